"""The request middleware: a request id, one access log line and the HTTP metrics per request.

Pure ASGI (no BaseHTTPMiddleware), so streamed exports and uploads pass through untouched.
"""

from __future__ import annotations

import logging
import time
from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from app import metrics
from app.logs import accept_request_id, reset_request_id, set_request_id

log = logging.getLogger("motionscribe.access")

REQUEST_ID_HEADER = b"x-request-id"


def route_template(scope: Scope, app_root: str = "") -> str:
    """The matched route's path template (``/api/v1/clips/{clip_id}``), never the raw path:
    metric labels must stay few however many clips there are.

    FastAPI hands over the route as its router declared it (``/clips/{clip_id}``), without the
    prefixes it was included under; those are the leading segments of the request path.
    ``app_root`` is the --root-path the server was given (not part of the template).
    """
    path = scope["path"].removeprefix(app_root) or "/"
    route = scope.get("route")
    own = getattr(route, "path", None)
    if isinstance(own, str) and own:
        own_segments = [part for part in own.split("/") if part]
        segments = [part for part in path.split("/") if part]
        prefix = segments[: max(0, len(segments) - len(own_segments))]
        return "/" + "/".join([*prefix, *own_segments])
    mounted = scope.get("root_path", "").removeprefix(app_root)
    if route is None and mounted:  # a Mount (the static files) matched
        return f"{mounted}/{{path}}"
    return "unmatched"


class RequestMiddleware:
    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        headers = dict(scope.get("headers") or [])
        raw = headers.get(REQUEST_ID_HEADER)
        request_id = accept_request_id(raw.decode("latin-1") if raw else None)
        app_root = scope.get("root_path", "")
        state: dict[str, Any] = scope.setdefault("state", {})
        state["request_id"] = request_id
        status = 500
        started = time.perf_counter()

        async def send_with_id(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = int(message["status"])
                message.setdefault("headers", [])
                message["headers"] = [
                    *[(k, v) for k, v in message["headers"] if k.lower() != REQUEST_ID_HEADER],
                    (REQUEST_ID_HEADER, request_id.encode("latin-1")),
                ]
            await send(message)

        token = set_request_id(request_id)
        try:
            await self.app(scope, receive, send_with_id)
        finally:
            seconds = time.perf_counter() - started
            method = scope["method"]
            route = route_template(scope, app_root)
            metrics.observe_request(method=method, route=route, status=status, seconds=seconds)
            path = scope["path"]
            user_id = state.get("user_id")
            log.info(
                "%s %s %d %.1f ms user=%s",
                method,
                path,
                status,
                seconds * 1000,
                user_id if user_id is not None else "-",
                extra={
                    "method": method,
                    "path": path,
                    "route": route,
                    "status": status,
                    "duration_ms": round(seconds * 1000, 1),
                    "user_id": user_id,
                    "client": _client(scope),
                },
            )
            reset_request_id(token)


def _client(scope: Scope) -> str | None:
    client = scope.get("client")
    return str(client[0]) if client else None
