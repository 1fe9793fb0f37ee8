"""The segment page's proposed segments: the active model's timeline of a clip (``Clip.drafts``,
stored by the worker), less what a researcher has already marked or turned down."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from app.annotation.bulk_pairing import containing_span, loose_sentences
from app.annotation.drafts import piece_frames
from app.annotation.models import Segment, SegmentDraftRejection
from app.annotation.schemas import ProposedBounds, SegmentDraftPublic
from app.clips import service as clip_service
from app.clips.models import Clip
from app.errors import Conflict, InvalidInput
from app.users.models import User


def _proposals(clip: Clip) -> list[tuple[int, int, Mapping[str, Any]]]:
    """(start frame, end frame, piece) of each stored piece."""
    return [(*piece_frames(p, clip.fps, clip.n_frames), p) for p in clip.drafts or []]


def _covered(start: int, end: int, segments: list[tuple[int, int]]) -> bool:
    """Does a saved segment hold more than half of frames [start, end)?"""
    return any(2 * (min(end, b) - max(start, a)) > end - start for a, b in segments)


# How the proposals are listed: in the clip's time order, or the pieces the model is least sure
# of first (its top sentence least likely right), which a researcher checks first.
SEGMENT_DRAFT_ORDERS = ("time", "uncertain")


def list_segment_drafts(
    *, session: Session, clip_id: int, order: str = "time"
) -> list[SegmentDraftPublic]:
    """The active model's proposed segments of a clip, in time order or (``order="uncertain"``)
    least sure first: none that a saved segment covers for the most part (one accepted,
    adjusted or drawn there), none rejected for this model version. Each suggests the clip's
    sentences written inside it that no segment links yet."""
    if order not in SEGMENT_DRAFT_ORDERS:
        raise InvalidInput(
            f"order must be one of {', '.join(SEGMENT_DRAFT_ORDERS)} (got {order!r})"
        )
    clip = clip_service.get(session=session, clip_id=clip_id)
    version = clip.uncertainty_model
    if version is None or not clip.drafts:
        return []
    saved_bounds = [
        (int(a), int(b))
        for a, b in session.execute(
            select(Segment.start_frame, Segment.end_frame).where(Segment.clip_id == clip.id)
        )
    ]
    rejected = {
        (int(a), int(b))
        for a, b in session.execute(
            select(SegmentDraftRejection.start_frame, SegmentDraftRejection.end_frame).where(
                SegmentDraftRejection.clip_id == clip.id,
                SegmentDraftRejection.model_version == version,
            )
        )
    }
    proposals = [
        (start, end, piece)
        for start, end, piece in _proposals(clip)
        if (start, end) not in rejected and not _covered(start, end, saved_bounds)
    ]
    # Each loose sentence goes with the proposal holding its time, as "link inside" pairs them.
    spans = [(k, start, end) for k, (start, end, _) in enumerate(proposals)]
    inside: dict[int, list[int]] = {k: [] for k in range(len(proposals))}
    for annotation in sorted(loose_sentences(session, clip.id), key=lambda a: (a.time_s, a.id)):
        k = containing_span(annotation.time_s * clip.fps, spans, clip.n_frames)
        if k is not None:
            inside[k].append(annotation.id)
    out = []
    for k, (start, end, piece) in enumerate(proposals):
        start_s, end_s = start / clip.fps, end / clip.fps
        probability = piece.get("probability")
        out.append(
            SegmentDraftPublic(
                model_version=version,
                start_frame=start,
                end_frame=end,
                start_s=round(start_s, 6),
                end_s=round(end_s, 6),
                sentence=str(piece["sentence"]) if piece.get("sentence") else None,
                probability=None if probability is None else float(probability),
                annotation_ids=inside[k],
            )
        )
    if order == "uncertain":
        # A piece with no sentence the crowd may see is the least sure of all; ties by time.
        out.sort(
            key=lambda d: 1.0 - d.probability if d.probability is not None else 2.0, reverse=True
        )
    return out


def reject_segment_draft(
    *, session: Session, clip_id: int, user: User, draft: ProposedBounds
) -> None:
    """Turn down one proposed segment of the clip's current model version: it is not proposed
    again. Conflict when the model proposes no such segment (or is no longer the one)."""
    clip = clip_service.get(session=session, clip_id=clip_id)
    proposed = {(start, end) for start, end, _ in _proposals(clip)}
    if clip.uncertainty_model != draft.model_version or (
        (draft.start_frame, draft.end_frame) not in proposed
    ):
        raise Conflict(
            f"model version {draft.model_version} proposes no segment of frames "
            f"{draft.start_frame}-{draft.end_frame} of clip {clip.id}: reload the proposals"
        )
    session.add(
        SegmentDraftRejection(
            clip_id=clip.id,
            model_version=draft.model_version,
            start_frame=draft.start_frame,
            end_frame=draft.end_frame,
            rejected_by=user.id,
        )
    )
    session.commit()
