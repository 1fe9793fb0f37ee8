"""The annotation task: which clip an annotator should describe next, at which time, about whom.

The paper's crowd task shows a clip, a playback time and a subject word. The clip is chosen by a
score whose terms are pure functions (``app.annotation.task_scoring``, where the formula is)
over candidates read by index walks (``app.annotation.task_candidates``); :func:`choose_task`
gathers their inputs. With a trained model, perplexity is computed for at most ``n_scored``
candidates, cached per model version and clip revision (``annotations_rev``) in
``app.annotation.task_cache``, and the describer runs for at most ``n_described`` top candidates,
of which at most ``max_describe_calls`` uncached segments per request (a segment not yet
described counts as agreeing, and is described on a later request).

The model comes in as a :class:`TaskModel` (``app.training.serving.TaskScorer`` at the edge), so
annotation does not import the learner; the route turns the :class:`Task` into the API's
``TaskPublic`` with the clip's URLs.

Playback time: the middle of the first segment that has no sentence (linked or written inside
it), else the point of the clip with the fewest nearby sentences (Gaussian kernel of
``bandwidth_s``; ties go to the point nearest the middle). Subject: ``subject_words`` in turn,
by the number of sentences the annotator has written.
"""

from __future__ import annotations

import logging
import math
from collections import defaultdict
from collections.abc import Hashable, Sequence
from dataclasses import dataclass
from datetime import datetime
from typing import Protocol

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.annotation import task_cache
from app.annotation.models import SKIP_REASONS, Annotation, Segment, TaskSkip, segment_annotations
from app.annotation.schemas import TaskSkipCreate, TaskSkipPublic
from app.annotation.task_cache import clear_caches
from app.annotation.task_candidates import (
    AnnotatorView,
    Candidate,
    annotator_view,
    below_floor,
    first_choice,
    lacking_segment,
    most_uncertain,
    neediest,
    recent_symbols,
    window,
)
from app.annotation.task_scoring import (
    TASK_KEY_RING,
    UNCERTAIN_POOL,
    TaskPolicy,
    disagreement,
    perplexing_score,
    pick_subject,
    playback_time,
    reference_perplexity,
    task_score,
    tie_break,
    uncertain_score,
)
from app.clips.models import Clip
from app.db import utcnow
from app.errors import AppError, InvalidInput, NotFound
from app.users.models import User

__all__ = ["Task", "TaskModel", "TaskPolicy", "choose_task", "clear_caches", "skip_task"]

log = logging.getLogger(__name__)

RANDOM_DRAW = 16  # clips the "random" strategy draws from, after a random point of the ring


class TaskModel(Protocol):
    """What the task choice asks of a trained model (``app.training.serving.TaskScorer``)."""

    @property
    def version(self) -> Hashable:
        """Says which model this is; the caches keep one version's values at a time."""
        ...

    def sentence_log_prob(self, sentence: str) -> tuple[float, int]:
        """(log P(sentence), number of predicted tokens) under the model's n-gram."""
        ...

    def best_sentence(self, bvh_path: str, fps: float, span: tuple[int, int] | None) -> str:
        """The best sentence for frames ``span`` (None: all) of the clip file ``bvh_path``
        (relative to the media folder) at ``fps``; "" when there is none. Raises AppError when
        the file cannot be read."""
        ...


@dataclass(frozen=True)
class Task:
    """The chosen clip, where to start playback, the subject word, and why."""

    clip: Clip
    time_s: float
    subject: str
    segment_id: int | None
    reason: str
    score: float
    gold: bool = False  # a qualification task on a gold clip (app.annotation.gold)

    @property
    def clip_id(self) -> int:
        return self.clip.id


