"""The motion language module: P(word | symbol) through latent states, fit by EM.

Takano (2015), eqs. (16)-(17). With counts n(l, w) of word w in the sentences attached to the
segments of motion symbol l,

    P(w | l) = sum_s P(w | s) P(s | l)

    E-step (16):  P(s | l, w) = P(w | s) P(s | l) / sum_s' P(w | s') P(s' | l)
    M-step (17):  P(w | s) ∝ sum_l n(l, w) P(s | l, w),   P(s | l) ∝ sum_w n(l, w) P(s | l, w)

and the log-likelihood L = sum_{l, w} n(l, w) log sum_s P(w | s) P(s | l) never decreases.

Implementation: the E- and M-steps are fused over the nonzero counts only. With
Q(l, w) = sum_s P(s | l) P(w | s) and R(l, w) = n(l, w) / Q(l, w) (a sparse matrix),

    sum_l n(l, w) P(s | l, w) = P(w | s) [P(s | .)^T R](s, w)
    sum_w n(l, w) P(s | l, w) = P(s | l) [R P(w | .)^T](l, s)

so an iteration costs O(nnz(n) * n_latent) time and never forms the (n_symbols, n_latent,
n_words) posterior.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

if TYPE_CHECKING:
    import scipy.sparse as sp

log = logging.getLogger(__name__)

# Entries per chunk when evaluating Q at the nonzero counts: bounds the (chunk, n_latent)
# temporaries to about 32 MB.
_CHUNK_ELEMENTS = 1 << 22


def count_words(
    symbols: ArrayLike, sentences: Sequence[Sequence[int]], n_symbols: int, n_words: int
) -> NDArray[np.float64]:
    """Count n(symbol, word) from sentences attached to segments.

    Parameters
    ----------
    symbols : array-like of int, shape (n_sentences,)
        The symbol of the segment each sentence describes.
    sentences : sequence of int sequences, length n_sentences
        Word ids (see :class:`app.learning.text.Vocabulary`).
    n_symbols, n_words : int

    Returns
    -------
    counts : array, shape (n_symbols, n_words)
    """
    symbols = np.asarray(symbols, dtype=np.int64).reshape(-1)
    if len(symbols) != len(sentences):
        raise ValueError(f"got {len(symbols)} symbols for {len(sentences)} sentences")
    if len(symbols) and (symbols.min() < 0 or symbols.max() >= n_symbols):
        raise ValueError(
            f"symbols must lie in 0..{n_symbols - 1}, got range {symbols.min()}..{symbols.max()}"
        )
    lengths = np.fromiter((len(s) for s in sentences), dtype=np.int64, count=len(sentences))
    words = (
        np.concatenate([np.asarray(s, dtype=np.int64) for s in sentences])
        if lengths.sum()
        else np.zeros(0, dtype=np.int64)
    )
    if len(words) and (words.min() < 0 or words.max() >= n_words):
        raise ValueError(
            f"word ids must lie in 0..{n_words - 1}, got range {words.min()}..{words.max()}"
        )
    counts = np.zeros((n_symbols, n_words))
    np.add.at(counts, (np.repeat(symbols, lengths), words), 1.0)
    return counts


def _check_stochastic(name: str, p: NDArray[np.float64], shape: tuple[int, int]) -> None:
    if p.shape != shape:
        raise ValueError(f"{name} must have shape {shape}, got {p.shape}")
    if not np.all(np.isfinite(p)) or p.min() < 0:
        raise ValueError(f"{name} must be finite and non-negative")
    sums = p.sum(axis=1)
    if not np.allclose(sums, 1.0, atol=1e-8):
        raise ValueError(f"{name} rows must sum to 1 (got row sums of {sums[:10]})")


class MotionLanguageModel:
    """P(word | symbol) = sum_s P(word | s) P(s | symbol), fit by EM (Takano 2015, eqs. 16-17).

    Parameters
    ----------
    n_latent : int
        Number of latent states s.
    n_iter : int
        Maximum number of EM iterations.
    tol : float
        Stop when the log-likelihood per counted word improves by less than this.
    smoothing : float
        Additive (Lidstone) smoothing of P(w | s), applied once after EM: with the expected
        number of words N_s = sum_l n(l) P(s | l) emitted from state s,
        P(w | s) <- (N_s P(w | s) + smoothing) / (N_s + smoothing * n_words).
        0 keeps the EM estimate, where words never counted have probability 0 (log -inf).
        Smoothing reaches every column, the special-token columns included.
    random_state : int or numpy.random.Generator
        Seeds the random initial parameters.

    Attributes
    ----------
    p_latent_given_symbol_ : array, shape (n_symbols, n_latent)
        P(s | l). Symbols without counts get the corpus-average latent distribution.
    p_word_given_latent_ : array, shape (n_latent, n_words)
        P(w | s), smoothed if ``smoothing > 0``.
    log_likelihoods_ : array, shape (n_iter_run,)
        L before each M-step; non-decreasing.
    n_iter_ : int
    converged_ : bool
    """

    def __init__(
        self,
        n_latent: int = 10,
        *,
        n_iter: int = 200,
        tol: float = 1e-6,
        smoothing: float = 0.0,
        random_state: int | np.random.Generator = 0,
    ) -> None:
        self.n_latent = n_latent
        self.n_iter = n_iter
        self.tol = tol
        self.smoothing = smoothing
        self.random_state = random_state

    # ------------------------------------------------------------------ fitting
    def _check_hyperparameters(self) -> None:
        if int(self.n_latent) != self.n_latent or self.n_latent < 1:
            raise ValueError(f"n_latent must be a positive integer, got {self.n_latent!r}")
        if self.n_iter < 1:
            raise ValueError(f"n_iter must be >= 1, got {self.n_iter}")
        if not self.tol >= 0:
            raise ValueError(f"tol must be >= 0, got {self.tol}")
        if not self.smoothing >= 0:
            raise ValueError(f"smoothing must be >= 0, got {self.smoothing}")

    def fit(
        self,
        counts: ArrayLike | sp.spmatrix | sp.sparray,
        *,
        init: tuple[ArrayLike, ArrayLike] | None = None,
    ) -> MotionLanguageModel:
        """Fit P(s | l) and P(w | s) to word counts by EM.

        Parameters
        ----------
        counts : array or scipy sparse matrix, shape (n_symbols, n_words)
            n(l, w) >= 0; non-integer (e.g. posterior-weighted) counts are fine.
        init : (p_latent_given_symbol, p_word_given_latent), optional
            Initial parameters, shapes (n_symbols, n_latent) and (n_latent, n_words), rows summing
            to 1. Default: P(s | l) ~ Dirichlet(1) and P(w | s) ∝ corpus frequency of w times
            Uniform(0.5, 1.5), drawn from ``random_state``.
        """
        self._check_hyperparameters()
        import scipy.sparse as sp  # only fitting and scoring counts need it

        coo = sp.coo_array(counts, dtype=np.float64)
        if coo.ndim != 2:
            raise ValueError(f"counts must be 2-D (n_symbols, n_words), got shape {coo.shape}")
        coo.sum_duplicates()
        keep = coo.data != 0
        rows, cols, vals = (
            coo.row[keep].astype(np.intp),
            coo.col[keep].astype(np.intp),
            coo.data[keep],
        )
        if not np.all(np.isfinite(vals)) or (len(vals) and vals.min() < 0):
            bad = vals[~np.isfinite(vals) | (vals < 0)][:5]
            raise ValueError(f"counts must be finite and non-negative, got {bad}")
        n_symbols, n_words = coo.shape
        n_latent = int(self.n_latent)
        total = float(vals.sum())
        if total <= 0:
            raise ValueError(
                f"counts must contain at least one word, got shape {coo.shape} of zeros"
            )

        rng = np.random.default_rng(self.random_state)
        if init is None:
            p_ls = rng.dirichlet(np.ones(n_latent), size=n_symbols)
            word_freq = np.bincount(cols, weights=vals, minlength=n_words) / total
            p_wl = word_freq[None, :] * rng.uniform(0.5, 1.5, size=(n_latent, n_words))
            p_wl /= p_wl.sum(axis=1, keepdims=True)
        else:
            p_ls = np.array(init[0], dtype=np.float64)
            p_wl = np.array(init[1], dtype=np.float64)
            _check_stochastic("init p_latent_given_symbol", p_ls, (n_symbols, n_latent))
            _check_stochastic("init p_word_given_latent", p_wl, (n_latent, n_words))

        row_total = np.bincount(rows, weights=vals, minlength=n_symbols)
        empty_rows = row_total == 0
        if empty_rows.any():
            log.info(
                "%d of %d symbols have no words; they get the corpus-average P(s)",
                int(empty_rows.sum()),
                n_symbols,
            )

        log_likelihoods: list[float] = []
        converged = False
        for _ in range(self.n_iter):
            q = self._mixture_at(p_ls, p_wl, rows, cols)
            if np.any(q <= 0):
                raise ValueError(
                    "a counted word has zero probability under the initial "
                    "parameters; give it positive P(w | s) in init"
                )
            log_likelihoods.append(float(vals @ np.log(q)))
            ratio = sp.csr_array((vals / q, (rows, cols)), shape=(n_symbols, n_words))
            # Fused E/M-step (module docstring): expected counts of (l, s) and (s, w).
            exp_ls = p_ls * (ratio @ p_wl.T)
            exp_wl = p_wl * (ratio.T @ p_ls).T
            p_ls = _normalise_rows(exp_ls, fallback=p_ls)
            p_wl = _normalise_rows(exp_wl, fallback=p_wl)
            if (
                len(log_likelihoods) > 1
                and log_likelihoods[-1] - log_likelihoods[-2] < self.tol * total
            ):
                converged = True
                break

        # Symbols without words do not constrain P(s | l); give them the average.
        prior = row_total @ p_ls / total
        p_ls[empty_rows] = prior
        if self.smoothing > 0:
            n_from_state = row_total @ p_ls
            p_wl = (n_from_state[:, None] * p_wl + self.smoothing) / (
                n_from_state[:, None] + self.smoothing * n_words
            )

        self.p_latent_given_symbol_ = p_ls
        self.p_word_given_latent_ = p_wl
        self.log_likelihoods_ = np.asarray(log_likelihoods)
        self.n_iter_ = len(log_likelihoods)
        self.converged_ = converged
        self.n_symbols_, self.n_words_ = n_symbols, n_words
        log.debug(
            "EM: %d iterations, L = %.6g, converged=%s",
            self.n_iter_,
            log_likelihoods[-1],
            converged,
        )
        return self

    @staticmethod
    def _mixture_at(
        p_ls: NDArray[np.float64],
        p_wl: NDArray[np.float64],
        rows: NDArray[np.intp],
        cols: NDArray[np.intp],
    ) -> NDArray[np.float64]:
        """Q(l_i, w_i) = sum_s P(s | l_i) P(w_i | s) for each nonzero count, shape (nnz,)."""
        q = np.empty(len(rows))
        p_wl_t = p_wl.T
        step = max(1, _CHUNK_ELEMENTS // p_ls.shape[1])
        for start in range(0, len(rows), step):
            sl = slice(start, start + step)
            q[sl] = np.einsum("ik,ik->i", p_ls[rows[sl]], p_wl_t[cols[sl]])
        return q

    # ------------------------------------------------------------------ use
    def _check_fitted(self) -> None:
        if not hasattr(self, "p_word_given_latent_"):
            raise ValueError("MotionLanguageModel is not fitted; call fit(counts) first")

    def word_given_symbol(self, symbols: ArrayLike | None = None) -> NDArray[np.float64]:
        """P(w | l), shape (n_symbols, n_words), or (len(symbols), n_words) for the rows of
        ``symbols`` only (the whole table is n_symbols x n_words doubles: 600 MB for 15,000
        symbols and 5,000 words); rows sum to 1."""
        self._check_fitted()
        given = self.p_latent_given_symbol_
        if symbols is not None:
            given = given[np.asarray(symbols, dtype=np.int64)]
        return given @ self.p_word_given_latent_

    def log_word_given_symbol(self) -> NDArray[np.float64]:
        """log P(w | l), shape (n_symbols, n_words); -inf where the probability is 0."""
        with np.errstate(divide="ignore"):  # unseen words without smoothing: log 0 = -inf
            return np.log(self.word_given_symbol())

    def log_word_given_mixture(self, weights: ArrayLike) -> NDArray[np.float64]:
        """log sum_l weights[l] P(w | l) for a mixture of symbols, shape (n_words,).

        Parameters
        ----------
        weights : array-like, shape (n_symbols,)
            Non-negative (e.g. the posterior P(l | motion) over symbols); normalised here.
        """
        self._check_fitted()
        weights = np.asarray(weights, dtype=np.float64)
        if weights.shape != (self.n_symbols_,):
            raise ValueError(f"weights must have shape ({self.n_symbols_},), got {weights.shape}")
        if not np.all(np.isfinite(weights)) or weights.min() < 0 or weights.sum() <= 0:
            raise ValueError(
                f"weights must be finite, non-negative and not all 0, got "
                f"min {weights.min()} and sum {weights.sum()}"
            )
        p = (weights / weights.sum()) @ self.p_latent_given_symbol_ @ self.p_word_given_latent_
        with np.errstate(divide="ignore"):  # words with probability 0 under every symbol
            out: NDArray[np.float64] = np.log(p)
        return out

    def log_likelihood(self, counts: ArrayLike | sp.spmatrix | sp.sparray) -> float:
        """L = sum_{l, w} n(l, w) log P(w | l) of (e.g. held-out) counts under the model."""
        self._check_fitted()
        import scipy.sparse as sp  # only fitting and scoring counts need it

        coo = sp.coo_array(counts, dtype=np.float64)
        if coo.shape != (self.n_symbols_, self.n_words_):
            raise ValueError(
                f"counts must have shape {(self.n_symbols_, self.n_words_)}, got {coo.shape}"
            )
        coo.sum_duplicates()
        keep = coo.data != 0
        rows, cols = coo.row[keep].astype(np.intp), coo.col[keep].astype(np.intp)
        q = self._mixture_at(self.p_latent_given_symbol_, self.p_word_given_latent_, rows, cols)
        with np.errstate(divide="ignore"):
            return float(coo.data[keep] @ np.log(q))

    # ------------------------------------------------------------------ persistence
    def to_arrays(self) -> dict[str, NDArray[np.float64]]:
        """The fitted parameters as plain arrays (for ``np.savez``)."""
        self._check_fitted()
        return {
            "p_latent_given_symbol": self.p_latent_given_symbol_,
            "p_word_given_latent": self.p_word_given_latent_,
            "log_likelihoods": self.log_likelihoods_,
        }

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, ArrayLike], **hyper: object) -> MotionLanguageModel:
        """Rebuild a fitted model from :meth:`to_arrays` output; ``hyper`` go to ``__init__``."""
        p_ls = np.array(arrays["p_latent_given_symbol"], dtype=np.float64)
        p_wl = np.array(arrays["p_word_given_latent"], dtype=np.float64)
        if p_ls.ndim != 2 or p_wl.ndim != 2 or p_ls.shape[1] != p_wl.shape[0]:
            raise ValueError(f"inconsistent shapes {p_ls.shape} and {p_wl.shape}")
        _check_stochastic("p_latent_given_symbol", p_ls, p_ls.shape)
        _check_stochastic("p_word_given_latent", p_wl, p_wl.shape)
        hyper.setdefault("n_latent", p_ls.shape[1])
        model = cls(**hyper)  # type: ignore[arg-type]
        if model.n_latent != p_ls.shape[1]:
            raise ValueError(
                f"n_latent={model.n_latent} does not match arrays with "
                f"{p_ls.shape[1]} latent states"
            )
        model.p_latent_given_symbol_ = p_ls
        model.p_word_given_latent_ = p_wl
        model.log_likelihoods_ = np.array(arrays.get("log_likelihoods", []), dtype=np.float64)
        model.n_iter_ = len(model.log_likelihoods_)
        model.converged_ = False
        model.n_symbols_, model.n_words_ = p_ls.shape[0], p_wl.shape[1]
        return model


def _normalise_rows(x: NDArray[np.float64], fallback: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rows of ``x`` scaled to sum 1; rows summing to 0 are taken from ``fallback``."""
    sums = x.sum(axis=1, keepdims=True)
    zero = sums[:, 0] <= 0
    out = x / np.where(zero[:, None], 1.0, sums)
    out[zero] = fallback[zero]
    return out
