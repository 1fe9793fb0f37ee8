"""The sentence submission path kept its behaviour when it became a single-statement fast path:
who may submit and with which credentials, what counts against the limit, what is stored, and
the quality checks' ASCII shortcuts against their general rules."""

from __future__ import annotations

import random
import unicodedata

from fastapi.testclient import TestClient
from sqlalchemy import select

from app.annotation import quality
from app.annotation.models import Annotation
from app.users import service as user_service
from app.users.models import ApiToken, User
from tests.utils import make_user
from tests.utils.annotation import post_annotation
from tests.utils.clips import add_clip


def test_refused_submissions_count_against_the_limit(session_factory, settings, app):
    app.state.rate_limiter.reset()
    settings.annotations_per_minute = 3
    clip = add_clip(session_factory, settings)
    _, headers = make_user(session_factory, "annotator")
    with TestClient(app) as client:
        assert (
            post_annotation(client, headers, clip.id, sentence="walk walk walk").status_code == 422
        )
        assert post_annotation(client, headers, 999_999).status_code == 404
        assert post_annotation(client, headers, clip.id).status_code == 201
        refused = post_annotation(client, headers, clip.id)
    assert refused.status_code == 429, refused.text
    assert int(refused.headers["Retry-After"]) >= 1
    with session_factory() as session:
        assert len(session.scalars(select(Annotation.id)).all()) == 1


def test_over_the_limit_the_answer_is_429_whatever_else_is_wrong(session_factory, settings, app):
    app.state.rate_limiter.reset()
    settings.annotations_per_minute = 1
    clip = add_clip(session_factory, settings)
    _, headers = make_user(session_factory, "annotator")
    with TestClient(app) as client:
        assert post_annotation(client, headers, clip.id).status_code == 201
        assert (
            post_annotation(client, headers, clip.id, sentence="walk walk walk").status_code == 429
        )
        assert post_annotation(client, headers, 999_999).status_code == 429
        assert post_annotation(client, headers, clip.id).status_code == 429
    with session_factory() as session:
        assert len(session.scalars(select(Annotation.id)).all()) == 1


def test_who_may_submit_and_the_errors_of_those_who_may_not(client, session_factory, settings):
    clip = add_clip(session_factory, settings)
    researcher, researcher_headers = make_user(session_factory, "researcher")
    response = post_annotation(client, researcher_headers, clip.id)
    assert response.status_code == 201, response.text
    assert response.json()["annotator"] == researcher.name
    assert response.json()["annotator_id"] == researcher.id
    assert response.json()["status"] == "pending" and response.json()["review_reason"] is None

    wrong_scheme = post_annotation(client, {"Authorization": "Basic abc"}, clip.id)
    assert wrong_scheme.status_code == 401
    assert wrong_scheme.json() == {"detail": "Authorization header must be 'Bearer <token>'"}
    unknown = post_annotation(client, {"Authorization": "Bearer not-a-token"}, clip.id)
    assert unknown.status_code == 401
    assert unknown.json() == {"detail": "invalid or revoked API token"}
    assert unknown.headers["WWW-Authenticate"] == "Bearer"
    nobody = client.post(f"/api/v1/clips/{clip.id}/annotations", json={})
    assert nobody.status_code == 401, "no credentials: 401 before the body is read"

    user, headers = make_user(session_factory, "annotator")
    with session_factory() as session:
        for token in session.scalars(select(ApiToken).where(ApiToken.user_id == user.id)):
            user_service.revoke_token(session=session, token_id=token.id)
    assert post_annotation(client, headers, clip.id).status_code == 401
    deactivated, deactivated_headers = make_user(session_factory, "annotator")
    with session_factory() as session:
        user_service.update(
            session=session, user=session.get(User, deactivated.id), is_active=False
        )
    assert post_annotation(client, deactivated_headers, clip.id).status_code == 401


def test_a_browser_session_submits_with_its_csrf_token(client, session_factory, settings):
    clip = add_clip(session_factory, settings)
    user, _ = make_user(session_factory, "annotator")
    signed_in = client.post(
        "/api/v1/auth/login", json={"name": user.name, "password": "correct horse battery"}
    )
    assert signed_in.status_code == 200, signed_in.text
    csrf = signed_in.json()["csrf_token"]
    assert post_annotation(client, {}, clip.id).status_code == 403  # no CSRF token
    response = post_annotation(client, {"X-CSRF-Token": csrf}, clip.id)
    assert response.status_code == 201, response.text
    assert response.json()["annotator"] == user.name


def test_the_token_records_its_use(client, session_factory, settings):
    clip = add_clip(session_factory, settings)
    user, headers = make_user(session_factory, "annotator")
    assert post_annotation(client, headers, clip.id).status_code == 201
    with session_factory() as session:
        token = session.scalars(select(ApiToken).where(ApiToken.user_id == user.id)).one()
        assert token.last_used_at is not None


def test_ascii_shortcuts_agree_with_the_general_rules():
    for code in range(128):
        char = chr(code)
        assert quality._is_punctuation(char) == (char in quality._ASCII_PUNCTUATION), repr(char)
    rng = random.Random(12)
    for _ in range(5000):
        text = "".join(chr(rng.randrange(128)) for _ in range(rng.randint(0, 40)))
        assert quality._controls(text) == sorted(
            {c for c in text if unicodedata.category(c) in ("Cc", "Cf")}
        )
        assert quality._n_punctuation(text) == sum(quality._is_punctuation(c) for c in text)


def test_spell_check_shortcut_agrees_with_the_library():
    library = quality._english()
    words = list(library.word_frequency.dictionary)[:5000]
    odd = [
        "xqzt",
        "walkd",
        "person's",
        "dancers'",
        "123's",
        "nan",
        "inf",
        "infinity",
        "1e5",
        "naïve",
        "x" * 60,
        "don't",
        "42",
        "ab1",
        "ß",
        "İstanbul",
    ]

    def by_library(tokens: list[str]) -> list[str]:
        unknown = library.unknown({w for w in tokens if any(c.isalpha() for c in w)})
        still = {w for w in unknown if "'" not in w or not library.known([w.split("'")[0]])}
        return [w for w in dict.fromkeys(tokens) if w in still]

    rng = random.Random(3)
    for _ in range(2000):
        tokens = [
            rng.choice(words + odd) + (rng.choice(["", "'s", "'"]) if rng.random() < 0.2 else "")
            for _ in range(rng.randint(1, 10))
        ]
        assert quality.unknown_words(tokens) == by_library(tokens), tokens
