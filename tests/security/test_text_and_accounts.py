"""Text and accounts: no 500 from odd text, and account changes that hold.

6. 500s: a NUL in a clip search (FTS5 "unterminated string"), 1,100 nested ``[`` sent to sign in
   (RecursionError), and NUL stored in token names, skip comments, review reasons and guidance
   (which PostgreSQL refuses in text). Now each is a 422 with a message, and every string a
   request body may carry states its rule in the OpenAPI schema.
8. API tokens outlived a password change, and came back with a reactivated account.
9. "ａｄｍｉｎ" (full-width), "аdmin" (Cyrillic) and "ADMIN" beside "admin" were accepted; a
   clip named "\\u202egnp.bvh" showed as "hvb.png".
10. A wrong password cost two hashes for a deactivated account, one for any other.
"""

from __future__ import annotations

import pytest

from app.demo.synthetic import make_clip
from app.users import service as user_service
from tests.utils import make_user

PASSWORD = "correct horse battery"


def _detail(response, status_code: int) -> str:
    assert response.status_code == status_code, response.text
    detail: str = response.json()["detail"]
    return detail


# --- 6. no 500s ---------------------------------------------------------------------------------


def test_a_nul_in_a_clip_search_is_a_422_on_the_api_and_a_message_on_the_page(
    client, session_factory
):
    _, headers = make_user(session_factory, "researcher", name="res")
    assert "control characters" in _detail(
        client.get("/api/v1/clips", params={"q": "a\x00b"}, headers=headers), 422
    )
    signed_in = client.post("/api/v1/auth/login", json={"name": "res", "password": PASSWORD})
    assert signed_in.status_code == 200
    page = client.get("/clips", params={"q": "a\x00b"})
    assert page.status_code == 200 and "control characters" in page.text
    # A quote alone, or an FTS5 operator, is only text.
    for q in ['"', 'a"b', "walk*", "NEAR(a b)", "a OR b"]:
        assert client.get("/api/v1/clips", params={"q": q}, headers=headers).status_code == 200


def test_deeply_nested_json_is_a_422(client, session_factory):
    _, headers = make_user(session_factory, "annotator")
    deep = "[" * 1100 + "]" * 1100
    login = client.post(
        "/api/v1/auth/login", content=deep, headers={"content-type": "application/json"}
    )
    assert "deeper than 32 levels" in _detail(login, 422)
    checked = client.post(
        "/api/v1/sentences/check",
        content='{"sentence": ' + deep + "}",
        headers={**headers, "content-type": "application/json"},
    )
    assert "deeper than 32 levels" in _detail(checked, 422)
    # Nesting inside a string is text, not depth.
    fine = client.post("/api/v1/sentences/check", json={"sentence": "[" * 100}, headers=headers)
    assert fine.status_code == 200, fine.text


@pytest.mark.parametrize("bad", ["a\x00b", "a\x1bb", "a\x85b"])
def test_control_characters_in_request_text_are_422(client, session_factory, bad):
    admin, headers = make_user(session_factory, "admin")
    requests = [
        ("POST", f"/api/v1/users/{admin.id}/tokens", {"name": bad}),
        ("POST", "/api/v1/tasks/skip", {"clip_id": 1, "time_s": 0.0, "comment": bad}),
        ("POST", "/api/v1/annotations/1/review", {"verdict": "rejected", "reason": bad}),
        ("PUT", "/api/v1/guidance", {"instructions": bad}),
        ("PUT", "/api/v1/guidance", {"instructions": "ok", "good_examples": [{"sentence": bad}]}),
        (
            "POST",
            "/api/v1/clips/1/annotations",
            {"time_s": 0.0, "subject": "a person", "sentence": f"a person {bad} walks"},
        ),
        ("POST", "/api/v1/sentences/check", {"sentence": bad}),
    ]
    for method, path, body in requests:
        response = client.request(method, path, json=body, headers=headers)
        assert "control characters" in _detail(response, 422), (path, response.text)
    # Sign-in answers every malformed body with one message.
    login = client.post("/api/v1/auth/login", json={"name": bad, "password": "x"})
    assert "send a user name and a password" in _detail(login, 422)