def _clip_perplexities(session: Session, candidates: list[Candidate], model: TaskModel) -> None:
    """Each candidate's log-perplexity, cached per (model version, clip, sentences revision)."""
    version = model.version
    missing = []
    for c in candidates:
        if not c.n_annotations:  # nothing but rejected sentences counts as none
            continue
        cached = task_cache.clip_perplexity.get(version, (c.clip_id, c.annotations_rev))
        if cached is None:
            missing.append(c)
        else:
            c.perplexity = cached[0]
    if not missing:
        return
    per_clip: dict[int, list[tuple[float, int]]] = defaultdict(list)
    rows = session.execute(
        select(Annotation.clip_id, Annotation.id, Annotation.sentence).where(
            Annotation.clip_id.in_([c.clip_id for c in missing])
        )
    )
    for clip_id, annotation_id, sentence in rows:
        key = (annotation_id, sentence)
        scored = task_cache.sentence_scores.get(version, key)
        if scored is None:
            scored = model.sentence_log_prob(sentence)
            task_cache.sentence_scores.put(version, key, scored)
        per_clip[clip_id].append(scored)
    for c in missing:
        pairs = per_clip.get(c.clip_id, [])
        n_tokens = sum(n for _, n in pairs)
        c.perplexity = -sum(lp for lp, _ in pairs) / n_tokens if n_tokens else None
        task_cache.clip_perplexity.put(version, (c.clip_id, c.annotations_rev), (c.perplexity,))


def _clip_disagreements(
    session: Session, candidates: list[Candidate], model: TaskModel, policy: TaskPolicy
) -> None:
    ids = [c.clip_id for c in candidates]
    if not ids:
        return
    version = model.version
    clips = {clip.id: clip for clip in session.scalars(select(Clip).where(Clip.id.in_(ids)))}
    # Sentences linked to each segment, and every sentence of the clip (for clips w/o segments).
    linked: dict[int, dict[tuple[int, int], list[str]]] = defaultdict(lambda: defaultdict(list))
    for clip_id, start, end, sentence in session.execute(
        select(Segment.clip_id, Segment.start_frame, Segment.end_frame, Annotation.sentence)
        .join(segment_annotations, segment_annotations.c.segment_id == Segment.id)
        .join(Annotation, Annotation.id == segment_annotations.c.annotation_id)
        .where(Segment.clip_id.in_(ids))
    ):
        linked[clip_id][(start, end)].append(sentence)
    sentences_of: dict[int, list[str]] = defaultdict(list)
    for clip_id, sentence in session.execute(
        select(Annotation.clip_id, Annotation.sentence).where(Annotation.clip_id.in_(ids))
    ):
        sentences_of[clip_id].append(sentence)

    calls = 0
    for c in candidates:
        clip = clips[c.clip_id]
        spans: list[tuple[tuple[int, int] | None, list[str]]] = list(linked[clip.id].items())
        if not spans:
            spans = [(None, sentences_of[clip.id])]
        worst = 0.0
        for span, crowd in spans:
            key = (clip.sha256, span)
            text = task_cache.model_sentences.get(version, key)
            if text is None:
                if calls >= policy.max_describe_calls:
                    continue
                calls += 1
                try:
                    text = model.best_sentence(clip.bvh_path, clip.fps, span)
                except AppError as e:  # a clip file gone or unreadable: no opinion
                    log.warning("cannot describe clip %d for the task score: %s", clip.id, e)
                    text = ""
                task_cache.model_sentences.put(version, key, text)
            if text:
                worst = max(worst, disagreement(text, crowd))
        c.disagree = worst


