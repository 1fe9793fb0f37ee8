"""Dataset statistics from the database: the records read, computed live for a small dataset
and from the worker's snapshot for a large one.

The statistics themselves are ``app.stats.measures`` (pure functions over plain records). Up to
``LIVE_LIMIT`` sentences everything is computed per request; above it ``read_stats`` gives the
counts from indexes and the rest from the worker's latest snapshot (``as_of``).
"""

from __future__ import annotations

import logging
import threading
import time
from collections import defaultdict
from dataclasses import asdict, dataclass
from datetime import UTC, datetime, timedelta
from typing import Any

from sqlalchemy import case, delete, exists, func, select
from sqlalchemy.orm import Session

from app.annotation.models import Annotation, Segment, segment_annotations
from app.annotation.pairs import list_pairs
from app.annotation.review import AgreementFlags
from app.clips.models import Clip
from app.db import utcnow
from app.stats.measures import (
    Counts,
    DatasetStats,
    SegmentRecord,
    SentenceRecord,
    compute_stats,
)
from app.stats.models import StatsSnapshot
from app.stats.schemas import StatsPublic
from app.users.models import User

log = logging.getLogger(__name__)


def dataset_stats(*, session: Session) -> DatasetStats:
    """Read clips, annotations and the (segment, sentence) pairs, then ``compute_stats``."""
    clip_ids = list(session.scalars(select(Clip.id).order_by(Clip.id)))
    n_segments = session.scalar(select(func.count()).select_from(Segment)) or 0
    query = (
        select(Annotation.id, Annotation.clip_id, User.name, Annotation.sentence, Annotation.time_s)
        .join(User, User.id == Annotation.annotator_id)
        .order_by(Annotation.id)
    )
    sentences = [SentenceRecord(*row) for row in session.execute(query)]
    grouped: dict[int, list[SentenceRecord]] = defaultdict(list)
    bounds: dict[int, tuple[int, float, float]] = {}
    for row in list_pairs(session=session):
        if row.segment_id is None:  # only linked pairs are listed here
            continue
        grouped[row.segment_id].append(
            SentenceRecord(
                row.annotation_id,
                row.clip_id,
                row.annotator,
                row.sentence,
                row.time_s,
                row.provenance,
            )
        )
        bounds[row.segment_id] = (row.clip_id, row.start_s, row.end_s)
    segments = [
        SegmentRecord(sid, *bounds[sid], sentences=tuple(grouped[sid])) for sid in sorted(grouped)
    ]
    return compute_stats(
        clip_ids=clip_ids, n_segments=n_segments, sentences=sentences, segments=segments
    )


# --- at scale: counts by index per request, the rest from the worker's snapshot ---------------
# Up to this many sentences the statistics are computed per request (a few hundred ms); above
# it the text statistics come from a snapshot the worker computes (a ``stats`` job), at most
# SNAPSHOT_MAX_AGE old when asked for, and only the counts are read per request.
LIVE_LIMIT = 20_000
SNAPSHOT_MAX_AGE = timedelta(minutes=10)
_KEEP_SNAPSHOTS = 3


def is_large(*, session: Session) -> bool:
    """More than LIVE_LIMIT sentences? (a walk of LIVE_LIMIT primary-key entries at most)"""
    beyond = select(Annotation.id).order_by(Annotation.id).offset(LIVE_LIMIT).limit(1)
    return session.scalar(beyond) is not None


def live_counts(*, session: Session) -> Counts:
    """The counts of ``compute_stats`` from the per-clip counts and indexes: one pass over the
    clip rows, one over the links (rejected sentences found on ``ix_annotations_rejected``)."""
    n_clips, n_annotated, n_sentences = session.execute(
        select(
            func.count(),
            func.count().filter(Clip.n_annotations > 0),
            func.coalesce(func.sum(Clip.n_annotations), 0),
        ).select_from(Clip)
    ).one()
    sa = segment_annotations.c
    rejected = exists().where(Annotation.id == sa.annotation_id, Annotation.status == "rejected")
    n_pairs, n_linked_segments = session.execute(
        select(func.count(), func.count(func.distinct(sa.segment_id))).where(~rejected)
    ).one()
    has_sentences = exists().where(Annotation.annotator_id == User.id)
    return Counts(
        clips=int(n_clips),
        annotated_clips=int(n_annotated),
        segments=int(session.scalar(select(func.count()).select_from(Segment)) or 0),
        segments_with_sentences=int(n_linked_segments),
        annotations=int(n_sentences),
        annotators=int(
            session.scalar(select(func.count()).select_from(User).where(has_sentences)) or 0
        ),
        pairs=int(n_pairs),
    )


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
class _SnapshotHead:
    id: int
    computed_at: datetime


def _latest_snapshot(session: Session) -> _SnapshotHead | None:
    row = session.execute(
        select(StatsSnapshot.id, StatsSnapshot.computed_at)
        .order_by(StatsSnapshot.id.desc())
        .limit(1)
    ).first()
    return None if row is None else _SnapshotHead(int(row[0]), _aware(row[1]))


