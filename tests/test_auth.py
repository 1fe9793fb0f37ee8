"""Sign-in, session cookie + CSRF, bearer tokens, the rate limiter and every route's role."""

import threading

import pytest
from fastapi.testclient import TestClient

from app import ratelimit
from app.auth import SESSION_COOKIE
from app.ratelimit import DatabaseRateLimiter, RateLimited
from app.users import service as user_service
from tests.utils import make_user

PASSWORD = "correct horse battery"


def _login(client, name, password=PASSWORD, **kwargs):
    return client.post("/api/v1/auth/login", json={"name": name, "password": password}, **kwargs)


def _assert_error(response, status_code, *fragments):
    """The one error body shape: {"detail": "<message>"}."""
    assert response.status_code == status_code, response.text
    body = response.json()
    assert list(body) == ["detail"] and isinstance(body["detail"], str), body
    for fragment in fragments:
        assert fragment in body["detail"], body


# --- sign in and out ------------------------------------------------------------------------


def test_login_json_sets_session_cookie_and_returns_csrf(client, session_factory):
    make_user(session_factory, "annotator", name="ann")
    response = _login(client, "ann")
    assert response.status_code == 200, response.text
    body = response.json()
    assert body["user"]["name"] == "ann" and body["user"]["role"] == "annotator"
    assert "password_hash" not in body["user"]
    assert len(body["csrf_token"]) >= 20
    cookie = response.headers["set-cookie"]
    assert cookie.startswith(f"{SESSION_COOKIE}=")
    assert "HttpOnly" in cookie and "SameSite=lax" in cookie.replace("Lax", "lax")
    assert "Secure" not in cookie  # plain http (the test server)
    me = client.get("/api/v1/auth/me")
    assert me.status_code == 200
    assert me.json() == {"user": body["user"], "csrf_token": body["csrf_token"], "auth": "cookie"}


def test_login_form_signs_in(client, session_factory):
    make_user(session_factory, "researcher", name="res")
    response = client.post("/api/v1/auth/login", data={"name": "res", "password": PASSWORD})
    assert response.status_code == 200, response.text
    assert client.get("/api/v1/auth/me").json()["user"]["name"] == "res"


def test_login_cookie_secure_over_https(app, session_factory):
    make_user(session_factory, "annotator", name="tls")
    with TestClient(app, base_url="https://testserver") as client:
        response = _login(client, "tls")
    assert response.status_code == 200
    assert "Secure" in response.headers["set-cookie"]


@pytest.mark.parametrize(
    ("name", "password"), [("ann", "wrong password"), ("nobody", PASSWORD), ("ANN", PASSWORD)]
)
def test_login_wrong_credentials_401(client, session_factory, name, password):
    make_user(session_factory, "annotator", name="ann")
    response = _login(client, name, password)
    _assert_error(response, 401, "wrong user name or password")
    assert "set-cookie" not in response.headers
    _assert_error(client.get("/api/v1/auth/me"), 401, "sign in")


def test_login_deactivated_user_told_why_only_with_right_password(client, session_factory):
    user, _ = make_user(session_factory, "annotator", name="gone")
    with session_factory() as session:
        user_service.update(session=session, user=session.get(type(user), user.id), is_active=False)
    _assert_error(_login(client, "gone"), 403, "deactivated")
    # A wrong password learns nothing about the account.
    _assert_error(_login(client, "gone", "not the password"), 401, "wrong user name or password")
    page = client.post("/login", data={"name": "gone", "password": PASSWORD})
    assert page.status_code == 403 and "This account is deactivated" in page.text
    page = client.post("/login", data={"name": "gone", "password": "not the password"})
    assert page.status_code == 401 and "Wrong user name or password" in page.text


def test_login_token_only_user_cannot_sign_in(client, session_factory):
    make_user(session_factory, "admin", name="robot", password=None)
    _assert_error(_login(client, "robot", "anything at all"), 401)


@pytest.mark.parametrize(
    ("kwargs", "fragment"),
    [
        ({"json": {"name": "ann"}}, "password"),
        ({"content": b"{not json", "headers": {"content-type": "application/json"}}, "JSON"),
        ({"content": b"name=ann", "headers": {"content-type": "text/plain"}}, "JSON or as a form"),
        ({"json": {"name": "ann", "password": "x" * 2000}}, "password"),
    ],
)
def test_login_malformed_body_422(client, kwargs, fragment):
    _assert_error(client.post("/api/v1/auth/login", **kwargs), 422, fragment)


