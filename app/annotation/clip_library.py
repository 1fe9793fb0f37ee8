"""The clip library as researchers and annotators see it: clips with what the crowd did to them.

Searching clips by their sentences, counting each clip's sentences and segments, and the
broken-video reports that annotators' skips raise all read annotation tables, so they live here,
above ``app.clips`` (which knows nothing of annotations) and are called by the clip routes.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from datetime import UTC

from sqlalchemy import ColumnElement, ScalarSelect, Select, func, or_, select
from sqlalchemy.orm import InstrumentedAttribute, Session

from app.annotation import search_index
from app.annotation.models import (
    BROKEN_VIDEO,
    Annotation,
    Segment,
    TaskSkip,
    is_open_broken_report,
)
from app.bounds import check_text
from app.clips import service as clip_service
from app.clips.models import RENDER_STATUSES, Clip
from app.clips.schemas import ClipPublic, ClipReport
from app.db import utcnow
from app.errors import InvalidInput
from app.users.models import User

MAX_SEARCH_WORDS = 10
# Distinct annotators reporting a broken video before the clip is flagged for researchers.
BROKEN_REPORTS_TO_FLAG = 2


def _like_pattern(word: str) -> str:
    escaped = word.replace("!", "!!").replace("%", "!%").replace("_", "!_")
    return f"%{escaped}%"


def _open_broken_reports() -> ScalarSelect[int]:
    """Per clip (correlated): distinct annotators who skipped it as a broken video since the
    clip's reports were last cleared."""
    return (
        select(func.count(func.distinct(TaskSkip.annotator_id)))
        .where(TaskSkip.clip_id == Clip.id, is_open_broken_report())
        .scalar_subquery()
    )


def _ever_flagged_clip_ids() -> Select[int]:
    """Clips that enough annotators ever skipped as broken videos: a superset of the flagged
    ones (some may have been cleared since), grouped from the few broken-video skips alone."""
    return (
        select(TaskSkip.clip_id)
        .where(TaskSkip.reason == BROKEN_VIDEO)
        .group_by(TaskSkip.clip_id)
        .having(func.count(func.distinct(TaskSkip.annotator_id)) >= BROKEN_REPORTS_TO_FLAG)
    )


def _search_filters(
    q: str | None,
    render_status: str | None,
    flagged: bool = False,
    annotator_id: int | None = None,
    fts: bool = False,
) -> list[ColumnElement[bool]]:
    """``fts``: the database has the SQLite trigram table (``app.annotation.search_index``);
    PostgreSQL's trigram index needs nothing from the query."""
    filters: list[ColumnElement[bool]] = []
    if flagged:
        # The superset first, so the per-clip count (which knows when reports were cleared)
        # runs for those few clips, not for every clip.
        filters.append(Clip.id.in_(_ever_flagged_clip_ids()))
        filters.append(_open_broken_reports() >= BROKEN_REPORTS_TO_FLAG)
    if render_status is not None:
        if render_status not in RENDER_STATUSES:
            raise InvalidInput(
                f"render_status must be one of {', '.join(sorted(RENDER_STATUSES))} "
                f"(got {render_status!r})"
            )
        filters.append(Clip.render_status == render_status)
    try:
        # A NUL ends an FTS5 string ("unterminated string") and PostgreSQL refuses one.
        words = check_text(q or "").split()
    except ValueError as e:
        raise InvalidInput(f"search: {e}") from None
    if len(words) > MAX_SEARCH_WORDS:
        raise InvalidInput(f"search for at most {MAX_SEARCH_WORDS} words (got {len(words)})")
    for word in words:
        # Each word somewhere in the clip's sentences (case-insensitive substring).
        pattern = _like_pattern(word)
        matching: ColumnElement[bool] = Annotation.sentence.ilike(pattern, escape="!")
        if fts and len(word) >= search_index.MIN_INDEXED_CHARS:
            # The trigram table narrows the sentences; the ILIKE above still decides.
            candidates = select(search_index.search_table.c.rowid).where(
                search_index.search_table.c[search_index.SEARCH_TABLE].match(
                    search_index.phrase(word)
                )
            )
            matching = Annotation.id.in_(candidates) & matching
        # The matching sentences' clips once (IN), not a correlated EXISTS per clip: SQLite
        # would re-run the trigram lookup for every clip (seconds at 20,000 clips).
        in_sentences = select(Annotation.clip_id).where(matching)
        if annotator_id is None:
            filters.append(Clip.id.in_(in_sentences))
        else:
            # Only the searcher's own sentences (or the clip's name): otherwise the answer
            # would tell whether another annotator wrote the word.
            own = in_sentences.where(Annotation.annotator_id == annotator_id)
            filters.append(or_(Clip.id.in_(own), Clip.name.ilike(pattern, escape="!")))
    return filters


# How the clip library lists clips: oldest first, or most uncertain under the active model first
# (the clips a researcher would segment and annotators describe first under ``uncertain``).
CLIP_ORDERS = ("oldest", "uncertain")
# A word search counts its matches up to this many: an exact count of a common word rechecks
# every matching sentence (PostgreSQL's trigram index only narrows them), the page does not.
SEARCH_COUNT_CAP = 1000


@dataclass(frozen=True)
class ClipSearch:
    clips: list[Clip]  # the page
    total: int  # the clips matching, or SEARCH_COUNT_CAP when ``at_least``
    at_least: bool = False  # a word search matched more than SEARCH_COUNT_CAP clips


