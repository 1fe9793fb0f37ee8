"""GuardedRoute, the route class of every router: a route's body is capped, and none of it is
read before the sender is known to be allowed.

FastAPI reads and parses a route's body (``request.body()``, ``request.form()``) before it runs
the route's dependencies, which is where :mod:`app.auth` says who is asking. So without this,
anyone who can reach the port could make the server read a body of any size, into memory or a
spooled temporary file, before it answered 401. GuardedRoute puts two steps in front:

1. **The cap.** A body over the route's limit is refused with 413: at once when Content-Length
   declares it, else as soon as the bytes that arrived pass it. Multipart is no exception. The
   limit is one of :data:`BODY_LIMITS`, named on the endpoint with :func:`body_limit`
   (``default``: ``MOTIONSCRIBE_JSON_BODY_MAX_BYTES``; ``upload``: the BVH upload limit;
   ``sign-in``: 64 KiB) and read from the settings at request time.
2. **The gate.** A route whose dependencies need a signed-in user with some role
   (:func:`app.auth.gate_requirement` knows which do) and that reads a body has that user
   looked up, and the role checked, before a byte of the body is read: 401, 403 or the page
   redirect, as the dependency itself would answer. Routes that read no body are not gated:
   their dependencies run before anything else.

Routes without a user to check (sign-in, sign-out) are only capped.
"""

from __future__ import annotations

import asyncio
import re
import weakref
from collections.abc import Callable, Coroutine
from typing import Any, TypeVar

import anyio
from fastapi import Request, Response
from fastapi.dependencies.models import Dependant
from fastapi.routing import APIRoute
from starlette.exceptions import HTTPException
from starlette.types import Message, Receive

from app import auth
from app.config import Settings

# Room for the multipart framing and the small fields on top of an uploaded file itself.
MULTIPART_OVERHEAD_BYTES = 64 * 1024
# A sign-in or sign-out form: a name, two passwords of <= 1024 characters (each up to 12 bytes
# in JSON, as \\ud83d\\ude00), a next= path, a token.
SIGN_IN_BODY_MAX_BYTES = 64 * 1024

DEFAULT = "default"
UPLOAD = "upload"
SIGN_IN = "sign-in"
BODY_LIMITS = frozenset({DEFAULT, UPLOAD, SIGN_IN})
_BODY_LIMIT_ATTRIBUTE = "__motionscribe_body_limit__"

Endpoint = TypeVar("Endpoint", bound=Callable[..., Any])


def body_limit(kind: str) -> Callable[[Endpoint], Endpoint]:
    """Give an endpoint a body limit other than ``default`` (put it under ``@router.post``)."""
    if kind not in BODY_LIMITS:
        raise ValueError(f"body limit must be one of {sorted(BODY_LIMITS)} (got {kind!r})")

    def mark(endpoint: Endpoint) -> Endpoint:
        setattr(endpoint, _BODY_LIMIT_ATTRIBUTE, kind)
        return endpoint

    return mark


def max_body_bytes(kind: str, settings: Settings) -> tuple[int, str]:
    """The largest body a route of ``kind`` accepts, and what the 413 says."""
    if kind == UPLOAD:
        limit = settings.upload_max_bytes
        return (
            limit + MULTIPART_OVERHEAD_BYTES,
            f"the upload is larger than the limit of {limit} bytes",
        )
    limit = SIGN_IN_BODY_MAX_BYTES if kind == SIGN_IN else settings.json_body_max_bytes
    return limit, f"the request body is larger than the limit of {limit} bytes"


# Threads for the short database work of the busiest requests (the gate's look-up, the
# annotation insert), by database (bench/bench_annotators.py, docs/performance.md): on SQLite
# the database's work runs in this process too and one writer goes at a time, so 2 beat 4
# (p99 150 against 250 ms); on PostgreSQL a thread also waits for the server, and 4 did best
# (0.60x the floor, against 0.54x with 2 and 0.47x with 8). The work is short and holds the
# GIL: forty threads taking turns at it (the default pool) only add switching and tail latency.
DATABASE_THREADS = {"sqlite": 2}
DATABASE_THREADS_DEFAULT = 4