def test_logout_needs_csrf_then_clears_cookie(client, session_factory):
    make_user(session_factory, "annotator", name="ann")
    csrf = _login(client, "ann").json()["csrf_token"]
    _assert_error(client.post("/api/v1/auth/logout"), 403, "CSRF")
    assert client.get("/api/v1/auth/me").status_code == 200
    response = client.post("/api/v1/auth/logout", headers={"X-CSRF-Token": csrf})
    assert response.status_code == 204
    assert f'{SESSION_COOKIE}=""' in response.headers["set-cookie"]
    _assert_error(client.get("/api/v1/auth/me"), 401)


def test_read_me_with_bearer_token(client, session_factory):
    _, headers = make_user(session_factory, "researcher", name="api", password=None)
    body = client.get("/api/v1/auth/me", headers=headers).json()
    assert body["user"]["name"] == "api" and body["auth"] == "token" and body["csrf_token"] is None


@pytest.mark.parametrize(
    ("header", "fragment"),
    [("Bearer ms_not-a-real-token", "invalid or revoked"), ("Basic abc", "Bearer <token>")],
)
def test_bad_authorization_header_401(client, header, fragment):
    response = client.get("/api/v1/auth/me", headers={"Authorization": header})
    _assert_error(response, 401, fragment)
    assert response.headers["www-authenticate"] == "Bearer"


def test_tampered_session_cookie_is_ignored(client, session_factory):
    make_user(session_factory, "admin", name="adm")
    _login(client, "adm")
    value = client.cookies[SESSION_COOKIE]
    client.cookies.set(SESSION_COOKIE, value[:-2] + ("AA" if not value.endswith("AA") else "BB"))
    _assert_error(client.get("/api/v1/auth/me"), 401)


# --- CSRF on cookie sessions; none for bearer tokens ----------------------------------------


def test_cookie_post_without_csrf_403_with_csrf_passes(client, session_factory):
    make_user(session_factory, "admin", name="adm")
    csrf = _login(client, "adm").json()["csrf_token"]
    new_user = {"name": "newbie", "role": "annotator", "password": "long enough pw"}
    _assert_error(client.post("/api/v1/users", json=new_user), 403, "CSRF")
    wrong = client.post("/api/v1/users", json=new_user, headers={"X-CSRF-Token": csrf + "x"})
    _assert_error(wrong, 403, "CSRF")
    with session_factory() as session:
        assert user_service.get_by_name(session=session, name="newbie") is None
    ok = client.post("/api/v1/users", json=new_user, headers={"X-CSRF-Token": csrf})
    assert ok.status_code == 201, ok.text
    # Safe methods need no token.
    assert client.get("/api/v1/users").status_code == 200


def test_csrf_token_of_another_session_is_refused(app, client, session_factory):
    make_user(session_factory, "admin", name="adm")
    _login(client, "adm")
    with TestClient(app) as other:
        other_csrf = _login(other, "adm").json()["csrf_token"]
    response = client.post(
        "/api/v1/users",
        json={"name": "x1", "role": "annotator"},
        headers={"X-CSRF-Token": other_csrf},
    )
    _assert_error(response, 403, "CSRF")


def test_bearer_post_needs_no_csrf(client, session_factory):
    _, headers = make_user(session_factory, "admin", password=None)
    response = client.post(
        "/api/v1/users", json={"name": "viaapi", "role": "annotator"}, headers=headers
    )
    assert response.status_code == 201, response.text


# --- login rate limit ------------------------------------------------------------------------


@pytest.fixture()
def strict_login(app, settings):
    """Two sign-in attempts per name a minute (10 per address), counted from zero."""
    app.state.settings = settings.model_copy(update={"login_per_minute": 2})
    app.state.rate_limiter.reset()
    yield 2


def test_login_rate_limited_per_name_429(client, session_factory, strict_login):
    make_user(session_factory, "annotator", name="ann")
    make_user(session_factory, "annotator", name="bob")
    for _ in range(strict_login):
        assert _login(client, "ann", "wrong password").status_code == 401
    response = _login(client, "ann")  # right password, but over the limit
    _assert_error(response, 429, "too many sign-in attempts", "try again in")
    retry_after = int(response.headers["retry-after"])
    # A sliding window estimated from two fixed ones: the wait is under two windows.
    assert 1 <= retry_after <= 120
    assert "set-cookie" not in response.headers
    # Case and surrounding spaces do not give a name a fresh budget.
    _assert_error(_login(client, " ANN "), 429)
    # Another name from the same address still signs in.
    assert _login(client, "bob").status_code == 200


