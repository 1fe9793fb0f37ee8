"""Scores for generated sentences: the paper's top-k exact-match accuracy, BLEU-4 and ROUGE-L,
and three that measure meaning rather than wording.

Sentences arrive already tokenised (lists of words); exact match compares the token sequences, so
the caller decides the normalisation (``text.tokenize`` lower-cases and drops punctuation).

- *label accuracy*: the top sentence describes the right motion. :class:`LabelIndex` finds the
  training sentences nearest to it (the same meaning, else the most content words in common)
  and takes the majority label of the segments they were written for; correct when it is the
  test segment's label.
- *distinct@k*: the share of different meanings (``phrasing.meaning_key``) among the top k.
- *expected calibration error*: the gap between the probability shown for a sentence and how
  often such sentences are right (label accuracy's rule), over 10 equal-width bins: of the top
  sentence, and of every sentence shown in the top k. The *Brier score* is the mean squared gap
  between each shown probability and its outcome (0 or 1); :func:`reliability_bins` gives the
  reliability diagram.
- *not sure*: the share of wrong top sentences the describer flagged ``not_sure`` (higher is
  better), and the share of right ones it flagged (lower is better).
"""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

Tokens = Sequence[str]


def first_correct_rank(hypotheses: Sequence[Tokens], references: Sequence[Tokens]) -> int | None:
    """1-based rank of the first hypothesis equal to any reference, or None if none is."""
    reference_set = {tuple(r) for r in references}
    for rank, hypothesis in enumerate(hypotheses, start=1):
        if tuple(hypothesis) in reference_set:
            return rank
    return None


def accuracy_at_k(ranks: Sequence[int | None], k: int) -> np.ndarray:
    """Fraction of test segments whose first correct sentence is within the top 1..k.

    Returns
    -------
    array, shape (k,)
        Element ``i`` is accuracy@(i+1), the paper's top-(i+1) sentence accuracy.
    """
    if not ranks:
        return np.zeros(k)
    hits = np.array([r if r is not None else k + 1 for r in ranks])
    return np.array([(hits <= i).mean() for i in range(1, k + 1)])


def _ngrams(tokens: Tokens, n: int) -> Counter[tuple[str, ...]]:
    return Counter(tuple(tokens[i : i + n]) for i in range(len(tokens) - n + 1))


def corpus_bleu(
    hypotheses: Sequence[Tokens], references: Sequence[Sequence[Tokens]], max_n: int = 4
) -> float:
    """Corpus BLEU-4 (Papineni et al. 2002): clipped n-gram precisions, brevity penalty.

    Each hypothesis is compared with all of its references; the reference length used for the
    brevity penalty is the one closest to the hypothesis length. Returns a value in [0, 1].
    """
    if len(hypotheses) != len(references):
        raise ValueError(f"{len(hypotheses)} hypotheses but {len(references)} reference lists")
    matched = np.zeros(max_n)
    total = np.zeros(max_n)
    hyp_len = ref_len = 0
    for hypothesis, refs in zip(hypotheses, references, strict=True):
        hyp_len += len(hypothesis)
        if refs:
            ref_len += min((abs(len(r) - len(hypothesis)), len(r)) for r in refs)[1]
        for n in range(1, max_n + 1):
            counts = _ngrams(hypothesis, n)
            max_ref: Counter[tuple[str, ...]] = Counter()
            for r in refs:
                max_ref |= _ngrams(r, n)
            matched[n - 1] += sum(min(c, max_ref[g]) for g, c in counts.items())
            total[n - 1] += max(len(hypothesis) - n + 1, 0)
    if hyp_len == 0 or np.any(matched == 0):
        return 0.0
    log_precision = float(np.mean(np.log(matched / total)))
    brevity = 1.0 if hyp_len > ref_len else math.exp(1.0 - ref_len / hyp_len)
    return brevity * math.exp(log_precision)


def _lcs_length(a: Tokens, b: Tokens) -> int:
    previous = [0] * (len(b) + 1)
    for x in a:
        current = [0]
        for j, y in enumerate(b, start=1):
            current.append(previous[j - 1] + 1 if x == y else max(previous[j], current[j - 1]))
        previous = current
    return previous[-1]


def rouge_l(hypothesis: Tokens, references: Sequence[Tokens], beta: float = 1.2) -> float:
    """ROUGE-L F-measure (Lin 2004) of one hypothesis: the best over its references."""
    best = 0.0
    for reference in references:
        lcs = _lcs_length(hypothesis, reference)
        if lcs == 0:
            continue
        recall, precision = lcs / len(reference), lcs / len(hypothesis)
        f = (1 + beta**2) * recall * precision / (recall + beta**2 * precision)
        best = max(best, f)
    return best


