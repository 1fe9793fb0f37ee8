"""Wrong passwords for a name are limited where they come from, without locking the name's
owner out everywhere (ten once did)."""

from __future__ import annotations

from fastapi.testclient import TestClient

from app.ratelimit import LOGIN_IP_FACTOR
from tests.utils import make_user

PASSWORD = "correct horse battery"


def _login(client, name, password):
    return client.post("/api/v1/auth/login", json={"name": name, "password": password})


def _strict(app, settings, per_minute=3):
    app.state.settings = settings.model_copy(update={"login_per_minute": per_minute})
    app.state.rate_limiter.reset()
    return per_minute


def test_hammering_a_name_does_not_lock_its_owner_out_elsewhere(app, settings, session_factory):
    budget = _strict(app, settings)
    make_user(session_factory, "annotator", name="victim")
    with TestClient(app, client=("198.51.100.7", 40000)) as attacker:
        for _ in range(budget):
            assert _login(attacker, "victim", "guess").status_code == 401
        refused = _login(attacker, "victim", PASSWORD)
        assert refused.status_code == 429 and "retry-after" in refused.headers
    with TestClient(app, client=("203.0.113.20", 40001)) as owner:
        assert _login(owner, "victim", PASSWORD).status_code == 200


def test_per_address_budget_still_holds(app, settings, session_factory):
    budget = _strict(app, settings) * LOGIN_IP_FACTOR
    make_user(session_factory, "annotator", name="someone")
    with TestClient(app, client=("198.51.100.8", 40000)) as attacker:
        for i in range(budget):
            assert _login(attacker, f"name-{i}", "guess").status_code == 401
        response = _login(attacker, "someone", PASSWORD)
        assert response.status_code == 429, response.text
        assert "too many sign-in attempts" in response.json()["detail"]


def test_successful_sign_ins_do_not_use_up_the_budget(app, settings, session_factory):
    """A class behind one NAT address signing in together is not locked out."""
    budget = _strict(app, settings)
    for i in range(budget * LOGIN_IP_FACTOR + 5):
        make_user(session_factory, "annotator", name=f"pupil-{i}")
    with TestClient(app, client=("192.0.2.50", 40000)) as school:
        for i in range(budget * LOGIN_IP_FACTOR + 5):
            assert _login(school, f"pupil-{i}", PASSWORD).status_code == 200
