"""Admin user management: accounts, roles, passwords and API tokens."""

import threading

import pytest
from fastapi.testclient import TestClient

from tests.utils import make_user

USERS = "/api/v1/users"


@pytest.fixture()
def admin_headers(session_factory):
    return make_user(session_factory, "admin", name="root", password=None)[1]


def _error(response, status_code, fragment):
    assert response.status_code == status_code, response.text
    assert response.json() == {"detail": response.json()["detail"]}
    assert fragment in response.json()["detail"]


def test_create_user_and_sign_in(client, admin_headers):
    response = client.post(
        USERS,
        json={"name": "alice", "role": "researcher", "password": "s3cret-enough"},
        headers=admin_headers,
    )
    assert response.status_code == 201, response.text
    body = response.json()
    assert body["name"] == "alice" and body["role"] == "researcher" and body["is_active"]
    assert set(body) == {"id", "name", "role", "is_active", "created_at"}
    login = client.post("/api/v1/auth/login", json={"name": "alice", "password": "s3cret-enough"})
    assert login.status_code == 200 and login.json()["user"]["id"] == body["id"]


@pytest.mark.parametrize(
    ("payload", "status_code", "fragment"),
    [
        ({"name": "bob", "role": "superuser"}, 422, "role must be one of"),
        ({"name": "bob", "role": "annotator", "password": "short"}, 422, "at least 8"),
        ({"name": "bad name!", "role": "annotator"}, 422, "user name must be"),
        ({"name": "root", "role": "annotator"}, 409, "already exists"),
    ],
)
def test_create_user_rejects_bad_input(client, admin_headers, payload, status_code, fragment):
    _error(client.post(USERS, json=payload, headers=admin_headers), status_code, fragment)


def test_read_users_lists_in_order_with_paging(client, session_factory, admin_headers):
    for name in ("u1", "u2", "u3"):
        make_user(session_factory, "annotator", name=name, password=None)
    names = [u["name"] for u in client.get(USERS, headers=admin_headers).json()]
    assert names == ["root", "u1", "u2", "u3"]
    page = client.get(USERS, params={"offset": 1, "limit": 2}, headers=admin_headers).json()
    assert [u["name"] for u in page] == ["u1", "u2"]


def test_update_user_role_password_and_active(client, session_factory, admin_headers):
    user, user_headers = make_user(session_factory, "annotator", name="ann")
    path = f"{USERS}/{user.id}"
    response = client.patch(path, json={"role": "researcher"}, headers=admin_headers)
    assert response.status_code == 200 and response.json()["role"] == "researcher"
    assert client.get("/api/v1/auth/me", headers=user_headers).json()["user"]["role"] == (
        "researcher"
    )
    assert client.patch(
        path, json={"password": "a brand new one"}, headers=admin_headers
    ).is_success
    login = client.post("/api/v1/auth/login", json={"name": "ann", "password": "a brand new one"})
    assert login.status_code == 200
    response = client.patch(path, json={"is_active": False}, headers=admin_headers)
    assert response.status_code == 200 and response.json()["is_active"] is False
    # A deactivated user's tokens and cookie stop working.
    _error(client.get("/api/v1/auth/me", headers=user_headers), 401, "invalid or revoked")
    _error(client.get("/api/v1/auth/me"), 401, "sign in")
    _error(client.patch(path, json={"role": "boss"}, headers=admin_headers), 422, "role")
    _error(client.patch(f"{USERS}/9999", json={}, headers=admin_headers), 404, "user 9999")


def test_update_user_keeps_last_active_admin(client, session_factory, admin_headers):
    me = client.get("/api/v1/auth/me", headers=admin_headers).json()["user"]
    path = f"{USERS}/{me['id']}"
    _error(client.patch(path, json={"role": "annotator"}, headers=admin_headers), 409, "last")
    _error(client.patch(path, json={"is_active": False}, headers=admin_headers), 409, "last")
    other, _ = make_user(session_factory, "admin", password=None)
    response = client.patch(path, json={"role": "researcher"}, headers=admin_headers)
    assert response.status_code == 200
    assert response.json()["role"] == "researcher"


def test_issue_list_and_revoke_token(client, session_factory, admin_headers):
    user, _ = make_user(session_factory, "researcher", name="api-user", password=None)
    issued = client.post(
        f"{USERS}/{user.id}/tokens", json={"name": "bulk import"}, headers=admin_headers
    )
    assert issued.status_code == 201, issued.text
    body = issued.json()
    assert body["token"].startswith("ms_") and body["name"] == "bulk import"
    token_headers = {"Authorization": f"Bearer {body['token']}"}
    me = client.get("/api/v1/auth/me", headers=token_headers)
    assert me.json()["user"]["name"] == "api-user"

    listed = client.get(f"{USERS}/{user.id}/tokens", headers=admin_headers).json()
    assert [t["id"] for t in listed][-1] == body["id"]
    for row in listed:
        assert "token" not in row and "token_sha256" not in row
        assert body["token"] not in str(row)
    assert listed[-1]["last_used_at"] is not None and listed[-1]["revoked"] is False

    assert client.delete(f"/api/v1/tokens/{body['id']}", headers=admin_headers).status_code == 204
    _error(client.get("/api/v1/auth/me", headers=token_headers), 401, "invalid or revoked")
    listed = client.get(f"{USERS}/{user.id}/tokens", headers=admin_headers).json()
    assert listed[-1]["revoked"] is True


def test_issue_token_default_name_and_missing_ids(client, admin_headers):
    me = client.get("/api/v1/auth/me", headers=admin_headers).json()["user"]
    issued = client.post(f"{USERS}/{me['id']}/tokens", headers=admin_headers)
    assert issued.status_code == 201 and issued.json()["name"] == "token"
    _error(client.post(f"{USERS}/424242/tokens", headers=admin_headers), 404, "user 424242")
    _error(client.get(f"{USERS}/424242/tokens", headers=admin_headers), 404, "user 424242")
    _error(client.delete("/api/v1/tokens/424242", headers=admin_headers), 404, "token 424242")


def test_create_same_user_concurrently_one_wins(app, admin_headers):
    n = 4
    barrier = threading.Barrier(n)
    codes = []

    def create():
        barrier.wait()
        response = client.post(
            USERS, json={"name": "twin", "role": "annotator"}, headers=admin_headers
        )
        codes.append((response.status_code, response.json()))

    with TestClient(app) as client:
        threads = [threading.Thread(target=create) for _ in range(n)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
        listed = client.get(USERS, headers=admin_headers).json()
    assert sorted(code for code, _ in codes) == [201] + [409] * (n - 1), codes
    assert all("already exists" in body["detail"] for code, body in codes if code == 409)
    assert [u["name"] for u in listed].count("twin") == 1
