"""The annotation task: which clip an annotator should describe next, at which time, about whom.

The paper's crowd task shows a clip, a playback time and a subject word. The clip is chosen by a
score; every term is a pure function below (tested on its own), and :func:`choose_task` only
gathers their inputs from the database.

Score of a clip c (higher first)::

    need(c)         = 1 / (1 + a_c / max(d_c, 1 s))             a_c sentences, d_c seconds
    no model:         score = need(c)
    with a model:     score = W_NEED * need(c) + W_PERPLEXITY * perplexing(c)
                              + W_DISAGREEMENT * disagreement(c)
    perplexing(c)   = L_c / (L_c + L_ref)                       0 for a clip without sentences
    disagreement(c) = 1 - max_s overlap(model's top sentence, s) over the crowd's sentences s

``L_c`` is the per-word log-perplexity (nats per predicted token) of the clip's sentences under
the active model's n-gram (the KIT Motion-Language dataset's perplexity-based selection), and
``L_ref`` the median of ``L_c`` over the scored candidates, so a clip as perplexing as the median
gets 1/2 whatever the model's scale. ``overlap`` is the Dice coefficient of the content words
(see :func:`word_overlap`); the model's sentence is its best one for each segment of the clip
that has linked sentences (else for the whole clip), and the clip takes its largest
disagreement. With the default weights an unannotated clip (need 1) still beats an annotated clip
of median perplexity, and is beaten by a clip the model finds clearly more perplexing than the
rest or describes quite differently from the crowd.

Candidates: clips the annotator has written at most ``max_own_per_clip - 1`` sentences for and
none in the last ``recent_s`` seconds (if that leaves nothing, every clip); of those, the clips
the annotator has not skipped (if every one is skipped, the one skipped longest ago); among them
the clips whose render is ready, if any. Equal scores go by :func:`tie_break`, a rotation
per annotator over the clips' random ``task_key``, so annotators spread over equally needy clips.

Cost does not grow with the number of clips: ``need`` is a column kept by triggers
(app/clips/counters.py), and the neediest clip is a walk of ``ix_clips_task_order``, a page at
a time, each page checked against the annotator's own rows (``ix_annotations_annotator_clip``)
and skips. With a model,
perplexity is computed for at most ``n_scored`` candidates (half the neediest, half a random
window of ``task_key`` that rotates with the annotator's work), cached per model version and
clip revision (``annotations_rev``), and the describer runs for
at most ``n_described`` top candidates, of which at most ``max_describe_calls`` uncached segments
per request (a segment not yet described counts as agreeing, and is described on a later
request).

Playback time: the middle of the first segment that has no sentence (linked or written inside
it), else the point of the clip with the fewest nearby sentences (Gaussian kernel of
``bandwidth_s``; ties go to the point nearest the middle). Subject: ``subject_words`` in turn,
by the number of sentences the annotator has written.
"""

from __future__ import annotations

import hashlib
import logging
import math
import threading
from collections import OrderedDict, defaultdict
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
from sqlalchemy import func, literal, select, tuple_
from sqlalchemy.orm import Session

from app.annotation.models import SKIP_REASONS, Annotation, Segment, TaskSkip, segment_annotations
from app.annotation.schemas import TaskClip, TaskPublic, TaskSkipCreate, TaskSkipPublic
from app.clips.models import RENDER_STATUSES, TASK_KEY_BITS, Clip
from app.db import utcnow
from app.errors import AppError, InvalidInput, NotFound
from app.learning.text import tokenize
from app.users.models import User

if TYPE_CHECKING:
    from app.learning.ngram import NGramModel
    from app.learning.text import Vocabulary
    from app.training.pipeline import TrainedModel

log = logging.getLogger(__name__)

W_NEED = 1.0
W_PERPLEXITY = 0.6
W_DISAGREEMENT = 0.4
# Words that say little about the motion; left out of the model/crowd overlap.
STOPWORDS = frozenset(
    "a an the and or then is are be being his her their its he she they someone person man "
    "woman somebody human figure of to in on at with by".split()
)
DEFAULT_SUBJECT = "a person"


@dataclass(frozen=True)
class TaskPolicy:
    max_own_per_clip: int = 3
    recent_s: float = 600.0
    n_scored: int = 200
    n_described: int = 5
    max_describe_calls: int = 2
    bandwidth_s: float = 1.0


