"""Bulk pairing: segments and (segment, sentence) links made for whole clips at once.

Three actions, applied in the order given, to one clip or to a selection of clips:

- ``whole_clip``: one segment over the whole clip (frames ``0 .. n_frames``), for clips that
  show a single motion (as every Bandai clip does);
- ``boundaries``: a segment between each pair of consecutive suggested boundaries
  (``app.clips.boundaries``), from the start of the clip to its end;
- ``link_inside``: each sentence not linked to any segment yet (and not rejected) is linked to
  the segment its playback time falls inside (``start <= t < end``; the clip's last instant
  belongs to the segment that ends there); where segments overlap, the shortest one wins.

Bulk actions never create overlaps: a new segment that would overlap an existing one is skipped
and reported, so running an action twice changes nothing the second time. A request is one
transaction: if any clip of the selection fails (say its BVH file is gone) nothing is written.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.orm import Session, selectinload

from app.annotation.models import Annotation, Segment, is_usable, segment_annotations
from app.annotation.schemas import PairingLink, PairingResult
from app.annotation.segments import LinksChanged, overlaps
from app.clips import boundaries as boundary_service
from app.clips.models import Clip
from app.errors import InvalidInput, NotFound
from app.users.models import User

log = logging.getLogger(__name__)

ACTIONS = ("whole_clip", "boundaries", "link_inside")
MAX_CLIPS = 500


def check_actions(actions: Sequence[str]) -> list[str]:
    """The actions, deduplicated in order, or InvalidInput naming the unknown ones."""
    if not actions:
        raise InvalidInput(f"give at least one action: {', '.join(ACTIONS)}")
    unknown = [a for a in actions if a not in ACTIONS]
    if unknown:
        raise InvalidInput(
            f"unknown pairing action {', '.join(map(repr, unknown))}: use {', '.join(ACTIONS)}"
        )
    return list(dict.fromkeys(actions))


def spans_between(boundaries: Sequence[int], n_frames: int) -> list[tuple[int, int]]:
    """``[(0, b1), (b1, b2), ..., (bk, n_frames)]`` over the boundaries inside the clip."""
    cuts = sorted({b for b in boundaries if 0 < b < n_frames})
    edges = [0, *cuts, n_frames]
    return [(a, b) for a, b in zip(edges, edges[1:], strict=False) if b > a]


def containing_span(
    frame_time: float, spans: Sequence[tuple[int, int, int]], n_frames: int
) -> int | None:
    """The id of the shortest ``(id, start, end)`` span holding the time ``frame_time`` (in
    frames, fractional); the clip's very end belongs to the span ending there."""
    holding = [
        (end - start, sid)
        for sid, start, end in spans
        if start <= frame_time < end or (frame_time >= n_frames and end == n_frames)
    ]
    return min(holding)[1] if holding else None


def _new_segments(
    session: Session,
    clip: Clip,
    author: User,
    spans: Sequence[tuple[int, int]],
    result: PairingResult,
    what: str,
) -> None:
    existing = [
        (s.start_frame, s.end_frame)
        for s in session.scalars(select(Segment).where(Segment.clip_id == clip.id))
    ]
    n_skipped = 0
    for start, end in spans:
        if overlaps((start, end), existing):
            n_skipped += 1
            continue
        segment = Segment(clip_id=clip.id, start_frame=start, end_frame=end, author_id=author.id)
        session.add(segment)
        session.flush()
        existing.append((start, end))
        result.created_segment_ids.append(segment.id)
    if n_skipped == 1 and len(spans) == 1:
        result.notes.append(f"{what}: not created, it would overlap segments already there")
    elif n_skipped:
        result.notes.append(
            f"{what}: {n_skipped} of {len(spans)} segments not created, they would overlap "
            "segments already there"
        )


def loose_sentences(session: Session, clip_id: int) -> list[Annotation]:
    """The clip's sentences no segment links yet, none rejected, by id: what linking may take."""
    linked = select(segment_annotations.c.annotation_id)
    return list(
        session.scalars(
            select(Annotation)
            .where(
                Annotation.clip_id == clip_id,
                is_usable(),
                Annotation.id.not_in(linked),
            )
            .order_by(Annotation.id)
        )
    )


def _link_inside(session: Session, clip: Clip, result: PairingResult) -> None:
    segments = list(
        session.scalars(
            select(Segment)
            .where(Segment.clip_id == clip.id)
            .options(selectinload(Segment.annotations))
        )
    )
    if not segments:
        result.notes.append("link inside: the clip has no segments to link sentences to")
        return
    loose = loose_sentences(session, clip.id)
    by_id = {s.id: s for s in segments}
    spans = [(s.id, s.start_frame, s.end_frame) for s in segments]
    n_outside = 0
    for annotation in loose:
        segment_id = containing_span(annotation.time_s * clip.fps, spans, clip.n_frames)
        if segment_id is None:
            n_outside += 1
            continue
        by_id[segment_id].annotations.append(annotation)
        result.links.append(PairingLink(segment_id=segment_id, annotation_id=annotation.id))
    if n_outside:
        result.notes.append(
            f"link inside: {n_outside} sentence{'s' if n_outside != 1 else ''} written outside "
            "every segment left unlinked"
        )


def _pair_clip(
    session: Session, clip: Clip, author: User, actions: Sequence[str], media_dir: Path
) -> PairingResult:
    result = PairingResult(clip_id=clip.id, clip_name=clip.name)
    for action in actions:
        if action == "whole_clip":
            _new_segments(session, clip, author, [(0, clip.n_frames)], result, "whole clip")
        elif action == "boundaries":
            found = boundary_service.suggested_boundaries(clip=clip, media_dir=media_dir)
            spans = spans_between(found.frames, clip.n_frames)
            _new_segments(session, clip, author, spans, result, "suggested boundaries")
        else:
            session.flush()
            _link_inside(session, clip, result)
    return result


def pair_clips(
    *,
    session: Session,
    clip_ids: Sequence[int],
    actions: Sequence[str],
    author: User,
    media_dir: Path,
    on_links_changed: LinksChanged | None = None,
) -> list[PairingResult]:
    """Apply ``actions`` to each clip of ``clip_ids`` (in order) in one transaction."""
    wanted = list(dict.fromkeys(int(i) for i in clip_ids))
    if not wanted:
        raise InvalidInput("choose at least one clip")
    if len(wanted) > MAX_CLIPS:
        raise InvalidInput(f"choose at most {MAX_CLIPS} clips at once (got {len(wanted)})")
    steps = check_actions(actions)
    clips = {c.id: c for c in session.scalars(select(Clip).where(Clip.id.in_(wanted)))}
    missing = [i for i in wanted if i not in clips]
    if missing:
        raise NotFound(f"clips {missing} not found; nothing was changed")
    try:
        results = [_pair_clip(session, clips[i], author, steps, media_dir) for i in wanted]
        session.commit()
    except BaseException:
        session.rollback()
        raise
    n_links = sum(len(r.links) for r in results)
    log.info(
        "bulk pairing %s on %d clips by %s: %d segments, %d links",
        "+".join(steps),
        len(results),
        author.name,
        sum(len(r.created_segment_ids) for r in results),
        n_links,
    )
    if n_links and on_links_changed is not None:
        on_links_changed(session)
    return results