def database_threads(request: Request) -> anyio.CapacityLimiter:
    """This app's database threads on the running event loop. One loop per server process,
    but a limiter made on one loop never wakes waiters of another (tests run one app on many
    loops), so each loop has its own. Made here because anyio needs a running loop for it."""
    state = request.app.state
    per_loop: weakref.WeakKeyDictionary[asyncio.AbstractEventLoop, anyio.CapacityLimiter] = (
        state.database_threads
    )
    loop = asyncio.get_running_loop()
    limiter = per_loop.get(loop)
    if limiter is None:  # no await since the lookup: no other request can race to make one
        name = state.engine.dialect.name
        limiter = anyio.CapacityLimiter(DATABASE_THREADS.get(name, DATABASE_THREADS_DEFAULT))
        per_loop[loop] = limiter
    return limiter


class BodyTooLarge(HTTPException):
    """413, raised from inside ``receive`` too: FastAPI passes an HTTPException raised while it
    reads a body on as it is (any other error there becomes a 400)."""

    def __init__(self, detail: str) -> None:
        # The rest of the body is not read, so the connection cannot carry another request.
        super().__init__(status_code=413, detail=detail, headers={"Connection": "close"})


def _capped(receive: Receive, max_bytes: int, message: str) -> Receive:
    seen = 0

    async def capped() -> Message:
        nonlocal seen
        received = await receive()
        if received["type"] == "http.request":
            seen += len(received.get("body", b""))
            if seen > max_bytes:
                raise BodyTooLarge(message)
        return received

    return capped


# Deeper JSON than any of our bodies needs; far below what makes Python's parser recurse out.
MAX_JSON_DEPTH = 32
# A JSON string (skipped whole, escapes included) or a bracket: all that nesting depends on.
_JSON_NESTING = re.compile(rb'"[^"\\]*(?:\\.[^"\\]*)*"|[\[{\]}]')


def json_depth(body: bytes, *, stop_after: int = MAX_JSON_DEPTH) -> int:
    """How deep the arrays and objects of ``body`` nest (counting stops past ``stop_after``)."""
    depth = deepest = 0
    for token in _JSON_NESTING.finditer(body):
        first = body[token.start()]
        if first in b"[{":
            depth += 1
            if depth > deepest:
                deepest = depth
                if deepest > stop_after:
                    break
        elif first in b"]}":
            depth -= 1
    return deepest


class JsonTooDeep(HTTPException):
    def __init__(self) -> None:
        super().__init__(
            status_code=422, detail=f"the JSON body nests deeper than {MAX_JSON_DEPTH} levels"
        )


def _is_json(request: Request) -> bool:
    content_type = request.headers.get("content-type", "").split(";")[0].strip().lower()
    return content_type == "application/json" or content_type.endswith("+json")


def _requirement(dependant: Dependant) -> auth.GateRequirement | None:
    """The strictest user requirement among the route's dependencies, sub-dependencies too."""
    found: list[auth.GateRequirement] = []
    pending = [dependant]
    while pending:
        current = pending.pop()
        requirement = auth.gate_requirement(current.call)
        if requirement is not None:
            found.append(requirement)
        pending.extend(current.dependencies)
    return max(found, key=auth.GateRequirement.rank, default=None)


class GuardedRoute(APIRoute):
    """An APIRoute whose body is capped and read only after the gate (module docstring)."""

    def get_route_handler(self) -> Callable[[Request], Coroutine[Any, Any, Response]]:
        handle = super().get_route_handler()
        kind: str = getattr(self.endpoint, _BODY_LIMIT_ATTRIBUTE, DEFAULT)
        # FastAPI reads the body before the dependencies when the route declares one. Routes
        # that read theirs in a dependency or the endpoint name their limit (uploads, sign-in):
        # gated all the same, whatever the order of their dependencies.
        reads_body = self.body_field is not None or kind != DEFAULT
        requirement = _requirement(self.dependant) if reads_body else None

        async def guarded(request: Request) -> Response:
            max_bytes, message = max_body_bytes(kind, request.app.state.settings)
            declared = request.headers.get("content-length", "")
            if declared.isdigit() and int(declared) > max_bytes:
                raise BodyTooLarge(message)
            if requirement is not None:
                await anyio.to_thread.run_sync(
                    auth.pass_gate, request, requirement, limiter=database_threads(request)
                )
            capped = Request(request.scope, _capped(request.receive, max_bytes, message))
            if self.body_field is not None and _is_json(capped):
                # Read here (FastAPI then reuses it) to refuse nesting that would make the
                # parser recurse out, before it tries.
                if json_depth(await capped.body()) > MAX_JSON_DEPTH:
                    raise JsonTooDeep()
            return await handle(capped)

        return guarded
