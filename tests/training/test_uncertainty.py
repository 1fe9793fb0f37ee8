"""Clips' uncertainty under the active model: the worker's job, queued on activation and for
clips that arrive later (the "uncertain" task strategy reads it)."""

from __future__ import annotations

import pytest
from sqlalchemy import select, update

from app.clips.models import Clip
from app.jobs.models import Job
from app.training import describing, trained_model
from app.training.dataset import clip_features
from app.training.models import ModelVersion
from app.training.uncertainty import clip_score, refresh_uncertainties
from tests.utils import make_user
from tests.utils.training import add_paired_clip, build_dataset, train
from worker import jobs
from worker.main import Worker, job_arguments


def uncertainty_worker(session_factory, settings) -> Worker:
    return Worker(
        session_factory=session_factory,
        settings=settings,
        functions={"uncertainty": jobs.uncertainty},
        arguments={"uncertainty": job_arguments(settings)["uncertainty"]},
    )


def ready(session_factory) -> None:
    with session_factory() as session:
        session.execute(update(Clip).values(render_status="ready"))
        session.commit()


def scores(session_factory) -> dict[int, tuple[float | None, int | None]]:
    with session_factory() as session:
        rows = session.execute(select(Clip.id, Clip.uncertainty, Clip.uncertainty_model))
        return {i: (u, m) for i, u, m in rows}


def test_a_new_active_model_scores_every_clip_and_later_clips_too(session_factory, settings, rng):
    build_dataset(session_factory, settings, rng, actions=("walk", "wave"), clips_per_action=2)
    ready(session_factory)
    train(session_factory, settings)
    with session_factory() as session:
        version = session.scalars(select(ModelVersion).where(ModelVersion.is_active)).one()
        queued = session.scalars(select(Job).where(Job.kind == "uncertainty")).all()
    assert [j.payload for j in queued] == [{"model_version": version.id}]
    assert all(u is None for u, _ in scores(session_factory).values())

    worker = uncertainty_worker(session_factory, settings)
    assert worker.run_once() and not worker.run_once()
    scored = scores(session_factory)
    assert len(scored) == 4 and all(m == version.id for _, m in scored.values())
    assert all(0.0 <= u <= 1.0 for u, _ in scored.values())
    # The figure is 1 - the probability shown beside the model's best sentence for the clip.
    model = trained_model.load_trained_model(settings.models_dir / version.path)
    with session_factory() as session:
        clip = session.scalars(select(Clip).order_by(Clip.id)).first()
    score = clip_score(model, settings.media_dir / clip.bvh_path)
    assert scored[clip.id][0] == pytest.approx(score.uncertainty)
    with session_factory() as session:
        stored = session.get(Clip, clip.id)
        assert stored.uncertainty_symbol == score.symbol is not None
        assert stored.uncertainty_n == stored.n_usable_annotations == 2

    # A clip that arrives later: the idle worker notices it and queues one job for it.
    researcher, _ = make_user(session_factory, "researcher")
    annotator, _ = make_user(session_factory, "annotator")
    with session_factory() as session:
        add_paired_clip(
            session, settings, "walk", rng, author_id=researcher.id, annotator_id=annotator.id
        )
    ready(session_factory)
    worker.when_idle()
    worker._next_uncertainty_check = 0.0
    worker.when_idle()  # a job is waiting: not a second one
    with session_factory() as session:
        assert len(session.scalars(select(Job).where(Job.kind == "uncertainty")).all()) == 2
    assert worker.run_once()
    assert all(u is not None and m == version.id for u, m in scores(session_factory).values())


def test_the_job_of_a_model_no_longer_active_scores_nothing(session_factory, settings, rng):
    build_dataset(session_factory, settings, rng, actions=("walk", "wave"), clips_per_action=2)
    ready(session_factory)
    train(session_factory, settings)
    with session_factory() as session:
        session.execute(update(ModelVersion).values(is_active=False))
        session.commit()
    assert uncertainty_worker(session_factory, settings).run_once()
    assert all(u is None and m is None for u, m in scores(session_factory).values())


