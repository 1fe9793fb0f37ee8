"""k-best sentence search: Takano (2015) eq. (26), as exact best-first (A*) search.

A sentence w_1 .. w_n for a motion (symbol, or a posterior mixture of symbols) scores

    raw(w) = word_weight * sum_i log P(w_i | motion) + log P(w_1 .. w_n)          (eq. 26)
    score(w) = raw(w) / n ** length_alpha + word_bonus * n    if length_normalise
             = raw(w) + word_bonus * n                        otherwise

where log P(w_1 .. w_n) is ``lm.score_sentence``: with an end-token model it includes
log P(EOS | ...), and EOS itself adds nothing to the first sum (P(EOS | motion) is taken as 1).
Without the end token (the paper), every prefix is a complete sentence.

The search walks the tree of prefixes best-first (A*). Every heap entry carries f, an upper
bound on the score of every sentence below it. For an additive objective (no normalisation),

    f(prefix of L words, raw r, history state s) = r + max over m of [U_m(s) + word_bonus (L + m)],
        m in [max(0, min_words - L), max_words - L]

where U_m(s) bounds the raw gain of any m more words and the end from the language model state
s. ``heuristic="backoff"`` computes U per query by a max-plus recursion over the language model
as a graph of contexts (:meth:`~app.learning.ngram.NGramModel.backoff_graph`):
U_m(s) = max_w [word_weight log P(w | motion) + log P(w | s) + U_{m-1}(s after w)]. It is exact
over each context's stored n-grams and bounds the backed-off words through the shorter context,
so it is admissible and nearly tight (where the best continuation runs through stored n-grams it
is the exact best completion). Without normalisation the recursion stops once longer
continuations cannot matter (beyond that, U_m <= D1 + max U_{m_stop} + (m - m_stop - 1) * the
best one-word gain). Its inner loop is a numba kernel (in ``_kernels``), O(n_ngrams) per step,
with a numpy twin for the tests.

Sentences leave the heap in score order, so **the result is the exact top k** whenever the
search finishes within ``max_expansions`` node expansions (``SearchResult.exact``).

With ``length_normalise`` the objective is not additive, but for a fixed length n the score is
increasing in the raw score; so the top k lies in the union over n of the raw top k of length
n. Each length is searched exactly (with f = r + U_{n-L}(s)), in the order of its root bound,
each search stopping once it cannot beat the k-th best found so far, and lengths whose bound
is already beaten are skipped: again exact within the budget.

``heuristic="none"`` (U = 0) is Dijkstra's algorithm, valid only when no extension can raise a
score (no normalisation, ``word_bonus <= 0``, log P(w | motion) <= 0); it is the baseline of
``bench/bench_search.py``.

Children of an expanded prefix are pushed lazily: one heap entry per parent points at its next
best child (sorted by f), so an expansion costs one ``lm.log_prob_next`` vector and a partial
sort, not n_words heap pushes. Distinct prefixes are distinct sentences, so the k results are
distinct by construction.

If the budget runs out, the best open hypotheses are completed greedily (following the bound),
the result is marked ``exact=False`` and logged; the sentences are still distinct and sorted.

UNK, BOS and EOS are never emitted as words, nor are ids in ``exclude``.
"""

from __future__ import annotations

import heapq
import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.learning.ngram import BackoffGraph, NGramModel
from app.learning.text import BOS_ID, EOS_ID, UNK_ID

log = logging.getLogger(__name__)

HEURISTICS = frozenset({"backoff", "none"})

_TERM, _CHILD = 0, 1  # heap entry kinds; a terminal wins ties
_CHUNK = 16  # children sorted per expansion before a full sort is needed


@dataclass(frozen=True)
class ScoredSentence:
    """A sentence and its score (module docstring).

    Attributes
    ----------
    ids : tuple of int
        Word ids, without BOS/EOS.
    score : float
        The objective the search maximises.
    log_p_words : float
        sum_i log P(w_i | motion), unweighted.
    log_p_sequence : float
        ``lm.score_sentence(ids)``.
    """

    ids: tuple[int, ...]
    score: float
    log_p_words: float
    log_p_sequence: float


