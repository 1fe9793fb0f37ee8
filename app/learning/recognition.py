"""Which motion symbol a segment shows: two experts, their fusion, and honest probabilities.

The HMM bank (``hmm_bank``) scores how each symbol's dynamics explain the frames. It is precise
within the performers it was trained on and confidently wrong on a new performer whose pace or
posture differs. The descriptor model (:class:`DescriptorModel`) scores the segment's named
summary (turn, travel, which limb moves: ``app.motion.descriptors``) with one Gaussian per symbol
and a variance shared by all symbols; it sees less detail and is more robust across performers.

:func:`rank_fusion` combines them by their rankings (Borda count: a symbol's ranks under both
experts, summed), so neither expert's scale (the HMM's overconfidence) can overrule the other;
ties go to the descriptor model's score. Probabilities are ``softmax(T * fused)``: a symbol
ranked one place better by one expert is e^T times as likely. ``T = 1`` by default;
:func:`fit_temperature` can fit ``T`` on segments held out during training (``Describer`` with
``calibration_folds``), but folds of the training clips share their sessions, and on new
sessions the fitted ``T`` was overconfident where ``T = 1`` was not (docs/accuracy.md).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from app.learning.meanings import top_indices

RECOGNITIONS = frozenset({"hmm", "descriptor", "fused"})
# Added to the shared variance (standardised units) so that a descriptor constant within every
# symbol does not make any deviation infinitely unlikely.
_VARIANCE_FLOOR = 0.1


class DescriptorModel:
    """One centre per symbol over standardised descriptors, spread shared by all symbols.

    Each descriptor's deviation from a centre is scored with a Student-t of ``nu`` degrees of
    freedom (a Gaussian as ``nu`` grows) and a diagonal scale shared by all symbols: a
    nearest-centroid classifier in a metric learnt from the spread within symbols, well posed
    for symbols of one or two segments and robust to one descriptor gone wrong.
    """

    def __init__(self, nu: float = 1.0) -> None:
        self.nu = nu

    def fit(self, descriptors: NDArray[np.float64], symbols: NDArray[np.int64]) -> DescriptorModel:
        """Learn ``mean_``, ``scale_`` (n_descriptors,), ``centres_`` (n_symbols, n_descriptors)
        and ``variance_`` (n_descriptors,).
        """
        descriptors = np.asarray(descriptors, dtype=float)
        symbols = np.asarray(symbols)
        if descriptors.ndim != 2 or len(descriptors) != len(symbols):
            raise ValueError(
                f"need descriptors (n, d) and n symbols (got {descriptors.shape}, {symbols.shape})"
            )
        n_symbols = int(symbols.max()) + 1
        self.mean_ = descriptors.mean(axis=0)
        scale = descriptors.std(axis=0)
        self.scale_ = np.where(scale > 1e-9, scale, 1.0)
        z = (descriptors - self.mean_) / self.scale_
        self.centres_ = np.zeros((n_symbols, z.shape[1]))
        residuals = np.zeros_like(z)
        for symbol in range(n_symbols):
            members = symbols == symbol
            if not members.any():
                raise ValueError(f"symbol {symbol} has no segment")
            self.centres_[symbol] = z[members].mean(axis=0)
            residuals[members] = z[members] - self.centres_[symbol]
        self.variance_ = residuals.var(axis=0) + _VARIANCE_FLOOR
        return self

    def score(self, descriptor: NDArray[np.float64]) -> NDArray[np.float64]:
        """Log-density (up to a constant) of one descriptor under each symbol, (n_symbols,)."""
        z = (np.asarray(descriptor, dtype=float) - self.mean_) / self.scale_
        squared = ((z - self.centres_) ** 2) / self.variance_
        # Student-t per descriptor (nu degrees of freedom): one descriptor far off (an arm frozen
        # by a bad capture) costs log(1 + d^2 / nu), not d^2 / 2, so it cannot outvote the rest.
        scores: NDArray[np.float64] = (
            -0.5 * (self.nu + 1.0) * np.log1p(squared / self.nu).sum(axis=1)
        )
        return scores

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {
            "nu": np.array(self.nu),
            "mean": self.mean_,
            "scale": self.scale_,
            "centres": self.centres_,
            "variance": self.variance_,
        }

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> DescriptorModel:
        model = cls(float(arrays["nu"]))
        model.mean_, model.scale_ = arrays["mean"], arrays["scale"]
        model.centres_, model.variance_ = arrays["centres"], arrays["variance"]
        return model


def _ranks(scores: NDArray[np.float64]) -> NDArray[np.float64]:
    """0 for the lowest score .. n-1 for the highest (ties by position)."""
    ranks: NDArray[np.float64] = np.argsort(np.argsort(scores, kind="stable")).astype(float)
    return ranks


def rank_fusion(
    hmm_scores: NDArray[np.float64],
    descriptor_scores: NDArray[np.float64],
    *more_scores: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Borda count of the experts' rankings; a tie goes to the stronger preference.

    Each expert's preference is measured in its own spread over the leading candidates (the
    ``_TIE_CANDIDATES`` best Borda counts) and the HMMs' and the descriptor model's are summed:
    an expert that puts one symbol far ahead of the others outweighs one that barely prefers
    another. Leading candidates, not all symbols: the same whether the bank scored every symbol
    or a prefilter's shortlist.

    Every argument has shape (n_symbols,); so does the result (higher is better).
    ``more_scores``: further experts' scores (the MiniRocket expert), ranked like the first two.
    """
    borda: NDArray[np.float64] = _ranks(hmm_scores) + _ranks(descriptor_scores)
    for scores in more_scores:
        borda = borda + _ranks(scores)
    leading = top_indices(borda, _TIE_CANDIDATES)
    strength = _in_own_spread(hmm_scores, leading) + _in_own_spread(descriptor_scores, leading)
    # At most 0.1 either way: a tie-break, never a reordering of Borda counts (1 apart).
    fused: NDArray[np.float64] = borda + 1e-3 * np.clip(strength, -100.0, 100.0)
    return fused


