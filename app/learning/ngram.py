"""The natural language module: a word n-gram model over vocabulary ids.

Every sentence is padded on the left with ``order - 1`` BOS ids; with ``end_token=True`` an EOS id
is appended and predicted like a word, with ``end_token=False`` (the paper) EOS gets no mass and a
sentence may stop anywhere. BOS is never predicted. The predicted set T is every id except BOS (and
except EOS without the end token); UNK is an ordinary member of T, so words outside the vocabulary
keep the small mass UNK has (its training count if ``min_count`` sent words to UNK, else the
smoothing's share).

Smoothing (``SMOOTHINGS``), with c(h, w) counts, N(h) = sum_w c(h, w) and T(h) the number of
distinct w seen after h:

- ``"mle"``: P(w | h) = c(h, w) / N(h); an unseen context uses the next shorter context. Then
  every probability is mixed with a uniform floor, (1 - floor) P + floor / |T|, so no word of T
  has log-probability -inf (``floor=0`` gives the pure maximum-likelihood model). Order 2, MLE and
  no end token is the paper's model: start probabilities P(w_1) = P(w_1 | BOS) and transitions
  P(w_i | w_{i-1}).
- ``"witten_bell"``: interpolated Witten-Bell,
  P(w | h) = (c(h, w) + T(h) P(w | h')) / (N(h) + T(h)), down to a uniform distribution over T.
- ``"kneser_ney"``: interpolated Kneser-Ney with one absolute discount D per order,
  P(w | h) = max(c'(h, w) - D, 0) / N'(h) + gamma(h) P(w | h'), gamma(h) making it sum to 1,
  where c' is the raw count at the highest order and the continuation count (distinct left
  neighbours) below it, except for n-grams starting with BOS, which nothing precedes, and keep raw
  counts (as KenLM does). The unigram level interpolates with the uniform distribution over T.
  ``discount=None`` estimates D = n1 / (n1 + 2 n2) per order from the count-of-counts.

An unseen context always backs off to its shorter context, for every smoothing.

:meth:`NGramModel.log_prob_next` is the search's hot path: one full-vocabulary vector per context,
built from the shorter context's vector plus the stored words, kept in an LRU cache.
:meth:`NGramModel.backoff_graph` lays the model out as a graph over contexts for the search's
admissible bound (``app.learning.search``).
"""

from __future__ import annotations

import logging
import threading
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from app.learning.text import BOS_ID, EOS_ID

log = logging.getLogger(__name__)

SMOOTHINGS = frozenset({"mle", "witten_bell", "kneser_ney"})


@dataclass(frozen=True)
class BackoffGraph:
    """The model as a graph over contexts, for the search heuristic's max-plus recursion.

    States are the root (index 0, a history with no seen suffix) and every seen context c of
    1..order-1 ids (the context of a stored n-gram), ordered by length, then key; so a state's
    parent c[1:] comes before it. A history is in the state of its longest seen suffix, where
    P(w | history) = P(w | c): ``entry_log_prob`` for the words stored after c, and
    ``state_log_backoff[c] + log P(w | c[1:])`` for every other word (at the root every word of
    T is an entry); with the MLE floor, never below ``log_floor`` (-inf for other smoothings).

    Attributes
    ----------
    level_offset : tuple of int, length order + 1
        First state of each context length 0..order-1; ``level_offset[-1]`` = n_states.
    state_start : array of int, shape (n_states + 1,)
        Entries of state s are ``state_start[s]:state_start[s + 1]`` (never empty).
    entry_word, entry_next : arrays of int, shape (n_entries,)
        The word, and the state of the history after it.
    entry_log_prob : array, shape (n_entries,)
    state_log_backoff : array, shape (n_states,)
        log gamma(c); -inf at the root and for MLE.
    state_parent : array of int, shape (n_states,)
        State of c[1:]; -1 at the root.
    word_state : array of int, shape (n_words,)
        State of a history that ends in w with nothing seen before it.
    log_floor : float
    """

    level_offset: tuple[int, ...]
    state_start: NDArray[np.int64]
    entry_word: NDArray[np.int64]
    entry_next: NDArray[np.int64]
    entry_log_prob: NDArray[np.float64]
    state_log_backoff: NDArray[np.float64]
    state_parent: NDArray[np.int64]
    word_state: NDArray[np.int64]
    log_floor: float

    @property
    def n_states(self) -> int:
        return self.level_offset[-1]


