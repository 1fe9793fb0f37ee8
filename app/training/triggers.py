"""What starts a training run: a researcher's request, enough new pairs since the last run,
or time (the idle worker). Each queues it through `runs.create_run`."""

from __future__ import annotations

import logging
from collections.abc import Callable
from datetime import UTC, datetime, timedelta

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.db import utcnow
from app.training.models import TrainingRun
from app.training.runs import count_pairs, create_run
from app.training.versions import serialise_training

log = logging.getLogger(__name__)


def request_run(
    *, session: Session, requested_by: int | None, config: str = "default"
) -> tuple[TrainingRun, bool]:
    """(the run, whether it is new): a researcher's request, answered with the run already
    queued with the same config when there is one (a double click, a retried request), else a
    new one (``create_run``)."""
    serialise_training(session)  # two identical requests at once: one run
    queued = session.scalar(
        select(TrainingRun)
        .where(TrainingRun.status == "queued", TrainingRun.config == config)
        .order_by(TrainingRun.id)
        .limit(1)
    )
    if queued is not None:
        session.commit()  # ends the transaction, and with it the lock
        log.info("training run %d already queued with %s: not queued again", queued.id, config)
        return queued, False
    return create_run(session=session, requested_by=requested_by, config=config), True


def _pairs_since_last_run(session: Session) -> tuple[int, datetime | None] | None:
    """(new pairs since the newest run, when that run was queued), under the training lock;
    None while a run is queued or running (the transaction is then rolled back)."""
    serialise_training(session)  # two annotators linking at once queue one run, not two
    active = session.scalar(
        select(func.count())
        .select_from(TrainingRun)
        .where(TrainingRun.status.in_(("queued", "running")))
    )
    if active:
        session.rollback()
        return None
    newest = session.execute(
        select(TrainingRun.n_pairs, TrainingRun.created_at)
        .where(TrainingRun.n_pairs.is_not(None))
        .order_by(TrainingRun.id.desc())
        .limit(1)
    ).first()
    baseline, queued_at = (newest[0], newest[1]) if newest is not None else (0, None)
    return count_pairs(session=session) - (baseline or 0), queued_at


def maybe_schedule_auto_run(*, session: Session, threshold: int) -> TrainingRun | None:
    """Queue an ``auto`` run once ``threshold`` new pairs arrived since the last run; else None.

    "Since the last run" counts from the pairs of the newest run (0 before any), failed ones
    included, so a run that keeps failing is not requeued on every new pair. Nothing is queued
    while a run is queued or running, or if ``threshold`` < 1 (auto-training off). Call it after
    committing the change that added pairs.
    """
    if threshold < 1:
        return None
    since = _pairs_since_last_run(session)
    if since is None or since[0] < threshold:
        session.rollback()
        return None
    return create_run(session=session, requested_by=None, trigger="auto")


def maybe_schedule_timed_run(
    *, session: Session, minutes: float, now: datetime | None = None
) -> TrainingRun | None:
    """Queue an ``auto`` run when the newest run was queued ``minutes`` ago or more (or there
    is none) and a pair has arrived since; else None. The worker calls it when idle, so a crowd
    that adds fewer than ``auto_train_threshold`` pairs still gets a fresh model in time.
    ``minutes`` <= 0: off."""
    if minutes <= 0:
        return None
    since = _pairs_since_last_run(session)
    if since is None:
        return None
    n_new, queued_at = since
    now = now or utcnow()
    if queued_at is not None and queued_at.tzinfo is None:
        queued_at = queued_at.replace(tzinfo=UTC)  # SQLite hands back naive UTC
    due = queued_at is None or now - queued_at >= timedelta(minutes=minutes)
    if n_new < 1 or not due:
        session.rollback()
        return None
    return create_run(session=session, requested_by=None, trigger="auto")


def auto_run_trigger(threshold: int) -> Callable[[Session], None]:
    """What annotation calls after new links are committed: queue an automatic run once
    ``threshold`` new pairs have arrived.

    A failure is logged, not raised: the segment is saved, and a 500 would make the client
    retry and create it twice; the next link change (or a manual run) tries again.
    """

    def links_changed(session: Session) -> None:
        try:
            maybe_schedule_auto_run(session=session, threshold=threshold)
        except Exception:
            session.rollback()
            log.exception("could not schedule an automatic training run")

    return links_changed