# How many of the best Borda counts set each expert's spread for the tie-break.
_TIE_CANDIDATES = 5


def _in_own_spread(scores: NDArray[np.float64], leading: NDArray[np.intp]) -> NDArray[np.float64]:
    """``scores`` less their mean over ``leading``, in their standard deviation there."""
    spread = float(scores[leading].std())
    standard: NDArray[np.float64] = (scores - scores[leading].mean()) / (
        spread if spread > 0 else 1.0
    )
    return standard


class RocketExpert:
    """The symbol whose training segments look most alike in MiniRocket's embedding.

    Each segment's per-frame features are resampled to ``n_steps`` and transformed by MiniRocket
    (Dempster, Schmidt and Webb, KDD 2021; sktime's ``MiniRocketMultivariate``, the authors'
    code), a representation made for time-series classification: thousands of random
    convolutions and the share of each output above a bias learnt from the training series. A
    symbol scores the cosine similarity of its nearest training segment: no labels beyond the
    symbols, nothing tuned, and well posed for symbols of a single segment.
    """

    def __init__(self, n_steps: int = 64, random_state: int = 0) -> None:
        self.n_steps = n_steps
        self.random_state = random_state

    def fit(
        self, sequences: Sequence[NDArray[np.float64]], symbols: NDArray[np.int64]
    ) -> RocketExpert:
        """Learn the transform's ``parameters_``, the training segments' unit ``embeddings_``
        (n_segments, n_kernels) and their ``symbols_``."""
        # sktime (and numba's compilation of its kernels) only for models that use this expert.
        from sktime.transformations.panel.rocket import MiniRocketMultivariate

        symbols = np.asarray(symbols, dtype=np.int64)
        if len(sequences) != len(symbols) or not len(symbols):
            raise ValueError(f"need one symbol per sequence (got {len(sequences)}, {len(symbols)})")
        series = self._series(sequences)
        rocket = MiniRocketMultivariate(random_state=self.random_state).fit(series)
        self.parameters_ = tuple(np.asarray(p) for p in rocket.parameters)
        # float32: 9,996 features a segment, 40 kB each in the model file (float64 twice that).
        self.embeddings_ = self._embed(series).astype(np.float32)
        self.symbols_ = symbols
        self.n_symbols_ = int(symbols.max()) + 1
        return self

    def _series(self, sequences: Sequence[NDArray[np.float64]]) -> NDArray[np.float32]:
        from app.learning.retrieval import resample

        return np.stack([resample(s, self.n_steps) for s in sequences]).astype(np.float32)

    def _embed(self, series: NDArray[np.float32]) -> NDArray[np.float64]:
        # The fitted transform's kernel, called on the stored parameters: a saved model needs
        # only arrays, never a pickled transformer.
        from sktime.transformations.panel.rocket._minirocket_multi_numba import _transform_multi

        transformed = np.asarray(_transform_multi(series, self.parameters_), dtype=float)
        norms = np.linalg.norm(transformed, axis=1, keepdims=True)
        unit: NDArray[np.float64] = transformed / np.where(norms > 0, norms, 1.0)
        return unit

    def score(self, features: NDArray[np.float64]) -> NDArray[np.float64]:
        """Per symbol, the cosine similarity of its nearest training segment, (n_symbols,)."""
        similarity = self.embeddings_ @ self._embed(self._series([features]))[0]
        scores = np.full(self.n_symbols_, -np.inf)
        np.maximum.at(scores, self.symbols_, similarity)
        return scores

    def to_arrays(self) -> dict[str, np.ndarray]:
        arrays = {f"parameter{i}": p for i, p in enumerate(self.parameters_)}
        arrays.update(
            n_steps=np.array(self.n_steps), embeddings=self.embeddings_, symbols=self.symbols_
        )
        return arrays

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> RocketExpert:
        expert = cls(int(arrays["n_steps"]))
        n_parameters = sum(1 for k in arrays if k.startswith("parameter"))
        expert.parameters_ = tuple(arrays[f"parameter{i}"] for i in range(n_parameters))
        expert.embeddings_, expert.symbols_ = arrays["embeddings"], arrays["symbols"]
        expert.n_symbols_ = int(expert.symbols_.max()) + 1
        return expert


