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
    median_task_s: float | None  # median gap between consecutive sentences (breaks left out)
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
    """Per annotator with sentences or skips: gold agreement, time per task and skip rate."""
    names = {int(i): str(n) for i, n in session.execute(select(User.id, User.name))}
    written: dict[int, list[Annotation]] = {}
    for a in session.scalars(
        select(Annotation).order_by(Annotation.annotator_id, Annotation.created_at)
    ):
        written.setdefault(a.annotator_id, []).append(a)
    skips = {
        int(i): int(n)
        for i, n in session.execute(
            select(TaskSkip.annotator_id, func.count()).group_by(TaskSkip.annotator_id)
        )
    }
    gold = {c.id for c, _ in gold_clips(session=session)}
    # (author, sentence) of each gold clip's approved sentences: one's own are no reference.
    refs: dict[int, list[tuple[int, str]]] = {clip_id: [] for clip_id in gold}
    for clip_id, author, text in session.execute(
        select(Annotation.clip_id, Annotation.annotator_id, Annotation.sentence).where(
            Annotation.clip_id.in_(gold), Annotation.status == "approved"
        )
    ):
        refs[int(clip_id)].append((int(author), str(text)))
    out = []
    for user_id in sorted(set(written) | set(skips), key=lambda i: names.get(i, "")):
        mine = written.get(user_id, [])
        scores = []
        for a in mine:
            if a.clip_id in gold:
                others = [text for author, text in refs[a.clip_id] if author != user_id]
                got = compare(a.sentence, others)
                if got is not None:
                    scores.append(got.agreement)
        gaps = [
            (b.created_at - a.created_at).total_seconds()
            for a, b in zip(mine, mine[1:], strict=False)
        ]
        gaps = [g for g in gaps if 0 < g <= TASK_GAP_MAX_S]
        n_skips = int(skips.get(user_id, 0))
        total = n_skips + len(mine)
        out.append(
            AnnotatorQuality(
                annotator=names.get(user_id, "?"),
                n_sentences=len(mine),
                n_gold=len(scores),
                gold_agreement=round(statistics.fmean(scores), 3) if scores else None,
                median_task_s=round(statistics.median(gaps), 1) if gaps else None,
                skip_rate=round(n_skips / total, 3) if total else None,
            )
        )
    return out
