"""Enqueue jobs for the worker. Claiming, leases and retries live in worker/main.py's loop
through ``claim``/``finish``/``fail`` here, so every worker uses the same rules."""

from __future__ import annotations

from datetime import timedelta
from typing import Any

from sqlalchemy import or_, select, update
from sqlalchemy.orm import Session

from app.db import utcnow
from app.errors import InvalidInput
from app.jobs.models import JOB_KINDS, Job


def enqueue(*, session: Session, kind: str, payload: dict[str, Any], max_attempts: int = 3) -> Job:
    """Add a job to the session; the caller commits, so the job lands with what it is for."""
    if kind not in JOB_KINDS:
        raise InvalidInput(f"unknown job kind {kind!r}")
    job = Job(kind=kind, payload=payload, max_attempts=max_attempts)
    session.add(job)
    return job


def claim(
    *, session: Session, worker_id: str, lease_s: float, kinds: frozenset[str] = JOB_KINDS
) -> Job | None:
    """Take the oldest runnable job: queued, or running with an expired lease (its worker died).

    PostgreSQL: ``FOR UPDATE SKIP LOCKED`` lets several workers claim at once without taking
    the same job. SQLite: the conditional UPDATE below is atomic under its single writer lock.
    """
    now = utcnow()
    runnable = or_(
        (Job.status == "queued") & (Job.run_after <= now),
        (Job.status == "running") & (Job.lease_until < now),
    )
    query = select(Job.id).where(runnable, Job.kind.in_(kinds)).order_by(Job.id).limit(1)
    if session.get_bind().dialect.name == "postgresql":
        query = query.with_for_update(skip_locked=True)
    job_id = session.scalar(query)
    if job_id is None:
        session.rollback()
        return None
    claimed = session.execute(
        update(Job)
        .where(Job.id == job_id, runnable)
        .values(
            status="running",
            attempts=Job.attempts + 1,
            lease_until=now + timedelta(seconds=lease_s),
            locked_by=worker_id,
        )
    )
    session.commit()
    if claimed.rowcount != 1:  # another worker was faster
        return None
    return session.get(Job, job_id)


def renew_lease(*, session: Session, job: Job, worker_id: str, lease_s: float) -> bool:
    """Extend the lease while a long job runs; False if the job was taken from us."""
    result = session.execute(
        update(Job)
        .where(Job.id == job.id, Job.locked_by == worker_id, Job.status == "running")
        .values(lease_until=utcnow() + timedelta(seconds=lease_s))
    )
    session.commit()
    return result.rowcount == 1


def finish(*, session: Session, job: Job) -> None:
    job.status = "succeeded"
    job.finished_at = utcnow()
    job.lease_until = None
    session.commit()


def fail(*, session: Session, job: Job, error: str, retry_in_s: float = 5.0) -> None:
    """Record the error; requeue unless the job has used all its attempts."""
    job.last_error = error[-4000:]
    job.lease_until = None
    if job.attempts >= job.max_attempts:
        job.status = "failed"
        job.finished_at = utcnow()
    else:
        job.status = "queued"
        job.run_after = utcnow() + timedelta(seconds=retry_in_s)
    session.commit()