@dataclass(frozen=True)
class SearchResult:
    """The k best sentences and how the search went.

    Attributes
    ----------
    sentences : tuple of ScoredSentence
        Distinct, best first.
    exact : bool
        True when the search finished within its budget: the sentences are the exact top k.
    n_expansions : int
        Prefixes expanded (one language-model vector each).
    n_pops : int
        Heap entries popped.
    """

    sentences: tuple[ScoredSentence, ...]
    exact: bool
    n_expansions: int
    n_pops: int


@dataclass(frozen=True)
class SearchOptions:
    """How the search scores and bounds sentences (one place for what every entry point takes).

    Attributes
    ----------
    max_words, min_words : int
        Sentence length limits (a sentence has at least one word). ``min_words=3`` is the
        paper's filter against fragments.
    length_normalise, length_alpha, word_bonus : bool, float, float
        Length treatment: divide the raw score by n ** length_alpha, and/or add word_bonus per
        word.
    word_weight : float
        Weight of sum_i log P(w_i | motion) against the language model.
    heuristic : str
        One of ``HEURISTICS``: "backoff" (default) or "none" (plain Dijkstra, restricted).
    max_expansions : int
        Budget of prefix expansions before falling back to greedy completion.
    exclude : tuple of int
        Word ids never to emit (in addition to UNK, BOS, EOS).
    """

    max_words: int = 20
    min_words: int = 0
    length_normalise: bool = False
    length_alpha: float = 1.0
    word_bonus: float = 0.0
    word_weight: float = 1.0
    heuristic: str = "backoff"
    max_expansions: int = 20_000
    exclude: tuple[int, ...] = ()


def _options(options: SearchOptions | None, changes: dict[str, Any]) -> SearchOptions:
    """``options`` (default ones if None) with the keyword ``changes`` applied."""
    if "exclude" in changes:
        changes = {**changes, "exclude": tuple(int(i) for i in changes["exclude"])}
    return replace(options or SearchOptions(), **changes)


@dataclass(frozen=True)
class _Objective:
    word_weight: float
    length_normalise: bool
    length_alpha: float
    word_bonus: float

    def score(self, raw: float, n: int) -> float:
        if self.length_normalise:
            return float(raw / float(n) ** self.length_alpha + self.word_bonus * n)
        return raw + self.word_bonus * n


def _check_objective(
    word_weight: float, length_normalise: bool, length_alpha: float, word_bonus: float
) -> _Objective:
    if not (np.isfinite(word_weight) and word_weight >= 0):
        raise ValueError(f"word_weight must be finite and >= 0, got {word_weight}")
    if not (np.isfinite(length_alpha) and length_alpha >= 0):
        raise ValueError(f"length_alpha must be finite and >= 0, got {length_alpha}")
    if not np.isfinite(word_bonus):
        raise ValueError(f"word_bonus must be finite, got {word_bonus}")
    return _Objective(
        float(word_weight), bool(length_normalise), float(length_alpha), float(word_bonus)
    )


def _check_log_p_word(log_p_word: ArrayLike, lm: NGramModel) -> NDArray[np.float64]:
    lpw = np.asarray(log_p_word, dtype=np.float64)
    n_words = lm.n_words_
    if lpw.shape != (n_words,):
        raise ValueError(
            f"log_p_word must have shape ({n_words},) like the language model's "
            f"vocabulary, got {lpw.shape}"
        )
    if np.any(np.isnan(lpw)) or np.any(lpw == np.inf):
        raise ValueError(
            f"log_p_word must not contain NaN or +inf, got "
            f"{lpw[np.isnan(lpw) | (lpw == np.inf)][:5]}"
        )
    return lpw


