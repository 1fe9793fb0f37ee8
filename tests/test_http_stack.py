"""app.http_stack: the HTTP parser and event loop serve (and the benchmark's floor) run on."""

from __future__ import annotations

import pytest

from app import http_stack as http_stack_module
from app.http_stack import HttpStack, http_stack


def test_http_stack_auto_takes_the_c_parts_when_installed() -> None:
    # Both are dependencies (pyproject.toml): a plain install serves on them.
    assert http_stack() == HttpStack(http="httptools", loop="uvloop")
    assert str(http_stack()) == "httptools + uvloop"


def test_http_stack_auto_falls_back_to_pure_python(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(http_stack_module, "_installed", lambda module: False)
    assert http_stack() == HttpStack(http="h11", loop="asyncio")


def test_http_stack_named_choice_is_kept() -> None:
    assert http_stack("h11", "asyncio") == HttpStack(http="h11", loop="asyncio")
    assert http_stack("httptools", "asyncio") == HttpStack(http="httptools", loop="asyncio")


def test_http_stack_unknown_choice_is_refused() -> None:
    with pytest.raises(ValueError, match="http must be one of"):
        http_stack("zttp")
    with pytest.raises(ValueError, match="loop must be one of"):
        http_stack(loop="trio")