def _logsumexp(values: NDArray[np.float64]) -> float:
    top = float(values.max())
    return top + float(np.log(np.exp(values - top).sum()))


def softmax(scores: NDArray[np.float64], temperature: float) -> NDArray[np.float64]:
    scaled = temperature * (scores - scores.max())
    result: NDArray[np.float64] = np.exp(scaled - _logsumexp(scaled))
    return result


def fit_temperature(
    scores: Sequence[NDArray[np.float64]], truth: Sequence[int], *, bounds: tuple[float, float]
) -> float:
    """The ``T`` maximising the held-out log-likelihood of the true symbols under softmax(T s).

    Parameters
    ----------
    scores : per held-out segment, its score vector (lengths may differ between folds)
    truth : per held-out segment, the index of its true symbol in its score vector
    bounds : search interval for T (a temperature of 0 means "always unsure")
    """
    from scipy.optimize import minimize_scalar

    if not scores or len(scores) != len(truth):
        raise ValueError(f"need matching, non-empty scores and truth ({len(scores)}, {len(truth)})")

    def negative_log_likelihood(temperature: float) -> float:
        total = 0.0
        for s, y in zip(scores, truth, strict=True):
            scaled = temperature * (s - s.max())
            total -= float(scaled[y]) - _logsumexp(scaled)
        return total / len(scores)

    result = minimize_scalar(negative_log_likelihood, bounds=bounds, method="bounded")
    return float(result.x)
