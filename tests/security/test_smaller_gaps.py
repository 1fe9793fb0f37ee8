"""The smaller gaps: the session cookie's path under --root-path, no-store
on authenticated answers, no paths on disk in the public /readyz, one session per sign-in, CSV
formula prefixes, annotators' view of sentence counts, and the README's password."""

from __future__ import annotations

import re

import pytest
from fastapi.testclient import TestClient

from app.pairs_format import neutralise_cell, restore_cell
from app.training.models import ModelVersion
from app.users.service import SETUP_PASSWORD
from tests.utils import add_annotation, make_user

PASSWORD = "correct horse battery"


def _login(client, name, password=PASSWORD, **extra):
    return client.post("/api/v1/auth/login", json={"name": name, "password": password, **extra})


def test_the_session_cookie_is_scoped_to_the_root_path(app, session_factory):
    make_user(session_factory, "annotator", name="ann")
    with TestClient(app, root_path="/ms") as client:
        signed_in = _login(client, "ann")
        assert signed_in.status_code == 200, signed_in.text
        assert "Path=/ms;" in signed_in.headers["set-cookie"] + ";"
        out = client.post(
            "/api/v1/auth/logout", headers={"X-CSRF-Token": signed_in.json()["csrf_token"]}
        )
        assert out.status_code == 204 and "Path=/ms" in out.headers["set-cookie"]
    with TestClient(app) as client:
        assert "Path=/;" in _login(client, "ann").headers["set-cookie"] + ";"


def test_authenticated_answers_are_not_stored(client, session_factory):
    _, headers = make_user(session_factory, "annotator")
    assert client.get("/api/v1/auth/me", headers=headers).headers["cache-control"] == "no-store"
    assert client.get("/api/v1/clips", headers=headers).headers["cache-control"] == "no-store"
    assert "cache-control" not in client.get("/healthz").headers
    assert client.get("/static/css/app.css").headers.get("cache-control") != "no-store"


def test_readyz_names_no_path_on_disk(client, session_factory, settings):
    ready = client.get("/readyz")
    assert ready.json()["checks"]["templates"] == {"ok": True, "detail": "all present"}
    with session_factory() as session:
        session.add(ModelVersion(path="gone.msm", sha256="0" * 64, n_symbols=1, is_active=True))
        session.commit()
    broken = client.get("/readyz")
    assert broken.status_code == 503 and "gone.msm" in broken.json()["checks"]["model"]["detail"]
    for text in (ready.text, broken.text):
        assert str(settings.data_dir) not in text and "/templates" not in text


def test_signing_in_again_ends_the_previous_session(client, session_factory):
    make_user(session_factory, "annotator", name="ann")
    first = _login(client, "ann")
    old_cookie = first.cookies["ms_session"]
    assert _login(client, "ann").status_code == 200
    assert client.get("/api/v1/auth/me").status_code == 200  # the new session
    stale = TestClient(client.app, cookies={"ms_session": old_cookie})
    assert stale.get("/api/v1/auth/me").status_code == 401


@pytest.mark.parametrize(
    "value", ["|cmd /c calc", "\uff1d1+1", "\uff0b1", "\uff0d1", "\uff20SUM(A1)"]
)
def test_csv_cells_a_spreadsheet_would_run_are_neutralised(value):
    assert neutralise_cell(value) == "'" + value
    assert restore_cell(neutralise_cell(value)) == value
    assert neutralise_cell("a | b") == "a | b"


def test_annotators_count_only_their_own_sentences_on_a_clip(client, session_factory, rng):
    from app.clips import service as clip_service
    from app.demo.synthetic import make_clip

    researcher, as_researcher = make_user(session_factory, "researcher")
    first, as_first = make_user(session_factory, "annotator")
    other, _ = make_user(session_factory, "annotator")
    with session_factory() as session:
        clip, _ = clip_service.create_from_upload(
            session=session,
            media_dir=client.app.state.settings.media_dir,
            filename="walk.bvh",
            data=make_clip("walk", rng=rng).encode(),
            uploaded_by=researcher.id,
        )
        clip_id = clip.id
    add_annotation(session_factory, clip_id, first.id, "a person walks forward")
    for _ in range(3):
        add_annotation(session_factory, clip_id, other.id, "a person is walking")
    listed = client.get("/api/v1/clips", headers=as_first).json()
    assert [c["n_annotations"] for c in listed] == [1]
    assert client.get(f"/api/v1/clips/{clip_id}", headers=as_first).json()["n_annotations"] == 1
    assert (
        client.get(f"/api/v1/clips/{clip_id}", headers=as_researcher).json()["n_annotations"] == 4
    )


def test_the_readme_password_signs_in_only_to_be_replaced(client, session_factory):
    make_user(session_factory, "admin", name="admin", password=SETUP_PASSWORD)
    refused = _login(client, "admin", SETUP_PASSWORD)
    assert refused.status_code == 403 and "choose a new one" in refused.json()["detail"]
    assert "set-cookie" not in refused.headers
    same = _login(client, "admin", SETUP_PASSWORD, new_password=SETUP_PASSWORD)
    assert same.status_code == 422
    short = _login(client, "admin", SETUP_PASSWORD, new_password="short")
    assert short.status_code == 422
    changed = _login(client, "admin", SETUP_PASSWORD, new_password=PASSWORD)
    assert changed.status_code == 200, changed.text
    assert _login(client, "admin", SETUP_PASSWORD).status_code == 401  # replaced for good
    assert _login(client, "admin", PASSWORD).status_code == 200


def test_the_sign_in_page_asks_for_a_new_password_first(client, session_factory):
    make_user(session_factory, "admin", name="admin", password=SETUP_PASSWORD)
    form = {"name": "admin", "password": SETUP_PASSWORD, "next": "/admin"}
    asked = client.post("/login", data=form, follow_redirects=False)
    assert asked.status_code == 403 and 'name="new_password"' in asked.text
    assert "set-cookie" not in asked.headers
    differ = {**form, "new_password": PASSWORD, "new_password_again": PASSWORD + "!"}
    assert "differ" in client.post("/login", data=differ, follow_redirects=False).text
    done = {**form, "new_password": PASSWORD, "new_password_again": PASSWORD}
    signed_in = client.post("/login", data=done, follow_redirects=False)
    assert signed_in.status_code == 303 and signed_in.headers["location"].endswith("/admin")
    assert re.search(r"ms_session=", signed_in.headers["set-cookie"])