# The latest snapshot's payload, read once per process (hundreds of kB for a big crowd).
_payloads: dict[int, dict[str, Any]] = {}
_payloads_lock = threading.Lock()


def _payload(session: Session, head: _SnapshotHead) -> dict[str, Any]:
    with _payloads_lock:
        payload = _payloads.get(head.id)
    if payload is None:
        payload = session.scalar(select(StatsSnapshot.payload).where(StatsSnapshot.id == head.id))
        payload = payload or {}
        with _payloads_lock:
            _payloads.clear()
            _payloads[head.id] = payload
    return payload


def _refresh_if_old(session: Session, head: _SnapshotHead | None) -> bool:
    """Queue a ``stats`` job when the snapshot is missing or old; True while one is pending."""
    from app.jobs import queue as job_queue

    if head is not None and utcnow() - head.computed_at <= SNAPSHOT_MAX_AGE:
        return job_queue.is_pending(session=session, kind="stats")
    job_queue.enqueue_unless_pending(session=session, kind="stats", payload={})
    session.commit()  # the job, if queued; and the producers' turn the check held ends
    return True


def _aware(value: datetime) -> datetime:
    # SQLite hands back naive datetimes (stored as UTC); PostgreSQL aware ones.
    return value.replace(tzinfo=UTC) if value.tzinfo is None else value


def read_stats(*, session: Session) -> dict[str, Any]:
    """``GET /stats`` as JSON-ready data (a StatsPublic): computed now for a small dataset; for
    a large one the counts now and the rest from the latest snapshot (``as_of``;
    ``refreshing`` while the worker computes a newer one).

    Plain data rather than a schema: the snapshot was validated when it was made, and
    validating a big crowd's statistics again on every request would cost more than the rest.
    """
    if not is_large(session=session):
        return StatsPublic.model_validate(dataset_stats(session=session)).model_dump(mode="json")
    head = _latest_snapshot(session)
    refreshing = _refresh_if_old(session, head)
    if head is None:  # the first one is being computed: counts only
        nothing = compute_stats(clip_ids=[], n_segments=0, sentences=[], segments=[])
        base = StatsPublic.model_validate(nothing).model_dump(mode="json")
    else:
        base = _payload(session, head)
    return {
        **base,
        "counts": asdict(live_counts(session=session)),
        "as_of": None if head is None else head.computed_at.isoformat(),
        "refreshing": refreshing,
    }


def snapshot_flags(*, session: Session) -> dict[str, list[str]] | None:
    """{annotator: flags} from the latest snapshot for a large dataset, None for a small one
    (then the caller computes them); a missing or old snapshot is queued for the worker."""
    if not is_large(session=session):
        return None
    head = _latest_snapshot(session)
    _refresh_if_old(session, head)
    if head is None:
        return {}
    annotators = _payload(session, head).get("annotators", [])
    return {a["annotator"]: list(a["flags"]) for a in annotators if a.get("flags")}


def _data_fingerprint(session: Session) -> tuple[object, ...]:
    """What the agreement flags depend on, from three aggregate queries: any new, edited,
    reviewed or deleted sentence, and any change to the segments or their links, changes it."""
    sa = segment_annotations.c
    annotations = select(
        func.count(Annotation.id),
        func.max(Annotation.id),
        func.max(Annotation.updated_at),
        func.max(Annotation.reviewed_at),
        func.sum(case((Annotation.status == "rejected", 1), else_=0)),
    )
    links = select(func.count(), func.sum(sa.segment_id), func.sum(sa.annotation_id * 7919))
    segments = select(func.count(Segment.id), func.max(Segment.updated_at))
    row = (
        *session.execute(annotations).one(),
        *session.execute(links.select_from(segment_annotations)).one(),
        *session.execute(segments).one(),
    )
    return (str(session.get_bind().engine.url), *row)


_flags_cache: dict[tuple[object, ...], AgreementFlags] = {}
_flags_lock = threading.Lock()


def annotator_flags(*, session: Session) -> AgreementFlags:
    """{annotator name: agreement flags} for the annotators that have any.

    The statistics read every sentence; the review page asks after every verdict, so the
    answer is kept until the data it depends on changes (``_data_fingerprint``). A large
    dataset's come from the latest snapshot (``snapshot_flags``).
    """
    large = snapshot_flags(session=session)  # None: small enough to compute
    if large is not None:
        return large
    key = _data_fingerprint(session)
    with _flags_lock:
        cached = _flags_cache.get(key)
    if cached is not None:
        return {name: list(flags) for name, flags in cached.items()}
    stats = dataset_stats(session=session)
    flags = {a.annotator: list(a.flags) for a in stats.annotators if a.flags}
    with _flags_lock:
        _flags_cache.clear()  # one entry: the current data
        _flags_cache[key] = flags
    return {name: list(f) for name, f in flags.items()}
