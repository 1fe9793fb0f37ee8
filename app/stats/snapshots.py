"""The worker's snapshots of a large dataset's statistics: computing and keeping them, reading
the latest, and when a new one is due.

A snapshot is computed by the worker's ``stats`` job (`compute_snapshot`); the idle worker
queues that job when the latest snapshot is missing or older than `SNAPSHOT_MAX_AGE`
(`queue_if_stale`), so that reading the statistics (``GET /stats``, the review page) never
writes.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any

from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from app.db import utcnow
from app.jobs import queue as job_queue
from app.stats.models import StatsSnapshot
from app.stats.records import dataset_stats, is_large
from app.stats.schemas import StatsPublic

log = logging.getLogger(__name__)

SNAPSHOT_MAX_AGE = timedelta(minutes=10)
_KEEP_SNAPSHOTS = 3


def compute_snapshot(*, session: Session) -> StatsSnapshot:
    """Compute the whole statistics and store them as the latest snapshot (the worker's job)."""
    started = time.perf_counter()
    stats = dataset_stats(session=session)
    payload = StatsPublic.model_validate(stats).model_dump(mode="json")
    snapshot = StatsSnapshot(
        seconds=time.perf_counter() - started,
        n_annotations=stats.counts.annotations,
        payload=payload,
    )
    session.add(snapshot)
    session.flush()
    session.execute(delete(StatsSnapshot).where(StatsSnapshot.id <= snapshot.id - _KEEP_SNAPSHOTS))
    session.commit()
    log.info(
        "statistics of %d sentences computed in %.1f s", snapshot.n_annotations, snapshot.seconds
    )
    return snapshot


@dataclass(frozen=True)
class SnapshotHead:
    id: int
    computed_at: datetime


def latest_snapshot(session: Session) -> SnapshotHead | None:
    row = session.execute(
        select(StatsSnapshot.id, StatsSnapshot.computed_at)
        .order_by(StatsSnapshot.id.desc())
        .limit(1)
    ).first()
    return None if row is None else SnapshotHead(int(row[0]), _aware(row[1]))


# The latest snapshot's payload, read once per process (hundreds of kB for a big crowd).
_payloads: dict[int, dict[str, Any]] = {}
_payloads_lock = threading.Lock()


def payload(session: Session, head: SnapshotHead) -> dict[str, Any]:
    with _payloads_lock:
        payload = _payloads.get(head.id)
    if payload is None:
        payload = session.scalar(select(StatsSnapshot.payload).where(StatsSnapshot.id == head.id))
        payload = payload or {}
        with _payloads_lock:
            _payloads.clear()
            _payloads[head.id] = payload
    return payload


def _aware(value: datetime) -> datetime:
    # SQLite hands back naive datetimes (stored as UTC); PostgreSQL aware ones.
    return value.replace(tzinfo=UTC) if value.tzinfo is None else value


def is_stale(head: SnapshotHead | None) -> bool:
    """No snapshot yet, or the latest is older than `SNAPSHOT_MAX_AGE`."""
    return head is None or utcnow() - head.computed_at > SNAPSHOT_MAX_AGE


def queue_if_stale(*, session: Session) -> bool:
    """The idle worker's check: queue a ``stats`` job for a large dataset whose snapshot is
    stale and none is pending; commits. True when it queued one."""
    if not is_large(session=session) or not is_stale(latest_snapshot(session)):
        return False
    queued = job_queue.enqueue_unless_pending(session=session, kind="stats", payload={})
    session.commit()  # the job, if queued; and the producers' turn the check held ends
    return queued is not None


def refreshing(session: Session, head: SnapshotHead | None) -> bool:
    """Whether a newer snapshot is on its way (or due at the worker's next idle check)."""
    return is_stale(head) or job_queue.is_pending(session=session, kind="stats")