# --- pure scoring ------------------------------------------------------------------------------
def need_score(n_annotations: int, duration_s: float) -> float:
    """1 / (1 + sentences per second): 1 for an unannotated clip, falling as sentences arrive.

    Durations under a second count as one second, so a 0.2 s clip with one sentence is not
    treated as five times as covered as a 1 s clip.
    """
    if n_annotations < 0:
        raise ValueError(f"n_annotations must be >= 0 (got {n_annotations})")
    return 1.0 / (1.0 + n_annotations / max(float(duration_s), 1.0))


def log_perplexity(
    ngram: NGramModel, vocabulary: Vocabulary, sentences: Sequence[str]
) -> float | None:
    """Per-token negative log-probability (nats) of ``sentences`` under ``ngram``.

    ``-sum log P(s) / sum n_s``, where n_s counts the predicted tokens of s (its words, plus the
    end token when the model predicts one); words outside the vocabulary score as UNK. None when
    no sentence has a word.
    """
    total, n_tokens = 0.0, 0
    for sentence in sentences:
        log_p, n = sentence_log_prob(ngram, vocabulary, sentence)
        total += log_p
        n_tokens += n
    if n_tokens == 0:
        return None
    return -total / n_tokens


def sentence_log_prob(
    ngram: NGramModel, vocabulary: Vocabulary, sentence: str
) -> tuple[float, int]:
    """(log P(sentence), number of predicted tokens); (0, 0) for a sentence without words."""
    tokens = tokenize(sentence)
    if not tokens:
        return 0.0, 0
    ids = vocabulary.encode(tokens).tolist()
    return float(ngram.score_sentence(ids)), len(tokens) + int(bool(ngram.end_token))


def perplexing_score(log_ppl: float | None, reference: float) -> float:
    """L / (L + L_ref) in [0, 1): 1/2 at the reference, 0 without sentences."""
    if log_ppl is None or log_ppl <= 0:
        return 0.0
    return log_ppl / (log_ppl + max(reference, 1e-9))


def reference_perplexity(values: Sequence[float | None]) -> float:
    """The median of the known per-word log-perplexities (1 nat if there are none)."""
    known = [v for v in values if v is not None and v > 0]
    return float(np.median(known)) if known else 1.0


def content_words(sentence: str) -> set[str]:
    return {w for w in tokenize(sentence) if w not in STOPWORDS}


def word_overlap(a: str, b: str) -> float:
    """Dice coefficient of the content words of two sentences, in [0, 1].

    Two sentences without content words agree (1); one without against one with: 0.
    """
    wa, wb = content_words(a), content_words(b)
    if not wa and not wb:
        return 1.0
    return 2.0 * len(wa & wb) / (len(wa) + len(wb))


def disagreement(model_sentence: str, crowd_sentences: Sequence[str]) -> float:
    """1 - the best overlap of the model's sentence with any crowd sentence (0 if no crowd)."""
    if not crowd_sentences:
        return 0.0
    return 1.0 - max(word_overlap(model_sentence, s) for s in crowd_sentences)


def task_score(
    need: float, perplexing: float = 0.0, disagree: float = 0.0, *, has_model: bool = False
) -> float:
    """The clip's score (see the module docstring)."""
    if not has_model:
        return need
    return W_NEED * need + W_PERPLEXITY * perplexing + W_DISAGREEMENT * disagree


def playback_time(
    duration_s: float, annotation_times: Sequence[float], *, bandwidth_s: float = 1.0
) -> float:
    """The time (s, 3 decimals) in ``[0, duration_s]`` with the fewest nearby sentences.

    Candidate times are the centres of ``2 ceil(d / bandwidth) + 1`` equal bins (odd, so the
    middle is one; at most 401); each gets ``sum_i exp(-((t - a_i) / bandwidth)^2 / 2)``. The
    minimum wins; among ties (within 1e-9), the time nearest the middle of the clip.
    """
    if not duration_s > 0:
        return 0.0
    if not bandwidth_s > 0:
        raise ValueError(f"bandwidth_s must be positive (got {bandwidth_s})")
    n = 2 * int(min(200, math.ceil(duration_s / bandwidth_s))) + 1
    grid = (np.arange(n) + 0.5) * (duration_s / n)
    times = np.asarray(annotation_times, dtype=np.float64)
    if times.size:
        density = np.exp(-0.5 * ((grid[:, None] - times[None, :]) / bandwidth_s) ** 2).sum(axis=1)
    else:
        density = np.zeros(n)
    best = np.flatnonzero(density <= density.min() + 1e-9)
    pick = best[np.argmin(np.abs(grid[best] - duration_s / 2))]
    return round(float(min(max(grid[pick], 0.0), duration_s)), 3)


