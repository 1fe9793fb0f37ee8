"""Segments: frame ranges of a clip, linked to the sentences written for them.

Researchers and admins create, change and delete any segment (they curate together).

Segments are stored as frame indices of the clip's own frame rate: ``start_frame = floor(start_s
* fps + 1/2)`` (the nearest frame, halves up), ``end_frame`` likewise and exclusive, with
``0 <= start_frame < end_frame <= n_frames``; they are shown back as ``frame / fps`` seconds, so
a round trip through the API, the pairs export and the learner selects exactly the same frames.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable, Sequence
from typing import cast

from sqlalchemy import select
from sqlalchemy.orm import Session, selectinload

from app import metrics
from app.annotation.drafts import (
    SegmentProvenance,
    segment_provenance,
)
from app.annotation.models import Annotation, Segment
from app.annotation.schemas import (
    LinkedAnnotation,
    SegmentCreate,
    SegmentPublic,
    SegmentUpdate,
)
from app.annotation.service import user_names
from app.clips import service as clip_service
from app.clips.models import Clip
from app.db import get_or_404
from app.errors import Conflict, InvalidInput
from app.users.models import User

log = logging.getLogger(__name__)


def seconds_to_frame(seconds: float, fps: float) -> int:
    """The nearest frame index of ``seconds`` at ``fps`` (halves round up)."""
    return math.floor(seconds * fps + 0.5)


def _frames(clip: Clip, start_s: float, end_s: float) -> tuple[int, int]:
    if not (math.isfinite(start_s) and math.isfinite(end_s)):
        raise InvalidInput(f"segment bounds must be finite numbers (got {start_s!r}, {end_s!r})")
    start, end = seconds_to_frame(start_s, clip.fps), seconds_to_frame(end_s, clip.fps)
    if not 0 <= start < end <= clip.n_frames:
        raise InvalidInput(
            f"segment {start_s:g}-{end_s:g} s is frames {start}-{end} of clip {clip.id} "
            f"({clip.n_frames} frames at {clip.fps:g} fps, {clip.duration_s:g} s): need "
            f"0 <= start < end <= {clip.n_frames}, i.e. 0 <= start_s < end_s <= "
            f"{clip.duration_s:g} and at least one frame apart"
        )
    return start, end


def _annotations_of_clip(session: Session, clip_id: int, ids: Sequence[int]) -> list[Annotation]:
    """The annotations ``ids`` (deduplicated, in order), or InvalidInput naming the bad ids."""
    wanted = list(dict.fromkeys(int(i) for i in ids))
    if not wanted:
        return []
    found = {a.id: a for a in session.scalars(select(Annotation).where(Annotation.id.in_(wanted)))}
    missing = [i for i in wanted if i not in found]
    foreign = [i for i in wanted if i in found and found[i].clip_id != clip_id]
    if missing or foreign:
        details = [f"{i} belongs to clip {found[i].clip_id}" for i in foreign]
        details += [f"{i} does not exist" for i in missing]
        raise InvalidInput(
            f"annotation ids {sorted(missing + foreign)} are not annotations of clip "
            f"{clip_id} ({'; '.join(details)}); link only sentences written for this clip"
        )
    return [found[i] for i in wanted]


def overlaps(span: tuple[int, int], others: Sequence[tuple[int, int]]) -> bool:
    """Does frames ``[start, end)`` share a frame with any of ``others``? The one rule for every
    path that makes segments (a segment, its new bounds, bulk pairing)."""
    return any(min(span[1], b) - max(span[0], a) > 0 for a, b in others)


def _by_start(segments: Iterable[Segment]) -> list[Segment]:
    """Segments in the order the segment page lists and numbers them (1, 2, ...)."""
    return sorted(segments, key=lambda s: (s.start_frame, s.id))


def _overlap_warnings(segment: Segment, others: Iterable[Segment], fps: float) -> list[str]:
    warnings = []
    for number, other in enumerate(_by_start(others), start=1):
        if other.id == segment.id:
            continue
        overlap = min(segment.end_frame, other.end_frame) - max(
            segment.start_frame, other.start_frame
        )
        if overlap > 0:
            warnings.append(
                f"overlaps segment {number} ({other.start_frame / fps:.3f}-"
                f"{other.end_frame / fps:.3f} s) by {overlap} frames ({overlap / fps:.3f} s)"
            )
    return warnings


def _refuse_overlap(session: Session, clip: Clip, start: int, end: int, own_id: int | None) -> None:
    """Conflict when frames ``[start, end)`` overlap another segment of the clip (named by
    its number in the clip's start order, as the segment page numbers them)."""
    for number, other in enumerate(_by_start(_clip_segments(session, clip.id)), start=1):
        if other.id != own_id and overlaps((start, end), [(other.start_frame, other.end_frame)]):
            shared = min(end, other.end_frame) - max(start, other.start_frame)
            raise Conflict(
                f"frames {start}-{end} overlap segment {number} (frames {other.start_frame}-"
                f"{other.end_frame}) by {shared} frames: move the bounds clear of it, or save "
                "with allow_overlap to keep overlapping segments"
            )


def _segment_public(
    segment: Segment, clip: Clip, others: Iterable[Segment], names: dict[int, str]
) -> SegmentPublic:
    fps = clip.fps
    start_s, end_s = segment.start_frame / fps, segment.end_frame / fps
    warnings = _overlap_warnings(segment, others, fps)
    for a in segment.annotations:
        if not start_s <= a.time_s <= end_s:
            warnings.append(
                f"annotation {a.id} was written at {a.time_s:.3f} s, outside this segment "
                f"({start_s:.3f}-{end_s:.3f} s)"
            )
    return SegmentPublic(
        id=segment.id,
        clip_id=segment.clip_id,
        fps=fps,
        start_frame=segment.start_frame,
        end_frame=segment.end_frame,
        start_s=start_s,
        end_s=end_s,
        author_id=segment.author_id,
        annotations=[
            LinkedAnnotation(
                id=a.id,
                sentence=a.sentence,
                subject=a.subject,
                time_s=a.time_s,
                annotator_id=a.annotator_id,
                annotator=names.get(a.annotator_id, "?"),
            )
            for a in segment.annotations
        ],
        warnings=warnings,
        provenance=cast(SegmentProvenance, segment.provenance),
        draft_model=segment.draft_model,
        created_at=segment.created_at,
        updated_at=segment.updated_at,
    )


def _clip_segments(session: Session, clip_id: int) -> list[Segment]:
    return list(
        session.scalars(
            select(Segment)
            .where(Segment.clip_id == clip_id)
            .options(selectinload(Segment.annotations))
            .order_by(Segment.start_frame, Segment.id)
        )
    )


def _publish(session: Session, segments: Sequence[Segment], clip: Clip) -> list[SegmentPublic]:
    others = _clip_segments(session, clip.id)
    names = user_names(session, (a.annotator_id for s in segments for a in s.annotations))
    return [_segment_public(s, clip, others, names) for s in segments]


# Called after new (segment, sentence) links are committed, with the session: the edge passes
# training's trigger (`app.training.triggers.auto_run_trigger`), so annotation never imports
# training.
LinksChanged = Callable[[Session], None]


def _get_segment(session: Session, segment_id: int) -> Segment:
    return get_or_404(session, Segment, segment_id, "segment")


def create_segment(
    *,
    session: Session,
    clip_id: int,
    author: User,
    segment_in: SegmentCreate,
    on_links_changed: LinksChanged | None = None,
) -> SegmentPublic:
    """A segment ``[start_s, end_s)`` of a clip, linked to sentences written for that clip."""
    clip = clip_service.get(session=session, clip_id=clip_id)
    start, end = _frames(clip, segment_in.start_s, segment_in.end_s)
    annotations = _annotations_of_clip(session, clip.id, segment_in.annotation_ids)
    if not segment_in.allow_overlap:
        _refuse_overlap(session, clip, start, end, None)
    draft = segment_in.draft
    segment = Segment(
        clip_id=clip.id,
        start_frame=start,
        end_frame=end,
        author_id=author.id,
        provenance=segment_provenance(
            start, end, None if draft is None else (draft.start_frame, draft.end_frame)
        ),
        draft_model=None if draft is None else draft.model_version,
    )
    segment.annotations = annotations
    session.add(segment)
    session.commit()
    metrics.instruments().segments_created.inc()
    if annotations and on_links_changed is not None:
        on_links_changed(session)
    return _publish(session, [segment], clip)[0]


def list_segments(*, session: Session, clip_id: int) -> list[SegmentPublic]:
    """A clip's segments by start frame, with their sentences and warnings."""
    clip = clip_service.get(session=session, clip_id=clip_id)
    return _publish(session, _clip_segments(session, clip.id), clip)


def get_segment(*, session: Session, segment_id: int) -> SegmentPublic:
    segment = _get_segment(session, segment_id)
    clip = clip_service.get(session=session, clip_id=segment.clip_id)
    return _publish(session, [segment], clip)[0]


def update_segment(
    *,
    session: Session,
    segment_id: int,
    segment_in: SegmentUpdate,
    on_links_changed: LinksChanged | None = None,
) -> SegmentPublic:
    """New bounds (each optional) and links: replaced by ``annotation_ids``, then changed by
    ``add_annotation_ids`` and ``remove_annotation_ids``."""
    segment = _get_segment(session, segment_id)
    clip = clip_service.get(session=session, clip_id=segment.clip_id)
    if segment_in.start_s is not None or segment_in.end_s is not None:
        start_s = segment_in.start_s
        end_s = segment_in.end_s
        bounds = (segment.start_frame, segment.end_frame)
        new_bounds = _frames(
            clip,
            segment.start_frame / clip.fps if start_s is None else start_s,
            segment.end_frame / clip.fps if end_s is None else end_s,
        )
        if not segment_in.allow_overlap and new_bounds != bounds:
            _refuse_overlap(session, clip, *new_bounds, segment.id)
        segment.start_frame, segment.end_frame = new_bounds
        if segment.provenance == "draft-accepted" and bounds != (
            segment.start_frame,
            segment.end_frame,
        ):
            segment.provenance = "draft-adjusted"  # the proposal's bounds, changed afterwards
    before = [a.id for a in segment.annotations]
    ids = list(before if segment_in.annotation_ids is None else segment_in.annotation_ids)
    ids += [i for i in segment_in.add_annotation_ids if i not in ids]
    removed = set(segment_in.remove_annotation_ids)
    ids = [i for i in ids if i not in removed]
    if set(ids) != set(before):
        segment.annotations = _annotations_of_clip(session, clip.id, ids)
    session.commit()
    if set(ids) - set(before) and on_links_changed is not None:
        on_links_changed(session)
    return _publish(session, [segment], clip)[0]


def delete_segment(*, session: Session, segment_id: int) -> None:
    """Delete a segment and its links; the annotations stay."""
    segment = _get_segment(session, segment_id)
    session.delete(segment)
    session.commit()
