"""No silent downgrades: a run's model replaces the active one only when it is judged at least
as accurate on held-out segments neither has seen."""

from __future__ import annotations

from sqlalchemy import select

from app.training import judging
from app.training.models import ModelVersion, TrainingRun
from tests.utils import make_user
from tests.utils.training import build_dataset, train


def active_version(session_factory):
    with session_factory() as session:
        return session.scalar(select(ModelVersion).where(ModelVersion.is_active.is_(True)))


def test_run_with_too_few_held_out_segments_keeps_the_active_model(
    client, session_factory, settings, rng
):
    build_dataset(session_factory, settings, rng, clips_per_action=3)
    first = train(session_factory, settings)
    assert active_version(session_factory).run_id == first  # nothing to downgrade: activated
    second = train(session_factory, settings)
    assert active_version(session_factory).run_id == first
    _, headers = make_user(session_factory, "researcher")
    body = client.get(f"/api/v1/training-runs/{second}", headers=headers).json()
    assert body["status"] == "succeeded" and body["activated"] is False
    assert f"{judging.MIN_JUDGE_SEGMENTS} are needed" in body["activation_reason"]
    with session_factory() as session:
        kept = session.scalar(select(ModelVersion).where(ModelVersion.run_id == second))
        assert kept is not None and not kept.is_active  # kept, and can be activated by hand
    response = client.post(f"/api/v1/models/{kept.id}/activate", headers=headers)
    assert response.status_code == 200, response.text
    assert active_version(session_factory).run_id == second


def test_worse_run_is_kept_inactive_and_a_better_one_replaces_it(
    client, session_factory, settings, rng, monkeypatch
):
    # Judge on the few held-out segments this small data set has (the rule, not its size).
    monkeypatch.setattr(judging, "MIN_JUDGE_SEGMENTS", 4)
    build_dataset(session_factory, settings, rng, clips_per_action=4)
    good = train(session_factory, settings)
    # New clips: the runs below are judged on them, which no model has seen.
    build_dataset(session_factory, settings, rng, clips_per_action=1)
    worse = train(session_factory, settings, config="paper")  # one symbol per segment
    assert active_version(session_factory).run_id == good
    with session_factory() as session:
        run = session.get(TrainingRun, worse)
        assert run.status == "succeeded" and run.metrics["activated"] is False
        assert "is below the active version" in run.metrics["activation_reason"]
        assert run.metrics["evaluation"] == "clips the active model has not seen"
        assert run.metrics["compared_with"]["n_segments"] == 4
    better = train(session_factory, settings)
    with session_factory() as session:
        run = session.get(TrainingRun, better)
        assert run.metrics["activated"] is True, run.metrics["activation_reason"]
    assert active_version(session_factory).run_id == better