def search(
    *,
    session: Session,
    q: str | None = None,
    render_status: str | None = None,
    flagged: bool = False,
    offset: int = 0,
    limit: int = 100,
    annotator_id: int | None = None,
    order: str = "oldest",
) -> ClipSearch:
    """One page of clips and the number matching. ``q``: words that must all appear in the
    clip's sentences (then the number is counted up to ``SEARCH_COUNT_CAP``: more is "at
    least"); ``flagged``: only clips flagged as broken; ``annotator_id``: search only this
    annotator's sentences, or the clip names. ``order`` (``CLIP_ORDERS``): oldest first, or the
    clips the active model is least sure of first (unscored ones last)."""
    if order not in CLIP_ORDERS:
        raise InvalidInput(f"order must be one of {', '.join(CLIP_ORDERS)} (got {order!r})")
    fts = session.get_bind().dialect.name == "sqlite"
    filters = _search_filters(q, render_status, flagged, annotator_id, fts)
    at_least = False
    if q and q.strip():
        matching = select(Clip.id).where(*filters).limit(SEARCH_COUNT_CAP + 1).subquery()
        total = session.scalar(select(func.count()).select_from(matching)) or 0
        at_least = total > SEARCH_COUNT_CAP
        total = min(total, SEARCH_COUNT_CAP)
    else:
        total = session.scalar(select(func.count()).select_from(Clip).where(*filters)) or 0
    query = select(Clip).where(*filters)
    if order == "uncertain":
        query = query.order_by(Clip.uncertainty.is_(None), Clip.uncertainty.desc())
    page = session.scalars(query.order_by(Clip.id).offset(offset).limit(limit))
    return ClipSearch(list(page), int(total), at_least)


def _count_by_clip(
    session: Session, column: InstrumentedAttribute[int], clip_ids: Sequence[int]
) -> dict[int, int]:
    rows = session.execute(
        select(column, func.count()).where(column.in_(clip_ids)).group_by(column)
    ).all()
    return {int(clip_id): int(n) for clip_id, n in rows}


def _count_by_clip_for(
    session: Session, clip_ids: Sequence[int], annotator_id: int
) -> dict[int, int]:
    rows = session.execute(
        select(Annotation.clip_id, func.count())
        .where(Annotation.clip_id.in_(clip_ids), Annotation.annotator_id == annotator_id)
        .group_by(Annotation.clip_id)
    ).all()
    return {int(clip_id): int(n) for clip_id, n in rows}


def count_children(*, session: Session, clips: Sequence[Clip]) -> dict[int, tuple[int, int]]:
    """{clip id: (n_annotations, n_segments)}: the first kept on the clip row by triggers
    (app/annotation/clip_counters.py), the second counted on ``ix_segments_clip_id``."""
    if not clips:
        return {}
    ids = [c.id for c in clips]
    # Read again rather than from the objects: a trigger changes the row behind the session.
    n_annotations = dict(
        session.execute(select(Clip.id, Clip.n_annotations).where(Clip.id.in_(ids))).all()
    )
    n_segments = _count_by_clip(session, Segment.clip_id, ids)
    return {i: (int(n_annotations.get(i, 0)), int(n_segments.get(i, 0))) for i in ids}


def broken_report_counts(*, session: Session, clip_ids: Sequence[int]) -> dict[int, int]:
    """{clip id: open broken-video reports (distinct annotators)} for the given clips."""
    if not clip_ids:
        return {}
    rows = session.execute(
        select(Clip.id, _open_broken_reports()).where(Clip.id.in_(clip_ids))
    ).all()
    return {int(clip_id): int(n or 0) for clip_id, n in rows}


def publish(
    *, session: Session, clips: Sequence[Clip], annotator_id: int | None = None
) -> list[ClipPublic]:
    """The clips as the API shows them, with their counts and broken-video reports. For an
    annotator (``annotator_id``) ``n_annotations`` counts their own sentences only: how much
    others wrote is not theirs to see."""
    ids = [c.id for c in clips]
    counts = count_children(session=session, clips=clips)
    if annotator_id is not None:
        own = _count_by_clip_for(session, ids, annotator_id)
        counts = {i: (own.get(i, 0), n_segments) for i, (_, n_segments) in counts.items()}
    reports = broken_report_counts(session=session, clip_ids=ids)
    return [
        ClipPublic.from_clip(
            c,
            n_annotations=counts[c.id][0],
            n_segments=counts[c.id][1],
            n_broken_reports=reports.get(c.id, 0),
            flag_at=BROKEN_REPORTS_TO_FLAG,
        )
        for c in clips
    ]


def list_reports(*, session: Session, clip_id: int) -> list[ClipReport]:
    """Every skip of the clip's task, newest first, with its reason and comment."""
    clip = clip_service.get(session=session, clip_id=clip_id)
    rows = session.execute(
        select(TaskSkip, User.name)
        .join(User, User.id == TaskSkip.annotator_id)
        .where(TaskSkip.clip_id == clip.id)
        .order_by(TaskSkip.created_at.desc(), TaskSkip.id.desc())
    )
    cleared = clip.reports_cleared_at
    if cleared is not None and cleared.tzinfo is None:
        cleared = cleared.replace(tzinfo=UTC)
    out = []
    for skip, name in rows:
        created = skip.created_at if skip.created_at.tzinfo else skip.created_at.replace(tzinfo=UTC)
        out.append(
            ClipReport(
                id=skip.id,
                annotator=name,
                reason=skip.reason,
                comment=skip.comment,
                time_s=skip.time_s,
                created_at=created,
                open=cleared is None or created > cleared,
            )
        )
    return out


def clear_reports(*, session: Session, clip_id: int) -> ClipPublic:
    """Mark the clip's reports as dealt with (the flag goes until new reports arrive)."""
    clip = clip_service.get(session=session, clip_id=clip_id)
    clip.reports_cleared_at = utcnow()
    session.commit()
    return publish(session=session, clips=[clip])[0]
