"""Gold clips: an admin vouches for a clip's approved sentences; annotators are measured on them.

A new annotator's first ``gold_tasks`` tasks (setting) are on gold clips they have not written
for, and after each save they are told how their sentence compares with the reference sentences
(the clip's approved ones by other annotators; ``word_overlap``, the content-word Dice the task
scoring uses). The Admin page shows each annotator's agreement on gold clips beside their time
per task and skip rate, so a researcher can spot careless work.
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass
from datetime import datetime

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.annotation.models import Annotation, TaskSkip
from app.annotation.task_scoring import word_overlap
from app.clips.models import Clip
from app.db import get_or_404
from app.errors import Conflict, NotFound
from app.users.models import User

# Gaps between one's consecutive sentences longer than this are breaks, not time on a task.
TASK_GAP_MAX_S = 600.0
# The time per task is the median over each annotator's newest sentences: their current pace.
RECENT_TASKS = 200


@dataclass(frozen=True)
class GoldFeedback:
    agreement: float  # the best overlap with a reference sentence, 0..1
    closest: str  # that reference sentence
    n_references: int


@dataclass(frozen=True)
class AnnotatorQuality:
    annotator: str
    n_sentences: int
    n_gold: int  # sentences on gold clips that have references
    gold_agreement: float | None  # mean agreement of those
    median_task_s: float | None  # median gap between their newest sentences (breaks left out)
    skip_rate: float | None  # skips / (skips + sentences)


def _references(session: Session, clip_id: int, but: int | None = None) -> list[str]:
    """The gold clip's approved sentences (other annotators' when ``but`` is given)."""
    query = select(Annotation.sentence).where(
        Annotation.clip_id == clip_id, Annotation.status == "approved"
    )
    if but is not None:
        query = query.where(Annotation.annotator_id != but)
    return list(session.scalars(query.order_by(Annotation.id)))


def set_gold(*, session: Session, clip_id: int, gold: bool) -> Clip:
    """Mark a clip gold (it needs an approved sentence to compare with) or not."""
    clip = get_or_404(session, Clip, clip_id, "clip")
    if gold and not _references(session, clip.id):
        raise Conflict(
            f"clip {clip.id} has no approved sentence to compare with: approve its good "
            "sentences on the Review page first"
        )
    clip.is_gold = gold
    session.commit()
    return clip


def gold_clips(*, session: Session) -> list[tuple[Clip, int]]:
    """(gold clip, its approved sentences), oldest first."""
    approved = (
        select(func.count())
        .where(Annotation.clip_id == Clip.id, Annotation.status == "approved")
        .scalar_subquery()
    )
    rows = session.execute(select(Clip, approved).where(Clip.is_gold).order_by(Clip.id))
    return [(clip, int(n)) for clip, n in rows]


def next_gold_clip(*, session: Session, user: User, gold_tasks: int) -> tuple[int, int] | None:
    """(gold clip id, how many gold tasks the user has done) while the user still qualifies:
    fewer than ``gold_tasks`` gold clips written for, and one left they have neither written
    for nor skipped. None otherwise."""
    if gold_tasks <= 0:
        return None
    # This runs on every /tasks/next: gold clips are few (a partial index holds just them), so
    # list them first and touch the user's annotations only when there are some.
    gold = list(session.scalars(select(Clip.id).where(Clip.is_gold).order_by(Clip.id)))
    if not gold:
        return None
    done = set(
        session.scalars(
            select(Annotation.clip_id)
            .where(Annotation.annotator_id == user.id, Annotation.clip_id.in_(gold))
            .distinct()
        )
    )
    if len(done) >= gold_tasks:
        return None
    skipped = set(
        session.scalars(
            select(TaskSkip.clip_id).where(
                TaskSkip.annotator_id == user.id, TaskSkip.clip_id.in_(gold)
            )
        )
    )
    left = [clip_id for clip_id in gold if clip_id not in done and clip_id not in skipped]
    return (int(left[0]), len(done)) if left else None


def compare(sentence: str, references: list[str]) -> GoldFeedback | None:
    if not references:
        return None
    best = max(references, key=lambda r: word_overlap(sentence, r))
    return GoldFeedback(round(word_overlap(sentence, best), 3), best, len(references))


def feedback(*, session: Session, annotation_id: int, user: User) -> GoldFeedback:
    """How one's sentence on a gold clip compares with its reference sentences."""
    annotation = get_or_404(session, Annotation, annotation_id, "annotation")
    if annotation.annotator_id != user.id and not user.has_role("researcher"):
        raise NotFound(f"annotation {annotation_id} not found")
    clip = session.get(Clip, annotation.clip_id)
    result = None
    if clip is not None and clip.is_gold:
        result = compare(
            annotation.sentence, _references(session, clip.id, but=annotation.annotator_id)
        )
    if result is None:
        raise NotFound(f"annotation {annotation_id} is not on a gold clip with references")
    return result


