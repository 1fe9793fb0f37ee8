"""What starts a training run by itself: enough new pairs since the last run, or time."""

from __future__ import annotations

from sqlalchemy import func, select

from app.jobs.models import Job
from app.training import runs as run_service
from app.training import triggers as run_triggers
from app.training.models import TrainingRun
from tests.utils import make_user
from tests.utils.training import add_paired_clip, build_dataset, small
from worker.jobs import run_place


def test_maybe_schedule_auto_run_after_threshold_new_pairs(session_factory, settings, rng):
    build_dataset(session_factory, settings, rng, actions=("walk",), clips_per_action=2)  # 4 pairs
    with session_factory() as session:
        assert run_triggers.maybe_schedule_auto_run(session=session, threshold=5) is None
        assert run_triggers.maybe_schedule_auto_run(session=session, threshold=0) is None
        run = run_triggers.maybe_schedule_auto_run(session=session, threshold=4)
        assert run is not None and run.trigger == "auto" and run.n_pairs == 4
        # One run at a time: nothing more while it is queued.
        assert run_triggers.maybe_schedule_auto_run(session=session, threshold=1) is None
        run_id = run.id
    with session_factory() as session:
        run_service.execute_run(session=session, run_id=run_id, place=run_place(small(settings)))
    researcher, _ = make_user(session_factory, "researcher")
    annotator, _ = make_user(session_factory, "annotator")
    with session_factory() as session:
        add_paired_clip(
            session, settings, "wave", rng, author_id=researcher.id, annotator_id=annotator.id
        )
        assert run_triggers.maybe_schedule_auto_run(session=session, threshold=3) is None  # 2 new
        add_paired_clip(
            session, settings, "wave", rng, author_id=researcher.id, annotator_id=annotator.id
        )
        again = run_triggers.maybe_schedule_auto_run(session=session, threshold=3)
        assert again is not None and again.n_pairs == 8
        assert session.scalar(select(func.count()).select_from(Job).where(Job.kind == "train")) == 2


def test_timed_run_is_queued_when_due_and_a_pair_arrived(session_factory, settings, rng):
    from datetime import timedelta

    from app.db import utcnow

    build_dataset(session_factory, settings, rng, actions=("walk",), clips_per_action=2)  # 4 pairs
    now = utcnow()
    with session_factory() as session:
        assert run_triggers.maybe_schedule_timed_run(session=session, minutes=0, now=now) is None
        first = run_triggers.maybe_schedule_timed_run(session=session, minutes=10, now=now)
        assert first is not None and first.trigger == "auto" and first.n_pairs == 4  # none yet
        assert run_triggers.maybe_schedule_timed_run(session=session, minutes=10, now=now) is None
        first.status = "failed"  # done with, however it ended
        session.commit()
        later = now + timedelta(hours=1)
        # Due, but nothing new to learn from.
        assert run_triggers.maybe_schedule_timed_run(session=session, minutes=10, now=later) is None
    researcher, _ = make_user(session_factory, "researcher")
    annotator, _ = make_user(session_factory, "annotator")
    with session_factory() as session:
        add_paired_clip(
            session, settings, "wave", rng, author_id=researcher.id, annotator_id=annotator.id
        )
        soon = now + timedelta(minutes=5)
        assert run_triggers.maybe_schedule_timed_run(session=session, minutes=10, now=soon) is None
        due = now + timedelta(minutes=11)
        again = run_triggers.maybe_schedule_timed_run(session=session, minutes=10, now=due)
        assert again is not None and again.n_pairs == 6
        assert session.scalar(select(func.count()).select_from(Job).where(Job.kind == "train")) == 2


def test_idle_worker_queues_the_timed_run(session_factory, settings, rng):
    from worker.main import Worker

    build_dataset(session_factory, settings, rng, actions=("walk",), clips_per_action=1)
    off = Worker(session_factory=session_factory, settings=settings)
    off.when_idle()  # auto_train_minutes is 0 by default: nothing
    with session_factory() as session:
        assert session.scalars(select(TrainingRun)).all() == []
    timed = settings.model_copy(update={"auto_train_minutes": 30.0})
    Worker(session_factory=session_factory, settings=timed).when_idle()
    Worker(session_factory=session_factory, settings=timed).when_idle()  # one at a time
    with session_factory() as session:
        runs = session.scalars(select(TrainingRun)).all()
    assert [(r.trigger, r.status) for r in runs] == [("auto", "queued")]
