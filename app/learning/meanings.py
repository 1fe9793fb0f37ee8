"""What each symbol's crowd said, by meaning, and how probable each meaning is for a motion.

A *meaning* is what a sentence says apart from its subject and wording
(``phrasing.meaning_key``): "runs", "is running" and "a man runs" are one meaning. For every
symbol the table keeps

- the phrases its crowd wrote (the words after the subject) with their *weight*: summed over
  the symbol's segments, the share of each segment's sentences that say it; and
- each meaning's *support*: the share of the symbol's segments whose crowd said it at least once.

The probability shown for a sentence is about its meaning: the chance that the meaning describes
the motion. Its evidence is ``sum_l P(l | motion) * support_l(meaning)``: a meaning said for every
segment of the probable symbol is likely right; one said for one segment in four of a symbol
that merged four motions is not, and contradictory meanings of one symbol cannot all be high.
:class:`MeaningCalibration` turns that evidence, with the top symbol's posterior, into a
probability fitted on segments held out from the recognisers (``describer``'s held-out folds);
without one the evidence is shown as it is.
"""

from __future__ import annotations

from collections.abc import Callable, Container, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Meaning = tuple[str, ...]
# Evidence and posteriors are clipped to [_EPS, 1 - _EPS] before their logits are taken.
_EPS = 1e-4


@dataclass(frozen=True)
class Phrase:
    """What the crowd said for one symbol: a sentence after its subject, and how often."""

    rest: tuple[int, ...]  # word ids after the subject
    subject: tuple[int, ...]  # the subject most often written before it
    weight: float  # sum over the symbol's segments of the share of their sentences saying it
    support: float = 0.0  # share of the symbol's segments that said its meaning at least once
    # Share of the whole crowd's sentences with this rest that were written with ``subject``.
    subject_share: float = 1.0

    @property
    def sentence_weight(self) -> float:
        """The weight of the whole sentence, subject and rest, word for word."""
        return self.weight * self.subject_share


