"""Feature normalisation ahead of the HMMs: whitened PCA (optionally after removing each
sequence's mean), or a discriminant projection learnt from the motion symbols.

One HMM fitted to one clip memorises the performer's posture of that session. Removing each
sequence's mean pose keeps what moves, and a few whitened principal directions keep the
HMMs' diagonal Gaussians well conditioned with little data.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


class PoseNormaliser:
    """Standardise features, optionally centring each sequence and projecting on whitened PCA.

    Parameters
    ----------
    remove_sequence_mean : subtract every sequence's own mean frame first
    n_components : number of PCA dimensions kept; None keeps all standardised dimensions
    """

    def __init__(self, remove_sequence_mean: bool = True, n_components: int | None = 12) -> None:
        self.remove_sequence_mean = remove_sequence_mean
        self.n_components = n_components

    def _centre(self, sequences: Sequence[np.ndarray]) -> list[np.ndarray]:
        if not self.remove_sequence_mean:
            return [np.asarray(s, dtype=float) for s in sequences]
        return [s - s.mean(axis=0, keepdims=True) for s in sequences]

    def fit(self, sequences: Sequence[np.ndarray]) -> PoseNormaliser:
        """Learn ``mean_`` (n_features,), ``projection_`` (n_features, n_out)."""
        frames = np.concatenate(self._centre(sequences))
        if len(frames) < 2:
            raise ValueError(f"need at least 2 frames to fit the normaliser (got {len(frames)})")
        self.mean_ = frames.mean(axis=0)
        scale = frames.std(axis=0)
        scale = np.where(scale > 1e-8, scale, 1.0)
        standard = (frames - self.mean_) / scale
        if self.n_components is None:
            self.projection_ = np.diag(1.0 / scale)
            return self
        n_out = min(self.n_components, standard.shape[1], len(frames) - 1)
        _, singular, vt = np.linalg.svd(standard, full_matrices=False)
        std_out = singular[:n_out] / np.sqrt(len(frames) - 1)
        std_out = np.where(std_out > 1e-8, std_out, 1.0)
        # x -> ((x - mean) / scale) @ V_k / sigma_k: unit variance in every kept direction.
        self.projection_ = (vt[:n_out].T / scale[:, None]) / std_out[None, :]
        return self

    def transform(self, sequence: np.ndarray) -> np.ndarray:
        """Normalise one sequence, shape (n_frames, n_features) -> (n_frames, n_out)."""
        (centred,) = self._centre([sequence])
        projected: np.ndarray = (centred - self.mean_) @ self.projection_
        return projected

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {"mean": self.mean_, "projection": self.projection_}

    @classmethod
    def from_arrays(
        cls, arrays: dict[str, np.ndarray], *, remove_sequence_mean: bool, n_components: int | None
    ) -> PoseNormaliser:
        normaliser = cls(remove_sequence_mean, n_components)
        normaliser.mean_ = arrays["mean"]
        normaliser.projection_ = arrays["projection"]
        return normaliser


class DiscriminantProjection:
    """Standardise, then project on the directions that tell motion symbols apart (LDA).

    Whitened PCA keeps the directions that vary most, which across performers is mostly
    posture and style. Linear discriminant analysis keeps the directions along which the symbols'
    frames differ most relative to how they vary within a symbol (``S_b v = lambda S_w v``), so
    the HMMs model what the crowd's words distinguish. ``S_w`` is shrunk towards its mean
    eigenvalue (``shrinkage``) so that rare symbols and correlated features stay well posed.
    Output directions have unit variance over the training frames.

    Parameters
    ----------
    n_components : directions kept (at most n_features)
    shrinkage : 0 (plain LDA) .. 1 (within-class covariance replaced by a multiple of I)
    """

    def __init__(self, n_components: int = 24, shrinkage: float = 0.1) -> None:
        if n_components < 1 or not 0.0 <= shrinkage <= 1.0:
            raise ValueError(
                f"need n_components >= 1 and 0 <= shrinkage <= 1 (got {n_components}, {shrinkage})"
            )
        self.n_components = n_components
        self.shrinkage = shrinkage

    def fit(self, sequences: Sequence[np.ndarray], symbols: np.ndarray) -> DiscriminantProjection:
        """Learn ``mean_`` (n_features,) and ``projection_`` (n_features, n_out).

        ``symbols[i]`` is the symbol of ``sequences[i]``; every frame takes its sequence's.
        """
        from scipy.linalg import eigh

        if len(sequences) != len(symbols):
            raise ValueError(f"{len(sequences)} sequences but {len(symbols)} symbols")
        frames = np.concatenate([np.asarray(s, dtype=float) for s in sequences])
        if len(frames) < 2:
            raise ValueError(f"need at least 2 frames to fit the projection (got {len(frames)})")
        labels = np.repeat(np.asarray(symbols), [len(s) for s in sequences])
        self.mean_ = frames.mean(axis=0)
        scale = frames.std(axis=0)
        scale = np.where(scale > 1e-8, scale, 1.0)
        standard = (frames - self.mean_) / scale
        n_features = standard.shape[1]
        within = np.zeros((n_features, n_features))
        between = np.zeros_like(within)
        for symbol in np.unique(labels):
            block = standard[labels == symbol]
            centre = block.mean(axis=0)
            within += (block - centre).T @ (block - centre)
            between += len(block) * np.outer(centre, centre)
        within /= len(standard)
        between /= len(standard)
        target = np.trace(within) / n_features
        within = (1.0 - self.shrinkage) * within + self.shrinkage * target * np.eye(n_features)
        _, vectors = eigh(between, within)  # ascending eigenvalues
        n_out = min(self.n_components, n_features)
        directions = vectors[:, ::-1][:, :n_out]
        projected = standard @ directions
        spread = projected.std(axis=0)
        spread = np.where(spread > 1e-8, spread, 1.0)
        self.projection_ = (directions / scale[:, None]) / spread[None, :]
        return self

    def transform(self, sequence: np.ndarray) -> np.ndarray:
        """Project one sequence, shape (n_frames, n_features) -> (n_frames, n_out)."""
        projected: np.ndarray = (np.asarray(sequence, dtype=float) - self.mean_) @ self.projection_
        return projected

    def to_arrays(self) -> dict[str, np.ndarray]:
        return {"mean": self.mean_, "projection": self.projection_}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> DiscriminantProjection:
        projection = cls(n_components=int(arrays["projection"].shape[1]))
        projection.mean_ = arrays["mean"]
        projection.projection_ = arrays["projection"]
        return projection