def annotator_quality(*, session: Session) -> list[AnnotatorQuality]:
    """Per annotator with sentences or skips: gold agreement, time per task and skip rate.

    Counts are aggregated in the database; only the newest ``RECENT_TASKS`` sentences of each
    annotator (for the time per task) and the sentences on gold clips (for the agreement, a
    word measure computed here) come back as rows, so the cost does not grow with the corpus.
    """
    names = {int(i): str(n) for i, n in session.execute(select(User.id, User.name))}
    written = {
        int(i): int(n)
        for i, n in session.execute(
            select(Annotation.annotator_id, func.count()).group_by(Annotation.annotator_id)
        )
    }
    skips = {
        int(i): int(n)
        for i, n in session.execute(
            select(TaskSkip.annotator_id, func.count()).group_by(TaskSkip.annotator_id)
        )
    }
    gaps = _recent_task_gaps(session)
    agreement = _gold_agreement(session)
    out = []
    for user_id in sorted(set(written) | set(skips), key=lambda i: names.get(i, "")):
        n_written = written.get(user_id, 0)
        scores = agreement.get(user_id, [])
        mine = gaps.get(user_id, [])
        n_skips = skips.get(user_id, 0)
        total = n_skips + n_written
        out.append(
            AnnotatorQuality(
                annotator=names.get(user_id, "?"),
                n_sentences=n_written,
                n_gold=len(scores),
                gold_agreement=round(statistics.fmean(scores), 3) if scores else None,
                median_task_s=round(statistics.median(mine), 1) if mine else None,
                skip_rate=round(n_skips / total, 3) if total else None,
            )
        )
    return out


def _recent_task_gaps(session: Session) -> dict[int, list[float]]:
    """Per annotator, the gaps (s) between their newest ``RECENT_TASKS + 1`` sentences, breaks
    (gaps over ``TASK_GAP_MAX_S``) left out."""
    newest_first = (
        func.row_number()
        .over(
            partition_by=Annotation.annotator_id,
            order_by=(Annotation.created_at.desc(), Annotation.id.desc()),
        )
        .label("rank")
    )
    recent = select(Annotation.annotator_id, Annotation.created_at, newest_first).subquery()
    rows = session.execute(
        select(recent.c.annotator_id, recent.c.created_at)
        .where(recent.c.rank <= RECENT_TASKS + 1)
        .order_by(recent.c.annotator_id, recent.c.created_at)
    )
    times: dict[int, list[datetime]] = {}
    for user_id, created in rows:
        times.setdefault(int(user_id), []).append(created)
    gaps: dict[int, list[float]] = {}
    for user_id, stamps in times.items():
        between = [(b - a).total_seconds() for a, b in zip(stamps, stamps[1:], strict=False)]
        gaps[user_id] = [g for g in between if 0 < g <= TASK_GAP_MAX_S]
    return gaps


def _gold_agreement(session: Session) -> dict[int, list[float]]:
    """Per annotator, the agreement of each of their sentences on a gold clip with the clip's
    approved sentences by others (one's own are no reference); clips with none are left out."""
    on_gold = session.execute(
        select(Annotation.clip_id, Annotation.annotator_id, Annotation.sentence, Annotation.status)
        .join(Clip, Clip.id == Annotation.clip_id)
        .where(Clip.is_gold)
    ).all()
    references: dict[int, list[tuple[int, str]]] = {}
    for clip_id, author, text, status in on_gold:
        if status == "approved":
            references.setdefault(int(clip_id), []).append((int(author), str(text)))
    scores: dict[int, list[float]] = {}
    for clip_id, author, text, _ in on_gold:
        others = [t for a, t in references.get(int(clip_id), []) if a != author]
        got = compare(str(text), others)
        if got is not None:
            scores.setdefault(int(author), []).append(got.agreement)
    return scores