def _weighted(lpw: NDArray[np.float64], word_weight: float) -> NDArray[np.float64]:
    # word_weight * -inf would be NaN for a zero weight; an impossible word stays impossible.
    return np.where(np.isneginf(lpw), -np.inf, word_weight * np.where(np.isneginf(lpw), 0, lpw))


def _floor_term(
    graph: BackoffGraph, gain: NDArray[np.float64], after: NDArray[np.float64]
) -> float:
    if graph.log_floor == -np.inf:
        return -np.inf
    return float(graph.log_floor + np.max(gain) + np.max(after))


def _entry_base(graph: BackoffGraph, gain: NDArray[np.float64]) -> NDArray[np.float64]:
    """log P(word | state) + gain[word] per graph entry, shape (n_entries,)."""
    return graph.entry_log_prob + gain[graph.entry_word]


def _bound_step_compiled(
    graph: BackoffGraph,
    gain: NDArray[np.float64],
    after: NDArray[np.float64],
    base: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    from app.learning import _kernels  # numba compiles (or loads its cache) on first use

    out = np.empty(graph.n_states)
    _kernels.bound_step(
        graph.state_start,
        graph.entry_next,
        _entry_base(graph, gain) if base is None else base,
        graph.state_log_backoff,
        graph.state_parent,
        after,
        _floor_term(graph, gain, after),
        out,
    )
    return out


def _bound_step_numpy(
    graph: BackoffGraph,
    gain: NDArray[np.float64],
    after: NDArray[np.float64],
    base: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    out = np.empty(graph.n_states)
    floor_term = _floor_term(graph, gain, after)
    base = _entry_base(graph, gain) if base is None else base
    for level in range(len(graph.level_offset) - 1):
        lo, hi = graph.level_offset[level], graph.level_offset[level + 1]
        first, last = graph.state_start[lo], graph.state_start[hi]
        vals = base[first:last] + after[graph.entry_next[first:last]]
        best = np.maximum.reduceat(vals, graph.state_start[lo:hi] - first)
        if level:  # parents sit on the level below, already filled in
            best = np.maximum(best, graph.state_log_backoff[lo:hi] + out[graph.state_parent[lo:hi]])
        out[lo:hi] = np.maximum(best, floor_term)
    return out


_BOUND_STEP = {"compiled": _bound_step_compiled, "numpy": _bound_step_numpy}


def _bound_step(
    graph: BackoffGraph,
    gain: NDArray[np.float64],
    after: NDArray[np.float64],
    implementation: str = "compiled",
    base: NDArray[np.float64] | None = None,
) -> NDArray[np.float64]:
    """U(s) = max_w [log P(w | s) + gain[w] + after[state after w]], bounded, for every state.

    Parameters
    ----------
    graph : BackoffGraph
    gain : array, shape (n_words,)
    after : array, shape (n_states,)
    implementation : {"compiled", "numpy"}
    base : array, shape (n_entries,), optional
        ``_entry_base(graph, gain)``, when the caller reuses it across steps.

    Returns
    -------
    array, shape (n_states,)
        Exact over the stored words of each state. The backed-off words are bounded through the
        parent state c[1:]: log gamma(c) + U(c[1:]), whose next states forget the oldest word
        (exact for words not stored after c, whose history c + w is unseen) and whose stored
        words count at no less than their backed-off probability. The MLE floor is bounded by
        log_floor + max(gain) + max(after).
    """
    return _BOUND_STEP[implementation](graph, gain, after, base)


@dataclass(frozen=True)
class _GainBound:
    """Bounds on the raw gain of m more words (and the end) from each graph state.

    ``u[m, s]`` for m <= m_stop = len(u) - 1. Beyond it (when the recursion stopped early),
    u[m', s] <= tail[s] + (m' - m_stop - 1) * slope.
    """

    u: NDArray[np.float64]
    tail: NDArray[np.float64] | None
    slope: float


def _gain_bounds(
    lm: NGramModel,
    gain_word: NDArray[np.float64],
    max_words: int,
    min_len: int,
    heuristic: str,
    bonus: float,
    full: bool,
) -> _GainBound:
    """The max-plus recursion U_m(s) = max_w [log P(w | s) + gain(w) + U_{m-1}(s after w)].

    U_0 is the end: 0 without the end token, log P(EOS | s) with it. With U_m(s) <= D1(s) +
    max U_{m-1}, D1(s) = max_w [log P(w | s) + gain(w)], the recursion stops early (unless
    ``full``) once no longer sentence can beat the shorter ones' bound in any state.
    """
    if heuristic == "none":
        return _GainBound(np.zeros((max_words + 1, 1)), None, 0.0)
    graph = lm.backoff_graph()
    rows = np.empty((max_words + 1, graph.n_states))
    zeros = np.zeros(graph.n_states)
    rows[0] = 0.0
    if lm.end_token:
        eos_only = np.full(len(gain_word), -np.inf)
        eos_only[EOS_ID] = 0.0
        rows[0] = _bound_step(graph, eos_only, zeros)
    base = _entry_base(graph, gain_word)
    d1 = _bound_step(graph, gain_word, zeros, base=base)
    slope = float(d1.max())
    best = np.full(graph.n_states, -np.inf)  # max over min_len <= j <= m of U_j + bonus * j
    for m in range(1, max_words + 1):
        rows[m] = (
            d1
            if not lm.end_token and m == 1
            else _bound_step(graph, gain_word, rows[m - 1], base=base)
        )
        if m >= min_len:
            best = np.maximum(best, rows[m] + bonus * m)
        if full or m < min_len or m == max_words or slope + bonus > 0:
            continue
        tail = d1 + rows[m].max()
        if np.all((tail + bonus * (m + 1) <= best) | np.isneginf(best)):
            return _GainBound(rows[: m + 1], tail, slope)
    return _GainBound(rows, None, slope)


class _Search:
    """One best-first search over prefixes of min_len..max_words words (module docstring).

    ``objective`` must be additive (no length normalisation); :func:`search_k_best` reduces the
    normalised objective to one such search per length. The search stops early, still exact,
    once no open entry can reach ``threshold``.
    """

    def __init__(
        self,
        lpw: NDArray[np.float64],
        lm: NGramModel,
        gain_word: NDArray[np.float64],
        k: int,
        min_len: int,
        max_words: int,
        objective: _Objective,
        gain_bound: _GainBound,
        max_expansions: int,
        threshold: float = -np.inf,
    ) -> None:
        self.lpw, self.lm, self.gain_word, self.k = lpw, lm, gain_word, k
        self.objective = objective
        self.max_words, self.min_len = max_words, min_len
        self.max_expansions, self.threshold = max_expansions, threshold
        self.end = bool(lm.end_token)
        self.n_ctx = int(lm.order) - 1
        self.use_states = gain_bound.u.shape[1] > 1

        self.gain_bound = gain_bound
        self._h: dict[int, NDArray[np.float64]] = {}
        self._running: list[NDArray[np.float64]] = []

        # Prefix tree, one entry per node.
        self.parent: list[int] = [-1]
        self.word: list[int] = [-1]
        self.length: list[int] = [0]
        self.raw: list[float] = [0.0]
        self.sum_words: list[float] = [0.0]
        self.sum_lm: list[float] = [0.0]
        self.state: list[tuple[int, ...]] = [(BOS_ID,) * self.n_ctx]
        # Per expanded node: its valid children in f order (ids, f, lm log-prob), and whether
        # that is all of them (else only the best _CHUNK were sorted).
        self.children: dict[
            int, tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64], bool]
        ] = {}
        self.heap: list[tuple[float, int, int, int, int, float]] = []
        self.counter = 0
        self.n_expansions = 0
        self.n_pops = 0
        self.found: list[ScoredSentence] = []
        self.seen: set[tuple[int, ...]] = set()

    def h_row(self, length: int) -> NDArray[np.float64]:
        """h[L, s] = max over the m feasible at length L of U_m(s) + bonus * (L + m)."""
        row = self._h.get(length)
        if row is not None:
            return row
        gb, bonus = self.gain_bound, self.objective.word_bonus
        u, m_stop = gb.u, len(gb.u) - 1
        lo, hi = max(0, self.min_len - length), self.max_words - length
        top = min(hi, m_stop)
        if lo == 0:
            while len(self._running) <= top:  # running[j] = max_{m <= j} U_m + bonus * m
                m = len(self._running)
                row_m = u[m] + bonus * m
                self._running.append(row_m if m == 0 else np.maximum(self._running[-1], row_m))
            row = self._running[top].copy()
        elif lo <= top:
            row = u[lo] + bonus * lo
            for m in range(lo + 1, top + 1):
                row = np.maximum(row, u[m] + bonus * m)
        else:
            row = np.full(u.shape[1], -np.inf)
        if hi > m_stop and gb.tail is not None:
            # U_m' + bonus m' <= tail + bonus (m_stop + 1) + (m' - m_stop - 1)(slope + bonus)
            rate = gb.slope + bonus
            first = max(lo, m_stop + 1)
            steps = (first if rate <= 0 else hi) - m_stop - 1
            row = np.maximum(row, gb.tail + bonus * (m_stop + 1) + rate * steps)
        row += bonus * length
        self._h[length] = row
        return row

    # ------------------------------------------------------------------ heap
    def push(self, f: float, kind: int, node: int, rank: int, stop_lm: float = 0.0) -> None:
        self.counter += 1
        heapq.heappush(self.heap, (-f, kind, self.counter, node, rank, stop_lm))

    def ids_of(self, node: int) -> tuple[int, ...]:
        ids = []
        while node > 0:
            ids.append(self.word[node])
            node = self.parent[node]
        return tuple(reversed(ids))

    def emit(self, node: int, stop_lm: float) -> None:
        ids = self.ids_of(node)
        if ids in self.seen:
            return
        self.seen.add(ids)
        raw = self.raw[node] + stop_lm
        self.found.append(
            ScoredSentence(
                ids=ids,
                score=self.objective.score(raw, len(ids)),
                log_p_words=self.sum_words[node],
                log_p_sequence=self.sum_lm[node] + stop_lm,
            )
        )

    def sorted_children(self, node: int, full: bool) -> None:
        """Compute and store ``node``'s children in f order (top chunk, or all if ``full``).

        f of child w = raw(node) + gain(w) + log P(w | node) + h(L + 1, state after w).
        """
        lm_vec = self.lm.log_prob_next(self.state[node])
        h = self.h_row(self.length[node] + 1)
        if self.use_states:
            h = h[self.lm.child_states(self.state[node])]
        f = h + lm_vec
        f += self.gain_word
        if full:
            top = np.flatnonzero(f > -np.inf)
            if node in self.children:  # keep the ranks already handed out (ties)
                chunk = self.children[node][0]
                rest = np.setdiff1d(top, chunk, assume_unique=True)
                order = np.concatenate([chunk, rest[np.argsort(-f[rest], kind="stable")]])
                self.children[node] = (order, f[order] + self.raw[node], lm_vec[order], True)
                return
        else:
            top = np.argpartition(-f, _CHUNK - 1)[:_CHUNK] if len(f) > _CHUNK else np.arange(len(f))
        order = top[np.argsort(-f[top], kind="stable")]
        f_order = f[order]
        n_valid = int(np.count_nonzero(f_order > -np.inf))
        order, f_order = order[:n_valid], f_order[:n_valid] + self.raw[node]
        # A chunk that ends in an invalid child holds all valid children.
        self.children[node] = (order, f_order, lm_vec[order], full or n_valid < len(top))

    def stop_lm(self, node: int) -> float:
        return float(self.lm.log_prob_next(self.state[node])[EOS_ID]) if self.end else 0.0

    def expand(self, node: int) -> None:
        """Push ``node``'s end (if allowed) and its best child."""
        self.n_expansions += 1
        length = self.length[node]
        if length >= self.min_len:
            stop_lm = self.stop_lm(node)
            raw = self.raw[node] + stop_lm
            if raw > -np.inf:
                self.push(self.objective.score(raw, length), _TERM, node, 0, stop_lm)
        if length < self.max_words:
            self.sorted_children(node, full=False)
            order, f = self.children[node][:2]
            if len(order):
                self.push(float(f[0]), _CHILD, node, 0)

    def make_child(self, parent: int, rank: int) -> int:
        order, _, lm_vals, _ = self.children[parent]
        word, lm_val = int(order[rank]), float(lm_vals[rank])
        self.parent.append(parent)
        self.word.append(word)
        self.length.append(self.length[parent] + 1)
        self.raw.append(self.raw[parent] + float(self.gain_word[word]) + lm_val)
        self.sum_words.append(self.sum_words[parent] + float(self.lpw[word]))
        self.sum_lm.append(self.sum_lm[parent] + lm_val)
        self.state.append((self.state[parent] + (word,))[1:] if self.n_ctx else ())
        return len(self.parent) - 1

    def push_sibling(self, parent: int, rank: int) -> None:
        """Push the child of ``parent`` ranked ``rank`` (sorting the rest if needed)."""
        order, f, _, full = self.children[parent]
        if rank >= len(order):
            if full:
                return
            self.sorted_children(parent, full=True)
            order, f = self.children[parent][:2]
            if rank >= len(order):
                return
        self.push(float(f[rank]), _CHILD, parent, rank)

    # ------------------------------------------------------------------ loops
    def run(self) -> bool:
        """Exact best-first search; False if the expansion budget ran out first."""
        self.expand(0)
        while self.heap and len(self.found) < self.k:
            if -self.heap[0][0] <= self.threshold:
                break
            if self.n_expansions >= self.max_expansions:
                return False
            _, kind, _, node, rank, stop_lm = heapq.heappop(self.heap)
            self.n_pops += 1
            if kind == _TERM:
                self.emit(node, stop_lm)
                continue
            child = self.make_child(node, rank)
            self.push_sibling(node, rank + 1)
            self.expand(child)
        return True

    def complete_greedily(self) -> None:
        """After the budget: finish the best open hypotheses by following the bound."""
        while self.heap and len(self.found) < self.k:
            _, kind, _, node, rank, stop_lm = heapq.heappop(self.heap)
            self.n_pops += 1
            if kind == _TERM:
                self.emit(node, stop_lm)
                continue
            node = self.make_child(node, rank)
            self.push_sibling(self.parent[node], rank + 1)
            while True:
                self.n_expansions += 1
                length = self.length[node]
                stop_f, stop_lm = -np.inf, 0.0
                if length >= self.min_len:
                    stop_lm = self.stop_lm(node)
                    stop_f = self.objective.score(self.raw[node] + stop_lm, length)
                child_f = -np.inf
                if length < self.max_words:
                    self.sorted_children(node, full=False)
                    order, f = self.children[node][:2]
                    child_f = float(f[0]) if len(order) else -np.inf
                if stop_f == -np.inf and child_f == -np.inf:
                    break
                if stop_f >= child_f:
                    self.emit(node, stop_lm)
                    break
                node = self.make_child(node, 0)


