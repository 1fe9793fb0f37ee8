"""The jobs table with a wake-up: PostgreSQL ``LISTEN/NOTIFY`` for an idle worker (``job_queue =
notify``).

Everything but the wake-up is :class:`app.jobs.database.DatabaseQueue`: the table stays the
outbox and the queue. :meth:`NotifyQueue.enqueue` also calls ``pg_notify`` in the caller's
transaction, and PostgreSQL delivers a notification only when its transaction commits, so a
rolled-back change wakes nobody. The worker ``LISTEN``\\s on a connection of its own and claims
as soon as a notification arrives, instead of at its next poll.

Polling every ``worker_poll_s`` stays, for what no notification announces: a retry whose delay
ran out, an expired lease, and anything committed while the listening connection was down (it
is reconnected at most every ``RECONNECT_S``). A process on SQLite gets the polled table.

Cost: PostgreSQL serialises the commits of notifying transactions on one lock; at the rate jobs
are queued here (uploads, training runs, a stats refresh) that is not felt.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import psycopg
from sqlalchemy import text
from sqlalchemy.engine import make_url
from sqlalchemy.orm import Session

from app.jobs.database import DatabaseQueue
from app.jobs.interface import JobQueue

log = logging.getLogger(__name__)

CHANNEL = "motionscribe_jobs"
RECONNECT_S = 5.0  # between tries to listen again after the connection failed
_SLICE_S = 0.1  # how often a waiting worker looks at its stop flag


def make_queue(database_url: str) -> JobQueue:
    """A :class:`NotifyQueue` on PostgreSQL; the polled table elsewhere."""
    if make_url(database_url).get_backend_name() != "postgresql":
        log.info("job_queue=notify needs PostgreSQL: the worker polls the jobs table")
        return DatabaseQueue()
    return NotifyQueue(database_url)


class NotifyQueue(DatabaseQueue):
    """The jobs table; enqueue notifies :data:`CHANNEL`, an idle worker listens on it."""

    name = "notify"

    def __init__(self, database_url: str) -> None:
        # The listening connection is psycopg's own, not a pooled one held for ever.
        url = make_url(database_url).set(drivername="postgresql")
        self._conninfo = url.render_as_string(hide_password=False)
        self._listener: psycopg.Connection[Any] | None = None
        self._next_connect = 0.0
        self._down_logged = False

    def enqueue(
        self, *, session: Session, kind: str, payload: dict[str, Any], max_attempts: int = 3
    ) -> int:
        job_id = super().enqueue(
            session=session, kind=kind, payload=payload, max_attempts=max_attempts
        )
        # Queued with the transaction: sent if it commits, dropped if it rolls back.
        session.execute(
            text("SELECT pg_notify(:channel, :kind)"), {"channel": CHANNEL, "kind": kind}
        )
        return job_id

    def wait(self, *, timeout_s: float, stop: threading.Event) -> None:
        """Until a notification (or ``timeout_s``, or ``stop``). A listener set up just now
        returns at once: the caller's claim then sees what committed before it listened."""
        deadline = time.monotonic() + timeout_s
        listener, fresh = self._listen()
        if listener is None:
            stop.wait(timeout_s)
            return
        if fresh:
            return
        try:
            while not stop.is_set():
                left = deadline - time.monotonic()
                if left <= 0:
                    return
                if any(True for _ in listener.notifies(timeout=min(left, _SLICE_S))):
                    # The claims that follow see every job announced so far: drop the rest.
                    for _ in listener.notifies(timeout=0):
                        pass
                    return
        except psycopg.Error as e:
            log.warning("the job queue's listening connection failed (%s): polling", e)
            self._drop()
            stop.wait(max(0.0, deadline - time.monotonic()))

    def close(self) -> None:
        self._drop()

    def _listen(self) -> tuple[psycopg.Connection[Any] | None, bool]:
        """(the listening connection, whether it is new); None while PostgreSQL is not there."""
        if self._listener is not None and not self._listener.closed:
            return self._listener, False
        now = time.monotonic()
        if now < self._next_connect:
            return None, False
        try:
            listener = psycopg.connect(self._conninfo, autocommit=True, connect_timeout=5)
            listener.execute(f"LISTEN {CHANNEL}")
        except psycopg.Error as e:
            self._next_connect = now + RECONNECT_S
            if not self._down_logged:
                log.warning("cannot listen for jobs (%s): polling until it can", e)
                self._down_logged = True
            return None, False
        if self._down_logged:
            log.info("listening for jobs again")
        self._listener, self._down_logged = listener, False
        return listener, True

    def _drop(self) -> None:
        listener, self._listener = self._listener, None
        if listener is not None:
            try:
                listener.close()
            except psycopg.Error:
                pass
