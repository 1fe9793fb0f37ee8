"""The data a training run learns from: every segment in the database with linked sentences,
and its features, read from the clip files."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from sqlalchemy.orm import Session

from app.annotation import pair_rows
from app.errors import InvalidInput
from app.motion.features import FeatureConfig
from app.training import trained_model
from app.training.dataset import (
    PairsSegment,
    check_draft_policy,
    clip_features,
    segment_features,
)

log = logging.getLogger(__name__)


@dataclass
class RunDataset:
    """The segments a run learns from, in segment id order, with their features."""

    segments: list[PairsSegment]  # clip = the BVH path relative to the media directory
    features: list[np.ndarray]  # per segment, shape (n_frames_i, n_dims)
    segment_ids: list[int]
    n_pairs: int
    skipped: list[int] = field(default_factory=list)  # segments too short to learn from


def gather_dataset(
    *,
    session: Session,
    media_dir: Path,
    feature_config: FeatureConfig = trained_model.DEFAULT_FEATURES,
    drafts: str = "exclude",
) -> RunDataset:
    """Every segment with linked sentences, and its features (each clip file parsed once).
    Accepted model drafts count as ``drafts`` says (``DRAFT_POLICIES``; a segment with nothing
    else is left out when they do not count).

    Segment bounds are the frames as seconds of the clip's own rate, exactly as the admin export
    writes them, so the worker learns what ``motionscribe train`` learns from the export.
    Segments shorter than two feature frames are skipped (listed in ``skipped``); a clip file
    that is missing or unreadable fails the run (InvalidInput).
    """
    check_draft_policy(drafts)
    rows = pair_rows.list_pairs(session=session)
    by_segment: dict[int, PairsSegment] = {}
    for row in rows:  # ordered by segment id, then annotation id
        if row.segment_id is None:  # only linked pairs are listed here
            continue
        segment = by_segment.get(row.segment_id)
        if segment is None:
            segment = by_segment[row.segment_id] = PairsSegment(
                row.clip_path, row.start_s, row.end_s
            )
        draft_model = "" if row.draft_model is None else str(row.draft_model)
        segment.add_row(row.sentence, row.annotator, row.provenance, draft_model, drafts)
    by_segment = {i: segment for i, segment in by_segment.items() if segment.sentences}
    cache: dict[str, np.ndarray] = {}
    data = RunDataset([], [], [], len(rows))
    for segment_id, segment in by_segment.items():
        if segment.clip not in cache:
            cache[segment.clip] = clip_features(media_dir / segment.clip, feature_config)
        piece = segment_features(
            cache[segment.clip], feature_config.fps, segment.start_s, segment.end_s
        )
        if piece is None or len(piece) < 2:
            log.warning("segment %d is too short to learn from; skipped", segment_id)
            data.skipped.append(segment_id)
            continue
        data.segments.append(segment)
        data.features.append(piece)
        data.segment_ids.append(segment_id)
    if not data.segments:
        raise InvalidInput(
            f"none of the {len(by_segment)} segments with sentences is long enough to learn from"
        )
    return data
