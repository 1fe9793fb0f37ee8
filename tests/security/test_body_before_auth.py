"""Nobody reads a body for a sender who may not send it.

1. A 2 GB body sent as ``multipart/form-data`` to ``POST /api/v1/sentences/check`` without
   signing in was read whole before the 401 (server memory 323 MB -> 4.15 GB): the edge skipped
   its 1 MiB cap for multipart, and FastAPI parses a body before the route's dependencies say
   who is asking.
2. ``POST /login`` with a 1.5 GB file part was spooled to a temporary file before the answer.

Every route of the app is a GuardedRoute (app/routing.py). Here each route that reads a body is
sent an endless body, straight to the ASGI app so that every byte the app pulls is counted:
without credentials, with a made-up token, with a cookie but no CSRF token and with too low a
role, it answers at once and pulls nothing; the routes open to everyone (sign-in, sign-out) stop
at their small cap. Then the same over a real socket to uvicorn.
"""

from __future__ import annotations

import ast
import re
import socket
from typing import Any

import pytest
from fastapi import FastAPI
from fastapi.routing import APIRoute

from app.auth import AnnotatorUser
from app.routing import DEFAULT, SIGN_IN_BODY_MAX_BYTES, GuardedRoute, _requirement
from app.users import sessions as session_service
from tests.utils import REPO_ROOT, make_user
from tests.utils.asgi import CHUNK, ENDLESS, call

CONTENT_TYPES = {
    "json": "application/json",
    "multipart": "multipart/form-data; boundary=x",  # the attack's
}
# Open to everyone, so only capped: the forms that sign in and out.
PUBLIC_BODY_ROUTES = {("POST", "/login"), ("POST", "/logout"), ("POST", "/api/v1/auth/login")}


def all_routes(routes: list[Any], prefix: str = "") -> list[tuple[str, Any]]:
    """(full path, route) of every route, through included routers: FastAPI 0.16x keeps an
    included router as one entry (its ``original_router`` under ``include_context.prefix``)."""
    found = []
    for route in routes:
        included = getattr(route, "original_router", None)
        if included is not None:
            found += all_routes(included.routes, prefix + route.include_context.prefix)
        elif hasattr(route, "path"):
            found.append((prefix + route.path, route))
    return found


def body_routes(app: FastAPI) -> list[tuple[str, str, GuardedRoute]]:
    """(method, path with made-up ids, route) of every route that reads a request body."""
    found = []
    for full_path, route in all_routes(app.routes):
        if not isinstance(route, GuardedRoute):
            continue
        kind = getattr(route.endpoint, "__motionscribe_body_limit__", "default")
        if route.body_field is None and kind == DEFAULT:
            continue
        path = re.sub(r"\{[^}]+\}", "1", full_path)
        for method in sorted(route.methods):
            found.append((method, path, route))
    return found


def test_every_route_is_a_guarded_route(app):
    routes = all_routes(app.routes)
    plain = [
        f"{sorted(route.methods)} {path}"
        for path, route in routes
        if isinstance(route, APIRoute) and not isinstance(route, GuardedRoute)
    ]
    assert plain == []
    assert sum(isinstance(route, GuardedRoute) for _, route in routes) > 50


def test_no_router_is_included_with_dependencies_the_gate_would_not_see():
    """The gate reads each route's own dependencies; role checks on include_router() calls
    would be added beside them (FastAPI 0.16x), out of its sight. Keep them on the routes."""
    for path in sorted((REPO_ROOT / "app").rglob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Call) and getattr(node.func, "attr", "") == "include_router":
                keywords = {keyword.arg for keyword in node.keywords}
                assert "dependencies" not in keywords, f"{path}:{node.lineno}"


def test_a_plain_route_reads_the_whole_body_before_it_says_401(app):
    """What the gate is for: FastAPI parses the body before the dependencies run."""
    plain = FastAPI()
    plain.state.session_factory = app.state.session_factory
    plain.state.settings = app.state.settings

    @plain.post("/check")
    def check(body: dict[str, str], user: AnnotatorUser) -> None: ...

    assert not isinstance(plain.routes[-1], GuardedRoute)
    status, pulled = call(plain, "POST", "/check", {"content-type": "application/json"})
    assert status in (401, 422) and pulled >= ENDLESS


def test_the_routes_that_read_a_body_are_the_ones_expected(app):
    routes = body_routes(app)
    public = {
        (method, path) for method, path, route in routes if _requirement(route.dependant) is None
    }
    assert public == PUBLIC_BODY_ROUTES
    assert len(routes) - len(public) >= 15  # the API's JSON and upload routes (17 today)
    assert ("POST", "/api/v1/sentences/check") in {(m, p) for m, p, _ in routes}


