"""ASGI middleware: a request id, one access log line and the HTTP metrics per request; the
security headers on every response; the cap on request bodies.

Pure ASGI (no BaseHTTPMiddleware), so streamed exports and uploads pass through untouched.
"""

from __future__ import annotations

import json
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


# No inline script or style anywhere (pages load static/js and static/css); data blocks are
# <script type="application/json">, which a CSP does not run. Nothing may frame a page.
CONTENT_SECURITY_POLICY = "; ".join(
    [
        "default-src 'self'",
        "script-src 'self'",
        "style-src 'self'",
        "img-src 'self' data:",
        "media-src 'self'",
        "connect-src 'self'",
        "font-src 'self'",
        "object-src 'none'",
        "base-uri 'none'",
        "form-action 'self'",
        "frame-ancestors 'none'",
    ]
)
SECURITY_HEADERS = [
    (b"content-security-policy", CONTENT_SECURITY_POLICY.encode()),
    (b"x-frame-options", b"DENY"),
    (b"x-content-type-options", b"nosniff"),
    (b"referrer-policy", b"same-origin"),
    (b"cross-origin-opener-policy", b"same-origin"),
]
# Sent only over TLS (a browser ignores it over plain http, and must not learn it there).
HSTS = (b"strict-transport-security", b"max-age=31536000; includeSubDomains")


class SecurityHeaders:
    """Add the headers above to every HTTP response that does not set them itself."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        extra = [*SECURITY_HEADERS, HSTS] if scope.get("scheme") == "https" else SECURITY_HEADERS

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                headers = list(message.get("headers", []))
                present = {name.lower() for name, _ in headers}
                headers += [(name, value) for name, value in extra if name not in present]
                message = {**message, "headers": headers}
            await send(message)

        await self.app(scope, receive, send_with_headers)


class BodySizeLimit:
    """Refuse (413) a request body over ``max_bytes``, except multipart uploads, which the
    upload readers hold to their own, larger limit while they stream.

    The body is read up to the limit before the application sees it (JSON bodies are parsed
    whole anyway), so an oversized body costs at most ``max_bytes`` of memory, whether or not
    it declared a Content-Length.
    """

    def __init__(self, app: ASGIApp, *, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http" or self.max_bytes <= 0:
            await self.app(scope, receive, send)
            return
        headers = {name.lower(): value for name, value in scope.get("headers", [])}
        content_type = headers.get(b"content-type", b"").split(b";")[0].strip().lower()
        if content_type == b"multipart/form-data":
            await self.app(scope, receive, send)
            return
        declared = headers.get(b"content-length", b"")
        if declared.isdigit() and int(declared) > self.max_bytes:
            await self._refuse(send)
            return
        body = bytearray()
        more = True
        while more:
            message = await receive()
            if message["type"] == "http.disconnect":
                return
            body += message.get("body", b"")
            more = bool(message.get("more_body", False))
            if len(body) > self.max_bytes:
                await self._refuse(send)
                return
        replayed = False

        async def replay() -> Message:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": bytes(body), "more_body": False}
            return await receive()

        await self.app(scope, replay, send)

    async def _refuse(self, send: Send) -> None:
        content = json.dumps(
            {"detail": f"the request body is larger than the limit of {self.max_bytes} bytes"}
        ).encode()
        await send(
            {
                "type": "http.response.start",
                "status": 413,
                "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(content)).encode()),
                    (b"connection", b"close"),
                ],
            }
        )
        await send({"type": "http.response.body", "body": content})
