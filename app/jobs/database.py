"""The job queue in the database's ``jobs`` table, polled by the worker: the default backend.

The table is the transactional outbox and the queue at once: :meth:`DatabaseQueue.enqueue`
adds the row to the caller's transaction, so a job exists if and only if the caller's change
committed, and the worker claims from the same table.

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
import threading
import zlib
from collections.abc import Mapping, Sequence
from datetime import UTC, timedelta
from typing import Any

from sqlalchemy import ColumnElement, CursorResult, func, literal, or_, select, text, update
from sqlalchemy.orm import Session

from app.db import utcnow
from app.errors import InvalidInput
from app.jobs.interface import JOB_KINDS, ClaimedJob, QueueSummary
from app.jobs.models import Job
from app.logs import current_request_id

log = logging.getLogger(__name__)

_CLAIM_TRIES = 5  # candidates tried when other workers take them first
_PENDING = ("queued", "running")
_PRODUCER_LOCK_CLASS = 7302  # pg_advisory_xact_lock(7302, kind): producers of one kind in turn


def _claimed(job: Job) -> ClaimedJob:
    return ClaimedJob(
        id=job.id,
        kind=job.kind,
        payload=dict(job.payload),
        attempts=job.attempts,
        max_attempts=job.max_attempts,
        request_id=job.request_id,
    )


def _limit(max_attempts: int | None) -> ColumnElement[int]:
    """The attempt limit in SQL: the worker's setting when given, else the job's own column."""
    return literal(max_attempts) if max_attempts is not None else Job.max_attempts  # type: ignore[return-value]


def _payload_is(key: str, value: Any) -> ColumnElement[bool]:
    """``payload[key] == value`` in SQL, on SQLite's and PostgreSQL's JSON alike."""
    item = Job.payload[key]
    if isinstance(value, bool):
        return item.as_boolean() == value  # type: ignore[no-any-return]
    if isinstance(value, int):
        return item.as_integer() == value  # type: ignore[no-any-return]
    if isinstance(value, float):
        return item.as_float() == value  # type: ignore[no-any-return]
    if isinstance(value, str):
        return item.as_string() == value  # type: ignore[no-any-return]
    raise InvalidInput(f"a pending job is matched on str, int, float or bool (got {key}={value!r})")


def _owned(job_id: int, worker_id: str | None) -> ColumnElement[bool]:
    condition = (Job.id == job_id) & (Job.status == "running")
    if worker_id is not None:
        condition = condition & (Job.locked_by == worker_id)
    return condition


def _apply(session: Session, job_id: int, worker_id: str | None, values: dict[str, Any]) -> bool:
    result: CursorResult[Any] = session.execute(  # type: ignore[assignment]
        update(Job).where(_owned(job_id, worker_id)).values(**values)
    )
    session.commit()
    return bool(result.rowcount == 1)


class DatabaseQueue:
    """:class:`app.jobs.interface.JobQueue` on the ``jobs`` table; an idle worker polls."""

    name = "database"

    # --- producers ---------------------------------------------------------------------------

    def enqueue(
        self, *, session: Session, kind: str, payload: dict[str, Any], max_attempts: int = 3
    ) -> int:
        """Add a job to the session (flushed, not committed): it lands with what it is for.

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
        session.flush()
        return job.id

    def enqueue_unless_pending(
        self,
        *,
        session: Session,
        kind: str,
        payload: dict[str, Any],
        same: Sequence[str] = (),
    ) -> int | None:
        missing = [key for key in same if key not in payload]
        if missing:
            raise InvalidInput(f"the payload has no {', '.join(missing)} to compare")
        match = {k: payload[k] for k in same}
        if self.is_pending(session=session, kind=kind, payload=match):
            return None  # the common answer, found without taking the producers' turn
        # Producers of a kind take turns until they commit, so two cannot both see none pending
        # and both queue: PostgreSQL by an advisory lock on the kind, SQLite by its write lock
        # (a no-op UPDATE takes it, as app.training.versions.serialise_training does).
        if session.get_bind().dialect.name == "postgresql":
            session.execute(
                text("SELECT pg_advisory_xact_lock(:cls, :key)"),
                {"cls": _PRODUCER_LOCK_CLASS, "key": zlib.crc32(kind.encode()) - 2**31},
            )
        else:
            session.execute(update(Job).where(Job.id < 0).values(id=Job.id))
        if self.is_pending(session=session, kind=kind, payload=match):
            return None
        return self.enqueue(session=session, kind=kind, payload=payload)

    def is_pending(
        self, *, session: Session, kind: str, payload: Mapping[str, Any] | None = None
    ) -> bool:
        query = select(Job.id).where(Job.kind == kind, Job.status.in_(_PENDING))
        for key, value in (payload or {}).items():
            query = query.where(_payload_is(key, value))
        return session.scalar(query.limit(1)) is not None

    # --- the worker --------------------------------------------------------------------------

    def claim(
        self,
        *,
        session: Session,
        worker_id: str,
        lease_s: float,
        kinds: frozenset[str] = JOB_KINDS,
        max_attempts: int | None = None,
    ) -> ClaimedJob | None:
        """Take the oldest runnable job: queued and due, or running with an expired lease.

        A running job whose lease expired on its last allowed attempt is not retried: it is
        marked failed (its worker died or hung every time).
        """
        limit = _limit(max_attempts)
        now = utcnow()
        expired = (Job.status == "running") & (Job.lease_until < now)
        # Look before writing, so an idle poll takes no write lock (SQLite has only one).
        if (
            session.scalar(select(Job.id).where(expired, Job.attempts >= limit).limit(1))
            is not None
        ):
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
                session.commit()  # ends the read; unlike rollback, keeps the caller's objects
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
                job = session.get(Job, job_id, populate_existing=True)
                return None if job is None else _claimed(job)
            now = utcnow()  # another worker was faster: look again
        return None

    def renew_lease(
        self, *, session: Session, job: ClaimedJob, worker_id: str, lease_s: float
    ) -> bool:
        return _apply(
            session, job.id, worker_id, {"lease_until": utcnow() + timedelta(seconds=lease_s)}
        )

    def finish(self, *, session: Session, job: ClaimedJob, worker_id: str | None = None) -> bool:
        return _apply(
            session,
            job.id,
            worker_id,
            {"status": "succeeded", "finished_at": utcnow(), "lease_until": None},
        )

    def fail(
        self,
        *,
        session: Session,
        job: ClaimedJob,
        error: str,
        retry_in_s: float = 5.0,
        worker_id: str | None = None,
        max_attempts: int | None = None,
        retry: bool = True,
    ) -> str | None:
        limit = job.max_attempts if max_attempts is None else max_attempts
        now = utcnow()
        values: dict[str, Any] = {"last_error": error[-4000:], "lease_until": None}
        if not retry or job.attempts >= limit:
            values.update(status="failed", finished_at=now)
        else:
            values.update(status="queued", run_after=now + timedelta(seconds=retry_in_s))
        if not _apply(session, job.id, worker_id, values):
            return None
        return str(values["status"])

    def release(self, *, session: Session, job: ClaimedJob, worker_id: str) -> bool:
        return _apply(
            session,
            job.id,
            worker_id,
            {
                "status": "queued",
                "attempts": Job.attempts - 1,
                "lease_until": None,
                "locked_by": None,
                "run_after": utcnow(),
            },
        )

    def reclaim(
        self, *, session: Session, worker_ids: frozenset[str], max_attempts: int | None = None
    ) -> list[tuple[ClaimedJob, str]]:
        """Jobs still held by workers known to be dead (their supervisor saw them exit): back
        to the queue at once instead of when their leases run out, or failed if the dead
        attempt was their last."""
        if not worker_ids:
            return []
        held = list(
            session.scalars(
                select(Job).where(Job.status == "running", Job.locked_by.in_(worker_ids))
            )
        )
        reclaimed: list[tuple[ClaimedJob, str]] = []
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
                values.update(
                    status="queued", run_after=now, last_error="the worker running it died"
                )
            held_job = _claimed(job)
            # Conditional on the dead worker still holding it: nobody else took it meanwhile.
            if _apply(session, job.id, job.locked_by, values):
                reclaimed.append((held_job, str(values["status"])))
        if reclaimed:
            log.warning(
                "reclaimed %d job(s) of dead worker(s) %s",
                len(reclaimed),
                ", ".join(sorted(worker_ids)),
            )
        return reclaimed

    def wait(self, *, timeout_s: float, stop: threading.Event) -> None:
        stop.wait(timeout_s)  # polling: the next claim looks again

    def close(self) -> None:
        pass

    # --- health and metrics ------------------------------------------------------------------

    def summary(self, *, session: Session) -> QueueSummary:
        rows = session.execute(
            select(Job.kind, func.count(), func.min(Job.created_at))
            .where(Job.status == "queued")
            .group_by(Job.kind)
        ).all()
        counts = dict.fromkeys(JOB_KINDS, 0) | {kind: int(n) for kind, n, _ in rows}
        oldest = min((first for _, _, first in rows if first is not None), default=None)
        return QueueSummary(counts, oldest)

    def oldest_wait_s(self, *, session: Session) -> float | None:
        now = utcnow()
        oldest = session.scalar(
            select(func.min(Job.run_after)).where(Job.status == "queued", Job.run_after <= now)
        )
        if oldest is None:
            return None
        if oldest.tzinfo is None:  # SQLite hands back naive UTC
            oldest = oldest.replace(tzinfo=UTC)
        return max(0.0, (now - oldest).total_seconds())
