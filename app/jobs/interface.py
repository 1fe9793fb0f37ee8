"""What a job queue backend implements: :class:`JobQueue`, and the values it hands out.

Producers, the worker, ``/healthz`` and ``/metrics`` see only this (through
:mod:`app.jobs.queue`); a backend is one module with one class implementing it, named in
``app.jobs.queue.BACKENDS``.

The queue is a transactional outbox: :meth:`JobQueue.enqueue` writes the job into the caller's
session, so the job exists if and only if the caller's change commits. A backend that keeps its
queue elsewhere (Redis, say) still writes the job into that transaction and relays it after the
commit; it does not push at enqueue time, or a rolled-back change would leave a job behind.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Any, Protocol

from sqlalchemy.orm import Session

JOB_KINDS = frozenset({"render", "train", "stats", "uncertainty", "preview"})


@dataclass(frozen=True)
class ClaimedJob:
    """A job as its worker holds it: what it was queued with and the attempt it is on."""

    id: int
    kind: str
    payload: Mapping[str, Any]
    attempts: int  # counting this one
    max_attempts: int
    request_id: str | None  # of the request that queued it, for the worker's log lines


@dataclass(frozen=True)
class QueueSummary:
    queued_by_kind: dict[str, int]  # every kind of JOB_KINDS, 0 when none waits
    oldest_created_at: datetime | None  # of the jobs still queued


class JobQueue(Protocol):
    """The operations of a job queue. Every one takes the session it works in; the state
    changes after a claim are conditional on ``worker_id`` still holding the job, so a worker
    whose lease was taken over cannot overwrite its successor's result."""

    name: str  # the key of BACKENDS that chose it, for logs

    # --- producers ---------------------------------------------------------------------------

    def enqueue(
        self, *, session: Session, kind: str, payload: dict[str, Any], max_attempts: int = 3
    ) -> int:
        """Add a job to the caller's transaction (the caller commits); its id.
        ``InvalidInput`` for a kind outside :data:`JOB_KINDS` or fewer than 1 attempt."""
        ...

    def enqueue_unless_pending(
        self,
        *,
        session: Session,
        kind: str,
        payload: dict[str, Any],
        same: Sequence[str] = (),
    ) -> int | None:
        """:meth:`enqueue` unless a job of ``kind`` whose payload agrees with ``payload`` on
        the keys ``same`` (none: any job of the kind) is queued or running; the new job's id,
        or None. Producers of one kind running at once must not both queue."""
        ...

    def is_pending(
        self, *, session: Session, kind: str, payload: Mapping[str, Any] | None = None
    ) -> bool:
        """Whether a job of ``kind`` (whose payload has the items of ``payload``) is queued or
        running."""
        ...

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
        """Take the oldest runnable job with a lease of ``lease_s``; None if there is none.
        ``max_attempts`` overrides the jobs' own limit (the worker passes its setting)."""
        ...

    def renew_lease(
        self, *, session: Session, job: ClaimedJob, worker_id: str, lease_s: float
    ) -> bool:
        """Extend the lease while a long job runs; False if the job was taken from us."""
        ...

    def finish(self, *, session: Session, job: ClaimedJob, worker_id: str | None = None) -> bool:
        """Mark the job succeeded; False (nothing changed) if ``worker_id`` no longer holds it."""
        ...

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
        """Record the error; queued again after ``retry_in_s`` unless the attempts are used up
        (or ``retry`` is False). The new status, ``queued`` or ``failed``; None if
        ``worker_id`` no longer holds the job."""
        ...

    def release(self, *, session: Session, job: ClaimedJob, worker_id: str) -> bool:
        """Give a job back unfinished (shutting down): queued again at once, the attempt not
        counted."""
        ...

    def reclaim(
        self, *, session: Session, worker_ids: frozenset[str], max_attempts: int | None = None
    ) -> list[tuple[ClaimedJob, str]]:
        """The jobs held by workers known to be dead, back in the queue (or failed if that was
        their last attempt), each with its new status."""
        ...

    def wait(self, *, timeout_s: float, stop: threading.Event) -> None:
        """Block an idle worker until a job may be runnable, ``stop`` is set, or ``timeout_s``
        passed. Returning early is always allowed (the worker claims, finds nothing, waits
        again); waiting the whole timeout is polling, the fallback every backend has."""
        ...

    def close(self) -> None:
        """Release what :meth:`wait` holds (a listening connection, say)."""
        ...

    # --- health and metrics ------------------------------------------------------------------

    def summary(self, *, session: Session) -> QueueSummary:
        """How many jobs wait for a worker, by kind, and since when the oldest waits."""
        ...

    def oldest_wait_s(self, *, session: Session) -> float | None:
        """Seconds the oldest job due to run has waited; None if none is waiting."""
        ...
