"""The HTTP stack uvicorn runs ``serve`` on: its HTTP parser and its event loop.

``auto`` takes uvicorn's C parts when they are installed (``httptools``, ``uvloop``: both are
dependencies) and falls back to the pure-Python ones (``h11``, ``asyncio``). The choice is
resolved here rather than left to uvicorn's own ``auto`` so that the start line can say which
stack runs, and so that ``bench/floor_server.py`` runs on the very same one
(docs/performance.md, "Annotators under load").
"""

from __future__ import annotations

import importlib.util
from dataclasses import dataclass

AUTO = "auto"
HTTP_PARSERS = frozenset({AUTO, "h11", "httptools"})
EVENT_LOOPS = frozenset({AUTO, "asyncio", "uvloop"})


@dataclass(frozen=True)
class HttpStack:
    http: str  # uvicorn's ``http``: h11 or httptools
    loop: str  # uvicorn's ``loop``: asyncio or uvloop

    def __str__(self) -> str:
        return f"{self.http} + {self.loop}"


def _installed(module: str) -> bool:
    return importlib.util.find_spec(module) is not None


def http_stack(http: str = AUTO, loop: str = AUTO) -> HttpStack:
    """The parser and loop to run on: ``auto`` is the C one when installed, else the Python
    one; a named one is taken as it is (uvicorn fails at start if it is missing)."""
    if http not in HTTP_PARSERS:
        raise ValueError(f"http must be one of {sorted(HTTP_PARSERS)} (got {http!r})")
    if loop not in EVENT_LOOPS:
        raise ValueError(f"loop must be one of {sorted(EVENT_LOOPS)} (got {loop!r})")
    if http == AUTO:
        http = "httptools" if _installed("httptools") else "h11"
    if loop == AUTO:
        loop = "uvloop" if _installed("uvloop") else "asyncio"
    return HttpStack(http=http, loop=loop)