def test_login_rate_limited_per_address_429(client, session_factory, strict_login):
    budget = strict_login * ratelimit.LOGIN_IP_FACTOR
    for i in range(budget):
        assert _login(client, f"user{i}", "wrong password").status_code == 401
    _assert_error(_login(client, "fresh-name"), 429, "too many sign-in attempts")


def test_sliding_window_admits_again_after_window(app):
    # Windows of 60 s starting at t=6000: the previous window's count weighs less as it ages.
    now = [6000.0]
    limiter = DatabaseRateLimiter(app.state.engine, clock=lambda: now[0])
    for _ in range(3):
        assert limiter.hit("k", 3, 60) is None
        now[0] += 10
    retry_after = limiter.hit("k", 3, 60)  # t=6030: 3 in this window
    # Next window (t=6060) the 3 weigh 3 * (1 - f); one more fits once that is <= 2: f = 1/3.
    assert retry_after == pytest.approx(30 + 20)
    assert limiter.hit("other", 3, 60) is None  # keys are independent
    now[0] = 6060.0 + 20.0
    assert limiter.hit("k", 3, 60) is None  # 3 * (2/3) + 0 = 2 < 3
    assert limiter.hit("k", 3, 60) is not None  # 2 + 1 + 1 > 3: refused, and not counted
    now[0] = 6180.0  # two windows later everything has aged out
    for _ in range(3):
        assert limiter.hit("k", 3, 60) is None
    assert limiter.hit("k", 0, 60) is None  # limit 0: no limit


def test_rate_limit_error_says_when_to_retry(app):
    limiter = DatabaseRateLimiter(app.state.engine, clock=lambda: 6030.0)
    ratelimit.check(limiter, "k", 1, 60, "slow down")
    with pytest.raises(RateLimited, match="slow down; try again in") as err:
        ratelimit.check(limiter, "k", 1, 60, "slow down")
    # Limit 1: the event weighs on the whole next window too, so 30 s + 60 s.
    assert err.value.status_code == 429 and err.value.headers == {"Retry-After": "90"}


def test_rate_limit_counts_exactly_under_threads(app):
    limiter = DatabaseRateLimiter(app.state.engine, clock=lambda: 6000.0)
    accepted = []
    barrier = threading.Barrier(4)

    def hammer():
        barrier.wait()
        accepted.append(sum(limiter.hit("shared", 50, 60) is None for _ in range(40)))

    threads = [threading.Thread(target=hammer) for _ in range(4)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert sum(accepted) == 50


def test_limit_annotations_exempts_admins(app):
    limiter = DatabaseRateLimiter(app.state.engine, clock=lambda: 6000.0)
    for _ in range(2):
        ratelimit.limit_annotations(limiter, user_id=1, role="annotator", per_minute=2)
    with pytest.raises(RateLimited, match="at most 2 per minute"):
        ratelimit.limit_annotations(limiter, user_id=1, role="annotator", per_minute=2)
    for _ in range(50):
        ratelimit.limit_annotations(limiter, user_id=2, role="admin", per_minute=2)


# --- every route checks its role -------------------------------------------------------------

ROLE_TABLE = [
    ("GET", "/api/v1/auth/me", "annotator"),
    ("GET", "/api/v1/users", "admin"),
    ("POST", "/api/v1/users", "admin"),
    ("PATCH", "/api/v1/users/1", "admin"),
    ("POST", "/api/v1/users/1/tokens", "admin"),
    ("GET", "/api/v1/users/1/tokens", "admin"),
    ("DELETE", "/api/v1/tokens/1", "admin"),
    ("POST", "/api/v1/clips", "researcher"),
    ("GET", "/api/v1/clips", "annotator"),
    ("GET", "/api/v1/clips/1", "annotator"),
    ("GET", "/api/v1/clips/1/video", "annotator"),
    ("GET", "/api/v1/clips/1/poster", "annotator"),
    ("DELETE", "/api/v1/clips/1", "admin"),
]
BELOW = {"annotator": [], "researcher": ["annotator"], "admin": ["annotator", "researcher"]}


@pytest.mark.parametrize(("method", "path", "role"), ROLE_TABLE)
def test_route_requires_role(client, session_factory, method, path, role):
    _assert_error(client.request(method, path), 401, "sign in")
    for weaker in BELOW[role]:
        _, headers = make_user(session_factory, weaker, password=None)
        response = client.request(method, path, headers=headers)
        _assert_error(response, 403, f"needs the {role} role", f"you are {weaker}")
    _, headers = make_user(session_factory, role, password=None)
    # The role suffices: whatever the answer (404 for a missing id, 422 for an empty body),
    # it is not an authorisation error.
    assert client.request(method, path, headers=headers).status_code not in {401, 403}
