"""Which training segments of a probable symbol the motion is closest to.

A symbol is what the grouping could tell apart from the crowd's words and the motion tests. With a
small crowd it may hold segments of motions that differ (one "kicks", one "runs", one "punches",
said for one segment each): the symbol's posterior then says which group the motion belongs to,
not which of its segments it resembles, and its meanings share the mass evenly.

:class:`WithinSymbolNeighbours` spreads each symbol's posterior over its own training segments:

    P(segment j | motion) = P(l | motion) * w_j,   w_j ~ density_j(motion) ** (1 / T),

where ``l`` is j's symbol and ``density_j`` a kernel centred on j's descriptor with the
descriptor model's metric (its standardisation, its within-symbol variance and its Student-t
tails); the ``w_j`` of a symbol sum to 1. ``T`` is chosen from the data (:func:`fit_temperature`):
the one under which each training segment's own meanings are best predicted by the other
recording groups' segments of its symbol. Where near segments of a symbol say the same things, T
is small and a merged symbol's meanings follow the motion; where they do not (one motion, worded
differently by each crowd), T is infinite and every segment of the symbol weighs the same, which
is the symbol's own evidence.

A motion the recognisers put in the wrong symbol cannot reach its right meaning that way, and
with a small crowd that is common: the recognisers learn a dozen actions from two or three
performances each. :meth:`WithinSymbolNeighbours.vote` is a third opinion on the symbol, a
k-nearest-neighbour vote: the ``NEAREST_ANYWHERE`` training segments closest to the motion,
whatever their symbol, weighed by the same kernel (T = 1). :func:`blend` moves
``anywhere_share`` of the recognisers' posterior to it; the share is chosen from
``ANYWHERE_SHARES`` by the held-out folds that calibrate the probabilities (0 where the
recognisers do better, as with a large crowd; docs/accuracy.md, item 10).

Pure numpy; no web or database imports.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from numpy.typing import NDArray

from app.learning.meanings import top_indices
from app.learning.recognition import DescriptorModel

Meaning = tuple[str, ...]


class WithinSymbolNeighbours:
    """Per training segment: its symbol and its standardised descriptor (module docstring).

    Parameters
    ----------
    descriptors : (n_segments, n_descriptors) raw segment descriptors of the training segments
    symbols : (n_segments,) each segment's symbol
    model : the fitted descriptor model whose metric the kernel uses
    temperature : T above (``inf``: every segment of a symbol weighs the same)
    """

    def __init__(
        self,
        descriptors: NDArray[np.float64],
        symbols: NDArray[np.int64],
        model: DescriptorModel,
        temperature: float,
    ) -> None:
        if not temperature > 0:
            raise ValueError(f"temperature must be > 0 (got {temperature!r})")
        descriptors = np.asarray(descriptors, dtype=float)
        symbols = np.asarray(symbols, dtype=np.int64)
        if descriptors.ndim != 2 or len(descriptors) != len(symbols):
            raise ValueError(
                f"need descriptors (n, d) and n symbols (got {descriptors.shape}, {symbols.shape})"
            )
        self.mean = np.asarray(model.mean_, dtype=float)
        self.scale = np.asarray(model.scale_, dtype=float)
        self.z = (descriptors - self.mean) / self.scale
        self.symbols = symbols
        self.variance = np.asarray(model.variance_, dtype=float)
        self.nu = float(model.nu)
        self.temperature = float(temperature)
        self.members = _members(symbols)
        # The share of the posterior `blend` gives the nearest segments' `vote` (fit chooses it).
        self.anywhere_share = 0.0

    def posterior(
        self,
        symbol_posterior: NDArray[np.float64],
        descriptor: NDArray[np.float64],
        n_top: int,
    ) -> NDArray[np.float64]:
        """P(segment | motion), shape (n_segments,): the ``n_top`` most probable symbols' mass
        spread over their segments (the other segments get 0)."""
        out = np.zeros(len(self.symbols))
        query = (np.asarray(descriptor, dtype=float) - self.mean) / self.scale
        for symbol in top_indices(symbol_posterior, n_top).tolist():
            members = self.members[symbol]
            mass = float(symbol_posterior[symbol])
            if mass <= 0.0 or not len(members):
                continue
            log_density = _log_kernel(query[None], self.z[members], self.variance, self.nu)[0]
            out[members] = mass * _weights(log_density, self.temperature)
        return out

    def anywhere(self, descriptor: NDArray[np.float64], n_nearest: int) -> NDArray[np.float64]:
        """P(segment | motion) by closeness alone, whatever the segment's symbol, shape
        (n_segments,): the kernel's density (T = 1) normalised over the ``n_nearest`` closest
        segments (the other segments get 0)."""
        out = np.zeros(len(self.symbols))
        if not len(out) or n_nearest < 1:
            return out
        query = (np.asarray(descriptor, dtype=float) - self.mean) / self.scale
        log_density = _log_kernel(query[None], self.z, self.variance, self.nu)[0]
        nearest = top_indices(log_density, n_nearest)
        out[nearest] = _weights(log_density[nearest], 1.0)
        return out

    def vote(self, descriptor: NDArray[np.float64], n_symbols: int) -> NDArray[np.float64]:
        """P(symbol | motion) by the nearest segments' symbols (`anywhere`'s weights summed per
        symbol), shape (n_symbols,)."""
        near = self.anywhere(descriptor, NEAREST_ANYWHERE)
        votes = np.bincount(self.symbols, weights=near, minlength=n_symbols)[:n_symbols]
        return np.asarray(votes, dtype=float)

    def closeness(self, descriptor: NDArray[np.float64], symbol: int) -> float:
        """How close the motion is to ``symbol``'s nearest training segment: minus the
        Student-t distance per descriptor (0 on top of a segment; more negative, farther)."""
        if not 0 <= symbol < len(self.members) or not len(self.members[symbol]):
            return 0.0
        members = self.members[symbol]
        query = (np.asarray(descriptor, dtype=float) - self.mean) / self.scale
        squared = (query - self.z[members]) ** 2 / self.variance
        distance = np.log1p(squared / self.nu).sum(axis=1) / self.z.shape[1]
        return -float(distance.min())

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {
            "mean": self.mean,
            "scale": self.scale,
            "z": self.z,
            "symbols": self.symbols,
            "variance": self.variance,
            "nu": np.array(self.nu),
            "temperature": np.array(self.temperature),
            "anywhere_share": np.array(self.anywhere_share),
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> WithinSymbolNeighbours:
        neighbours = cls.__new__(cls)
        neighbours.mean = np.asarray(arrays["mean"], dtype=float)
        neighbours.scale = np.asarray(arrays["scale"], dtype=float)
        neighbours.z = np.asarray(arrays["z"], dtype=float)
        neighbours.symbols = np.asarray(arrays["symbols"], dtype=np.int64)
        neighbours.variance = np.asarray(arrays["variance"], dtype=float)
        neighbours.nu = float(arrays["nu"])
        neighbours.temperature = float(arrays["temperature"])
        # Models saved before the vote existed were calibrated without it.
        neighbours.anywhere_share = float(arrays.get("anywhere_share", 0.0))
        neighbours.members = _members(neighbours.symbols)
        return neighbours


def blend(
    posterior: NDArray[np.float64], vote: NDArray[np.float64], share: float
) -> NDArray[np.float64]:
    """The recognisers' ``posterior`` with ``share`` of its mass moved to the nearest
    segments' ``vote`` (not moved when the vote has no mass: `among_scored`)."""
    if share <= 0.0 or not vote.sum() > 0.0:
        return posterior
    blended: NDArray[np.float64] = (1.0 - share) * posterior + share * vote
    return blended