class LabelIndex:
    """Training sentences by meaning, with the labels of the segments they describe.

    Parameters
    ----------
    meanings : per training sentence, its meaning key (``phrasing.meaning_key`` of the words
        after the subject)
    labels : per training sentence, the label of its segment
    """

    def __init__(self, meanings: Sequence[Sequence[str]], labels: Sequence[str]) -> None:
        if len(meanings) != len(labels) or not labels:
            raise ValueError(f"need matching, non-empty meanings and labels ({len(labels)})")
        self._by_meaning: dict[tuple[str, ...], Counter[str]] = {}
        for meaning, label in zip(meanings, labels, strict=True):
            self._by_meaning.setdefault(tuple(meaning), Counter())[label] += 1
        self._keys = list(self._by_meaning)
        self._sets = [set(k) for k in self._keys]

    def label_of(self, meaning: Sequence[str]) -> str:
        """The majority label of the nearest training sentences to ``meaning``."""
        key = tuple(meaning)
        votes = self._by_meaning.get(key)
        if votes is None:
            words = set(key)
            overlap = [
                2.0 * len(words & other) / max(len(words) + len(other), 1) for other in self._sets
            ]
            best = max(overlap)
            votes = Counter()
            for k, value in zip(self._keys, overlap, strict=True):
                if value >= best - 1e-12:
                    votes.update(self._by_meaning[k])
        return max(sorted(votes), key=lambda label: votes[label])


def distinct_at_k(top_k_meanings: Sequence[Sequence[Sequence[str]]], k: int) -> float:
    """Mean share of different meanings among each segment's top k (1.0 = all different)."""
    shares = [len({tuple(m) for m in top[:k]}) / k for top in top_k_meanings if top]
    return float(np.mean(shares)) if shares else 0.0


def expected_calibration_error(
    probabilities: Sequence[float], correct: Sequence[bool], n_bins: int = 10
) -> float:
    """sum_b (n_b / n) |accuracy_b - mean probability_b| over equal-width probability bins."""
    if len(probabilities) != len(correct):
        raise ValueError(f"{len(probabilities)} probabilities but {len(correct)} outcomes")
    if not probabilities:
        return 0.0
    p = np.clip(np.asarray(probabilities, dtype=float), 0.0, 1.0)
    hit = np.asarray(correct, dtype=float)
    bins = np.minimum((p * n_bins).astype(int), n_bins - 1)
    error = 0.0
    for b in range(n_bins):
        inside = bins == b
        if inside.any():
            error += inside.mean() * abs(hit[inside].mean() - p[inside].mean())
    return float(error)


def brier_score(probabilities: Sequence[float], correct: Sequence[bool]) -> float:
    """Mean of (probability - outcome)^2; 0 is perfect, 0.25 is always saying 0.5."""
    if len(probabilities) != len(correct):
        raise ValueError(f"{len(probabilities)} probabilities but {len(correct)} outcomes")
    if not probabilities:
        return 0.0
    p = np.clip(np.asarray(probabilities, dtype=float), 0.0, 1.0)
    return float(np.mean((p - np.asarray(correct, dtype=float)) ** 2))


@dataclass(frozen=True)
class ReliabilityBin:
    """One bar of a reliability diagram: probabilities in [low, high)."""

    low: float
    high: float
    n: int
    mean_probability: float
    accuracy: float


def reliability_bins(
    probabilities: Sequence[float], correct: Sequence[bool], n_bins: int = 10
) -> list[ReliabilityBin]:
    """The non-empty equal-width bins of a reliability diagram (the bins of the ECE)."""
    if len(probabilities) != len(correct):
        raise ValueError(f"{len(probabilities)} probabilities but {len(correct)} outcomes")
    p = np.clip(np.asarray(probabilities, dtype=float), 0.0, 1.0)
    hit = np.asarray(correct, dtype=float)
    bins = np.minimum((p * n_bins).astype(int), n_bins - 1)
    result = []
    for b in range(n_bins):
        inside = bins == b
        if inside.any():
            result.append(
                ReliabilityBin(
                    b / n_bins,
                    (b + 1) / n_bins,
                    int(inside.sum()),
                    float(p[inside].mean()),
                    float(hit[inside].mean()),
                )
            )
    return result


def flag_rates(
    flagged: Sequence[bool], correct: Sequence[bool]
) -> tuple[float | None, float | None]:
    """(share of wrong answers flagged, share of right answers flagged); None where there are
    no wrong (or no right) answers."""
    if len(flagged) != len(correct):
        raise ValueError(f"{len(flagged)} flags but {len(correct)} outcomes")
    wrong = [f for f, c in zip(flagged, correct, strict=True) if not c]
    right = [f for f, c in zip(flagged, correct, strict=True) if c]
    return (
        float(np.mean(wrong)) if wrong else None,
        float(np.mean(right)) if right else None,
    )