def pick_subject(subject_words: Sequence[str], n_done: int) -> str:
    """The subject words in turn: the ``n_done``-th (modulo their number)."""
    words = [w for w in subject_words if w.strip()]
    if not words:
        return DEFAULT_SUBJECT
    return words[n_done % len(words)]


TASK_KEY_RING = 1 << TASK_KEY_BITS


def user_offset(user_id: int) -> int:
    """Where on the ring of task keys an annotator starts: a hash of the user id."""
    digest = hashlib.blake2b(f"user:{user_id}".encode(), digest_size=8).digest()
    return int.from_bytes(digest) % TASK_KEY_RING


def tie_break(user_id: int, task_key: int) -> int:
    """A stable per-(user, clip) order for equal scores, so annotators spread over clips.

    Clips carry a random ``task_key``; each annotator reads them round the ring from their own
    :func:`user_offset`. Unlike a hash of (user, clip), this order is an index range in SQL.
    """
    return (task_key - user_offset(user_id)) % TASK_KEY_RING


def task_order_key(user_id: int, clip: Any) -> tuple[float, int, int]:
    """The order clips are offered in without a model: neediest first, then ``tie_break``
    (then the id, for two clips that drew the same task key). ``clip`` has ``need``,
    ``task_key`` and ``clip_id``."""
    return (-clip.need, tie_break(user_id, clip.task_key), clip.clip_id)


# --- caches of model-dependent values, one model version at a time -----------------------------
class _VersionCache:
    """A bounded LRU of values computed with one model version; a new version empties it."""

    def __init__(self, maxsize: int) -> None:
        self.maxsize = maxsize
        self.version: Any = None
        self._data: OrderedDict[Any, Any] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, version: Any, key: Any) -> Any:
        with self._lock:
            if version != self.version or key not in self._data:
                return None
            self._data.move_to_end(key)
            return self._data[key]

    def put(self, version: Any, key: Any, value: Any) -> None:
        with self._lock:
            if version != self.version:
                self.version = version
                self._data.clear()
            self._data[key] = value
            while len(self._data) > self.maxsize:
                self._data.popitem(last=False)

    def clear(self) -> None:
        with self._lock:
            self.version = None
            self._data.clear()


# NGramModel's context cache is a plain OrderedDict, not safe for concurrent use; requests that
# score with the shared model take turns (cheap: results are cached per version).
# TODO: drop once app.learning.ngram's cache is thread-safe (describe requests share it too).
_model_lock = threading.Lock()
_sentence_scores = _VersionCache(maxsize=100_000)  # (annotation id, sentence) -> (log P, n)
_model_sentences = _VersionCache(maxsize=20_000)  # (clip sha256, frames | None) -> text | ""
_clip_perplexity = _VersionCache(maxsize=200_000)  # (clip id, annotations_rev) -> (L_c,)


def clear_caches() -> None:
    _sentence_scores.clear()
    _model_sentences.clear()
    _clip_perplexity.clear()


# --- database side -----------------------------------------------------------------------------
# Render statuses other than "ready", for the candidates when no ready clip is left.
NOT_READY = tuple(sorted(RENDER_STATUSES - {"ready"}))
# Clips read per index step; the annotator's exclusions are checked a page at a time.
_PAGE = 32


@dataclass
class _Candidate:
    clip_id: int
    n_annotations: int  # not rejected
    need: float
    task_key: int
    annotations_rev: int = 0
    perplexity: float | None = None
    perplexing: float = 0.0
    disagree: float = 0.0
    score: float = 0.0


_CANDIDATE_COLUMNS = (
    Clip.id,
    Clip.n_usable_annotations,
    Clip.need,
    Clip.task_key,
    Clip.annotations_rev,
)


@dataclass
class _Annotator:
    """One annotator's view of the clips: which of them wait (checked a page at a time, on the
    annotator's own rows through ``ix_annotations_annotator_clip``)."""

    session: Session
    user_id: int
    policy: TaskPolicy
    cutoff: datetime  # sentences since then are recent
    last_skip: dict[int, datetime]  # clip id -> latest skip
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

    def keep(self, rows: list[_Candidate]) -> list[_Candidate]:
        """The rows that may be offered: neither waiting nor skipped."""
        out = [c for c in rows if c.clip_id not in self.last_skip]
        waiting = self.waiting([c.clip_id for c in out])
        return [c for c in out if c.clip_id not in waiting]


