"""Every page carries the security headers and loads nothing from third parties (found: a page
on another port framed the signed-in /admin, and Swagger UI came from a CDN).

Every page is opened in Chromium under the strict Content-Security-Policy, and must load with
no CSP violation and no failed request of its own; a page elsewhere cannot frame it.
"""

from __future__ import annotations

import http.server
import threading

import numpy as np
import pytest
from fastapi.testclient import TestClient

from app.clips import service as clip_service
from app.demo.synthetic import make_clip
from tests.utils import free_port, make_user
from tests.utils.browser import sign_in

PAGES = ["/", "/annotate", "/clips", "/clips/{clip}/segment", "/models", "/describe", "/admin"]


def test_every_response_has_security_headers(client, session_factory):
    _, headers = make_user(session_factory, "admin", password=None)
    for path in ["/login", "/api/v1/auth/me", "/static/css/app.css", "/docs", "/nowhere"]:
        response = client.get(path, headers=headers)
        policy = response.headers.get("content-security-policy", "")
        for directive in ["default-src 'self'", "script-src 'self'", "frame-ancestors 'none'"]:
            assert directive in policy, (path, policy)
        assert "unsafe-inline" not in policy and "unsafe-eval" not in policy
        assert response.headers.get("x-frame-options") == "DENY"
        assert response.headers.get("x-content-type-options") == "nosniff"
        assert response.headers.get("referrer-policy") == "same-origin"
        assert "strict-transport-security" not in response.headers  # plain http


def test_hsts_only_over_tls(app):
    with TestClient(app, base_url="https://testserver") as client:
        response = client.get("/login")
    assert response.headers.get("strict-transport-security", "").startswith("max-age=")


def test_docs_load_nothing_from_elsewhere(client):
    page = client.get("/docs").text
    assert "cdn" not in page.lower() and "https://" not in page and "<script>" not in page
    for asset in ["/docs/assets/swagger-ui-bundle.js", "/docs/assets/swagger-ui.css"]:
        assert client.get(asset).status_code == 200
    assert client.get("/redoc").status_code == 404  # ReDoc would come from a CDN


def _watch(page, problems: list[str], base: str) -> None:
    page.on(
        "console",
        lambda m: (
            problems.append(f"console {m.type}: {m.text}")
            if m.type == "error" or "Content Security Policy" in m.text
            else None
        ),
    )
    page.on("pageerror", lambda e: problems.append(f"page error: {e}"))
    page.on(
        "requestfailed",
        # Requests a navigation cancels (ERR_ABORTED) are not failures of the page.
        lambda r: (
            problems.append(f"request failed: {r.url} {r.failure}")
            if r.url.startswith(base) and "ERR_ABORTED" not in (r.failure or "")
            else None
        ),
    )


@pytest.mark.slow
def test_every_page_works_under_the_csp(live_server, page, app, session_factory):
    make_user(session_factory, "admin", name="ada")
    data = make_clip("walk", rng=np.random.default_rng(3), duration_s=2.0).encode()
    with session_factory() as session:
        clip, _ = clip_service.create_from_upload(
            session=session,
            media_dir=app.state.settings.media_dir,
            filename="walk.bvh",
            data=data,
            uploaded_by=None,
        )
    problems: list[str] = []
    _watch(page, problems, live_server)
    # Chromium reports each blocked inline script/style/eval as a securitypolicyviolation event.
    page.add_init_script(
        "window.__csp = []; document.addEventListener('securitypolicyviolation',"
        " e => window.__csp.push(e.violatedDirective + ' ' + e.blockedURI));"
    )
    sign_in(page, live_server, "ada")
    for path in [*PAGES, "/docs"]:
        response = page.goto(live_server + path.format(clip=clip.id))
        assert response.status == 200, path
        page.wait_for_load_state("networkidle")
        assert page.evaluate("window.__csp") == [], path
    page.goto(live_server + "/docs")
    page.wait_for_selector(".opblock", timeout=20_000)  # Swagger UI rendered the operations
    assert page.evaluate("window.__csp") == []
    # A video that has not been rendered yet is a 404 the clips page expects; anything else
    # that failed is a problem.
    problems = [p for p in problems if "404" not in p]
    assert problems == [], problems


class _Framer(http.server.BaseHTTPRequestHandler):
    target = ""

    def do_GET(self):  # noqa: N802 - the stdlib's name
        body = f'<!doctype html><iframe id="f" src="{self.target}"></iframe>'.encode()
        self.send_response(200)
        self.send_header("Content-Type", "text/html")
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *args):
        pass


def test_another_port_cannot_frame_admin(live_server, page, session_factory):
    make_user(session_factory, "admin", name="ada")
    sign_in(page, live_server, "ada")
    handler = type("Handler", (_Framer,), {"target": f"{live_server}/admin"})
    evil = http.server.ThreadingHTTPServer(("127.0.0.1", free_port()), handler)
    threading.Thread(target=evil.serve_forever, daemon=True).start()
    try:
        page.goto(f"http://127.0.0.1:{evil.server_address[1]}/")
        page.wait_for_timeout(1000)
        [frame] = page.frames[1:]
        # Chromium replaces a refused frame with its own error page; the admin page never
        # renders inside it.
        assert not frame.url.startswith(live_server), frame.url
        assert "Users and roles" not in frame.content()
    finally:
        evil.shutdown()