def test_multi_line_text_keeps_its_line_breaks(client, session_factory):
    _, headers = make_user(session_factory, "admin")
    text = "Describe the motion.\n\nOne sentence:\tthe subject first."
    response = client.put("/api/v1/guidance", json={"instructions": text}, headers=headers)
    assert response.status_code == 200, response.text
    assert response.json()["instructions"].startswith("Describe the motion.\n\nOne sentence:")


def test_every_string_a_request_body_or_query_sends_states_its_rule(client):
    """In the OpenAPI document: a pattern (ours, or a stricter one) or an enum."""
    schema = client.get("/openapi.json").json()
    components = schema["components"]["schemas"]
    unstated: list[str] = []

    def visit(node, where: str, stated: bool = False) -> None:
        """``stated``: an enum or pattern above holds for the branches below (anyOf)."""
        if not isinstance(node, dict):
            return
        if "$ref" in node:
            name = node["$ref"].rsplit("/", 1)[1]
            visit(components[name], name, stated)
            return
        stated = stated or "enum" in node or "pattern" in node
        if node.get("type") == "string" and not stated and node.get("format") != "binary":
            unstated.append(where)  # (binary: an uploaded file's bytes)
        for key in ("anyOf", "oneOf", "allOf"):
            for i, option in enumerate(node.get(key, [])):
                visit(option, f"{where}[{i}]", stated)
        visit(node.get("items"), f"{where}[]")
        for name, prop in node.get("properties", {}).items():
            if "password" not in name:  # hashed, never stored as text nor shown
                visit(prop, f"{where}.{name}")

    for path, operations in schema["paths"].items():
        for method, operation in operations.items():
            for parameter in operation.get("parameters", []):
                visit(parameter.get("schema"), f"{method} {path} ?{parameter['name']}")
            for media in operation.get("requestBody", {}).get("content", {}).values():
                visit(media.get("schema"), f"{method} {path} body")
    assert unstated == []


def test_bvh_file_names_refuse_bidi_overrides_and_control_characters(client, session_factory, rng):
    _, headers = make_user(session_factory, "researcher")
    data = make_clip("walk", rng=rng).encode()
    # (A control character in a file name is percent-encoded by the client: "a%01.bvh".)
    for name in ["\u202egnp.bvh", "a\u2066b.bvh", "a\u202ab.bvh"]:
        response = client.post("/api/v1/clips", files={"file": (name, data)}, headers=headers)
        assert "control characters or bidirectional overrides" in _detail(response, 422)
    fine = client.post("/api/v1/clips", files={"file": ("walk é.bvh", data)}, headers=headers)
    assert fine.status_code == 201 and fine.json()["name"] == "walk é.bvh"


def test_a_describe_subject_with_a_control_character_is_422(client, session_factory, rng):
    _, headers = make_user(session_factory, "annotator")
    response = client.post(
        "/api/v1/describe",
        files={"file": ("walk.bvh", make_clip("walk", rng=rng).encode())},
        data={"subject": "she\x00"},
        headers=headers,
    )
    assert "subject" in _detail(response, 422)


# --- 8. tokens end with the password ------------------------------------------------------------


def test_a_password_change_or_deactivation_revokes_api_tokens(client, session_factory):
    _, admin = make_user(session_factory, "admin")
    for change in ({"password": "a brand new passphrase"}, {"is_active": False}):
        user, headers = make_user(session_factory, "annotator")
        assert client.get("/api/v1/auth/me", headers=headers).status_code == 200
        updated = client.patch(f"/api/v1/users/{user.id}", json=change, headers=admin)
        assert updated.status_code == 200, updated.text
        assert client.get("/api/v1/auth/me", headers=headers).status_code == 401, change
        if change == {"is_active": False}:
            back = client.patch(f"/api/v1/users/{user.id}", json={"is_active": True}, headers=admin)
            assert back.status_code == 200
            assert client.get("/api/v1/auth/me", headers=headers).status_code == 401
        tokens = client.get(f"/api/v1/users/{user.id}/tokens", headers=admin).json()
        assert tokens and all(token["revoked"] for token in tokens)


