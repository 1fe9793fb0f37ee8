"""Only the allowed Host names are answered, so a DNS-rebinding page cannot sign in.

A sign-in with ``Host: evil.com`` and ``Sec-Fetch-Site: same-origin`` (what a DNS-rebinding page
sends: the attacker's name now points at 127.0.0.1) succeeded, so a loopback instance with the
README's default admin password could be driven from any web page; and ``Host`` was echoed into
absolute static URLs. Now only ``MOTIONSCRIBE_ALLOWED_HOSTS`` (default: the loopback names,
plus the host ``serve`` binds) may be named; anything else is a 400 before any route runs, and
pages link their static files by path.
"""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from app.config import LOOPBACK_HOSTS, Settings
from app.middleware import host_allowed
from tests.utils import make_user

PASSWORD = "correct horse battery"


@pytest.mark.parametrize(
    ("host", "allowed"),
    [
        (b"127.0.0.1:8000", True),
        (b"localhost", True),
        (b"LOCALHOST:8000", True),
        (b"[::1]:8000", True),
        (b"evil.com", False),
        (b"evil.com:8000", False),
        (b"127.0.0.1.evil.com", False),
        (b"", False),
        (b"a.example.org", True),  # *.example.org
        (b"example.org", False),
        (b"a.example.org.evil.com", False),
    ],
)
def test_host_allowed(host, allowed):
    patterns = frozenset({*LOOPBACK_HOSTS, "*.example.org"})
    assert host_allowed(host, patterns) is allowed


def test_a_star_allows_any_host():
    assert host_allowed(b"anything.example", frozenset({"*"}))


def test_allowed_hosts_come_from_the_environment_as_a_list(monkeypatch):
    monkeypatch.setenv("MOTIONSCRIBE_ALLOWED_HOSTS", "motionscribe.example.org, 10.0.0.5")
    assert Settings().allowed_host_names == frozenset({"motionscribe.example.org", "10.0.0.5"})
    monkeypatch.delenv("MOTIONSCRIBE_ALLOWED_HOSTS")
    assert Settings().allowed_host_names == LOOPBACK_HOSTS


def test_a_dns_rebinding_sign_in_is_refused(app, session_factory):
    make_user(session_factory, "admin", name="admin")
    with TestClient(app, base_url="http://evil.com:8000") as browser:
        for path in ("/api/v1/auth/login", "/login"):
            response = browser.post(
                path,
                data={"name": "admin", "password": PASSWORD},
                headers={"Sec-Fetch-Site": "same-origin"},
                follow_redirects=False,
            )
            assert response.status_code == 400, (path, response.text)
            assert "set-cookie" not in response.headers
            assert "not a host this server answers for" in response.json()["detail"]
            assert response.headers["x-content-type-options"] == "nosniff"  # still the edge's
        assert browser.get("/healthz").status_code == 400


def test_pages_link_their_static_files_by_path(app):
    with TestClient(app, base_url="http://localhost:8000") as browser:
        page = browser.get("/login")
    assert page.status_code == 200
    assert 'href="/static/css/app.css"' in page.text
    assert "http://localhost" not in page.text
