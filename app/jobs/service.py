"""The job queue's rules: enqueue, claim with a lease, renew, finish, fail with retries, release.

A claimed job is ``running`` with ``locked_by`` = the worker and ``lease_until`` in the future;
the worker renews the lease while it works. A worker that dies (kill -9, power loss) stops
renewing, the lease runs out and the next claim takes the job again, counting another attempt.
A job that has used all its attempts (failing, or dying with its worker) ends ``failed`` with
``last_error``. Every state change after the claim is conditional on the worker still holding
the job, so a worker whose lease was taken over cannot overwrite its successor's result.

Concurrency: on PostgreSQL the candidate row is locked ``FOR UPDATE SKIP LOCKED``, so claimers
pass each other by; on SQLite (one writer at a time) the conditional UPDATE decides. Either way
the UPDATE re-checks that the job is still runnable, so a job is handed to one worker at a time.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any

from sqlalchemy import ColumnElement, CursorResult, func, literal, or_, select, update
from sqlalchemy.orm import Session

from app.db import utcnow
from app.errors import InvalidInput
from app.jobs.models import JOB_KINDS, Job
from app.logs import current_request_id

log = logging.getLogger(__name__)

_CLAIM_TRIES = 5  # candidates tried when other workers take them first


def enqueue(*, session: Session, kind: str, payload: dict[str, Any], max_attempts: int = 3) -> Job:
    """Add a job to the session; the caller commits, so the job lands with what it is for.

    A job queued while serving a request carries that request's id into the worker's logs.
    """
    if kind not in JOB_KINDS:
        raise InvalidInput(f"unknown job kind {kind!r}")
    if max_attempts < 1:
        raise InvalidInput(f"max_attempts must be at least 1 (got {max_attempts})")
    job = Job(
        kind=kind, payload=payload, max_attempts=max_attempts, request_id=current_request_id()
    )
    session.add(job)
    return job


def _limit(max_attempts: int | None) -> ColumnElement[int]:
    """The attempt limit in SQL: the worker's setting when given, else the job's own column."""
    return literal(max_attempts) if max_attempts is not None else Job.max_attempts  # type: ignore[return-value]


def claim(
    *,
    session: Session,
    worker_id: str,
    lease_s: float,
    kinds: frozenset[str] = JOB_KINDS,
    max_attempts: int | None = None,
) -> Job | None:
    """Take the oldest runnable job: queued and due, or running with an expired lease.

    A running job whose lease expired on its last allowed attempt is not retried: it is marked
    failed (its worker died or hung every time). ``max_attempts`` overrides the jobs' own limit
    (the worker passes its setting). Returns the job (fresh from the database) or None.
    """
    limit = _limit(max_attempts)
    now = utcnow()
    expired = (Job.status == "running") & (Job.lease_until < now)
    # Look before writing, so an idle poll takes no write lock (SQLite has only one).
    if session.scalar(select(Job.id).where(expired, Job.attempts >= limit).limit(1)) is not None:
        exhausted: CursorResult[Any] = session.execute(  # type: ignore[assignment]
            update(Job)
            .where(expired, Job.attempts >= limit)
            .values(
                status="failed",
                finished_at=now,
                lease_until=None,
                last_error="the lease expired on the last attempt (the worker died or hung)",
            )
        )
        session.commit()
        log.warning("%d job(s) failed: lease expired on their last attempt", exhausted.rowcount)

    runnable = or_((Job.status == "queued") & (Job.run_after <= now), expired) & (
        Job.attempts < limit
    )
    for _ in range(_CLAIM_TRIES):
        query = select(Job.id).where(runnable, Job.kind.in_(kinds)).order_by(Job.id).limit(1)
        if session.get_bind().dialect.name == "postgresql":
            query = query.with_for_update(skip_locked=True)
        job_id = session.scalar(query)
        if job_id is None:
            session.commit()  # ends the read; unlike rollback, keeps the caller's objects loaded
            return None
        claimed: CursorResult[Any] = session.execute(  # type: ignore[assignment]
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
        if claimed.rowcount == 1:
            return session.get(Job, job_id, populate_existing=True)
        now = utcnow()  # another worker was faster: look again
    return None


def _owned(job: Job, worker_id: str | None) -> ColumnElement[bool]:
    condition = (Job.id == job.id) & (Job.status == "running")
    if worker_id is not None:
        condition = condition & (Job.locked_by == worker_id)
    return condition


def _apply(session: Session, job: Job, worker_id: str | None, values: dict[str, Any]) -> bool:
    result: CursorResult[Any] = session.execute(  # type: ignore[assignment]
        update(Job).where(_owned(job, worker_id)).values(**values)
    )
    session.commit()
    if job in session:
        session.refresh(job)
    return bool(result.rowcount == 1)


def renew_lease(*, session: Session, job: Job, worker_id: str, lease_s: float) -> bool:
    """Extend the lease while a long job runs; False if the job was taken from us."""
    result: CursorResult[Any] = session.execute(  # type: ignore[assignment]
        update(Job)
        .where(_owned(job, worker_id))
        .values(lease_until=utcnow() + timedelta(seconds=lease_s))
    )
    session.commit()
    return bool(result.rowcount == 1)


def finish(*, session: Session, job: Job, worker_id: str | None = None) -> bool:
    """Mark the job succeeded; False (and nothing changed) if ``worker_id`` no longer holds it."""
    return _apply(
        session,
        job,
        worker_id,
        {"status": "succeeded", "finished_at": utcnow(), "lease_until": None},
    )


def fail(
    *,
    session: Session,
    job: Job,
    error: str,
    retry_in_s: float = 5.0,
    worker_id: str | None = None,
    max_attempts: int | None = None,
    retry: bool = True,
) -> str | None:
    """Record the error; requeue after ``retry_in_s`` unless the attempts are used up.

    Returns the new status (``queued`` or ``failed``), or None if ``worker_id`` no longer holds
    the job. ``retry=False`` fails it for good (an error no retry can fix).
    """
    limit = job.max_attempts if max_attempts is None else max_attempts
    now = utcnow()
    values: dict[str, Any] = {"last_error": error[-4000:], "lease_until": None}
    if not retry or job.attempts >= limit:
        values.update(status="failed", finished_at=now)
    else:
        values.update(status="queued", run_after=now + timedelta(seconds=retry_in_s))
    if not _apply(session, job, worker_id, values):
        return None
    return str(values["status"])


def release(*, session: Session, job: Job, worker_id: str) -> bool:
    """Give a job back unfinished (the worker is shutting down): queued again at once, and the
    attempt is not counted, since the job did not fail."""
    return _apply(
        session,
        job,
        worker_id,
        {
            "status": "queued",
            "attempts": Job.attempts - 1,
            "lease_until": None,
            "locked_by": None,
            "run_after": utcnow(),
        },
    )


@dataclass(frozen=True)
class QueueSummary:
    queued_by_kind: dict[str, int]
    oldest_created_at: datetime | None  # of the jobs still queued


def queue_summary(*, session: Session) -> QueueSummary:
    """How many jobs wait for a worker, by kind, and since when the oldest waits."""
    rows = session.execute(
        select(Job.kind, func.count(), func.min(Job.created_at))
        .where(Job.status == "queued")
        .group_by(Job.kind)
    ).all()
    counts = dict.fromkeys(JOB_KINDS, 0) | {kind: int(n) for kind, n, _ in rows}
    oldest = min((first for _, _, first in rows if first is not None), default=None)
    return QueueSummary(counts, oldest)


def reclaim(
    *, session: Session, worker_ids: frozenset[str], max_attempts: int | None = None
) -> list[tuple[Job, str]]:
    """Jobs still held by workers known to be dead (their supervisor saw them exit): back to
    the queue at once instead of when their leases run out, or failed if the dead attempt was
    their last. Returns each job with its new status.
    """
    if not worker_ids:
        return []
    held = list(
        session.scalars(select(Job).where(Job.status == "running", Job.locked_by.in_(worker_ids)))
    )
    reclaimed: list[tuple[Job, str]] = []
    for job in held:
        limit = job.max_attempts if max_attempts is None else max_attempts
        now = utcnow()
        values: dict[str, Any] = {"lease_until": None, "locked_by": None}
        if job.attempts >= limit:
            values.update(
                status="failed",
                finished_at=now,
                last_error="the worker died on the last attempt",
            )
        else:
            values.update(status="queued", run_after=now, last_error="the worker running it died")
        # Conditional on the dead worker still holding it: nobody else took it meanwhile.
        if _apply(session, job, job.locked_by, values):
            reclaimed.append((job, str(values["status"])))
    if reclaimed:
        log.warning(
            "reclaimed %d job(s) of dead worker(s) %s",
            len(reclaimed),
            ", ".join(sorted(worker_ids)),
        )
    return reclaimed


def oldest_queued_age_s(*, session: Session) -> float | None:
    """Seconds the oldest job due to run has waited in the queue; None if none is waiting."""
    now = utcnow()
    oldest = session.scalar(
        select(func.min(Job.run_after)).where(Job.status == "queued", Job.run_after <= now)
    )
    if oldest is None:
        return None
    if oldest.tzinfo is None:  # SQLite hands back naive UTC
        oldest = oldest.replace(tzinfo=UTC)
    return max(0.0, (now - oldest).total_seconds())
