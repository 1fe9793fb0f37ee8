"""The (segment, sentence) pairs in the database, as rows of the learner's pairs format.

Training and the admin export both read them from here, so an export feeds ``motionscribe
train/evaluate`` exactly as the worker's training sees the data. Rejected sentences (see
``app.annotation.review``) are left out unless asked for.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from datetime import UTC, date, datetime, time, timedelta

from sqlalchemy import ColumnElement, select
from sqlalchemy.orm import Session

from app.annotation.models import (
    REVIEW_STATUSES,
    USABLE_STATUSES,
    Annotation,
    Segment,
    segment_annotations,
)
from app.clips.models import Clip
from app.errors import InvalidInput, NotFound
from app.motion.bvh import nominal_fps
from app.pairs_format import LEARNER_COLUMNS
from app.users.models import User

# The learner's columns first (app/pairs_format.py), then what the export adds.
EXPORT_COLUMNS = (
    *LEARNER_COLUMNS,
    "segment_id",
    "annotation_id",
    "clip_id",
    "clip_name",
    "start_frame",
    "end_frame",
    "fps",
    "annotation_created_at",
    "annotation_updated_at",
    "status",
    "provenance",
    "draft_model",
    "segment_provenance",
    "source",
)


@dataclass(frozen=True)
class PairRow:
    segment_id: int | None  # None: a sentence not linked to any segment (a whole-clip row)
    annotation_id: int
    clip_id: int
    clip_path: str  # the BVH, relative to the media directory
    clip_name: str
    fps: float
    start_frame: int
    end_frame: int
    sentence: str
    annotator: str
    subject: str
    time_s: float
    created_at: datetime
    updated_at: datetime
    status: str = "pending"  # the sentence's review status
    provenance: str = "typed"  # typed, draft-accepted or draft-edited (app.annotation.drafts)
    draft_model: int | None = None  # the model version whose draft its author saw
    segment_provenance: str = ""  # drawn, draft-accepted or draft-adjusted; "" without one
    source: str = ""  # "<format>:<file>" for an imported sentence (app.interchange); "" if not

    @property
    def start_s(self) -> float:
        return self.start_frame / self.fps

    @property
    def end_s(self) -> float:
        return self.end_frame / self.fps


# What parse_statuses takes, for a schema to state: statuses separated by commas (empty
# places and spaces around them allowed), or "all" (in as many places).
_STATUS = r"\s*(?:pending|approved|rejected)?\s*"
_ALL = r"\s*(?:all)?\s*"
STATUSES_PATTERN = rf"^(?:{_STATUS}(?:,{_STATUS})*|{_ALL}(?:,{_ALL})*)$"


def parse_statuses(text: str | None) -> frozenset[str]:
    """The review statuses a ``?status=`` names: comma-separated, or ``all``; none given: all
    but the rejected."""
    if text is None or not text.strip():
        return USABLE_STATUSES
    names = {part.strip() for part in text.split(",") if part.strip()}
    if names == {"all"}:
        return REVIEW_STATUSES
    unknown = sorted(names - REVIEW_STATUSES)
    if unknown:
        raise InvalidInput(
            f"status {', '.join(unknown)} is not one of {', '.join(sorted(REVIEW_STATUSES))} "
            "or all (give several separated by commas)"
        )
    return frozenset(names)


@dataclass(frozen=True)
class PairSelection:
    """Which sentences an export reads: review statuses (default: all but the rejected, so
    pending sentences go out too), the annotators' names (empty: everyone) and when they were
    written, ``since`` included, ``until`` not."""

    statuses: frozenset[str] = USABLE_STATUSES
    annotators: frozenset[str] = field(default_factory=frozenset)
    since: datetime | None = None
    until: datetime | None = None

    def conditions(self) -> list[ColumnElement[bool]]:
        """The WHERE clauses (with ``Annotation`` and ``User`` in the query)."""
        where: list[ColumnElement[bool]] = [Annotation.status.in_(sorted(self.statuses))]
        if self.annotators:
            where.append(User.name.in_(sorted(self.annotators)))
        if self.since is not None:
            where.append(Annotation.created_at >= self.since)
        if self.until is not None:
            where.append(Annotation.created_at < self.until)
        return where


def _moment(value: date | datetime | str, what: str, *, end: bool) -> datetime:
    """A date (a whole day, UTC: its start, or for an end the start of the next) or a date and
    time (UTC unless it says otherwise); text in ISO form (``2026-12-01``) is read as either."""
    if isinstance(value, str):
        try:
            value = date.fromisoformat(value) if len(value) == 10 else datetime.fromisoformat(value)
        except ValueError:
            raise InvalidInput(
                f"{what} must be a date (2026-12-01) or an ISO date and time (got {value!r})"
            ) from None
    if not isinstance(value, datetime):
        return datetime.combine(value + timedelta(days=1 if end else 0), time(), tzinfo=UTC)
    return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


def parse_selection(
    *,
    status: str | None = None,
    annotator: str | None = None,
    since: date | datetime | str | None = None,
    until: date | datetime | str | None = None,
) -> PairSelection:
    """The selection a request names: ``status`` as :func:`parse_statuses`, ``annotator`` names
    separated by commas, ``since`` / ``until`` dates (both days included) or times. An
    ``until`` before ``since`` selects nothing."""
    names = frozenset(n.strip() for n in (annotator or "").split(",") if n.strip())
    start = None if since in (None, "") else _moment(since, "since", end=False)
    stop = None if until in (None, "") else _moment(until, "until", end=True)
    return PairSelection(parse_statuses(status), names, start, stop)


def check_annotators(session: Session, selection: PairSelection) -> None:
    """NotFound naming the annotators of ``selection`` no user is called."""
    if not selection.annotators:
        return
    known = set(session.scalars(select(User.name).where(User.name.in_(selection.annotators))))
    unknown = sorted(selection.annotators - known)
    if unknown:
        raise NotFound(f"no user is called {', '.join(repr(n) for n in unknown)}")


def decimal_text(value: float, places: int = 6) -> str:
    """At most ``places`` decimals, trailing zeros dropped: 1.0 -> "1", 0.9999990000000001 ->
    "0.999999" (no binary float noise in a file people read)."""
    text = f"{value:.{places}f}".rstrip("0").rstrip(".")
    return "0" if text in ("", "-0") else text


def frame_to_seconds_text(frame: int, fps: float) -> str:
    """The frame's time in the BVH (frame x Frame Time) with at most 6 decimals; reading it
    back, ``round(float(text) * fps)`` is the frame again for any clip under ~10^5 s."""
    return decimal_text(frame / fps)


def export_clip_path(clip_id: int, clip_name: str) -> str:
    """The clip's readable, unique path in an export: ``clips/<id>-<name>.bvh``."""
    stem = clip_name[:-4] if clip_name.lower().endswith(".bvh") else clip_name
    safe = re.sub(r"[^A-Za-z0-9._-]+", "_", stem).strip("._-")[:80] or "clip"
    return f"clips/{clip_id}-{safe}.bvh"


