"""The job queue as everyone outside app/jobs sees it: which backend, and the producers' calls.

Producers (services that need slow work done) call :func:`enqueue`,
:func:`enqueue_unless_pending` and :func:`is_pending` with their session; the job is part of
their transaction (the queue is a transactional outbox, see :mod:`app.jobs.interface`). The
worker, ``/healthz`` and ``/metrics`` call the :class:`JobQueue` of their session factory.

The backend is chosen once per process by the ``job_queue`` setting: the edges that read the
settings (``app.main``, ``worker.main``, ``app.cli``) build it with :func:`get_queue` and
:func:`bind` it to their session factory, so every session made there carries it. A session
from an unbound factory (a benchmark's, a test's) uses the database table, polled.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import Any

from sqlalchemy.orm import Session, sessionmaker

from app.jobs.database import DatabaseQueue
from app.jobs.interface import JOB_KINDS, ClaimedJob, JobQueue, QueueSummary

__all__ = [
    "BACKENDS",
    "JOB_KINDS",
    "ClaimedJob",
    "JobQueue",
    "QueueSummary",
    "bind",
    "bound",
    "enqueue",
    "enqueue_unless_pending",
    "get_queue",
    "is_pending",
    "queue_of",
]

_SESSION_KEY = "job_queue"  # in Session.info


def _notify(database_url: str) -> JobQueue:
    from app.jobs import pg_notify  # psycopg's listening side, only where chosen

    return pg_notify.make_queue(database_url)


# Setting value -> the backend for a database URL. A new backend is one module and one entry
# here (its factory imported inside a function, so a process loads only the backend it uses).
BACKENDS: dict[str, Callable[[str], JobQueue]] = {
    "database": lambda _url: DatabaseQueue(),
    "notify": _notify,
}
_DEFAULT = DatabaseQueue()  # for sessions of an unbound factory


def get_queue(name: str, database_url: str) -> JobQueue:
    """The backend ``name`` (the ``job_queue`` setting) for the database at ``database_url``."""
    make = BACKENDS.get(name)
    if make is None:
        raise ValueError(f"unknown job_queue {name!r}: choose one of {', '.join(sorted(BACKENDS))}")
    return make(database_url)


def bind(session_factory: sessionmaker[Session], queue: JobQueue) -> sessionmaker[Session]:
    """Make every session of ``session_factory`` carry ``queue``; the factory."""
    info = dict(session_factory.kw.get("info") or {})
    info[_SESSION_KEY] = queue
    session_factory.configure(info=info)
    return session_factory


def bound(session_factory: sessionmaker[Session]) -> JobQueue:
    """The queue :func:`bind` gave ``session_factory``; the database table if none."""
    queue = (session_factory.kw.get("info") or {}).get(_SESSION_KEY)
    return queue if queue is not None else _DEFAULT


def queue_of(session: Session) -> JobQueue:
    """The queue of the factory ``session`` came from; the database table if none."""
    queue = session.info.get(_SESSION_KEY)
    return queue if queue is not None else _DEFAULT


# --- the producers' calls ----------------------------------------------------------------------


def enqueue(*, session: Session, kind: str, payload: dict[str, Any], max_attempts: int = 3) -> int:
    """Queue a job in the caller's transaction (the caller commits); its id."""
    return queue_of(session).enqueue(
        session=session, kind=kind, payload=payload, max_attempts=max_attempts
    )


def enqueue_unless_pending(
    *, session: Session, kind: str, payload: dict[str, Any], same: Sequence[str] = ()
) -> int | None:
    """Queue a job unless one of ``kind`` (agreeing with ``payload`` on the keys ``same``) is
    queued or running; the new job's id, or None. In the caller's transaction."""
    return queue_of(session).enqueue_unless_pending(
        session=session, kind=kind, payload=payload, same=same
    )


def is_pending(*, session: Session, kind: str, payload: Mapping[str, Any] | None = None) -> bool:
    """Whether a job of ``kind`` (with the items of ``payload``) is queued or running."""
    return queue_of(session).is_pending(session=session, kind=kind, payload=payload)