def search_k_best(
    log_p_word: ArrayLike,
    lm: NGramModel,
    k: int = 5,
    options: SearchOptions | None = None,
    **changes: Any,
) -> SearchResult:
    """The k best sentences for a motion under eq. (26) (module docstring), with search stats.

    Parameters
    ----------
    log_p_word : array-like, shape (n_words,)
        log P(w | motion): a row of ``MotionLanguageModel.log_word_given_symbol()`` or
        ``log_word_given_mixture(...)``. -inf marks words that cannot be used.
    lm : NGramModel
        Fitted on the same vocabulary. ``end_token`` selects the mode: without it every prefix is
        a sentence (the paper), with it a sentence ends only by choosing EOS.
    k : int
        Number of distinct sentences wanted (fewer come back if fewer exist).
    options : SearchOptions, optional
        Scoring, length limits and budget; keyword ``changes`` (any SearchOptions field)
        override it.

    Returns
    -------
    SearchResult
    """
    opts = _options(options, changes)
    max_words, min_words, heuristic = opts.max_words, opts.min_words, opts.heuristic
    max_expansions, exclude = opts.max_expansions, opts.exclude
    lpw = _check_log_p_word(log_p_word, lm)
    objective = _check_objective(
        opts.word_weight, opts.length_normalise, opts.length_alpha, opts.word_bonus
    )
    if int(k) != k or k < 1:
        raise ValueError(f"k must be a positive integer, got {k!r}")
    if int(max_words) != max_words or max_words < 1:
        raise ValueError(f"max_words must be a positive integer, got {max_words!r}")
    if int(min_words) != min_words or not 0 <= min_words <= max_words:
        raise ValueError(
            f"min_words must be an integer in 0..max_words={max_words}, got {min_words!r}"
        )
    if heuristic not in HEURISTICS:
        raise ValueError(f"heuristic must be one of {sorted(HEURISTICS)}, got {heuristic!r}")
    if max_expansions < 1:
        raise ValueError(f"max_expansions must be >= 1, got {max_expansions}")

    k, max_words, min_len = int(k), int(max_words), max(1, int(min_words))
    emit = np.ones(lm.n_words_, dtype=bool)
    emit[[UNK_ID, BOS_ID, EOS_ID]] = False
    excluded = np.asarray(list(exclude), dtype=np.int64)
    if len(excluded) and (excluded.min() < 0 or excluded.max() >= lm.n_words_):
        raise ValueError(f"exclude ids must lie in 0..{lm.n_words_ - 1}, got {excluded.tolist()}")
    emit[excluded] = False
    gain_word = np.where(emit, _weighted(lpw, objective.word_weight), -np.inf)
    if heuristic == "none":
        problems = []
        if objective.length_normalise:
            problems.append("length_normalise=True")
        if objective.word_bonus > 0:
            problems.append(f"word_bonus={objective.word_bonus} > 0")
        if np.any(gain_word > 0):
            problems.append("log_p_word has positive entries")
        if problems:
            raise ValueError(
                "heuristic='none' needs scores that never rise with length, "
                f"but {', '.join(problems)}; use heuristic='backoff'"
            )

    if not objective.length_normalise:
        gain_bound = _gain_bounds(
            lm, gain_word, max_words, min_len, heuristic, objective.word_bonus, full=False
        )
        search = _Search(
            lpw, lm, gain_word, k, min_len, max_words, objective, gain_bound, int(max_expansions)
        )
        exact = search.run()
        if not exact:
            log.info(
                "k-best search hit max_expansions=%d after %d sentences; completing greedily",
                max_expansions,
                len(search.found),
            )
            search.complete_greedily()
        sentences = sorted(search.found, key=lambda s: -s.score)
        return SearchResult(
            sentences=tuple(sentences),
            exact=exact,
            n_expansions=search.n_expansions,
            n_pops=search.n_pops,
        )

    # Normalised: for a fixed length n the score is increasing in the raw score, so the top k
    # lies in the union over n of the raw top k of length n. Search the lengths in the order of
    # their bound, each stopping once it cannot beat the k-th best found so far.
    gain_bound = _gain_bounds(lm, gain_word, max_words, min_len, heuristic, 0.0, full=True)
    additive = _Objective(objective.word_weight, False, 0.0, 0.0)
    root = gain_bound.u[:, lm.context_state(()) if gain_bound.u.shape[1] > 1 else 0]
    lengths = sorted(
        (n for n in range(min_len, max_words + 1) if root[n] > -np.inf),
        key=lambda n: -objective.score(float(root[n]), n),
    )
    found: list[ScoredSentence] = []
    exact, n_expansions, n_pops = True, 0, 0
    for n in lengths:
        kth = found[k - 1].score if len(found) >= k else -np.inf
        if objective.score(float(root[n]), n) <= kth:
            break
        if n_expansions >= max_expansions:
            exact = False
            break
        scale = n**objective.length_alpha
        threshold = (kth - objective.word_bonus * n) * scale
        search = _Search(
            lpw,
            lm,
            gain_word,
            k,
            n,
            n,
            additive,
            gain_bound,
            int(max_expansions) - n_expansions,
            threshold,
        )
        finished = search.run()
        if not finished:
            log.info(
                "k-best search hit max_expansions=%d at length %d; completing greedily",
                max_expansions,
                n,
            )
            search.complete_greedily()
            exact = False
        n_expansions += search.n_expansions
        n_pops += search.n_pops
        found.extend(replace(s, score=objective.score(s.score, n)) for s in search.found)
        found.sort(key=lambda s: -s.score)
        del found[k:]
        if not finished:
            break
    return SearchResult(
        sentences=tuple(found), exact=exact, n_expansions=n_expansions, n_pops=n_pops
    )