def among_scored(vote: NDArray[np.float64], scores: NDArray[np.float64]) -> NDArray[np.float64]:
    """The ``vote`` renormalised over the symbols the recognisers scored (finite ``scores``;
    a large bank's prefilter leaves the others out), so that it cannot bring back a symbol
    the prefilter ruled out; all zero when none of them has a vote. With every symbol scored
    (no prefilter) the vote is returned as it is."""
    scored = np.isfinite(scores)
    if scored.all():
        return vote
    kept = np.where(scored, vote, 0.0)
    total = float(kept.sum())
    return kept / total if total > 0.0 else kept


def lead_rows(row_symbol: NDArray[np.int64], weights: NDArray[np.float64]) -> set[int]:
    """The rows (segments) of the symbol whose rows weigh most: the rows whose crowd chooses
    describe's first meaning."""
    top = int(np.argmax(np.bincount(row_symbol, weights=weights)))
    return set(np.flatnonzero(row_symbol == top).tolist())


def _members(symbols: NDArray[np.int64]) -> list[NDArray[np.int64]]:
    """Per symbol, the indices of its segments (one sort: banks have 15,000 symbols)."""
    n_symbols = int(symbols.max()) + 1 if len(symbols) else 0
    order = np.argsort(symbols, kind="stable")
    bounds = np.searchsorted(symbols[order], np.arange(n_symbols + 1))
    return [order[bounds[s] : bounds[s + 1]] for s in range(n_symbols)]


def _log_kernel(
    queries: NDArray[np.float64],
    centres: NDArray[np.float64],
    variance: NDArray[np.float64],
    nu: float,
) -> NDArray[np.float64]:
    """Student-t log-density (up to a constant) of each query around each centre, (q, c)."""
    squared = (queries[:, None, :] - centres[None, :, :]) ** 2 / variance
    log_density: NDArray[np.float64] = -0.5 * (nu + 1.0) * np.log1p(squared / nu).sum(axis=2)
    return log_density