def _by_strategy(
    annotator: AnnotatorView,
    statuses: Sequence[str],
    policy: TaskPolicy,
    model: TaskModel | None,
) -> tuple[Candidate, str] | None:
    """The clip ``policy.strategy`` picks and why, or None for the score of ``least-annotated``
    (also what ``uncertain`` falls back to before a model has scored any clip)."""
    if policy.strategy == "random":
        # The clips after a random point of the task_key ring, then one of them at random:
        # the first after the point alone would favour clips after wide gaps of the ring.
        rng = np.random.default_rng()
        picked = window(annotator, statuses, int(rng.integers(TASK_KEY_RING)), RANDOM_DRAW, set())
        if not picked:
            return None
        drawn = picked[int(rng.integers(len(picked)))]
        return drawn, "strategy random: any clip you may be offered"
    if policy.strategy != "uncertain":
        return None
    if policy.coverage_floor > 0:
        sparse = below_floor(annotator, statuses, policy.coverage_floor)
        if sparse is not None:
            return sparse, (
                f"strategy uncertain: every clip first gets {policy.coverage_floor} sentences "
                f"(this one has {sparse.n_annotations})"
            )
    if model is None:
        return None
    pool = most_uncertain(annotator, statuses, UNCERTAIN_POOL)
    if not pool:
        return None
    recent = recent_symbols(annotator.session, annotator.user_id)
    for c in pool:
        assert c.uncertainty is not None  # the walk reads only scored clips
        since = c.n_annotations - (c.uncertainty_n or 0)
        c.score = uncertain_score(c.uncertainty, since, c.uncertainty_symbol in recent)
    best = max(pool, key=lambda c: (c.score, -tie_break(annotator.user_id, c.task_key)))
    assert best.uncertainty is not None
    since = best.n_annotations - (best.uncertainty_n or 0)
    notes = [
        f"uncertainty {best.uncertainty:.2f}: its best sentence is right with probability "
        f"{1.0 - best.uncertainty:.2f}"
    ]
    if since > 0:
        notes.append(f"{since} sentences since the model scored it")
    if best.uncertainty_symbol in recent:
        notes.append("the same motion as one of your last clips, but the rest are surer")
    why = "; ".join(notes)
    return best, f"strategy uncertain: the model is least sure of this clip ({why})"


