"""Sessions are rows on the server and the cookie only names one: a saved cookie ends with
logout, a password reset or deactivation, and a forged one names nothing."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from itsdangerous import URLSafeTimedSerializer

from app.auth import SESSION_COOKIE
from app.config import DEFAULT_SECRET
from app.users.models import User, UserSession
from tests.utils import make_user

PASSWORD = "correct horse battery"


def _signed_in(app, name: str) -> tuple[TestClient, str]:
    client = TestClient(app)
    response = client.post("/api/v1/auth/login", json={"name": name, "password": PASSWORD})
    assert response.status_code == 200, response.text
    return client, response.json()["csrf_token"]


def _replay(app, cookie: str, csrf: str) -> tuple[int, int]:
    """(GET /auth/me, POST /sentences/check) with a saved cookie, as an attacker would."""
    with TestClient(app) as thief:
        thief.cookies.set(SESSION_COOKIE, cookie)
        me = thief.get("/api/v1/auth/me").status_code
        post = thief.post(
            "/api/v1/sentences/check",
            json={"sentence": "A person walks forward."},
            headers={"X-CSRF-Token": csrf},
        ).status_code
    return me, post


def test_saved_cookie_dies_with_api_logout(app, session_factory):
    make_user(session_factory, "annotator", name="ann")
    client, csrf = _signed_in(app, "ann")
    saved = client.cookies[SESSION_COOKIE]
    assert _replay(app, saved, csrf) == (200, 200)
    assert client.post("/api/v1/auth/logout", headers={"X-CSRF-Token": csrf}).status_code == 204
    assert _replay(app, saved, csrf) == (401, 401)


def test_saved_cookie_dies_with_web_logout(app, session_factory):
    make_user(session_factory, "annotator", name="ann")
    client, csrf = _signed_in(app, "ann")
    saved = client.cookies[SESSION_COOKIE]
    response = client.post("/logout", data={"csrf_token": csrf}, follow_redirects=False)
    assert response.status_code == 303
    assert _replay(app, saved, csrf) == (401, 401)


@pytest.mark.parametrize(
    "change", [{"password": "a brand new password"}, {"is_active": False}], ids=["password", "off"]
)
def test_saved_cookies_die_when_admin_resets_password_or_deactivates(app, session_factory, change):
    user, _ = make_user(session_factory, "annotator", name="ann")
    _, admin_headers = make_user(session_factory, "admin", password=None)
    first, csrf1 = _signed_in(app, "ann")
    second, csrf2 = _signed_in(app, "ann")
    saved = [(first.cookies[SESSION_COOKIE], csrf1), (second.cookies[SESSION_COOKIE], csrf2)]
    with TestClient(app) as admin:
        response = admin.patch(f"/api/v1/users/{user.id}", json=change, headers=admin_headers)
        assert response.status_code == 200, response.text
    for cookie, csrf in saved:
        assert _replay(app, cookie, csrf) == (401, 401)


def test_admin_lists_and_revokes_sessions(app, session_factory):
    user, _ = make_user(session_factory, "annotator", name="ann")
    _, admin_headers = make_user(session_factory, "admin", password=None)
    client, csrf = _signed_in(app, "ann")
    other, other_csrf = _signed_in(app, "ann")
    with TestClient(app) as admin:
        listed = admin.get(f"/api/v1/users/{user.id}/sessions", headers=admin_headers)
        assert listed.status_code == 200, listed.text
        rows = listed.json()
        assert len(rows) == 2 and all(r["active"] and r["revoked_at"] is None for r in rows)
        assert not any("token" in key or "csrf" in key for key in rows[0])
        newest = rows[0]["id"]
        revoked = admin.delete(f"/api/v1/sessions/{newest}", headers=admin_headers)
        assert revoked.status_code == 204
        # The newest session is `other`'s; `client` still works until everything is revoked.
        assert _replay(app, other.cookies[SESSION_COOKIE], other_csrf) == (401, 401)
        assert _replay(app, client.cookies[SESSION_COOKIE], csrf) == (200, 200)
        everything = admin.post(f"/api/v1/users/{user.id}/sessions/revoke", headers=admin_headers)
        assert everything.status_code == 200 and everything.json() == {"n_revoked": 1}
        assert _replay(app, client.cookies[SESSION_COOKIE], csrf) == (401, 401)
        rows = admin.get(f"/api/v1/users/{user.id}/sessions", headers=admin_headers).json()
        assert [r["active"] for r in rows] == [False, False]
        missing = admin.delete("/api/v1/sessions/999999", headers=admin_headers)
        assert missing.status_code == 404 and missing.json() == {
            "detail": "session 999999 not found"
        }


def test_sessions_api_is_admin_only(app, session_factory):
    user, headers = make_user(session_factory, "researcher", password=None)
    with TestClient(app) as client:
        for method, path in [
            ("GET", f"/api/v1/users/{user.id}/sessions"),
            ("POST", f"/api/v1/users/{user.id}/sessions/revoke"),
            ("DELETE", "/api/v1/sessions/1"),
        ]:
            assert client.request(method, path, headers=headers).status_code == 403


def test_cookie_carries_only_a_random_id(app, session_factory):
    make_user(session_factory, "admin", name="adm")
    client, _ = _signed_in(app, "adm")
    cookie = client.cookies[SESSION_COOKIE]
    assert "." not in cookie and len(cookie) >= 40  # no signed payload, 256 random bits
    with session_factory() as session:
        row = session.query(UserSession).one()
        assert row.token_sha256 != cookie  # the table keeps a digest, not the cookie


def test_cookie_forged_with_the_default_secret_is_refused(app, session_factory):
    """The old cookie format, signed with the public default secret, names an admin."""
    admin, _ = make_user(session_factory, "admin", name="adm")
    forged = URLSafeTimedSerializer(DEFAULT_SECRET, salt="ms-session").dumps(
        {"uid": admin.id, "csrf": "x"}
    )
    with TestClient(app) as attacker:
        attacker.cookies.set(SESSION_COOKIE, forged)
        assert attacker.get("/api/v1/auth/me").status_code == 401
        created = attacker.post(
            "/api/v1/users",
            json={"name": "mallory", "role": "admin", "password": "long enough pw"},
            headers={"X-CSRF-Token": "x"},
        )
        assert created.status_code == 401
    with session_factory() as session:
        assert session.query(User).filter_by(name="mallory").first() is None


def test_expired_session_is_refused(app, session_factory):
    from datetime import timedelta

    from app.db import utcnow

    make_user(session_factory, "annotator", name="ann")
    client, csrf = _signed_in(app, "ann")
    with session_factory() as session:
        row = session.query(UserSession).one()
        row.expires_at = utcnow() - timedelta(seconds=1)
        session.commit()
    assert _replay(app, client.cookies[SESSION_COOKIE], csrf) == (401, 401)
