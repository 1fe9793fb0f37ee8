"""The annotators' instructions: defaults for everyone, edited by admins, every problem listed."""

from __future__ import annotations

from tests.utils import make_user


def test_guidance_defaults_then_admin_edits(client, session_factory):
    _, annotator = make_user(session_factory, "annotator")
    admin_user, admin = make_user(session_factory, "admin")
    body = client.get("/api/v1/guidance", headers=annotator).json()
    assert body["is_default"] and body["good_examples"] and body["bad_examples"]
    assert client.get("/api/v1/guidance").status_code == 401

    new = {
        "instructions": "Describe the motion.\r\n\r\n  Use   the subject word.  ",
        "good_examples": [{"sentence": " a person  waves ", "why": "clear"}],
        "bad_examples": [{"sentence": "<b>wow</b>", "why": "says nothing"}],
    }
    assert client.put("/api/v1/guidance", json=new, headers=annotator).status_code == 403
    response = client.put("/api/v1/guidance", json=new, headers=admin)
    assert response.status_code == 200, response.text
    saved = client.get("/api/v1/guidance", headers=annotator).json()
    assert saved["instructions"] == "Describe the motion.\n\nUse the subject word."
    assert saved["good_examples"] == [{"sentence": "a person waves", "why": "clear"}]
    assert saved["bad_examples"] == [{"sentence": "<b>wow</b>", "why": "says nothing"}]
    assert saved["updated_by"] == admin_user.name and not saved["is_default"]


def test_update_guidance_lists_every_problem_and_keeps_the_old(client, session_factory):
    _, admin = make_user(session_factory, "admin")
    bad = {
        "instructions": "   ",
        "good_examples": [{"sentence": "", "why": ""}],
        "bad_examples": [{"sentence": "x" * 400, "why": ""}],
    }
    response = client.put("/api/v1/guidance", json=bad, headers=admin)
    assert response.status_code == 422
    problems = response.json()["problems"]
    assert len(problems) == 3, problems
    assert "instructions are empty" in problems[0]
    assert "good example 1 has no sentence" in problems[1]
    assert "bad example 1 is too long" in problems[2]
    assert client.get("/api/v1/guidance", headers=admin).json()["is_default"]