def _weights(log_density: NDArray[np.float64], temperature: float) -> NDArray[np.float64]:
    """density ** (1 / T) normalised over the last axis; even weights when T is infinite."""
    if not np.isfinite(temperature):
        return np.full(log_density.shape, 1.0 / log_density.shape[-1])
    scaled = log_density / temperature
    scaled = np.exp(scaled - scaled.max(axis=-1, keepdims=True))
    weights: NDArray[np.float64] = scaled / scaled.sum(axis=-1, keepdims=True)
    return weights


# How many of the closest segments of any symbol vote: a few, as a k-nearest-neighbour vote
# takes (the kernel's weights fall fast, so the nearest two or three decide).
NEAREST_ANYWHERE = 10
# The shares of the posterior the vote may get; the held-out folds choose one (ties: the
# smaller). Not 1: a vote alone gives a symbol no near segment holds no chance at all.
ANYWHERE_SHARES = (0.0, 0.25, 0.5, 0.75)

TEMPERATURES = (0.5, 1.0, 2.0, 4.0, 8.0, 16.0, 32.0, float("inf"))
# Per symbol, at most this many held-out segments score a temperature (keeps the fit quick on
# banks of symbols with thousands of segments).
_MAX_SCORED = 300
# Predicted word shares are kept this far from 0 and 1 (the log of 0 is no score).
_FLOOR = 1e-3


def fit_temperature(
    descriptors: NDArray[np.float64],
    symbols: NDArray[np.int64],
    groups: Sequence[str],
    meanings: Sequence[Mapping[Meaning, float]],
    model: DescriptorModel,
    temperatures: Sequence[float] = TEMPERATURES,
) -> float:
    """The T (of ``temperatures``) whose answers the other groups' crowds agree with most.

    Each training segment is held out with its recording group (``groups``: session or clip,
    so T is judged on motions from elsewhere, as describe meets them). The other groups'
    segments of its symbol, weighed by T, choose the meaning describe would put first; it
    scores the share of that meaning's words (stems) that the held-out segment's own crowd
    used (``meanings``: per segment, the share of its sentences saying each meaning). Words,
    not whole meanings: one annotator's wording is too rare to be matched exactly. On a tie
    the flatter weights win. ``inf`` (even weights) when no symbol has segments from two
    groups.
    """
    z = (np.asarray(descriptors, dtype=float) - model.mean_) / model.scale_
    variance = np.asarray(model.variance_, dtype=float)
    group_ids = np.unique(np.asarray(groups), return_inverse=True)[1]
    totals = np.zeros(len(temperatures))
    scored = 0
    for members in _members(np.asarray(symbols, dtype=np.int64)):
        if len(np.unique(group_ids[members])) < 2:
            continue
        keys = sorted({key for i in members.tolist() for key in meanings[i]})
        column = {key: c for c, key in enumerate(keys)}
        said = np.zeros((len(members), len(keys)))  # segment x meaning: share of sentences
        for row, i in enumerate(members.tolist()):
            for key, share in meanings[i].items():
                said[row, column[key]] = share
        # agreement[q, m]: the share of meaning m's words that segment q's crowd used.
        word_use = [_word_use(meanings[i]) for i in members.tolist()]
        agreement = np.array(
            [
                [sum(use.get(w, 0.0) for w in set(key)) / max(len(set(key)), 1) for key in keys]
                for use in word_use
            ]
        )
        queries = np.arange(len(members))[:_MAX_SCORED]
        log_density = _log_kernel(z[members[queries]], z[members], variance, model.nu)
        others = group_ids[members[queries]][:, None] != group_ids[members][None, :]
        keep = others.any(axis=1)
        log_density, others, queries = log_density[keep], others[keep], queries[keep]
        log_density = np.where(others, log_density, -np.inf)
        lengths = np.array([len(key) for key in keys])
        for t, temperature in enumerate(temperatures):
            if np.isfinite(temperature):
                weights = _weights(log_density, temperature)
            else:
                weights = others / others.sum(axis=1, keepdims=True)
            scores = weights @ said
            # describe's first: the highest score, the shorter meaning on a tie
            chosen = np.lexsort((lengths[None, :].repeat(len(scores), 0), -scores), axis=1)[:, 0]
            totals[t] += float(agreement[queries, chosen].sum())
        scored += len(queries)
    if not scored:
        return float("inf")
    best = max(
        range(len(temperatures)), key=lambda t: (round(float(totals[t]), 9), temperatures[t])
    )
    return float(temperatures[best])


def _word_use(meanings: Mapping[Meaning, float]) -> dict[str, float]:
    """The share of a segment's sentences that use each word of their meanings."""
    use: dict[str, float] = {}
    for key, share in meanings.items():
        for word in set(key):
            use[word] = use.get(word, 0.0) + share
    return use
