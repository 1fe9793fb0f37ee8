"""Builders for the HMM bank tests: random valid banks and sequences with known symbols."""

from __future__ import annotations

import numpy as np

from app.learning.hmm_bank import HMMBank


def random_bank(
    rng: np.random.Generator,
    n_symbols: int,
    n_states: int,
    n_features: int,
    *,
    topology: str = "left-to-right",
) -> HMMBank:
    """A bank with random but valid parameters."""
    if topology == "left-to-right":
        startprob = np.zeros((n_symbols, n_states))
        startprob[:, 0] = 1.0
        stay = rng.uniform(0.5, 0.95, size=(n_symbols, n_states))
        stay[:, -1] = 1.0
        transmat = np.zeros((n_symbols, n_states, n_states))
        idx = np.arange(n_states)
        transmat[:, idx, idx] = stay
        transmat[:, idx[:-1], idx[1:]] = 1.0 - stay[:, :-1]
    else:
        startprob = rng.dirichlet(np.ones(n_states), size=n_symbols)
        transmat = rng.dirichlet(np.ones(n_states), size=(n_symbols, n_states))
    arrays = {
        "startprob": startprob,
        "transmat": transmat,
        "means": rng.standard_normal((n_symbols, n_states, n_features)),
        "covars": rng.uniform(0.2, 1.5, size=(n_symbols, n_states, n_features)),
    }
    return HMMBank.from_arrays(arrays)


def synthetic_sequences(
    rng: np.random.Generator, lengths_per_symbol: list[list[int]], n_features: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each symbol walks through its own 4 prototype poses in order, with noise."""
    parts, lengths, symbols = [], [], []
    for k, symbol_lengths in enumerate(lengths_per_symbol):
        poses = 2.0 * rng.standard_normal((4, n_features))
        for n in symbol_lengths:
            phase = np.minimum(np.arange(n) * 4 // n, 3)
            parts.append(poses[phase] + 0.4 * rng.standard_normal((n, n_features)))
            lengths.append(n)
            symbols.append(k)
    return np.concatenate(parts), np.array(lengths), np.array(symbols)