def choose_task(
    *,
    session: Session,
    user: User,
    subject_words: Sequence[str],
    model: TaskModel | None = None,
    policy: TaskPolicy | None = None,
    now: datetime | None = None,
) -> Task:
    """The next task for ``user``; ``model`` is the active model, or None before the first one.

    Every query is an index walk (``ix_clips_task_order``, ``ix_clips_task_key``, the
    annotator's own rows): the cost does not grow with the number of clips. Raises NotFound
    when there is no clip at all.
    """
    policy = policy or TaskPolicy()
    now = now or utcnow()
    annotator = annotator_view(session, user, policy, now)
    # The count kept on the user row by triggers (app/users/counters.py), read with the user
    # at sign-in: counting a heavy annotator's rows took longer than the rest of the choice.
    n_done = user.n_annotations or 0
    notes: list[str] = []
    statuses, best = first_choice(annotator, notes)
    chosen = None if statuses is None else _by_strategy(annotator, statuses, policy, model)

    if chosen is not None:
        best, why = chosen
        if best.uncertainty is None:  # random, or the coverage floor
            best.score = task_score(best.need)
    elif model is None:
        best.score = task_score(best.need)
    else:
        pool = [best]
        if statuses is not None:
            pool = neediest(annotator, statuses, policy.n_scored // 2)
            seed = user.id * 1_000_003 + n_done
            start = int(np.random.default_rng(seed).integers(TASK_KEY_RING))
            pool += window(
                annotator, statuses, start, policy.n_scored - len(pool), {c.clip_id for c in pool}
            )
        _clip_perplexities(session, pool, model)
        reference = reference_perplexity([c.perplexity for c in pool])
        for c in pool:
            c.perplexing = perplexing_score(c.perplexity, reference)
            c.score = task_score(c.need, c.perplexing, has_model=True)
        pool.sort(key=lambda c: (-c.score, tie_break(user.id, c.task_key)))
        top = [c for c in pool[: policy.n_described] if c.n_annotations]
        _clip_disagreements(session, top, model, policy)
        for c in top:
            c.score = task_score(c.need, c.perplexing, c.disagree, has_model=True)
        best = min(pool, key=lambda c: (-c.score, tie_break(user.id, c.task_key)))
    clip = session.get(Clip, best.clip_id)
    assert clip is not None  # read in this transaction a moment ago

    times = list(session.scalars(select(Annotation.time_s).where(Annotation.clip_id == clip.id)))
    segment = lacking_segment(session, clip, times)
    if segment is not None:
        time_s = round((segment.start_frame + segment.end_frame) / 2 / clip.fps, 3)
        where = f"the middle of segment {segment.id}, which has no sentence yet"
    else:
        time_s = playback_time(clip.duration_s, times, bandwidth_s=policy.bandwidth_s)
        where = "the time with the fewest sentences nearby"
    terms = f"need {best.need:.2f} ({best.n_annotations} sentences in {clip.duration_s:.1f} s)"
    if model is not None and chosen is None:
        ppl = "none" if best.perplexity is None else f"{best.perplexity:.2f} nats/word"
        terms += (
            f", perplexing {best.perplexing:.2f} (log-perplexity {ppl}),"
            f" disagreement {best.disagree:.2f}"
        )
    reason = f"score {best.score:.3f}: {terms}; time is {where}"
    if chosen is not None:
        reason = f"{chosen[1]}; {terms}; time is {where}"
    if notes:
        reason += "; " + "; ".join(notes)
    return Task(
        clip=clip,
        time_s=time_s,
        subject=pick_subject(subject_words, n_done),
        segment_id=segment.id if segment is not None else None,
        reason=reason,
        score=best.score,
    )


def gold_task(
    *,
    session: Session,
    user: User,
    clip_id: int,
    n_done: int,
    gold_tasks: int,
    subject_words: Sequence[str],
    policy: TaskPolicy | None = None,
) -> Task:
    """A new annotator's qualification task on the gold clip ``clip_id`` (task ``n_done + 1``
    of ``gold_tasks``): its sentence is compared with the clip's approved ones after saving."""
    policy = policy or TaskPolicy()
    clip = session.get(Clip, clip_id)
    if clip is None:
        raise NotFound(f"clip {clip_id} not found")
    times = list(session.scalars(select(Annotation.time_s).where(Annotation.clip_id == clip.id)))
    return Task(
        clip=clip,
        time_s=playback_time(clip.duration_s, times, bandwidth_s=policy.bandwidth_s),
        subject=pick_subject(subject_words, user.n_annotations or 0),
        segment_id=None,
        reason=(
            f"qualification: gold task {n_done + 1} of {gold_tasks}, a clip whose sentences an "
            "admin vouches for; after saving you see how yours compares"
        ),
        score=0.0,
        gold=True,
    )


def skip_task(*, session: Session, user: User, skip_in: TaskSkipCreate) -> TaskSkipPublic:
    """Record that ``user`` passes on a clip's task (with an optional reason and comment)."""
    clip = session.get(Clip, skip_in.clip_id)
    if clip is None:
        raise NotFound(f"clip {skip_in.clip_id} not found")
    if not math.isfinite(skip_in.time_s) or not 0.0 <= skip_in.time_s <= clip.duration_s:
        raise InvalidInput(
            f"time_s {skip_in.time_s!r} is outside clip {clip.id}: give a time between 0 and "
            f"{clip.duration_s:g} s"
        )
    if skip_in.reason is not None and skip_in.reason not in SKIP_REASONS:
        raise InvalidInput(
            f"reason {skip_in.reason!r} is not one of {', '.join(sorted(SKIP_REASONS))}"
        )
    comment = " ".join((skip_in.comment or "").split()) or None
    skip = TaskSkip(
        annotator_id=user.id,
        clip_id=clip.id,
        time_s=float(skip_in.time_s),
        reason=skip_in.reason,
        comment=comment,
    )
    session.add(skip)
    session.commit()
    return TaskSkipPublic(
        id=skip.id,
        clip_id=skip.clip_id,
        time_s=skip.time_s,
        reason=skip.reason,
        comment=skip.comment,
        created_at=skip.created_at,
    )
