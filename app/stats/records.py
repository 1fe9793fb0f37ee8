"""The dataset as the statistics read it from the database: every sentence and segment as plain
records (`dataset_stats`, computed by ``app.stats.measures``), the counts from indexes
(`live_counts`), and whether the dataset is too large to compute per request (`is_large`).
"""

from __future__ import annotations

import logging
from collections import defaultdict

from sqlalchemy import exists, func, select
from sqlalchemy.orm import Session

from app.annotation.models import Annotation, Segment, segment_annotations
from app.annotation.pair_rows import list_pairs
from app.clips.models import Clip
from app.stats.measures import (
    Counts,
    DatasetStats,
    SegmentRecord,
    SentenceRecord,
    compute_stats,
)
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