def _pair_row(
    annotation: Annotation, clip: Clip, annotator: str, segment: Segment | None
) -> PairRow:
    """The row of a sentence on its segment, or (``segment`` None) on its whole clip."""
    return PairRow(
        segment_id=None if segment is None else segment.id,
        annotation_id=annotation.id,
        clip_id=clip.id,
        clip_path=clip.bvh_path,
        clip_name=clip.name,
        fps=clip.fps,
        start_frame=0 if segment is None else segment.start_frame,
        end_frame=clip.n_frames if segment is None else segment.end_frame,
        sentence=annotation.sentence,
        annotator=annotator,
        subject=annotation.subject,
        time_s=annotation.time_s,
        created_at=annotation.created_at,
        updated_at=annotation.updated_at,
        status=annotation.status,
        provenance=annotation.provenance,
        draft_model=annotation.draft_model,
        segment_provenance="" if segment is None else segment.provenance,
        source=annotation.source or "",
    )


def list_pairs(*, session: Session, selection: PairSelection | None = None) -> list[PairRow]:
    """Every (segment, linked annotation) pair whose sentence ``selection`` picks (by default
    all but the rejected), ordered by segment then annotation."""
    selection = selection or PairSelection()
    query = (
        select(Segment, Annotation, Clip, User.name)
        .join(segment_annotations, segment_annotations.c.segment_id == Segment.id)
        .join(Annotation, Annotation.id == segment_annotations.c.annotation_id)
        .join(Clip, Clip.id == Segment.clip_id)
        .join(User, User.id == Annotation.annotator_id)
        .where(*selection.conditions())
        .order_by(Segment.id, Annotation.id)
    )
    return [
        _pair_row(annotation, clip, annotator, segment)
        for segment, annotation, clip, annotator in session.execute(query)
    ]


def list_unlinked(*, session: Session, selection: PairSelection | None = None) -> list[PairRow]:
    """Sentences not yet linked to any segment, each as a whole-clip row at its own time,
    ordered by clip, time and annotation."""
    linked = select(segment_annotations.c.annotation_id).where(
        segment_annotations.c.annotation_id == Annotation.id
    )
    query = (
        select(Annotation, Clip, User.name)
        .join(Clip, Clip.id == Annotation.clip_id)
        .join(User, User.id == Annotation.annotator_id)
        .where(~linked.exists(), *(selection or PairSelection()).conditions())
        .order_by(Clip.id, Annotation.time_s, Annotation.id)
    )
    return [
        _pair_row(annotation, clip, annotator, None)
        for annotation, clip, annotator in session.execute(query)
    ]


def as_pairs_record(row: PairRow) -> dict[str, str]:
    """One CSV record in EXPORT_COLUMNS order; ``clip`` is the export's ``clips/<id>-<name>.bvh``
    (the dataset zip carries the files under those names); ``fps`` the BVH's nominal rate."""
    return {
        "clip": export_clip_path(row.clip_id, row.clip_name),
        "start_s": frame_to_seconds_text(row.start_frame, row.fps),
        "end_s": frame_to_seconds_text(row.end_frame, row.fps),
        "sentence": row.sentence,
        "annotator": row.annotator,
        "subject": row.subject,
        "time_s": decimal_text(row.time_s),
        "segment_id": "" if row.segment_id is None else str(row.segment_id),
        "annotation_id": str(row.annotation_id),
        "clip_id": str(row.clip_id),
        "clip_name": row.clip_name,
        "start_frame": str(row.start_frame),
        "end_frame": str(row.end_frame),
        "fps": decimal_text(nominal_fps(row.fps)),
        "annotation_created_at": row.created_at.isoformat(),
        "annotation_updated_at": row.updated_at.isoformat(),
        "status": row.status,
        "provenance": row.provenance,
        "draft_model": "" if row.draft_model is None else str(row.draft_model),
        "segment_provenance": row.segment_provenance,
        "source": row.source,
    }