class MeaningTable:
    """Per symbol, its crowd's phrases grouped by meaning; ranks and scores meanings.

    Parameters
    ----------
    phrases : per symbol, its phrases
    meaning_of : the meaning of a phrase's ``rest`` (word ids after the subject)
    """

    def __init__(
        self,
        phrases: Sequence[Sequence[Phrase]],
        meaning_of: Callable[[tuple[int, ...]], Meaning],
    ) -> None:
        self.phrases = [list(table) for table in phrases]
        self.meaning: dict[tuple[int, ...], Meaning] = {}
        # meaning -> {symbol: support}; insertion order is symbol order.
        self.support: dict[Meaning, dict[int, float]] = {}
        self._wording: dict[bool, dict[Meaning, Phrase]] = {}
        self._concentration: dict[bool, dict[Meaning, float]] = {}
        self._totals: dict[bool, dict[tuple[int, ...], float]] = {}
        for symbol, table in enumerate(self.phrases):
            for phrase in table:
                key = self.meaning.setdefault(phrase.rest, meaning_of(phrase.rest))
                owners = self.support.setdefault(key, {})
                owners[symbol] = max(owners.get(symbol, 0.0), phrase.support)

    def usual_wording(self, whole_sentence: bool = False) -> dict[Meaning, Phrase]:
        """Per meaning, the phrase the whole crowd wrote it with most often (weights summed
        over the rows; the shorter on a tie); ``whole_sentence``: counting only the sentences
        written with the phrase's subject too. Built on first use and kept."""
        if whole_sentence not in self._wording:
            totals = self._rest_totals(whole_sentence)
            first: dict[tuple[int, ...], Phrase] = {}
            for table in self.phrases:
                for phrase in table:
                    first.setdefault(phrase.rest, phrase)
            wording: dict[Meaning, Phrase] = {}
            for rest, total in totals.items():
                key = self.meaning[rest]
                best = wording.get(key)
                if best is None or (total, -len(rest)) > (totals[best.rest], -len(best.rest)):
                    wording[key] = first[rest]
            self._wording[whole_sentence] = wording
        return self._wording[whole_sentence]

    def concentration(self, whole_sentence: bool = True) -> dict[Meaning, float]:
        """Per meaning, the share of its weight (over the whole crowd) that its usual whole
        sentence has: P(this sentence word for word | the meaning), the same for any motion;
        without ``whole_sentence``, its usual rest's share (the subject is someone else's)."""
        if whole_sentence not in self._concentration:
            usual_total = self._rest_totals(whole_sentence)
            meaning_total: dict[Meaning, float] = {}
            for rest, total in self._rest_totals(whole_sentence=False).items():
                key = self.meaning[rest]
                meaning_total[key] = meaning_total.get(key, 0.0) + total
            best = {
                key: usual_total[p.rest] for key, p in self.usual_wording(whole_sentence).items()
            }
            # A meaning said once has its one wording's whole weight: shrink each share towards
            # the crowd's overall one by one segment's worth, so rare meanings don't outrank
            # common ones on that alone.
            overall = sum(best.values()) / max(sum(meaning_total.values()), 1e-300)
            self._concentration[whole_sentence] = {
                key: (best[key] + overall) / (meaning_total[key] + 1.0) for key in best
            }
        return self._concentration[whole_sentence]

    def _rest_totals(self, whole_sentence: bool) -> dict[tuple[int, ...], float]:
        """Per rest, its weight over the whole crowd (``whole_sentence``: written with its
        subject); built on first use and kept, for the wordings and the concentrations."""
        if whole_sentence not in self._totals:
            totals: dict[tuple[int, ...], float] = {}
            for table in self.phrases:
                for phrase in table:
                    weight = phrase.sentence_weight if whole_sentence else phrase.weight
                    totals[phrase.rest] = totals.get(phrase.rest, 0.0) + weight
            self._totals[whole_sentence] = totals
        return self._totals[whole_sentence]

    def evidence(self, meaning: Meaning, posterior: NDArray[np.float64]) -> float:
        """sum_l P(l | motion) * support_l(meaning): 0 for a meaning no symbol's crowd said."""
        owners = self.support.get(meaning, {})
        return float(min(1.0, sum(posterior[s] * share for s, share in owners.items())))

    def strongest_owner(self, meaning: Meaning, posterior: NDArray[np.float64]) -> int | None:
        """The symbol contributing most to the meaning's evidence (None if it has no owner)."""
        owners = self.support.get(meaning, {})
        if not owners:
            return None
        return max(owners, key=lambda s: (posterior[s] * owners[s], -s))

    def rank(
        self,
        posterior: NDArray[np.float64],
        k: int,
        n_symbols: int,
        visible: Container[Meaning] | None = None,
        lead: Container[int] | None = None,
        by_wording: bool = False,
        whole_sentence: bool = True,
    ) -> list[tuple[Meaning, Phrase]]:
        """The crowd's top-k meanings for the ``n_symbols`` most probable symbols, each with its
        heaviest phrase (only meanings in ``visible``, when given).

        A meaning scores sum_l P(l | motion) * (its weight in l / l's total weight), summed over
        the phrases that say it: the chance that a crowd member describing this motion would
        say it. The first is the most common meaning of the most probable symbol, so the top
        answer always describes the recognised motion. ``lead``: the rows whose scores choose
        the first instead (rows that are one symbol's segments); the most probable row alone
        when not given. ``by_wording``: score and write each meaning by its usual whole
        sentence instead, the chance that a crowd member would write it word for word (the
        meaning's score times its `concentration`): what an exact match needs; without
        ``whole_sentence`` (another subject will be written), by its usual rest.
        """
        order = top_indices(posterior, n_symbols)
        score: dict[Meaning, float] = {}
        wording: dict[Meaning, Phrase] = {}  # meaning -> its heaviest phrase
        first: Meaning | None = None
        led: dict[Meaning, float] = {}  # meaning -> its score from the lead rows
        first_own: dict[Meaning, float] = {}  # the first symbol's shares, when it leads
        for symbol in order.tolist():
            table = self.phrases[symbol]
            total = sum(p.weight for p in table)
            if not table or total <= 0:
                continue
            own: dict[Meaning, float] = {}
            for phrase in table:
                key = self.meaning[phrase.rest]
                if visible is not None and key not in visible:
                    continue
                share = phrase.weight / total
                own[key] = own.get(key, 0.0) + share
                score[key] = score.get(key, 0.0) + posterior[symbol] * share
                heaviest = wording.get(key)
                if heaviest is None or (phrase.weight, -len(phrase.rest)) > (
                    heaviest.weight,
                    -len(heaviest.rest),
                ):
                    wording[key] = phrase
            if lead is not None:
                if symbol in lead:
                    for key, share in own.items():
                        led[key] = led.get(key, 0.0) + posterior[symbol] * share
            elif first is None and own:
                first_own = own
                first = max(own, key=lambda key: (own[key], -len(key)))
        if by_wording:
            concentration = self.concentration(whole_sentence)
            wording = self.usual_wording(whole_sentence)  # read only
            for scores in (score, led, first_own):
                for key in scores:
                    scores[key] *= concentration.get(key, 0.0)
            if first_own:
                first = max(first_own, key=lambda key: (first_own[key], -len(key)))
        if led:
            first = max(led, key=lambda key: (led[key], -len(key), key))
        ranked = sorted(score, key=lambda key: (-score[key], len(key), key))
        if first is not None:
            ranked.remove(first)
            ranked.insert(0, first)
        return [(key, wording[key]) for key in ranked[:k]]