def test_set_password_from_the_cli_path_revokes_tokens(client, session_factory):
    user, headers = make_user(session_factory, "annotator")
    with session_factory() as session:
        user_service.set_password(
            session=session, user=session.get(type(user), user.id), password="another one here"
        )
    assert client.get("/api/v1/auth/me", headers=headers).status_code == 401


# --- 9. user names --------------------------------------------------------------------------


def test_user_names_are_ascii_and_unique_whatever_their_case(client, session_factory):
    make_user(session_factory, "admin", name="admin")
    _, headers = make_user(session_factory, "admin")
    for look_alike in ["ａｄｍｉｎ", "аdmin", "adm\u200bin", "ad min"]:
        response = client.post(
            "/api/v1/users", json={"name": look_alike, "role": "annotator"}, headers=headers
        )
        assert response.status_code == 422, (look_alike, response.text)
    for same in ["ADMIN", "Admin", " admin "]:
        response = client.post(
            "/api/v1/users", json={"name": same, "role": "annotator"}, headers=headers
        )
        assert "'admin' already exists" in _detail(response, 409), same
    made = client.post(
        "/api/v1/users", json={"name": "Ann.Lee_2-b", "role": "annotator"}, headers=headers
    )
    assert made.status_code == 201 and made.json()["name"] == "Ann.Lee_2-b"


# --- 10. one hash, whatever the account ---------------------------------------------------------


def test_sign_in_costs_one_argon2_verification_whatever_the_account(
    client, session_factory, monkeypatch
):
    make_user(session_factory, "annotator", name="active")
    gone, _ = make_user(session_factory, "annotator", name="gone")
    with session_factory() as session:
        user_service.update(session=session, user=session.get(type(gone), gone.id), is_active=False)
    make_user(session_factory, "annotator", name="tokens-only", password=None)
    calls: list[str] = []
    real = user_service._hasher

    class Counting:  # argon2's PasswordHasher has slots: count around it instead
        def verify(self, *args):
            calls.append("verify")
            return real.verify(*args)

        def hash(self, *args, **kwargs):
            calls.append("hash")
            return real.hash(*args, **kwargs)

    monkeypatch.setattr(user_service, "_hasher", Counting())
    for name, password, status in [
        ("active", "wrong password!", 401),
        ("gone", "wrong password!", 401),
        ("gone", PASSWORD, 403),  # the right password learns why
        ("nobody", "wrong password!", 401),
        ("tokens-only", "wrong password!", 401),
        ("a\x00b", "wrong password!", 422),  # refused before any look-up
        ("active", PASSWORD, 200),
    ]:
        calls.clear()
        response = client.post("/api/v1/auth/login", json={"name": name, "password": password})
        assert response.status_code == status, (name, response.text)
        assert calls == ([] if status == 422 else ["verify"]), (name, calls)


def test_passwords_get_argon2id_at_rfc_9106_cost_unless_the_test_suite_asks_otherwise():
    """The suite's accounts are hashed cheaply (tests/conftest.py); nothing else is."""
    import argon2

    production = user_service.password_hasher({})
    stored = production.hash(PASSWORD)
    parameters = argon2.extract_parameters(stored)
    assert parameters.type is argon2.Type.ID
    assert parameters.memory_cost >= 64 * 1024 and parameters.time_cost >= 3
    cheap = user_service.password_hasher({user_service.CHEAP_HASHES_ENV: "1"})
    assert argon2.extract_parameters(cheap.hash(PASSWORD)).memory_cost < parameters.memory_cost
    # A hash carries its parameters: each verifies the other's.
    assert production.verify(cheap.hash(PASSWORD), PASSWORD)
    assert cheap.verify(stored, PASSWORD)
    # tests/conftest.py names the same variable, early enough for the app's own hasher.
    suite = argon2.extract_parameters(user_service._hasher.hash(PASSWORD))
    assert suite.memory_cost < parameters.memory_cost
