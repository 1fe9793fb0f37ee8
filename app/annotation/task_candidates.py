"""The annotation task's candidate clips: which clips an annotator may be offered, in what order.

Candidates: clips the annotator has written at most ``max_own_per_clip - 1`` sentences for and
none in the last ``recent_s`` seconds (if that leaves nothing, every clip); of those, the clips
the annotator has not skipped (if every one is skipped, the one skipped longest ago); among them
the clips whose render is ready, if any.

Cost does not grow with the number of clips: ``need`` is a column kept by triggers
(app/annotation/clip_counters.py), and the neediest clip is a walk of
``ix_clips_task_order``, a page at a time, each page checked against the annotator's own rows
(``ix_annotations_annotator_clip``) and skips. With a model, the scored pool is half the
neediest (:func:`neediest`), half a random :func:`window` of ``task_key`` that rotates with
the annotator's work.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import Any

from sqlalchemy import func, literal, select, tuple_
from sqlalchemy.orm import Session

from app.annotation.models import (
    Annotation,
    Segment,
    TaskSkip,
    is_open_broken_report,
    segment_annotations,
)
from app.annotation.task_scoring import TASK_KEY_RING, TaskPolicy, task_order_key, user_offset
from app.clips.models import RENDER_STATUSES, Clip
from app.errors import NotFound
from app.users.models import User

# Render statuses other than "ready", for the candidates when no ready clip is left.
NOT_READY = tuple(sorted(RENDER_STATUSES - {"ready"}))
# Clips read per index step; the annotator's exclusions are checked a page at a time.
_PAGE = 32


@dataclass
class Candidate:
    clip_id: int
    n_annotations: int  # not rejected
    need: float
    task_key: int
    annotations_rev: int = 0
    perplexity: float | None = None
    perplexing: float = 0.0
    disagree: float = 0.0
    score: float = 0.0
    uncertainty: float | None = None
    uncertainty_symbol: int | None = None
    uncertainty_n: int | None = None


CANDIDATE_COLUMNS = (
    Clip.id,
    Clip.n_usable_annotations,
    Clip.need,
    Clip.task_key,
    Clip.annotations_rev,
)


@dataclass
class AnnotatorView:
    """One annotator's view of the clips: which of them wait (checked a page at a time, on the
    annotator's own rows through ``ix_annotations_annotator_clip``)."""

    session: Session
    user_id: int
    policy: TaskPolicy
    cutoff: datetime  # sentences since then are recent
    last_skip: dict[int, datetime]  # clip id -> latest skip
    # Clips the annotator reported broken since an admin last cleared the reports: never offered
    # to them again until then (each would be the same broken video).
    reported: frozenset[int] = frozenset()
    use_exclusions: bool = True

    def waiting(self, clip_ids: Sequence[int]) -> set[int]:
        """Those of ``clip_ids`` the annotator wrote for ``max_own_per_clip`` times or since
        ``cutoff``."""
        if not self.use_exclusions or not clip_ids:
            return set()
        over = (func.count() >= self.policy.max_own_per_clip) | (
            func.max(Annotation.created_at) >= self.cutoff
        )
        return set(
            self.session.scalars(
                select(Annotation.clip_id)
                .where(Annotation.annotator_id == self.user_id, Annotation.clip_id.in_(clip_ids))
                .group_by(Annotation.clip_id)
                .having(over)
            )
        )

    def keep(self, rows: list[Candidate]) -> list[Candidate]:
        """The rows that may be offered: neither waiting nor skipped."""
        out = [c for c in rows if c.clip_id not in self.last_skip]
        waiting = self.waiting([c.clip_id for c in out])
        return [c for c in out if c.clip_id not in waiting]


def annotator_view(
    session: Session, user: User, policy: TaskPolicy, now: datetime
) -> AnnotatorView:
    """``user``'s view at ``now``: their latest skip of each clip, the clips they reported
    broken (since the reports were last cleared), and the recent cutoff."""
    last_skip = {
        int(clip_id): when
        for clip_id, when in session.execute(
            select(TaskSkip.clip_id, func.max(TaskSkip.created_at))
            .where(TaskSkip.annotator_id == user.id)
            .group_by(TaskSkip.clip_id)
        )
    }
    reported = frozenset(
        int(clip_id)
        for clip_id in session.scalars(
            select(TaskSkip.clip_id)
            .join(Clip, Clip.id == TaskSkip.clip_id)
            .where(TaskSkip.annotator_id == user.id, is_open_broken_report())
            .distinct()
        )
    )
    return AnnotatorView(
        session, user.id, policy, now - timedelta(seconds=policy.recent_s), last_skip, reported
    )


UNCERTAINTY_COLUMNS = (Clip.uncertainty, Clip.uncertainty_symbol, Clip.uncertainty_n)


