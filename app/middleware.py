"""ASGI middleware, one layer at the edge of every HTTP request: a request id, one access log
line and the HTTP metrics; the security headers on every response. (Request bodies are capped
by each route, before anything reads them: app/routing.py.)

One pure ASGI layer (no BaseHTTPMiddleware), so streamed exports and uploads pass through
untouched, and each message passes one wrapper, not three (the busiest route is a few hundred
microseconds of Python all told; docs/performance.md).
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


def host_allowed(host: bytes, patterns: frozenset[str]) -> bool:
    """Whether a Host header names one of ``patterns`` (lower-case names; ``*.example.org``
    for its subdomains; ``*`` for any). The port does not count."""
    if "*" in patterns:
        return True
    name = host.decode("latin-1").strip().lower()
    if name.startswith("["):  # [::1]:8000
        name = name[1 : name.find("]")] if "]" in name else ""
    elif name.count(":") == 1:
        name = name.partition(":")[0]
    if not name:
        return False
    if name in patterns:
        return True
    return any(p.startswith("*.") and name.endswith(p[1:]) for p in patterns)


class HttpEdge:
    """Around every HTTP request:

    - a request id (the client's ``X-Request-ID`` if it is sane, else a new one) in the logs
      and on the response;
    - one access line and the request metrics when the request ends, errors included;
    - the security headers on every response that does not set them itself (HSTS over TLS),
      and ``Cache-Control: no-store`` on an authenticated one that sets no Cache-Control;
    - a Host header outside ``allowed_hosts`` refused (400) before anything else runs.
    """

    def __init__(self, app: ASGIApp, *, allowed_hosts: frozenset[str]) -> None:
        self.app = app
        self.allowed_hosts = allowed_hosts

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
        security = [*SECURITY_HEADERS, HSTS] if scope.get("scheme") == "https" else SECURITY_HEADERS
        own_headers = [*security, (REQUEST_ID_HEADER, request_id.encode("latin-1"))]
        status = 500
        started = time.perf_counter()

        async def send_with_headers(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = int(message["status"])
                sent = [
                    (name, value)
                    for name, value in message.get("headers", [])
                    if name.lower() != REQUEST_ID_HEADER
                ]
                present = {name.lower() for name, _ in sent}
                sent += [(name, value) for name, value in own_headers if name not in present]
                if b"cache-control" not in present and state.get("user_id") is not None:
                    # What a signed-in user was shown stays out of every cache.
                    sent.append((b"cache-control", b"no-store"))
                message = {**message, "headers": sent}
            await send(message)

        token = set_request_id(request_id)
        try:
            if host_allowed(headers.get(b"host", b""), self.allowed_hosts):
                await self.app(scope, receive, send_with_headers)
            else:
                await _refuse_host(send_with_headers)
        finally:
            seconds = time.perf_counter() - started
            self._log(scope, state, route_template(scope, app_root), status, seconds)
            reset_request_id(token)

    @staticmethod
    def _log(scope: Scope, state: dict[str, Any], route: str, status: int, seconds: float) -> None:
        method = scope["method"]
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


async def _refuse_host(send: Send) -> None:
    detail = "the Host header is not a host this server answers for (MOTIONSCRIBE_ALLOWED_HOSTS)"
    body = json.dumps({"detail": detail}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": 400,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})


def _client(scope: Scope) -> str | None:
    client = scope.get("client")
    return str(client[0]) if client else None
