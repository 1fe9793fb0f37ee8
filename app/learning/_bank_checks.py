"""Argument checks of `HMMBank`'s methods: each raises ValueError with what was wrong."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

IMPLEMENTATIONS = frozenset({"auto", "compiled", "numpy", "hmmlearn"})


def _check_implementation(implementation: str) -> None:
    if implementation not in IMPLEMENTATIONS:
        raise ValueError(
            f"implementation must be one of {sorted(IMPLEMENTATIONS)} (got {implementation!r})"
        )


def _check_count(value: object, name: str) -> int:
    """A positive int (numpy ints too; not a bool or a float)."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be a positive int (got {value!r})")
    return int(value)


def _check_frames(X: ArrayLike, name: str) -> np.ndarray:
    X = np.asarray(X, dtype=np.float64)
    if X.ndim != 2 or X.shape[0] == 0 or X.shape[1] == 0:
        raise ValueError(f"{name} must have shape (n_frames, n_features) (got {X.shape})")
    bad = ~np.isfinite(X)
    if np.any(bad):
        rows = np.unique(np.nonzero(bad)[0])
        raise ValueError(
            f"{name} has {int(bad.sum())} non-finite values (NaN/inf) in rows {rows[:10].tolist()}"
        )
    return np.ascontiguousarray(X)


def _check_lengths(lengths: ArrayLike, n_frames: int) -> np.ndarray:
    lengths = np.atleast_1d(np.asarray(lengths))
    if lengths.ndim != 1 or lengths.size == 0:
        raise ValueError(f"lengths must be a non-empty 1-D array (got shape {lengths.shape})")
    if not np.issubdtype(lengths.dtype, np.integer):
        as_int = lengths.astype(np.int64)
        if not np.array_equal(as_int, lengths):
            raise ValueError(f"lengths must be integers (got {lengths[:10].tolist()})")
        lengths = as_int
    lengths = lengths.astype(np.int64)
    if np.any(lengths <= 0):
        raise ValueError(f"lengths must be positive (got {lengths[lengths <= 0][:10].tolist()})")
    if int(lengths.sum()) != n_frames:
        raise ValueError(f"lengths sum to {int(lengths.sum())} but X has {n_frames} frames")
    return lengths


def _check_symbols(symbols: ArrayLike, n_sequences: int) -> np.ndarray:
    symbols = np.atleast_1d(np.asarray(symbols))
    if symbols.shape != (n_sequences,):
        raise ValueError(
            f"symbols must have one entry per sequence ({n_sequences}) (got shape {symbols.shape})"
        )
    if not np.issubdtype(symbols.dtype, np.integer):
        raise ValueError(f"symbols must be integers (got dtype {symbols.dtype})")
    if np.any(symbols < 0):
        raise ValueError(f"symbols must be >= 0 (got {np.unique(symbols[symbols < 0]).tolist()})")
    present = np.zeros(int(symbols.max()) + 1, dtype=bool)
    present[symbols] = True
    if not np.all(present):
        raise ValueError(
            f"symbols must cover 0..{present.size - 1}; no sequence has symbols "
            f"{np.flatnonzero(~present)[:10].tolist()}"
        )
    return symbols.astype(np.int64)


def _check_distributions(a: np.ndarray, name: str) -> None:
    if not np.all(np.isfinite(a)) or np.any(a < 0):
        raise ValueError(f"{name} must be finite and >= 0 (smallest {np.nanmin(a)!r})")
    sums = a.sum(axis=-1)
    if not np.allclose(sums, 1.0):
        bad = np.argwhere(~np.isclose(sums, 1.0))[:5]
        raise ValueError(
            f"{name} rows must sum to 1 (got sums {[float(sums[tuple(i)]) for i in bad]} at "
            f"{bad.tolist()})"
        )