def candidate_rows(session: Session, query: Any) -> list[Candidate]:
    """The candidates a ``select(*CANDIDATE_COLUMNS)`` query reads (followed by the
    ``UNCERTAINTY_COLUMNS``, if it has them)."""
    rows = []
    for i, n, need, key, rev, *rest in session.execute(query):
        candidate = Candidate(int(i), int(n), float(need), int(key), int(rev))
        if rest:
            candidate.uncertainty, candidate.uncertainty_symbol, candidate.uncertainty_n = rest
        rows.append(candidate)
    return rows


def _pages(
    session: Session, where: list[Any], order: list[Any], after: Any, *, uncertain: bool = False
) -> Iterator[list[Candidate]]:
    """Pages of ``_PAGE`` rows in ``order`` (keyset: ``after(last row)`` is the next filter;
    ``uncertain``: the rows carry the clip's uncertainty)."""
    columns = (*CANDIDATE_COLUMNS, *UNCERTAINTY_COLUMNS) if uncertain else CANDIDATE_COLUMNS
    cursor: list[Any] = []
    while True:
        rows = candidate_rows(
            session,
            select(*columns).where(*where, *cursor).order_by(*order).limit(_PAGE),
        )
        if rows:
            yield rows
        if len(rows) < _PAGE:
            return
        cursor = [after(rows[-1])]


def _ring_pages(session: Session, where: list[Any], start: int) -> Iterator[list[Candidate]]:
    """Pages of clips by task_key from ``start`` round the ring (wrapping to 0)."""
    order = [Clip.task_key, Clip.id]

    def after(c: Candidate) -> Any:
        return tuple_(Clip.task_key, Clip.id) > tuple_(literal(c.task_key), literal(c.clip_id))

    yield from _pages(session, [*where, Clip.task_key >= start], order, after)
    yield from _pages(session, [*where, Clip.task_key < start], order, after)


def _task_order(session: Session, status: str, user_id: int) -> Iterator[list[Candidate]]:
    """Pages of the clips of ``status`` in task order (:func:`task_order_key`), walking
    ``ix_clips_task_order``: highest need first, equal needs round the annotator's ring.

    A page read by descending need holds whole need levels except perhaps its last one; that
    level is then read round the ring on its own, and the walk goes on below it.
    """
    where = [Clip.render_status == status]
    offset = user_offset(user_id)
    order: list[Any] = [Clip.need.desc(), Clip.task_key.desc(), Clip.id.desc()]
    below: float | None = None
    while True:
        lower = [] if below is None else [Clip.need < below]
        rows = candidate_rows(
            session, select(*CANDIDATE_COLUMNS).where(*where, *lower).order_by(*order).limit(_PAGE)
        )
        if len(rows) < _PAGE:
            if rows:
                yield sorted(rows, key=lambda c: task_order_key(user_id, c))
            return
        below = rows[-1].need
        whole_levels = [c for c in rows if c.need != below]
        if whole_levels:
            yield sorted(whole_levels, key=lambda c: task_order_key(user_id, c))
        yield from _ring_pages(session, [*where, Clip.need == below], offset)


def neediest(annotator: AnnotatorView, statuses: Sequence[str], n: int) -> list[Candidate]:
    """The first ``n`` clips of ``statuses`` in task order that the annotator may be offered."""
    found: list[Candidate] = []
    for status in statuses:
        taken: list[Candidate] = []
        for page in _task_order(annotator.session, status, annotator.user_id):
            taken += annotator.keep(page)
            if len(taken) >= n:
                break
        found += taken[:n]
    found.sort(key=lambda c: task_order_key(annotator.user_id, c))
    return found[:n]


def window(
    annotator: AnnotatorView, statuses: Sequence[str], start: int, n: int, skip_ids: set[int]
) -> list[Candidate]:
    """``n`` clips of ``statuses`` from ``start`` on the task_key ring that the annotator may be
    offered, other than ``skip_ids``: task keys are uniform random, so this is a random sample."""
    found: list[Candidate] = []
    for status in statuses:
        taken: list[Candidate] = []
        where = [Clip.render_status == status]
        for page in _ring_pages(annotator.session, where, start):
            taken += [c for c in annotator.keep(page) if c.clip_id not in skip_ids]
            if len(taken) >= n:
                break
        found += taken[:n]
    found.sort(key=lambda c: (c.task_key - start) % TASK_KEY_RING)
    return found[:n]


