"""What the HMM bank and its hmmlearn fitting code share: a fitted symbol, and where EM starts.

Plain numpy: the bank (``hmm_bank``) reads these without importing hmmlearn, and the fitting
code (``_hmm_fit``, imported only when fitting) builds on them; neither imports the other back.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

# A state whose summed posterior falls below this keeps its previous parameters in the M-step
# (hmmlearn would divide by ~0); it carries no weight in the EM objective, so EM stays monotone.
_EMPTY_STATE_MASS = 1e-10


@dataclass(frozen=True)
class _SymbolFit:
    startprob: np.ndarray  # (n,)
    transmat: np.ndarray  # (n, n)
    means: np.ndarray  # (n, n_features)
    covars: np.ndarray  # (n, n_features)
    history: np.ndarray  # (n_iter_run,)
    seconds: float

    @classmethod
    def reused(cls, parameters: Mapping[str, ArrayLike], n: int) -> _SymbolFit:
        """A fit taken over from an earlier bank (no EM history, no fit time)."""
        arrays = {
            name: np.array(parameters[name], dtype=np.float64)
            for name in ("startprob", "transmat", "means", "covars")
        }
        if arrays["startprob"].shape != (n,) or arrays["transmat"].shape != (n, n):
            raise ValueError(
                f"reused parameters have {arrays['startprob'].shape} start probabilities and "
                f"{arrays['transmat'].shape} transitions; the symbol uses {n} states"
            )
        return cls(history=np.empty(0), seconds=0.0, **arrays)

    def parameters(self) -> dict[str, np.ndarray]:
        """The fitted arrays, as `reused` takes them (an entry of a fit cache)."""
        return {
            "startprob": self.startprob,
            "transmat": self.transmat,
            "means": self.means,
            "covars": self.covars,
        }


def _initial_parameters(
    X: np.ndarray, lengths: np.ndarray, n: int, topology: str, min_covar: float, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Start values: state j gets the j-th of n equal time chunks of every sequence.

    Returns startprob (n,), transmat (n, n), means (n, n_features), covars (n, n_features).
    """
    n_features = X.shape[1]
    sums = np.zeros((n, n_features))
    squares = np.zeros((n, n_features))
    counts = np.zeros(n)
    offset = 0
    for length in lengths:
        edges = _chunk_edges(int(length), n) + offset
        for j in range(n):
            chunk = X[edges[j] : edges[j + 1]]
            sums[j] += chunk.sum(axis=0)
            squares[j] += (chunk**2).sum(axis=0)
            counts[j] += chunk.shape[0]
        offset += length
    global_mean, global_var = X.mean(axis=0), X.var(axis=0)
    means = np.empty((n, n_features))
    covars = np.empty((n, n_features))
    rng = np.random.default_rng(seed)
    for j in range(n):
        if counts[j] >= 1:
            means[j] = sums[j] / counts[j]
        else:  # no frame fell in this chunk: a draw near the global mean
            means[j] = global_mean + 0.1 * np.sqrt(global_var) * rng.standard_normal(n_features)
        if counts[j] >= 2:
            covars[j] = squares[j] / counts[j] - means[j] ** 2
        else:
            covars[j] = global_var
    np.maximum(covars, min_covar, out=covars)

    # Self-loop matching the mean chunk duration d (expected stay 1 / (1 - a) = d).
    duration = float(np.mean(lengths)) / n
    stay = float(np.clip(1.0 - 1.0 / max(duration, 1.0), 0.1, 0.95))
    if topology in ("left-to-right", "left-to-right-skip"):
        startprob = np.zeros(n)
        startprob[0] = 1.0
        transmat = np.diag(np.full(n, stay))
        transmat[np.arange(n - 1), np.arange(1, n)] = 1.0 - stay
        if topology == "left-to-right-skip" and n > 2:
            # A third of the way on may skip a state (a fast or partly missed performance).
            skip = np.arange(n - 2)
            transmat[skip, skip + 1] = 2.0 * (1.0 - stay) / 3.0
            transmat[skip, skip + 2] = (1.0 - stay) / 3.0
        transmat[n - 1, n - 1] = 1.0
    else:
        startprob = np.full(n, 1.0 / n)
        off = (1.0 - stay) / (n - 1) if n > 1 else 0.0
        transmat = np.full((n, n), off)
        np.fill_diagonal(transmat, stay if n > 1 else 1.0)
    return startprob, transmat, means, covars


def _chunk_edges(length: int, n: int) -> np.ndarray:
    """Frame edges of n equal time chunks of a sequence, shape (n + 1,)."""
    return np.round(np.linspace(0, length, n + 1)).astype(np.int64)


def _has_empty_chunk(lengths: np.ndarray, n: int) -> bool:
    """Whether some state's chunk gets no frame of any sequence (its start mean is random)."""
    counts = np.zeros(n, dtype=np.int64)
    for length in lengths:
        counts += np.diff(_chunk_edges(int(length), n))
    return bool(np.any(counts == 0))
