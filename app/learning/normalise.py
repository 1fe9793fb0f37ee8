"""Feature normalisation ahead of the HMMs: per-sequence mean removal, then whitened PCA.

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
        return (centred - self.mean_) @ self.projection_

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