def top_indices(values: NDArray[np.float64], n: int) -> NDArray[np.intp]:
    """``np.argsort(-values, kind="stable")[:n]`` without sorting all of ``values``: banks of
    15,000 symbols (and their segments) are ranked on every describe for the top few."""
    if n >= len(values):
        return np.argsort(-values, kind="stable")[:n]
    if n <= 0:
        return np.zeros(0, dtype=np.intp)
    negated = -np.asarray(values, dtype=float)
    kth = np.partition(negated, n - 1)[n - 1]
    above = np.flatnonzero(negated < kth)
    tied = np.flatnonzero(negated == kth)[: n - len(above)]
    chosen = np.concatenate([above, tied])
    ordered: NDArray[np.intp] = chosen[np.argsort(negated[chosen], kind="stable")]
    return ordered


def phrase_tables(
    segments: Sequence[Sequence[tuple[tuple[int, ...], tuple[int, ...]]]],
    symbols: Sequence[int],
    n_symbols: int,
    meaning_of: Callable[[tuple[int, ...]], Meaning],
) -> list[list[Phrase]]:
    """Per symbol, what its segments' crowds said after the subject, each segment weighing 1.

    ``segments``: per segment, its sentences as (subject ids, rest ids); ``symbols``: per
    segment, its symbol.
    """
    weights: list[dict[tuple[int, ...], float]] = [{} for _ in range(n_symbols)]
    said: list[dict[Meaning, int]] = [{} for _ in range(n_symbols)]  # meaning -> segments
    n_segments = [0] * n_symbols
    subjects: dict[tuple[int, ...], dict[tuple[int, ...], int]] = {}  # rest -> subject -> n
    for symbol, segment in zip(symbols, segments, strict=True):
        n_segments[symbol] += 1
        for key in {meaning_of(rest) for _, rest in segment}:
            said[symbol][key] = said[symbol].get(key, 0) + 1
        for subject, rest in segment:
            table = weights[symbol]
            table[rest] = table.get(rest, 0.0) + 1.0 / len(segment)
            counts = subjects.setdefault(rest, {})
            counts[subject] = counts.get(subject, 0) + 1
    tables = []
    for symbol, table in enumerate(weights):
        rows = []
        for rest, weight in sorted(table.items()):
            # The most common subject, the first written on a tie.
            subject, n_subject = max(subjects[rest].items(), key=lambda item: item[1])
            support = said[symbol][meaning_of(rest)] / max(n_segments[symbol], 1)
            share = n_subject / sum(subjects[rest].values())
            rows.append(Phrase(rest, subject, weight, support, share))
        tables.append(rows)
    return tables


def _logit(p: NDArray[np.float64]) -> NDArray[np.float64]:
    p = np.clip(p, _EPS, 1.0 - _EPS)
    result: NDArray[np.float64] = np.log(p) - np.log1p(-p)
    return result


@dataclass(frozen=True)
class ShownMeaning:
    """What the calibration knows of one shown sentence's meaning."""

    evidence: float  # MeaningTable.evidence
    top_posterior: float  # the most probable symbol's posterior
    closeness: float = 0.0  # neighbours.WithinSymbolNeighbours.closeness of the top symbol