class _LRU:
    """A small least-recently-used cache of read-only vectors.

    Locked: one fitted model serves concurrent requests (the web service's threads), and an
    unlocked get/move_to_end can race an eviction.
    """

    def __init__(self, maxsize: int) -> None:
        self.maxsize = maxsize
        self._data: OrderedDict[tuple[int, ...], NDArray[np.float64]] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, key: tuple[int, ...]) -> NDArray[np.float64] | None:
        with self._lock:
            value = self._data.get(key)
            if value is not None:
                self._data.move_to_end(key)
            return value

    def put(self, key: tuple[int, ...], value: NDArray[np.float64]) -> None:
        if self.maxsize <= 0:
            return
        with self._lock:
            self._data[key] = value
            if len(self._data) > self.maxsize:
                self._data.popitem(last=False)

    def clear(self) -> None:
        with self._lock:
            self._data.clear()


class NGramModel:
    """Word n-gram language model over ids ``0..n_words-1`` (see the module docstring).

    Parameters
    ----------
    order : int
        n (1 = unigram, 2 = bigram, ...).
    smoothing : str
        One of ``SMOOTHINGS``.
    discount : float or None
        Kneser-Ney discount D in (0, 1] for every order; None estimates one per order.
    end_token : bool
        Predict EOS at the end of every sentence (False: the paper's model, no end).
    floor : float
        Uniform mass mixed into the ``"mle"`` model, in [0, 1); ignored by the other smoothings,
        which are positive on T already.
    cache_size : int
        Context distributions kept by :meth:`log_prob_next` (each is n_words float64 values).

    Attributes
    ----------
    n_words_ : int
    ngrams_ : list of arrays, ngrams_[m - 1] of shape (n_m, m)
        The distinct m-grams (ids, lexicographically sorted) at predicted positions.
    counts_ : list of arrays, counts_[m - 1] of shape (n_m,)
        Their raw counts.
    discounts_ : array, shape (order,)
        The Kneser-Ney discount used per order (NaN for other smoothings).
    """

    def __init__(
        self,
        order: int = 3,
        *,
        smoothing: str = "kneser_ney",
        discount: float | None = 0.75,
        end_token: bool = True,
        floor: float = 1e-6,
        cache_size: int = 1024,
    ) -> None:
        self.order = order
        self.smoothing = smoothing
        self.discount = discount
        self.end_token = end_token
        self.floor = floor
        self.cache_size = cache_size

    # ------------------------------------------------------------------ fitting
    def _check_hyperparameters(self) -> None:
        if int(self.order) != self.order or self.order < 1:
            raise ValueError(f"order must be a positive integer, got {self.order!r}")
        if self.smoothing not in SMOOTHINGS:
            raise ValueError(
                f"smoothing must be one of {sorted(SMOOTHINGS)}, got {self.smoothing!r}"
            )
        if self.discount is not None and not 0 < self.discount <= 1:
            raise ValueError(f"discount must be in (0, 1] or None, got {self.discount}")
        if not 0 <= self.floor < 1:
            raise ValueError(f"floor must be in [0, 1), got {self.floor}")

    def fit(self, sentences: Sequence[Sequence[int]], n_words: int) -> NGramModel:
        """Count n-grams and build the smoothed model.

        Parameters
        ----------
        sentences : sequence of int sequences
            Word ids without BOS/EOS (these are added here).
        n_words : int
            Vocabulary size, including the special ids 0 (UNK), 1 (BOS), 2 (EOS).
        """
        self._check_hyperparameters()
        n = int(self.order)
        if n_words <= EOS_ID:
            raise ValueError(f"n_words must count the special ids 0..{EOS_ID}, got {n_words}")
        if float(n_words) ** n >= 2.0**63:
            raise ValueError(
                f"order {n} is too high for {n_words} words (n-gram keys would overflow int64)"
            )
        pad = [BOS_ID] * (n - 1)
        tail = [EOS_ID] if self.end_token else []
        pieces: list[NDArray[np.int64]] = []
        predicted: list[NDArray[np.int64]] = []
        offset = 0
        for i, sentence in enumerate(sentences):
            ids = np.asarray(sentence, dtype=np.int64).reshape(-1)
            if len(ids) and (ids.min() < 0 or ids.max() >= n_words):
                raise ValueError(
                    f"sentence {i}: ids must lie in 0..{n_words - 1}, got {ids.min()}..{ids.max()}"
                )
            if np.any((ids == BOS_ID) | (ids == EOS_ID)):
                raise ValueError(
                    f"sentence {i} contains BOS/EOS ids; pass words only: {ids.tolist()}"
                )
            seq = np.concatenate(
                [np.asarray(pad, dtype=np.int64), ids, np.asarray(tail, dtype=np.int64)]
            )
            pieces.append(seq)
            predicted.append(offset + np.arange(n - 1, len(seq)))
            offset += len(seq)
        positions = np.concatenate(predicted) if predicted else np.zeros(0, dtype=np.int64)
        if len(positions) == 0:
            raise ValueError(
                "no tokens to count: give at least one non-empty sentence (or use end_token=True)"
            )
        stream = np.concatenate(pieces)
        self.n_words_ = int(n_words)
        self.ngrams_ = []
        self.counts_ = []
        for m in range(1, n + 1):
            rows = np.stack([stream[positions - (m - 1) + j] for j in range(m)], axis=1)
            keys, counts = np.unique(self._keys(rows), return_counts=True)
            self.ngrams_.append(self._rows(keys, m))
            self.counts_.append(counts.astype(np.int64))
        self._build()
        log.debug(
            "n-gram model: order %d, %s, %s n-grams",
            n,
            self.smoothing,
            [len(c) for c in self.counts_],
        )
        return self

    def _keys(self, rows: NDArray[np.int64]) -> NDArray[np.int64]:
        """Rows of ids, shape (n, m), to int64 keys that sort like the rows."""
        m = rows.shape[1]
        powers = self.n_words_ ** np.arange(m - 1, -1, -1, dtype=np.int64)
        keys: NDArray[np.int64] = rows @ powers
        return keys

    def _rows(self, keys: NDArray[np.int64], m: int) -> NDArray[np.int64]:
        rows = np.empty((len(keys), m), dtype=np.int64)
        rest = keys.copy()
        for j in range(m - 1, -1, -1):
            rows[:, j] = rest % self.n_words_
            rest //= self.n_words_
        return rows

    def _key(self, ids: tuple[int, ...]) -> int:
        key = 0
        for i in ids:
            key = key * self.n_words_ + i
        return key

    def _build(self) -> None:
        """Derive the smoothed tables from ``ngrams_`` and ``counts_``."""
        n, v = int(self.order), self.n_words_
        self._target = np.ones(v, dtype=bool)
        self._target[BOS_ID] = False
        if not self.end_token:
            self._target[EOS_ID] = False
        self._uniform = self._target / self._target.sum()

        used = [c.astype(np.float64) for c in self.counts_]
        if self.smoothing == "kneser_ney":
            for m in range(1, n):  # continuation counts below the highest order
                higher_suffix = self._keys(self.ngrams_[m][:, 1:])
                uniq, n_left = np.unique(higher_suffix, return_counts=True)
                keys = self._keys(self.ngrams_[m - 1])
                where = np.searchsorted(uniq, keys)
                if not np.array_equal(uniq[np.minimum(where, len(uniq) - 1)], keys):
                    raise ValueError(
                        "corrupt n-gram tables: an m-gram is no suffix of any (m+1)-gram"
                    )
                continuation = n_left[where].astype(np.float64)
                starts_bos = self.ngrams_[m - 1][:, 0] == BOS_ID
                used[m - 1] = np.where(starts_bos, used[m - 1], continuation)
        self.discounts_ = np.full(n, np.nan)
        if self.smoothing == "kneser_ney":
            for m in range(n):
                self.discounts_[m] = (
                    self.discount if self.discount is not None else _estimate_discount(used[m])
                )

        # Unigram level.
        c1 = np.bincount(self.ngrams_[0][:, 0], weights=used[0], minlength=v)
        total = c1.sum()
        if self.smoothing == "kneser_ney":
            alpha = np.maximum(c1 - self.discounts_[0], 0.0) / total
            p1 = alpha + (1.0 - alpha.sum()) * self._uniform
        elif self.smoothing == "witten_bell":
            types = float(np.count_nonzero(c1))
            p1 = (c1 + types * self._uniform) / (total + types)
        else:
            p1 = c1 / total
        p1.flags.writeable = False
        self._p1: NDArray[np.float64] = p1

        # Higher levels: per context, the discounted mass of each seen word and the backoff weight.
        self._ctx_index: list[dict[int, int]] = [{}]
        self._ctx_keys: list[NDArray[np.int64]] = [np.zeros(1, dtype=np.int64)]
        self._ctx_start: list[NDArray[np.int64]] = [np.zeros(1, dtype=np.int64)]
        self._gamma: list[NDArray[np.float64]] = [np.zeros(0)]
        self._alpha: list[NDArray[np.float64]] = [np.zeros(0)]
        self._entry_keys: list[NDArray[np.int64]] = [self._keys(self.ngrams_[0])]
        for m in range(2, n + 1):
            rows, c = self.ngrams_[m - 1], used[m - 1]
            ctx_keys = self._keys(rows[:, :-1])
            first = np.flatnonzero(np.r_[True, ctx_keys[1:] != ctx_keys[:-1]])
            bounds = np.r_[first, len(rows)]
            ctx_of = np.repeat(np.arange(len(first)), np.diff(bounds))
            totals = np.add.reduceat(c, first)
            types = np.diff(bounds).astype(np.float64)
            if self.smoothing == "kneser_ney":
                alpha = np.maximum(c - self.discounts_[m - 1], 0.0) / totals[ctx_of]
                gamma = 1.0 - np.add.reduceat(alpha, first)
            elif self.smoothing == "witten_bell":
                alpha = c / (totals + types)[ctx_of]
                gamma = types / (totals + types)
            else:
                alpha = c / totals[ctx_of]
                gamma = np.zeros(len(first))
            self._ctx_index.append(
                dict(zip(ctx_keys[first].tolist(), range(len(first)), strict=True))
            )
            self._ctx_keys.append(ctx_keys[first])
            self._ctx_start.append(bounds.astype(np.int64))
            self._gamma.append(np.maximum(gamma, 0.0))
            self._alpha.append(alpha)
            self._entry_keys.append(self._keys(rows))
        self._prob_cache = _LRU(self.cache_size)
        self._log_cache = _LRU(self.cache_size)
        self._graph: BackoffGraph | None = None

    # ------------------------------------------------------------------ probabilities
    def _check_fitted(self) -> None:
        if not hasattr(self, "_p1"):
            raise ValueError("NGramModel is not fitted; call fit(sentences, n_words) first")

    def _context(self, context: Sequence[int]) -> tuple[int, ...]:
        """The last order-1 ids of the BOS-padded context."""
        need = int(self.order) - 1
        if need == 0:
            return ()
        ctx = tuple(int(i) for i in context[-need:]) if len(context) else ()
        for i in ctx:
            if not 0 <= i < self.n_words_:
                raise ValueError(
                    f"context ids must lie in 0..{self.n_words_ - 1}, got {list(context)}"
                )
        return (BOS_ID,) * (need - len(ctx)) + ctx

    def _prob_vector(self, ctx: tuple[int, ...], cache: bool = True) -> NDArray[np.float64]:
        """P(. | ctx) before the floor, shape (n_words,), read-only; cached if ``cache``."""
        m = len(ctx) + 1
        if m == 1:
            return self._p1
        cached = self._prob_cache.get(ctx) if cache else None
        if cached is not None:
            return cached
        lower = self._prob_vector(ctx[1:])
        ci = self._ctx_index[m - 1].get(self._key(ctx))
        if ci is None:
            return lower
        start, stop = self._ctx_start[m - 1][ci], self._ctx_start[m - 1][ci + 1]
        p: NDArray[np.float64] = self._gamma[m - 1][ci] * lower
        p[self.ngrams_[m - 1][start:stop, -1]] += self._alpha[m - 1][start:stop]
        p.flags.writeable = False
        if cache:
            self._prob_cache.put(ctx, p)
        return p

    def _prob_scalar(self, word: int, ctx: tuple[int, ...]) -> float:
        m = len(ctx) + 1
        if m == 1:
            return float(self._p1[word])
        lower = self._prob_scalar(word, ctx[1:])
        ci = self._ctx_index[m - 1].get(self._key(ctx))
        if ci is None:
            return lower
        p = float(self._gamma[m - 1][ci]) * lower
        keys = self._entry_keys[m - 1]
        start, stop = self._ctx_start[m - 1][ci], self._ctx_start[m - 1][ci + 1]
        key = self._key(ctx + (word,))
        j = start + int(np.searchsorted(keys[start:stop], key))
        if j < stop and keys[j] == key:
            p += float(self._alpha[m - 1][j])
        return p

    def _floored(
        self, p: NDArray[np.float64], word: NDArray[np.int64] | None = None
    ) -> NDArray[np.float64]:
        """Mix in the MLE floor; ``word`` names the ids of ``p`` when it is not a full vector."""
        if self.smoothing != "mle" or self.floor == 0:
            return p
        uniform = self._uniform if word is None else self._uniform[word]
        floored: NDArray[np.float64] = (1.0 - self.floor) * p + self.floor * uniform
        return floored

    def log_prob_next(self, context: Sequence[int]) -> NDArray[np.float64]:
        """log P(w | context) for every id w, shape (n_words,), read-only and cached.

        Parameters
        ----------
        context : sequence of int
            The words so far (leading BOS ids are allowed; padding is added here). Only the
            last ``order - 1`` ids matter.

        Returns
        -------
        array, shape (n_words,)
            -inf for BOS (and EOS without the end token); sums to 1 in probability.
        """
        self._check_fitted()
        ctx = self._context(context)
        cached = self._log_cache.get(ctx)
        if cached is not None:
            return cached
        p = self._floored(self._prob_vector(ctx, cache=False))
        with np.errstate(divide="ignore"):  # ids outside T: log 0 = -inf
            out: NDArray[np.float64] = np.log(p)
        out.flags.writeable = False
        self._log_cache.put(ctx, out)
        return out

    def log_prob(self, word: int, context: Sequence[int]) -> float:
        """log P(word | context) (see :meth:`log_prob_next` for ``context``)."""
        self._check_fitted()
        word = int(word)
        if not 0 <= word < self.n_words_:
            raise ValueError(f"word id must lie in 0..{self.n_words_ - 1}, got {word}")
        ctx = self._context(context)
        cached = self._log_cache.get(ctx)
        if cached is not None:
            return float(cached[word])
        p = self._prob_scalar(word, ctx)
        if self.smoothing == "mle":
            p = (1.0 - self.floor) * p + self.floor * float(self._uniform[word])
        return float(np.log(p)) if p > 0 else -np.inf

    def score_sentence(self, ids: Sequence[int]) -> float:
        """log P(w_1 .. w_n): start, transitions, and the end (EOS) when ``end_token``.

        Parameters
        ----------
        ids : sequence of int
            Word ids without BOS/EOS.
        """
        self._check_fitted()
        ids = [int(i) for i in ids]
        if any(i in (BOS_ID, EOS_ID) for i in ids):
            raise ValueError(f"score_sentence takes words without BOS/EOS, got {ids}")
        history = [BOS_ID] * (int(self.order) - 1)
        total = 0.0
        for word in ids + ([EOS_ID] if self.end_token else []):
            total += self.log_prob(word, history)
            history.append(word)
        return total

    def _entry_probs(self) -> list[NDArray[np.float64]]:
        """P(w | c) before the floor for every stored n-gram, one array per order."""
        n, v = int(self.order), self.n_words_
        p_entry: list[NDArray[np.float64]] = [self._p1[self.ngrams_[0][:, 0]]]
        for m in range(2, n + 1):
            ctx_of = (
                np.searchsorted(
                    self._ctx_start[m - 1], np.arange(len(self.ngrams_[m - 1])), side="right"
                )
                - 1
            )
            # Every stored m-gram's (m-1)-suffix is stored (counted at the same positions).
            suffix = self._entry_keys[m - 1] % (v ** (m - 1))
            lower = p_entry[m - 2][np.searchsorted(self._entry_keys[m - 2], suffix)]
            p_entry.append(self._alpha[m - 1] + self._gamma[m - 1][ctx_of] * lower)
        return p_entry

    def _state_offsets(self) -> list[int]:
        offsets = [0, 1]
        for length in range(1, int(self.order)):
            offsets.append(offsets[-1] + len(self._ctx_keys[length]))
        return offsets

    def _longest_seen_suffix(self, rows: NDArray[np.int64]) -> NDArray[np.int64]:
        """Global state of each history row, shape (n,), rows of shape (n, <= order-1)."""
        offsets = self._state_offsets()
        state = np.zeros(len(rows), dtype=np.int64)
        for j in range(1, rows.shape[1] + 1):
            keys = self._keys(rows[:, rows.shape[1] - j :])
            table = self._ctx_keys[j]
            pos = np.minimum(np.searchsorted(table, keys), len(table) - 1)
            found = table[pos] == keys
            state[found] = offsets[j] + pos[found]
        return state

    def backoff_graph(self) -> BackoffGraph:
        """The model as a :class:`BackoffGraph` (built once, then cached)."""
        self._check_fitted()
        if self._graph is not None:
            return self._graph
        n, v = int(self.order), self.n_words_
        offsets = self._state_offsets()
        p_entry = self._entry_probs()
        word_state = (
            self._longest_seen_suffix(np.arange(v, dtype=np.int64)[:, None])
            if n > 1
            else np.zeros(v, dtype=np.int64)
        )

        root_p = self._floored(self._p1)
        root_words = np.flatnonzero(root_p > 0)
        words, log_probs, nexts = (
            [root_words],
            [self._log(root_p[root_words])],
            [word_state[root_words]],
        )
        sizes = [np.array([len(root_words)])]
        backoffs, parents = [np.full(1, -np.inf)], [np.full(1, -1, dtype=np.int64)]
        for length in range(1, n):
            rows = self.ngrams_[length]  # (length + 1)-grams: a context of `length` ids + word
            words.append(rows[:, -1])
            log_probs.append(self._log(self._floored(p_entry[length], rows[:, -1])))
            nexts.append(self._longest_seen_suffix(rows[:, -(n - 1) :]))
            sizes.append(np.diff(self._ctx_start[length]))
            backoffs.append(self._log(self._gamma[length]))
            ctx_rows = self._rows(self._ctx_keys[length], length)
            parents.append(
                self._longest_seen_suffix(ctx_rows[:, 1:])
                if length > 1
                else np.zeros(len(ctx_rows), dtype=np.int64)
            )
        log_floor = (
            float(np.log(self.floor * self._uniform.max()))
            if self.smoothing == "mle" and self.floor > 0
            else -np.inf
        )
        self._graph = BackoffGraph(
            level_offset=tuple(offsets),
            state_start=np.r_[0, np.cumsum(np.concatenate(sizes))].astype(np.int64),
            entry_word=np.concatenate(words).astype(np.int64),
            entry_next=np.concatenate(nexts).astype(np.int64),
            entry_log_prob=np.concatenate(log_probs),
            state_log_backoff=np.concatenate(backoffs),
            state_parent=np.concatenate(parents).astype(np.int64),
            word_state=word_state,
            log_floor=log_floor,
        )
        return self._graph

    def context_state(self, context: Sequence[int]) -> int:
        """The :class:`BackoffGraph` state of a history (its longest seen suffix)."""
        self._check_fitted()
        ctx = self._context(context)
        offsets = self._state_offsets()
        for j in range(len(ctx), 0, -1):
            idx = self._ctx_index[j].get(self._key(ctx[len(ctx) - j :]))
            if idx is not None:
                return offsets[j] + idx
        return 0

    def child_states(self, context: Sequence[int]) -> NDArray[np.int64]:
        """The state after each next word w, shape (n_words,): of history ``context + (w,)``."""
        self._check_fitted()
        graph = self.backoff_graph()
        ctx = self._context(context)
        out = graph.word_state.copy()
        v = self.n_words_
        for j in range(2, len(ctx) + 1):
            prefix = self._key(ctx[len(ctx) - (j - 1) :])
            table = self._ctx_keys[j]
            lo, hi = np.searchsorted(table, [prefix * v, (prefix + 1) * v])
            out[table[lo:hi] % v] = graph.level_offset[j] + np.arange(lo, hi)
        return out

    @staticmethod
    def _log(p: NDArray[np.float64]) -> NDArray[np.float64]:
        with np.errstate(divide="ignore"):  # zero probabilities are -inf
            out: NDArray[np.float64] = np.log(p)
        return out

    def clear_cache(self) -> None:
        """Drop the cached context distributions."""
        self._check_fitted()
        self._prob_cache.clear()
        self._log_cache.clear()

    # ------------------------------------------------------------------ persistence
    def to_arrays(self) -> dict[str, NDArray[np.generic]]:
        """Hyperparameters and raw counts as plain arrays (no objects; ``np.savez``-safe)."""
        self._check_fitted()
        arrays: dict[str, NDArray[np.generic]] = {
            "order": np.array(int(self.order)),
            "smoothing": np.array(self.smoothing),
            "discount": np.array(np.nan if self.discount is None else float(self.discount)),
            "end_token": np.array(bool(self.end_token)),
            "floor": np.array(float(self.floor)),
            "n_words": np.array(self.n_words_),
        }
        for m in range(1, int(self.order) + 1):
            arrays[f"ngrams_{m}"] = self.ngrams_[m - 1]
            arrays[f"counts_{m}"] = self.counts_[m - 1]
        return arrays

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, ArrayLike], *, cache_size: int = 1024) -> NGramModel:
        """Rebuild a fitted model from :meth:`to_arrays` output."""
        discount = float(np.asarray(arrays["discount"]))
        model = cls(
            int(np.asarray(arrays["order"])),
            smoothing=str(np.asarray(arrays["smoothing"])),
            discount=None if np.isnan(discount) else discount,
            end_token=bool(np.asarray(arrays["end_token"])),
            floor=float(np.asarray(arrays["floor"])),
            cache_size=cache_size,
        )
        model._check_hyperparameters()
        model.n_words_ = int(np.asarray(arrays["n_words"]))
        model.ngrams_, model.counts_ = [], []
        for m in range(1, model.order + 1):
            rows = np.asarray(arrays[f"ngrams_{m}"], dtype=np.int64)
            counts = np.asarray(arrays[f"counts_{m}"], dtype=np.int64)
            if rows.ndim != 2 or rows.shape[1] != m or counts.shape != (len(rows),):
                raise ValueError(
                    f"ngrams_{m}/counts_{m} have shapes {rows.shape}/"
                    f"{counts.shape}, expected (n, {m})/(n,)"
                )
            if len(rows) and (rows.min() < 0 or rows.max() >= model.n_words_):
                raise ValueError(f"ngrams_{m} ids outside 0..{model.n_words_ - 1}")
            keys = model._keys(rows)
            if np.any(np.diff(keys) <= 0):
                raise ValueError(f"ngrams_{m} must be sorted and unique")
            model.ngrams_.append(rows)
            model.counts_.append(counts)
        model._build()
        return model


def _estimate_discount(counts: NDArray[np.float64]) -> float:
    """Ney's D = n1 / (n1 + 2 n2) from the count-of-counts, clipped to [0.1, 1]."""
    n1 = float(np.count_nonzero(counts == 1))
    n2 = float(np.count_nonzero(counts == 2))
    if n1 == 0 or n2 == 0:
        return 0.5
    return float(np.clip(n1 / (n1 + 2 * n2), 0.1, 1.0))