def _annotator(session: Session, user: User, policy: TaskPolicy, now: datetime) -> _Annotator:
    last_skip = {
        int(clip_id): when
        for clip_id, when in session.execute(
            select(TaskSkip.clip_id, func.max(TaskSkip.created_at))
            .where(TaskSkip.annotator_id == user.id)
            .group_by(TaskSkip.clip_id)
        )
    }
    return _Annotator(session, user.id, policy, now - timedelta(seconds=policy.recent_s), last_skip)


def _rows(session: Session, query: Any) -> list[_Candidate]:
    return [
        _Candidate(int(i), int(n), float(need), int(key), int(rev))
        for i, n, need, key, rev in session.execute(query)
    ]


def _pages(
    session: Session, where: list[Any], order: list[Any], after: Any
) -> Iterator[list[_Candidate]]:
    """Pages of ``_PAGE`` rows in ``order`` (keyset: ``after(last row)`` is the next filter)."""
    cursor: list[Any] = []
    while True:
        rows = _rows(
            session,
            select(*_CANDIDATE_COLUMNS).where(*where, *cursor).order_by(*order).limit(_PAGE),
        )
        if rows:
            yield rows
        if len(rows) < _PAGE:
            return
        cursor = [after(rows[-1])]


def _ring_pages(session: Session, where: list[Any], start: int) -> Iterator[list[_Candidate]]:
    """Pages of clips by task_key from ``start`` round the ring (wrapping to 0)."""
    order = [Clip.task_key, Clip.id]

    def after(c: _Candidate) -> Any:
        return tuple_(Clip.task_key, Clip.id) > tuple_(literal(c.task_key), literal(c.clip_id))

    yield from _pages(session, [*where, Clip.task_key >= start], order, after)
    yield from _pages(session, [*where, Clip.task_key < start], order, after)