@pytest.mark.parametrize("content_type", sorted(CONTENT_TYPES))
def test_no_body_is_read_before_the_sender_is_known(app, content_type):
    headers = {"content-type": CONTENT_TYPES[content_type], "transfer-encoding": "chunked"}
    for method, path, route in body_routes(app):
        requirement = _requirement(route.dependant)
        status, pulled = call(app, method, path, headers)
        if requirement is None:
            # Open to all, so capped small: refused once the cap is passed (a form sent as JSON
            # is not read at all, and answered as an empty form).
            assert pulled <= SIGN_IN_BODY_MAX_BYTES + len(CHUNK), (path, status, pulled)
            assert status >= 400 or pulled == 0, (path, status, pulled)
            continue
        expected = 303 if requirement.page else 401
        assert (status, pulled) == (expected, 0), f"{method} {path}"
        bogus = {**headers, "authorization": "Bearer not-a-token"}
        assert call(app, method, path, bogus) == (401, 0), f"{method} {path}"


def test_too_low_a_role_or_no_csrf_token_is_refused_before_the_body(app, session_factory):
    annotator, token_headers = make_user(session_factory, "annotator", password=None)
    with session_factory() as session:
        _row, secret = session_service.create(
            session=session, user=annotator, max_age_s=3600, address=None, user_agent=None
        )
    headers = {"content-type": "application/json", "transfer-encoding": "chunked"}
    checked = 0
    for method, path, route in body_routes(app):
        requirement = _requirement(route.dependant)
        if requirement is None or requirement.page:
            continue
        # A browser session that does not send the CSRF token: 403, nothing read.
        cookie = {**headers, "cookie": f"ms_session={secret}"}
        assert call(app, method, path, cookie) == (403, 0), f"{method} {path}"
        if requirement.role != "annotator":
            assert call(app, method, path, {**headers, **token_headers}) == (403, 0), path
            checked += 1
    assert checked >= 10


def test_a_declared_body_over_the_cap_is_refused_unread(app, session_factory):
    _, headers = make_user(session_factory, "admin", password=None)
    huge = {**headers, "content-type": "multipart/form-data; boundary=x"}
    huge["content-length"] = str(2 * 1024**3)
    for method, path, _route in body_routes(app):
        assert call(app, method, path, huge) == (413, 0), f"{method} {path}"
        anonymous = {k: v for k, v in huge.items() if k != "Authorization"}
        assert call(app, method, path, anonymous) == (413, 0), f"{method} {path}"


def test_a_signed_in_sender_is_still_held_to_the_cap(app, session_factory, settings):
    _, headers = make_user(session_factory, "annotator", password=None)
    headers = {**headers, "content-type": "multipart/form-data; boundary=x"}
    status, pulled = call(app, "POST", "/api/v1/sentences/check", headers)
    assert status == 413
    assert pulled <= settings.json_body_max_bytes + len(CHUNK)


def _exchange(port: int, head: str, body: bytes = b"") -> str:
    """Send a request head (and body) over a socket; the status line of the answer."""
    with socket.create_connection(("127.0.0.1", port), timeout=10) as connection:
        connection.sendall(head.encode() + body)
        answer = connection.recv(4096).decode("latin-1")
    return answer.split("\r\n", 1)[0]


def test_the_attacks_over_a_real_socket(live_server):
    port = int(live_server.rsplit(":", 1)[1])
    # 1. The multipart body to a JSON route: 401 on the head alone, not a byte sent.
    head = (
        "POST /api/v1/sentences/check HTTP/1.1\r\nHost: 127.0.0.1\r\n"
        "Content-Type: multipart/form-data; boundary=x\r\nTransfer-Encoding: chunked\r\n\r\n"
    )
    assert _exchange(port, head) == "HTTP/1.1 401 Unauthorized"
    declared = head.replace("Transfer-Encoding: chunked", f"Content-Length: {2 * 1024**3}")
    assert _exchange(port, declared) == "HTTP/1.1 413 Request Entity Too Large"
    # 2. The sign-in form with a 1.5 GB file part: 413 on the head when declared, and after
    # 64 KiB when streamed.
    login = (
        "POST /login HTTP/1.1\r\nHost: 127.0.0.1\r\n"
        f"Content-Type: multipart/form-data; boundary=x\r\nContent-Length: {1500 * 1024**2}\r\n\r\n"
    )
    assert _exchange(port, login) == "HTTP/1.1 413 Request Entity Too Large"
    part = (
        b'--x\r\nContent-Disposition: form-data; name="name"; filename="a"\r\n\r\n' + b"x" * 100_000
    )
    chunked = login.replace(f"Content-Length: {1500 * 1024**2}", "Transfer-Encoding: chunked")
    body = f"{len(part):x}\r\n".encode() + part + b"\r\n"
    assert _exchange(port, chunked, body) == "HTTP/1.1 413 Request Entity Too Large"