@dataclass(frozen=True)
class EvaluationReport:
    """What ``motionscribe evaluate`` prints and the training run stores."""

    n_segments: int
    accuracy_at_k: tuple[float, ...]
    bleu4: float
    rouge_l: float
    symbol_accuracy: float | None
    label_accuracy: float | None = None
    distinct_at_k: float | None = None
    calibration_error: float | None = None
    reliability_top: tuple[ReliabilityBin, ...] = ()  # of the top sentence
    # Over every sentence shown in the top k (probability against label accuracy's rule).
    calibration_error_top_k: float | None = None
    brier_top_k: float | None = None
    reliability_top_k: tuple[ReliabilityBin, ...] = ()
    not_sure_wrong: float | None = None  # share of wrong top sentences flagged not_sure
    not_sure_right: float | None = None  # share of right top sentences flagged not_sure

    def as_dict(self) -> dict[str, object]:
        return {
            "n_segments": self.n_segments,
            "accuracy_at_k": list(self.accuracy_at_k),
            "bleu4": self.bleu4,
            "rouge_l": self.rouge_l,
            "symbol_accuracy": self.symbol_accuracy,
            "label_accuracy": self.label_accuracy,
            "distinct_at_k": self.distinct_at_k,
            "calibration_error": self.calibration_error,
            "calibration_error_top_k": self.calibration_error_top_k,
            "brier_top_k": self.brier_top_k,
            "reliability_top": [dataclasses.asdict(b) for b in self.reliability_top],
            "reliability_top_k": [dataclasses.asdict(b) for b in self.reliability_top_k],
            "not_sure_wrong": self.not_sure_wrong,
            "not_sure_right": self.not_sure_right,
        }


def evaluate_sentences(
    top_k: Sequence[Sequence[Tokens]],
    references: Sequence[Sequence[Tokens]],
    k: int,
    symbol_correct: Sequence[bool] | None = None,
    *,
    label_correct: Sequence[bool] | None = None,
    top_k_meanings: Sequence[Sequence[Sequence[str]]] | None = None,
    top_probabilities: Sequence[float] | None = None,
    shown_probabilities: Sequence[Sequence[float]] | None = None,
    shown_correct: Sequence[Sequence[bool]] | None = None,
    not_sure: Sequence[bool] | None = None,
) -> EvaluationReport:
    """Score the top-k sentences of each test segment against its reference sentences.

    ``label_correct`` (per segment: its top sentence describes the right motion),
    ``top_k_meanings`` and ``top_probabilities`` (the probability shown for the top sentence)
    add label accuracy, distinct@k and the expected calibration error. ``shown_probabilities``
    and ``shown_correct`` (per segment, per sentence of its top k: the probability shown, and
    whether the sentence is right) add the ECE, Brier score and reliability diagram over every
    shown sentence; ``not_sure`` (per segment) the flag rates. Without ``label_correct`` the
    top sentence's outcome is its ``shown_correct``.
    """
    if len(top_k) != len(references):
        raise ValueError(f"{len(top_k)} results but {len(references)} reference lists")
    ranks = [first_correct_rank(h[:k], refs) for h, refs in zip(top_k, references, strict=True)]
    top1 = [h[0] if h else [] for h in top_k]
    rouge = [rouge_l(h, refs) for h, refs in zip(top1, references, strict=True)]
    # The top sentence's outcome: label accuracy's, else the shown sentences' rule.
    top_correct = label_correct
    if top_correct is None and shown_correct is not None:
        top_correct = [bool(hits) and bool(hits[0]) for hits in shown_correct]
    flat_p: list[float] = []
    flat_hit: list[bool] = []
    if shown_probabilities is not None and shown_correct is not None:
        for ps, hits in zip(shown_probabilities, shown_correct, strict=True):
            flat_p += list(ps)[:k]
            flat_hit += list(hits)[:k]
    wrong_flagged, right_flagged = (
        flag_rates(not_sure, top_correct) if not_sure is not None and top_correct else (None, None)
    )
    return EvaluationReport(
        n_segments=len(top_k),
        accuracy_at_k=tuple(float(a) for a in accuracy_at_k(ranks, k)),
        bleu4=corpus_bleu(top1, references),
        rouge_l=float(np.mean(rouge)) if rouge else 0.0,
        symbol_accuracy=float(np.mean(symbol_correct)) if symbol_correct else None,
        label_accuracy=float(np.mean(label_correct)) if label_correct else None,
        distinct_at_k=distinct_at_k(top_k_meanings, k) if top_k_meanings else None,
        calibration_error=(
            expected_calibration_error(top_probabilities, top_correct)
            if top_probabilities is not None and top_correct
            else None
        ),
        reliability_top=(
            tuple(reliability_bins(top_probabilities, top_correct))
            if top_probabilities is not None and top_correct
            else ()
        ),
        calibration_error_top_k=expected_calibration_error(flat_p, flat_hit) if flat_p else None,
        brier_top_k=brier_score(flat_p, flat_hit) if flat_p else None,
        reliability_top_k=tuple(reliability_bins(flat_p, flat_hit)) if flat_p else (),
        not_sure_wrong=wrong_flagged,
        not_sure_right=right_flagged,
    )
