"""One request straight to an ASGI app, counting every body byte the app pulls."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from typing import Any

import anyio

CHUNK = b"-" * 65536
ENDLESS = 8 * 1024 * 1024  # "endless": more than any cap but the upload limit's


def call(
    app: Any, method: str, path: str, headers: dict[str, str], *, body: bytes | None = None
) -> tuple[int, int]:
    """Send one request; returns (status, body bytes the app pulled).

    Without ``body`` the body is endless (until ``ENDLESS`` bytes), so a route that reads it
    whole shows as pulling them all; with it, that body in 64 KiB pieces.
    """
    pulled = 0
    status: list[int] = []
    pieces = (
        None
        if body is None
        else [body[i : i + len(CHUNK)] for i in range(0, len(body), len(CHUNK))]
    )

    async def receive() -> dict[str, Any]:
        nonlocal pulled
        if pieces is not None:
            if not pieces:
                await anyio.sleep_forever()  # the client stays: no disconnect
            piece = pieces.pop(0)
            pulled += len(piece)
            return {"type": "http.request", "body": piece, "more_body": bool(pieces)}
        if pulled >= ENDLESS:
            return {"type": "http.request", "body": b"", "more_body": False}
        pulled += len(CHUNK)
        return {"type": "http.request", "body": CHUNK, "more_body": True}

    async def send(message: dict[str, Any]) -> None:
        if message["type"] == "http.response.start":
            status.append(message["status"])

    scope = {
        "type": "http",
        "asgi": {"version": "3.0"},
        "http_version": "1.1",
        "method": method,
        "scheme": "http",
        "path": path,
        "raw_path": path.encode(),
        "query_string": b"",
        "root_path": "",
        "headers": [(b"host", b"testserver")]
        + [(k.lower().encode(), v.encode()) for k, v in headers.items()],
        "client": ("127.0.0.1", 40000),
        "server": ("testserver", 80),
    }

    async def run() -> None:
        await app(scope, receive, send)

    # Its own thread: the browser tests' Playwright keeps an event loop in the main thread.
    with ThreadPoolExecutor(1) as pool:
        pool.submit(anyio.run, run).result()
    return status[0], pulled
