"""The sign-in form refuses a submission from another site (login CSRF: a page that signs the
visitor's browser into the attacker's account, their sentences then credited to the attacker).

The real attack runs in Chromium: the attacker's page is served from another port of 127.0.0.1,
which is another origin but the *same site* (ports do not count), so Chromium sends
``Sec-Fetch-Site: same-site``; only ``same-origin`` (and ``none``) may sign in.
"""

from __future__ import annotations

import http.server
import threading

import pytest
from fastapi.testclient import TestClient

from tests.utils import free_port, make_user
from tests.utils.browser import sign_in

PASSWORD = "correct horse battery"


@pytest.mark.parametrize(
    ("headers", "status"),
    [
        ({"Sec-Fetch-Site": "cross-site"}, 403),
        ({"Sec-Fetch-Site": "same-site"}, 403),
        ({"Sec-Fetch-Site": "same-origin"}, 200),
        ({"Sec-Fetch-Site": "none"}, 200),
        ({"Origin": "http://evil.example"}, 403),
        ({"Origin": "null"}, 403),
        ({"Origin": "http://testserver"}, 200),
        ({}, 200),  # scripts and curl send neither
    ],
)
def test_login_checks_where_it_came_from(app, session_factory, headers, status):
    make_user(session_factory, "annotator", name="attacker")
    with TestClient(app) as browser:
        for path, kwargs in [
            ("/api/v1/auth/login", {"data": {"name": "attacker", "password": PASSWORD}}),
            ("/login", {"data": {"name": "attacker", "password": PASSWORD}}),
        ]:
            response = browser.post(path, headers=headers, follow_redirects=False, **kwargs)
            expected = 303 if (path == "/login" and status == 200) else status
            assert response.status_code == expected, (path, response.text)
            if status == 403:
                assert "set-cookie" not in response.headers
                assert "another site" in response.text
            browser.cookies.clear()


class _AttackerPage(http.server.BaseHTTPRequestHandler):
    target = ""

    def do_GET(self):  # noqa: N802 - the stdlib's name
        body = f"""<!doctype html><html><body>
<form id="f" method="post" action="{self.target}">
  <input name="name" value="attacker"><input name="password" value="{PASSWORD}">
</form>
<script>document.getElementById("f").submit();</script>
</body></html>""".encode()
        self.send_response(200)
        self.send_header("Content-Type", "text/html")
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *args):
        pass


@pytest.mark.parametrize("target", ["/login", "/api/v1/auth/login"])
def test_cross_site_page_cannot_sign_the_browser_in(live_server, page, session_factory, target):
    make_user(session_factory, "annotator", name="attacker")
    make_user(session_factory, "annotator", name="victim")
    handler = type("Handler", (_AttackerPage,), {"target": live_server + target})
    evil = http.server.ThreadingHTTPServer(("127.0.0.1", free_port()), handler)
    threading.Thread(target=evil.serve_forever, daemon=True).start()
    try:
        with page.expect_response(lambda r: r.url.startswith(live_server + target)) as info:
            page.goto(f"http://127.0.0.1:{evil.server_address[1]}/")
        assert info.value.status == 403
        assert info.value.request.header_value("sec-fetch-site") == "same-site"
        assert not [c for c in page.context.cookies() if c["name"] == "ms_session"]
        page.goto(f"{live_server}/annotate")
        assert "/login" in page.url  # still signed out
    finally:
        evil.shutdown()
    # The victim's own sign-in on the real page still works.
    sign_in(page, live_server, "victim")
    assert page.url.rstrip("/") == live_server
