"""The annotation task's scoring terms: pure functions of plain values, each tested on its own.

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

Equal scores go by :func:`tie_break`, a rotation per annotator over the clips' random
``task_key``, so annotators spread over equally needy clips. Playback time and subject word:
:func:`playback_time`, :func:`pick_subject`.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from app.clips.models import TASK_KEY_BITS
from app.learning.text import tokenize

if TYPE_CHECKING:
    from app.learning.ngram import NGramModel
    from app.learning.text import Vocabulary

W_NEED = 1.0
W_PERPLEXITY = 0.6
W_DISAGREEMENT = 0.4
# Words that say little about the motion; left out of the model/crowd overlap.
STOPWORDS = frozenset(
    "a an the and or then is are be being his her their its he she they someone person man "
    "woman somebody human figure of to in on at with by".split()
)
DEFAULT_SUBJECT = "a person"


# How /tasks/next picks the clip (the fairness rules of task_candidates.first_choice hold in all):
# "least-annotated": the score above (need, and with a model perplexity and disagreement);
# "random": any clip the annotator may be offered, uniformly;
# "uncertain": every clip first reaches ``coverage_floor`` sentences, then the clip the active
# model is least sure of (``Clip.uncertainty``, computed by the worker).
STRATEGIES = ("least-annotated", "random", "uncertain")
# "uncertain" chooses among this many of the most uncertain clips by :func:`uncertain_score`.
UNCERTAIN_POOL = 32
SAME_MOTION_PENALTY = 0.25


@dataclass(frozen=True)
class TaskPolicy:
    max_own_per_clip: int = 3
    recent_s: float = 600.0
    n_scored: int = 200
    n_described: int = 5
    max_describe_calls: int = 2
    bandwidth_s: float = 1.0
    strategy: str = "least-annotated"
    coverage_floor: int = 2

    def __post_init__(self) -> None:
        if self.strategy not in STRATEGIES:
            raise ValueError(f"task strategy must be one of {', '.join(STRATEGIES)}")
        if self.coverage_floor < 0:
            raise ValueError(f"coverage_floor must be >= 0 (got {self.coverage_floor})")


def uncertain_score(uncertainty: float, n_since_scored: int, repeats_recent_motion: bool) -> float:
    """The ``uncertain`` strategy's score of a clip: its uncertainty under the active model,
    divided by 1 + the sentences it received since the model scored it (the crowd has been
    answering that doubt; without this every annotator would get the same clip until the next
    retrain), less ``SAME_MOTION_PENALTY`` when the model recognised the same motion as in one
    of the annotator's last clips (no run of near-identical clips)."""
    score = uncertainty / (1.0 + max(0, n_since_scored))
    return score - (SAME_MOTION_PENALTY if repeats_recent_motion else 0.0)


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
