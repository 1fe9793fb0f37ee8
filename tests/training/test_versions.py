"""Model versions: listing, and switching the single active version."""

from __future__ import annotations

from sqlalchemy import func, select

from app.training.models import ModelVersion
from tests.utils import make_user
from tests.utils.training import build_dataset, train


def active_ids(session_factory):
    with session_factory() as session:
        return list(session.scalars(select(ModelVersion.id).where(ModelVersion.is_active)))


def test_read_models_lists_versions_newest_first(client, session_factory, settings, rng):
    _, headers = make_user(session_factory, "researcher")
    assert client.get("/api/v1/models", headers=headers).json() == []
    build_dataset(session_factory, settings, rng, clips_per_action=1)
    first, second = train(session_factory, settings), train(session_factory, settings)
    body = client.get("/api/v1/models", headers=headers).json()
    assert [v["run_id"] for v in body] == [second, first]
    # Too few held-out segments to judge the second against the first: the first keeps serving.
    assert [v["is_active"] for v in body] == [False, True]
    assert set(body[0]) == {"id", "created_at", "is_active", "n_symbols", "metrics", "run_id"}
    assert body[0]["n_symbols"] >= 1 and body[0]["metrics"]["n_segments"] == 4


def test_activate_model_switches_exactly_one(client, session_factory, settings, rng):
    _, headers = make_user(session_factory, "researcher")
    build_dataset(session_factory, settings, rng, clips_per_action=1)
    train(session_factory, settings)
    train(session_factory, settings)
    old, new = sorted(v["id"] for v in client.get("/api/v1/models", headers=headers).json())
    assert active_ids(session_factory) == [old]  # the new one waits to be judged or activated
    response = client.post(f"/api/v1/models/{new}/activate", headers=headers)
    assert response.status_code == 200, response.text
    assert response.json()["id"] == new and response.json()["is_active"] is True
    assert active_ids(session_factory) == [new]
    # Activating the active version again changes nothing.
    assert client.post(f"/api/v1/models/{new}/activate", headers=headers).status_code == 200
    assert active_ids(session_factory) == [new]
    with session_factory() as session:
        assert session.scalar(select(func.count()).select_from(ModelVersion)) == 2


def test_activate_model_not_found(client, session_factory):
    _, headers = make_user(session_factory, "researcher")
    response = client.post("/api/v1/models/41/activate", headers=headers)
    assert response.status_code == 404
    assert response.json() == {"detail": "model version 41 not found"}


def test_activate_model_with_missing_file_is_409(client, session_factory, settings, rng):
    _, headers = make_user(session_factory, "researcher")
    build_dataset(session_factory, settings, rng, clips_per_action=1)
    train(session_factory, settings)
    train(session_factory, settings)
    with session_factory() as session:
        old, new = session.scalars(select(ModelVersion).order_by(ModelVersion.id)).all()
        (settings.models_dir / new.path).unlink()
    response = client.post(f"/api/v1/models/{new.id}/activate", headers=headers)
    assert response.status_code == 409 and "file is missing" in response.json()["detail"]
    assert active_ids(session_factory) == [old.id]


def test_model_routes_require_a_researcher(client, session_factory):
    _, annotator = make_user(session_factory, "annotator")
    assert client.get("/api/v1/models").status_code == 401
    assert client.get("/api/v1/models", headers=annotator).status_code == 403
    assert client.post("/api/v1/models/1/activate", headers=annotator).status_code == 403
