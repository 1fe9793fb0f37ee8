"""Reading the dataset statistics: computed live for a small dataset, from the worker's latest
snapshot for a large one; and the annotators' agreement flags, kept per process until the data
they depend on changes. Reading never writes.

The statistics themselves are ``app.stats.measures`` (pure functions over plain records), the
records ``app.stats.records``, the snapshots ``app.stats.snapshots``. Up to
``records.LIVE_LIMIT`` sentences everything is computed per request; above it ``read_stats``
gives the counts from indexes and the rest from the latest snapshot (``as_of``).
"""

from __future__ import annotations

import logging
import threading
from dataclasses import asdict
from typing import Any

from sqlalchemy import case, func, select
from sqlalchemy.orm import Session

from app.annotation.models import Annotation, Segment, segment_annotations
from app.annotation.review import AgreementFlags
from app.stats import snapshots
from app.stats.measures import (
    compute_stats,
)
from app.stats.records import dataset_stats, is_large, live_counts
from app.stats.schemas import StatsPublic

log = logging.getLogger(__name__)


def read_stats(*, session: Session) -> dict[str, Any]:
    """``GET /stats`` as JSON-ready data (a StatsPublic): computed now for a small dataset; for
    a large one the counts now and the rest from the latest snapshot (``as_of``;
    ``refreshing`` while the worker computes a newer one).

    Plain data rather than a schema: the snapshot was validated when it was made, and
    validating a big crowd's statistics again on every request would cost more than the rest.
    """
    if not is_large(session=session):
        return StatsPublic.model_validate(dataset_stats(session=session)).model_dump(mode="json")
    head = snapshots.latest_snapshot(session)
    if head is None:  # the first one is being computed: counts only
        nothing = compute_stats(clip_ids=[], n_segments=0, sentences=[], segments=[])
        base = StatsPublic.model_validate(nothing).model_dump(mode="json")
    else:
        base = snapshots.payload(session, head)
    return {
        **base,
        "counts": asdict(live_counts(session=session)),
        "as_of": None if head is None else head.computed_at.isoformat(),
        "refreshing": snapshots.refreshing(session, head),
    }


def snapshot_flags(*, session: Session) -> dict[str, list[str]] | None:
    """{annotator: flags} from the latest snapshot for a large dataset, None for a small one
    (then the caller computes them); the worker refreshes an old snapshot (`snapshots`)."""
    if not is_large(session=session):
        return None
    head = snapshots.latest_snapshot(session)
    if head is None:
        return {}
    annotators = snapshots.payload(session, head).get("annotators", [])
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