def test_a_broken_clip_or_a_lost_model_file_does_not_stop_or_loop(session_factory, settings, rng):
    from app.training.versions import MODEL_CACHE

    build_dataset(session_factory, settings, rng, actions=("walk", "wave"), clips_per_action=2)
    ready(session_factory)
    train(session_factory, settings)
    with session_factory() as session:
        broken = session.scalars(select(Clip).order_by(Clip.id)).first()
        version = session.scalars(select(ModelVersion).where(ModelVersion.is_active)).one()
    (settings.media_dir / broken.bvh_path).write_text("HIERARCHY\nnot a motion\n")
    worker = uncertainty_worker(session_factory, settings)
    assert worker.run_once()
    scored = scores(session_factory)
    assert scored[broken.id] == (None, version.id)  # tried, and not tried again
    assert sum(u is not None for u, _ in scored.values()) == 3

    # The model file goes: the job gives up quietly, and the idle worker does not queue the
    # same unscored clip again and again.
    (settings.models_dir / version.path).unlink()
    MODEL_CACHE.clear()
    researcher, _ = make_user(session_factory, "researcher")
    annotator, _ = make_user(session_factory, "annotator")
    with session_factory() as session:
        add_paired_clip(
            session, settings, "walk", rng, author_id=researcher.id, annotator_id=annotator.id
        )
    ready(session_factory)
    for _ in range(3):
        worker._next_uncertainty_check = 0.0
        worker.when_idle()
        worker.run_once()
    with session_factory() as session:
        jobs_run = session.scalars(select(Job).where(Job.kind == "uncertainty")).all()
    assert len(jobs_run) == 2  # the activation's and one for the new clip
    assert all(j.status == "succeeded" for j in jobs_run)


def test_the_job_drafts_each_clip_with_the_sentences_annotators_may_see(
    session_factory, settings, rng
):
    """The stored drafts are the model's timeline of the clip, each piece with the top sentence
    among the meanings ``min_authors`` annotators wrote (one annotator wrote all of these)."""
    build_dataset(session_factory, settings, rng, actions=("walk", "wave"), clips_per_action=2)
    ready(session_factory)
    train(session_factory, settings)
    with session_factory() as session:
        version = session.scalars(select(ModelVersion).where(ModelVersion.is_active)).one()
        clips = session.scalars(select(Clip).order_by(Clip.id)).all()
    model = trained_model.load_trained_model(settings.models_dir / version.path)

    def drafts() -> dict[int, list[dict]]:
        with session_factory() as session:
            return dict(session.execute(select(Clip.id, Clip.drafts)).all())

    def refresh(min_authors: int) -> None:
        with session_factory() as session:
            session.execute(update(Clip).values(uncertainty_model=None))
            session.commit()
            refresh_uncertainties(
                session=session,
                models_dir=settings.models_dir,
                media_dir=settings.media_dir,
                version_id=version.id,
                min_authors=min_authors,
            )

    refresh(min_authors=2)
    for clip in clips:
        pieces = drafts()[clip.id]
        assert pieces and pieces[0]["start_s"] == 0.0
        assert pieces[-1]["end_s"] == pytest.approx(clip.n_frames / clip.fps, abs=0.05)
        assert all(p["sentence"] is None for p in pieces)  # no meaning has two authors

    refresh(min_authors=1)
    with_subject = 0
    for clip in clips:
        pieces = drafts()[clip.id]
        timeline = describing.timeline_features(
            model, clip_features(settings.media_dir / clip.bvh_path, model.features), k=1
        )
        assert [p["sentence"] for p in pieces] == [e.description.sentences[0][0] for e in timeline]
        assert [(p["start_s"], p["end_s"]) for p in pieces] == [
            (round(e.start_s, 3), round(e.end_s, 3)) for e in timeline
        ]
        for piece in pieces:
            assert 0.0 <= piece["probability"] <= 1.0
            # A subject the crowd uses is split off, so the task's subject can stand in front.
            if piece["predicate"] is not None:
                with_subject += 1
                assert piece["sentence"].endswith(" " + piece["predicate"])
    assert with_subject > 0