def below_floor(annotator: AnnotatorView, statuses: Sequence[str], floor: int) -> Candidate | None:
    """The first clip of ``statuses`` with fewer than ``floor`` usable sentences that the
    annotator may be offered: fewest first, equal counts round the annotator's ring
    (``ix_clips_coverage``)."""
    offset = user_offset(annotator.user_id)
    for status in statuses:
        for count in range(floor):  # one count at a time: an index walk each
            where = [Clip.render_status == status, Clip.n_usable_annotations == count]
            for page in _ring_pages(annotator.session, where, offset):
                kept = annotator.keep(page)
                if kept:
                    return kept[0]
    return None


def most_uncertain(annotator: AnnotatorView, statuses: Sequence[str], n: int) -> list[Candidate]:
    """The ``n`` clips of ``statuses`` the active model is least sure of (highest
    ``uncertainty``) that the annotator may be offered (``ix_clips_uncertainty``)."""
    found: list[Candidate] = []
    for status in statuses:
        where = [Clip.render_status == status, Clip.uncertainty.is_not(None)]
        order = [Clip.uncertainty.desc(), Clip.id.desc()]

        def after(c: Candidate) -> Any:
            return tuple_(Clip.uncertainty, Clip.id) < tuple_(
                literal(c.uncertainty), literal(c.clip_id)
            )

        for page in _pages(annotator.session, where, order, after, uncertain=True):
            found += annotator.keep(page)
            if len(found) >= n:
                return found[:n]
    return found


def recent_symbols(session: Session, user_id: int, n: int = 3) -> set[int]:
    """The motion symbols the active model recognised in the clips of the annotator's last
    ``n`` sentences."""
    last = (
        select(Annotation.clip_id)
        .where(Annotation.annotator_id == user_id)
        .order_by(Annotation.id.desc())
        .limit(n)
        .subquery()
    )
    rows = session.scalars(
        select(Clip.uncertainty_symbol).where(
            Clip.id.in_(select(last.c.clip_id)), Clip.uncertainty_symbol.is_not(None)
        )
    )
    return {int(s) for s in rows if s is not None}


def lacking_segment(
    session: Session, clip: Clip, annotation_times: Sequence[float]
) -> Segment | None:
    """The first segment (by start) with no linked sentence and no sentence written inside it."""
    n_links = (
        select(func.count())
        .select_from(segment_annotations)
        .where(segment_annotations.c.segment_id == Segment.id)
        .scalar_subquery()
    )
    for segment in session.scalars(
        select(Segment)
        .where(Segment.clip_id == clip.id, n_links == 0)
        .order_by(Segment.start_frame, Segment.id)
    ):
        start_s, end_s = segment.start_frame / clip.fps, segment.end_frame / clip.fps
        if not any(start_s <= t < end_s for t in annotation_times):
            return segment
    return None


def first_choice(
    annotator: AnnotatorView, notes: list[str]
) -> tuple[tuple[str, ...] | None, Candidate]:
    """The best clip without a model, and the statuses it was drawn from (None: the one
    skipped clip left).

    The fairness rules, in order: clips the annotator has written for ``max_own_per_clip``
    times or within ``recent_s`` wait (unless that is every clip); skipped clips wait until
    nothing else is left (then the one skipped longest ago), and a clip the annotator reported
    broken never comes back to them (until an admin clears the reports); rendered clips first.
    """
    session = annotator.session
    for use_exclusions in (True, False):
        annotator.use_exclusions = use_exclusions
        for statuses in (("ready",), NOT_READY):
            best = neediest(annotator, statuses, 1)
            if best:
                if statuses == NOT_READY:
                    notes.append("no rendered clip among the candidates")
                return statuses, best[0]
        # Every clip left is skipped: come back to the one passed on longest ago.
        waiting = annotator.waiting(list(annotator.last_skip))
        skipped = [
            i for i in annotator.last_skip if i not in waiting and i not in annotator.reported
        ]
        if skipped:
            notes.append(
                "you have skipped every other clip, so this is the one skipped longest ago"
            )
            best_id = min(skipped, key=lambda i: (_aware(annotator.last_skip[i]), i))
            candidate = candidate_rows(
                session, select(*CANDIDATE_COLUMNS).where(Clip.id == best_id)
            )[0]
            if session.scalar(select(Clip.render_status).where(Clip.id == best_id)) != "ready":
                notes.append("no rendered clip among the candidates")
            return None, candidate
        if not use_exclusions or session.scalar(select(Clip.id).limit(1)) is None:
            break
        notes.append("you have annotated every clip a lot or recently, so all clips count")
    if annotator.reported:
        raise NotFound(
            "every clip left is one you reported as broken: an admin will look at them "
            "(come back when there are new clips)"
        )
    raise NotFound("there are no clips to annotate yet: upload a clip first")


def _aware(value: datetime) -> datetime:
    # SQLite hands back naive datetimes (stored as UTC); PostgreSQL aware ones.
    return value.replace(tzinfo=UTC) if value.tzinfo is None else value