def k_best_sentences(
    log_p_word: ArrayLike,
    lm: NGramModel,
    k: int = 5,
    options: SearchOptions | None = None,
    **changes: Any,
) -> list[ScoredSentence]:
    """The k best distinct sentences, best first (see :func:`search_k_best`)."""
    return list(search_k_best(log_p_word, lm, k, options, **changes).sentences)


def rerank_candidates(
    candidates: Sequence[Sequence[int]],
    log_p_word: ArrayLike,
    lm: NGramModel,
    options: SearchOptions | None = None,
    **changes: Any,
) -> list[ScoredSentence]:
    """Score given sentences (e.g. the training sentences of the recognised symbol) like the search.

    Parameters
    ----------
    candidates : sequence of int sequences
        Word ids without BOS/EOS; duplicates are scored once.
    log_p_word, lm, options, changes
        As in :func:`search_k_best` (only the scoring fields matter here).

    Returns
    -------
    list of ScoredSentence
        Best first; candidates with a score of -inf (a word impossible under ``log_p_word``)
        are dropped.
    """
    opts = _options(options, changes)
    lpw = _check_log_p_word(log_p_word, lm)
    objective = _check_objective(
        opts.word_weight, opts.length_normalise, opts.length_alpha, opts.word_bonus
    )
    weighted = _weighted(lpw, objective.word_weight)
    scored: list[ScoredSentence] = []
    seen: set[tuple[int, ...]] = set()
    for i, candidate in enumerate(candidates):
        ids = tuple(int(w) for w in candidate)
        if not ids:
            raise ValueError(f"candidate {i} is empty")
        if min(ids) < 0 or max(ids) >= len(lpw):
            raise ValueError(f"candidate {i}: ids must lie in 0..{len(lpw) - 1}, got {list(ids)}")
        if ids in seen:
            continue
        seen.add(ids)
        log_p_sequence = lm.score_sentence(ids)  # raises for BOS/EOS inside
        raw = float(weighted[list(ids)].sum()) + log_p_sequence
        if raw == -np.inf:
            continue
        scored.append(
            ScoredSentence(
                ids=ids,
                score=objective.score(raw, len(ids)),
                log_p_words=float(lpw[list(ids)].sum()),
                log_p_sequence=log_p_sequence,
            )
        )
    scored.sort(key=lambda s: -s.score)
    return scored


def merge_sentences(*lists: Iterable[ScoredSentence], k: int | None = None) -> list[ScoredSentence]:
    """Merge scored lists (same objective) into one, best first, each sentence once."""
    best: dict[tuple[int, ...], ScoredSentence] = {}
    for sentences in lists:
        for s in sentences:
            if s.ids not in best or s.score > best[s.ids].score:
                best[s.ids] = s
    merged = sorted(best.values(), key=lambda s: -s.score)
    return merged if k is None else merged[:k]