def _task_order(session: Session, status: str, user_id: int) -> Iterator[list[_Candidate]]:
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
        rows = _rows(
            session, select(*_CANDIDATE_COLUMNS).where(*where, *lower).order_by(*order).limit(_PAGE)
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


def _neediest(annotator: _Annotator, statuses: Sequence[str], n: int) -> list[_Candidate]:
    """The first ``n`` clips of ``statuses`` in task order that the annotator may be offered."""
    found: list[_Candidate] = []
    for status in statuses:
        taken: list[_Candidate] = []
        for page in _task_order(annotator.session, status, annotator.user_id):
            taken += annotator.keep(page)
            if len(taken) >= n:
                break
        found += taken[:n]
    found.sort(key=lambda c: task_order_key(annotator.user_id, c))
    return found[:n]


def _window(
    annotator: _Annotator, statuses: Sequence[str], start: int, n: int, skip_ids: set[int]
) -> list[_Candidate]:
    """``n`` clips of ``statuses`` from ``start`` on the task_key ring that the annotator may be
    offered, other than ``skip_ids``: task keys are uniform random, so this is a random sample."""
    found: list[_Candidate] = []
    for status in statuses:
        taken: list[_Candidate] = []
        where = [Clip.render_status == status]
        for page in _ring_pages(annotator.session, where, start):
            taken += [c for c in annotator.keep(page) if c.clip_id not in skip_ids]
            if len(taken) >= n:
                break
        found += taken[:n]
    found.sort(key=lambda c: (c.task_key - start) % TASK_KEY_RING)
    return found[:n]


def _clip_perplexities(
    session: Session, candidates: list[_Candidate], version: Any, model: TrainedModel
) -> None:
    """Each candidate's log-perplexity, cached per (model version, clip, sentences revision)."""
    ngram, vocabulary = model.describer.ngram, model.describer.vocabulary
    missing = []
    for c in candidates:
        if not c.n_annotations:  # nothing but rejected sentences counts as none
            continue
        cached = _clip_perplexity.get(version, (c.clip_id, c.annotations_rev))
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
        scored = _sentence_scores.get(version, key)
        if scored is None:
            with _model_lock:
                scored = sentence_log_prob(ngram, vocabulary, sentence)
            _sentence_scores.put(version, key, scored)
        per_clip[clip_id].append(scored)
    for c in missing:
        pairs = per_clip.get(c.clip_id, [])
        n_tokens = sum(n for _, n in pairs)
        c.perplexity = -sum(lp for lp, _ in pairs) / n_tokens if n_tokens else None
        _clip_perplexity.put(version, (c.clip_id, c.annotations_rev), (c.perplexity,))


def _model_sentence(
    model: TrainedModel,
    version: Any,
    clip: Clip,
    span: tuple[int, int] | None,
    media_dir: Path,
    features_of: dict[int, np.ndarray],
) -> str:
    """The describer's best sentence for frames ``span`` of a clip (None: all); "" if it fails."""
    from app.training.dataset import clip_features, segment_features

    if clip.id not in features_of:
        features_of[clip.id] = clip_features(media_dir / clip.bvh_path, model.features)
    features = features_of[clip.id]
    start_s, end_s = (None, None) if span is None else (span[0] / clip.fps, span[1] / clip.fps)
    piece = segment_features(features, model.features.fps, start_s, end_s)
    if piece is None or len(piece) < 2:
        return ""
    with _model_lock:
        description = model.describer.describe(piece, k=1)
    return description.sentences[0][0] if description.sentences else ""


def _clip_disagreements(
    session: Session,
    candidates: list[_Candidate],
    version: Any,
    model: TrainedModel,
    media_dir: Path,
    policy: TaskPolicy,
) -> None:
    ids = [c.clip_id for c in candidates]
    if not ids:
        return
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
    features_of: dict[int, np.ndarray] = {}
    for c in candidates:
        clip = clips[c.clip_id]
        spans: list[tuple[tuple[int, int] | None, list[str]]] = list(linked[clip.id].items())
        if not spans:
            spans = [(None, sentences_of[clip.id])]
        worst = 0.0
        for span, crowd in spans:
            key = (clip.sha256, span)
            text = _model_sentences.get(version, key)
            if text is None:
                if calls >= policy.max_describe_calls:
                    continue
                calls += 1
                try:
                    text = _model_sentence(model, version, clip, span, media_dir, features_of)
                except AppError as e:  # a clip file gone or unreadable: no opinion
                    log.warning("cannot describe clip %d for the task score: %s", clip.id, e)
                    text = ""
                _model_sentences.put(version, key, text)
            if text:
                worst = max(worst, disagreement(text, crowd))
        c.disagree = worst


def _lacking_segment(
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


def _first_choice(
    annotator: _Annotator, notes: list[str]
) -> tuple[tuple[str, ...] | None, _Candidate]:
    """The best clip without a model, and the statuses it was drawn from (None: the one
    skipped clip left).

    The fairness rules, in order: clips the annotator has written for ``max_own_per_clip``
    times or within ``recent_s`` wait (unless that is every clip); skipped clips wait until
    nothing else is left (then the one skipped longest ago); rendered clips first.
    """
    session = annotator.session
    for use_exclusions in (True, False):
        annotator.use_exclusions = use_exclusions
        for statuses in (("ready",), NOT_READY):
            best = _neediest(annotator, statuses, 1)
            if best:
                if statuses == NOT_READY:
                    notes.append("no rendered clip among the candidates")
                return statuses, best[0]
        # Every clip left is skipped: come back to the one passed on longest ago.
        waiting = annotator.waiting(list(annotator.last_skip))
        skipped = [i for i in annotator.last_skip if i not in waiting]
        if skipped:
            notes.append(
                "you have skipped every other clip, so this is the one skipped longest ago"
            )
            best_id = min(skipped, key=lambda i: (_aware(annotator.last_skip[i]), i))
            candidate = _rows(session, select(*_CANDIDATE_COLUMNS).where(Clip.id == best_id))[0]
            if session.scalar(select(Clip.render_status).where(Clip.id == best_id)) != "ready":
                notes.append("no rendered clip among the candidates")
            return None, candidate
        if not use_exclusions or session.scalar(select(Clip.id).limit(1)) is None:
            break
        notes.append("you have annotated every clip a lot or recently, so all clips count")
    raise NotFound("there are no clips to annotate yet: upload a clip first")


def _aware(value: datetime) -> datetime:
    # SQLite hands back naive datetimes (stored as UTC); PostgreSQL aware ones.
    return value.replace(tzinfo=UTC) if value.tzinfo is None else value


def choose_task(
    *,
    session: Session,
    user: User,
    subject_words: Sequence[str],
    media_dir: Path,
    model: tuple[Any, TrainedModel] | None = None,
    policy: TaskPolicy | None = None,
    now: datetime | None = None,
) -> TaskPublic:
    """The next task for ``user``; ``model`` is (version key, model) of the active model or None.

    Every query is an index walk (``ix_clips_task_order``, ``ix_clips_task_key``, the
    annotator's own rows): the cost does not grow with the number of clips. Raises NotFound
    when there is no clip at all.
    """
    policy = policy or TaskPolicy()
    now = now or utcnow()
    annotator = _annotator(session, user, policy, now)
    n_done = session.scalar(select(func.count()).where(Annotation.annotator_id == user.id)) or 0
    notes: list[str] = []
    statuses, best = _first_choice(annotator, notes)

    if model is None:
        best.score = task_score(best.need)
    else:
        version, trained = model
        pool = [best]
        if statuses is not None:
            pool = _neediest(annotator, statuses, policy.n_scored // 2)
            seed = user.id * 1_000_003 + n_done
            start = int(np.random.default_rng(seed).integers(TASK_KEY_RING))
            pool += _window(
                annotator, statuses, start, policy.n_scored - len(pool), {c.clip_id for c in pool}
            )
        _clip_perplexities(session, pool, version, trained)
        reference = reference_perplexity([c.perplexity for c in pool])
        for c in pool:
            c.perplexing = perplexing_score(c.perplexity, reference)
            c.score = task_score(c.need, c.perplexing, has_model=True)
        pool.sort(key=lambda c: (-c.score, tie_break(user.id, c.task_key)))
        top = [c for c in pool[: policy.n_described] if c.n_annotations]
        _clip_disagreements(session, top, version, trained, media_dir, policy)
        for c in top:
            c.score = task_score(c.need, c.perplexing, c.disagree, has_model=True)
        best = min(pool, key=lambda c: (-c.score, tie_break(user.id, c.task_key)))
    clip = session.get(Clip, best.clip_id)
    assert clip is not None  # read in this transaction a moment ago

    times = list(session.scalars(select(Annotation.time_s).where(Annotation.clip_id == clip.id)))
    segment = _lacking_segment(session, clip, times)
    if segment is not None:
        time_s = round((segment.start_frame + segment.end_frame) / 2 / clip.fps, 3)
        where = f"the middle of segment {segment.id}, which has no sentence yet"
    else:
        time_s = playback_time(clip.duration_s, times, bandwidth_s=policy.bandwidth_s)
        where = "the time with the fewest sentences nearby"
    terms = f"need {best.need:.2f} ({best.n_annotations} sentences in {clip.duration_s:.1f} s)"
    if model is not None:
        ppl = "none" if best.perplexity is None else f"{best.perplexity:.2f} nats/word"
        terms += (
            f", perplexing {best.perplexing:.2f} (log-perplexity {ppl}),"
            f" disagreement {best.disagree:.2f}"
        )
    reason = f"score {best.score:.3f}: {terms}; time is {where}"
    if notes:
        reason += "; " + "; ".join(notes)
    return TaskPublic(
        clip_id=clip.id,
        time_s=time_s,
        subject=pick_subject(subject_words, n_done),
        segment_id=segment.id if segment is not None else None,
        reason=reason,
        score=best.score,
        clip=TaskClip(
            id=clip.id,
            name=clip.name,
            fps=clip.fps,
            n_frames=clip.n_frames,
            duration_s=clip.duration_s,
            render_status=clip.render_status,
            video_url=f"/api/v1/clips/{clip.id}/video",
            poster_url=f"/api/v1/clips/{clip.id}/poster",
        ),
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


def active_model(*, session: Session, models_dir: Path) -> tuple[Any, TrainedModel] | None:
    """(version id, model) of the active model version, or None before the first one."""
    from app.training.versions import load_active_model  # the learner loads only when asked

    try:
        loaded = load_active_model(session=session, models_dir=models_dir)
    except AppError as e:  # the active file missing or changed: choose as if untrained
        log.warning("task selection without the model: %s", e)
        return None
    if loaded is None:
        return None
    version, trained = loaded
    # The digest too: ids restart when a database is recreated, a model file's digest does not.
    return (getattr(version, "id", None), getattr(version, "sha256", None)), trained


def next_task(
    *,
    session: Session,
    user: User,
    subject_words: Sequence[str],
    media_dir: Path,
    models_dir: Path,
    policy: TaskPolicy | None = None,
) -> TaskPublic:
    """The next task for ``user``, using the active model once one exists."""
    return choose_task(
        session=session,
        user=user,
        subject_words=subject_words,
        media_dir=media_dir,
        model=active_model(session=session, models_dir=models_dir),
        policy=policy,
    )