def calibration_inputs(
    shown: Sequence[ShownMeaning], *, with_closeness: bool = False
) -> NDArray[np.float64]:
    """The calibration's input matrix: per shown meaning, the logits of its evidence and of
    the top symbol's posterior (and the motion's closeness to that symbol's nearest training
    segment, ``with_closeness``)."""
    evidence = _logit(np.array([m.evidence for m in shown], dtype=float))
    top = _logit(np.array([m.top_posterior for m in shown], dtype=float))
    if not with_closeness:
        return np.column_stack([evidence, top])
    closeness = np.array([m.closeness for m in shown], dtype=float)
    return np.column_stack([evidence, top, closeness])


class MeaningCalibration:
    """P(a shown meaning is right) = sigmoid(w . x + b), x from :func:`calibration_inputs`:
    the meaning's evidence and the top symbol's posterior, as logits.

    Tried and left out (docs/accuracy.md): whether the sentence is the top one, and how clearly
    each expert chose the top symbol (its margins). They helped on new sessions of the
    performers the model was trained on and misled on a new performer whose captures the
    HMMs fail on (CMU subject 7): a right top sentence shown at 0.01-0.13.

    Platt scaling (logistic regression, slopes L2-penalised with ``C``) on held-out examples:
    a probability that tracks how often such meanings were right on segments its recognisers
    never saw.
    """

    def __init__(self, c: float = 1.0, *, with_closeness: bool = False) -> None:
        self.c = c
        self.with_closeness = with_closeness

    def fit(self, shown: Sequence[ShownMeaning], correct: Sequence[bool]) -> MeaningCalibration:
        """One entry per held-out shown meaning in each argument."""
        from scipy.optimize import minimize

        if len(shown) != len(correct) or not correct:
            raise ValueError(f"need matching, non-empty examples ({len(shown)}, {len(correct)})")
        x = calibration_inputs(shown, with_closeness=self.with_closeness)
        n_slopes = x.shape[1]
        y = np.asarray(correct, dtype=float)
        if y.min() == y.max():
            # All right or all wrong: no slope to learn; the observed rate, shrunk to 1/2.
            self.coef_ = np.zeros(n_slopes)
            self.intercept_ = float(_logit(np.array([(y.sum() + 1.0) / (len(y) + 2.0)]))[0])
            return self

        def loss(w: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
            # Mean log-loss plus the L2 penalty on the slopes (not the intercept), as
            # scikit-learn's LogisticRegression(C) scaled by 1 / n; with its gradient.
            z = x @ w[:n_slopes] + w[n_slopes]
            p = 1.0 / (1.0 + np.exp(-z))
            value = float(np.mean(np.logaddexp(0.0, z) - y * z))
            value += float(w[:n_slopes] @ w[:n_slopes]) / (2.0 * self.c * len(y))
            residual = (p - y) / len(y)
            gradient = np.append(x.T @ residual + w[:n_slopes] / (self.c * len(y)), residual.sum())
            return value, gradient

        result = minimize(loss, np.zeros(n_slopes + 1), jac=True, method="L-BFGS-B")
        self.coef_ = np.asarray(result.x[:n_slopes], dtype=float)
        self.intercept_ = float(result.x[n_slopes])
        return self

    def predict(self, shown: Sequence[ShownMeaning]) -> NDArray[np.float64]:
        z = calibration_inputs(shown, with_closeness=self.with_closeness) @ self.coef_
        z = z + self.intercept_
        result: NDArray[np.float64] = 1.0 / (1.0 + np.exp(-z))
        return result

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {"c": np.array(self.c), "coef": self.coef_, "intercept": np.array(self.intercept_)}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> MeaningCalibration:
        coef = np.asarray(arrays["coef"], dtype=float)
        # Two slopes: evidence and top posterior; three: with the closeness.
        if len(coef) not in (2, 3):
            raise ValueError(f"calibration has {len(coef)} slopes; this version reads 2 or 3")
        model = cls(float(arrays["c"]), with_closeness=len(coef) == 3)
        model.coef_ = coef
        model.intercept_ = float(arrays["intercept"])
        return model
