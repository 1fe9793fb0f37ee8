"""The peers every learnt describer must beat: nearest-neighbour retrieval of sentences.

``retrieval`` (:class:`NearestNeighbourDescriber`), what a user could write in an afternoon:
summarise each segment by the mean, the standard deviation and the mean absolute frame-to-frame
velocity of its features, standardise the summaries over the training segments, take the
``n_neighbours`` nearest training segments (Euclidean) and answer their most frequent sentences
(ties go to the nearer neighbour).

``retrieval-rocket`` (:class:`RocketNeighbourDescriber`), an off-the-shelf time-series method
with no labels and no tuning: each segment's per-frame features resampled to 64 steps, through
MiniRocket (Dempster, Schmidt and Webb, KDD 2021; sktime's ``MiniRocketMultivariate``, the
authors' own code), then the
``n_neighbours`` training segments nearest by cosine similarity and their most frequent
sentences.

``retrieval-descriptors`` (:class:`NearestNeighbourDescriber` with ``representation=
"descriptors"`` and one neighbour): the learner's own motion descriptors
(``app.motion.descriptors``: turn, travel, which limb moves, ...) standardised, and the nearest
training segment's sentences. The learner's recognisers read the same descriptors, so this
peer says what the learning adds to a plain nearest neighbour in them.

``motionscribe evaluate`` runs all three beside the configured describers on the same split.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.learning.text import normalise_sentence
from app.motion.descriptors import segment_descriptor

REPRESENTATIONS = ("summary", "descriptors")


def summary(features: NDArray[np.float64], fps: float) -> NDArray[np.float64]:
    """Mean, standard deviation and mean |velocity| of each feature, shape (3 n_features,)."""
    features = np.asarray(features, dtype=float)
    if len(features) > 1:
        velocity = np.abs(np.diff(features, axis=0)).mean(axis=0) * fps
    else:
        velocity = np.zeros(features.shape[1])
    return np.concatenate([features.mean(axis=0), features.std(axis=0), velocity])


@dataclass(frozen=True)
class Retrieved:
    sentences: list[str]  # normalised (lower case, no punctuation), most frequent first
    neighbours: list[int]  # training segment indices, nearest first


def _vote(nearest: Sequence[int], sentences: Sequence[Sequence[str]], k: int) -> Retrieved:
    """The neighbours' most frequent sentences; ties go to the nearer neighbour."""
    votes: Counter[str] = Counter()
    first_seen: dict[str, int] = {}
    for rank, neighbour in enumerate(nearest):
        for sentence in sentences[neighbour]:
            votes[sentence] += 1
            first_seen.setdefault(sentence, rank)
    ranked = sorted(votes, key=lambda s: (-votes[s], first_seen[s]))
    return Retrieved(sentences=ranked[:k], neighbours=list(nearest))


def _check_fit_input(
    segment_features: Sequence[np.ndarray], segment_sentences: Sequence[Sequence[str]]
) -> None:
    if len(segment_features) != len(segment_sentences) or not segment_features:
        raise ValueError(
            f"need as many sentence lists as segments, at least one "
            f"(got {len(segment_features)} and {len(segment_sentences)})"
        )


class NearestNeighbourDescriber:
    """k-nearest-neighbour retrieval over segment summaries or motion descriptors (module
    docstring)."""

    def __init__(
        self, n_neighbours: int = 5, fps: float = 15.0, representation: str = "summary"
    ) -> None:
        if n_neighbours < 1:
            raise ValueError(f"n_neighbours must be at least 1 (got {n_neighbours})")
        if representation not in REPRESENTATIONS:
            raise ValueError(f"representation must be one of {REPRESENTATIONS}")
        self.n_neighbours = n_neighbours
        self.fps = fps
        self.representation = representation

    def _represent(self, features: np.ndarray) -> np.ndarray:
        if self.representation == "descriptors":
            return segment_descriptor(features, self.fps)
        return summary(features, self.fps)

    def fit(
        self, segment_features: Sequence[np.ndarray], segment_sentences: Sequence[Sequence[str]]
    ) -> NearestNeighbourDescriber:
        _check_fit_input(segment_features, segment_sentences)
        summaries = np.array([self._represent(f) for f in segment_features])
        self.mean_ = summaries.mean(axis=0)
        scale = summaries.std(axis=0)
        self.scale_ = np.where(scale > 1e-12, scale, 1.0)
        self.summaries_ = (summaries - self.mean_) / self.scale_
        self.sentences_ = [
            [normalise_sentence(s) for s in sentences] for sentences in segment_sentences
        ]
        return self

    def describe(self, features: np.ndarray, k: int = 5) -> Retrieved:
        query = (self._represent(features) - self.mean_) / self.scale_
        distances = np.linalg.norm(self.summaries_ - query, axis=1)
        nearest = np.argsort(distances, kind="stable")[: self.n_neighbours].tolist()
        return _vote(nearest, self.sentences_, k)


def resample(features: NDArray[np.float64], n_steps: int) -> NDArray[np.float64]:
    """Per-frame features (n_frames, n_features) linearly resampled to (n_features, n_steps)."""
    features = np.asarray(features, dtype=float)
    if len(features) == 1:
        return np.repeat(features.T, n_steps, axis=1)
    old = np.linspace(0.0, 1.0, len(features))
    new = np.linspace(0.0, 1.0, n_steps)
    return np.stack([np.interp(new, old, column) for column in features.T])


class RocketNeighbourDescriber:
    """k-nearest-neighbour retrieval over MiniRocket features (module docstring)."""

    def __init__(self, n_neighbours: int = 5, n_steps: int = 64, random_state: int = 0) -> None:
        if n_neighbours < 1:
            raise ValueError(f"n_neighbours must be at least 1 (got {n_neighbours})")
        self.n_neighbours = n_neighbours
        self.n_steps = n_steps
        self.random_state = random_state

    def _unit(self, series: NDArray[np.float64]) -> NDArray[np.float64]:
        transformed = np.asarray(self.rocket_.transform(series), dtype=float)
        norms = np.linalg.norm(transformed, axis=1, keepdims=True)
        unit: NDArray[np.float64] = transformed / np.where(norms > 0, norms, 1.0)
        return unit

    def fit(
        self, segment_features: Sequence[np.ndarray], segment_sentences: Sequence[Sequence[str]]
    ) -> RocketNeighbourDescriber:
        # sktime (and numba's compilation of its kernels) only for those who run this peer.
        from sktime.transformations.panel.rocket import MiniRocketMultivariate

        _check_fit_input(segment_features, segment_sentences)
        series = np.stack([resample(f, self.n_steps) for f in segment_features])
        self.rocket_ = MiniRocketMultivariate(random_state=self.random_state).fit(series)
        self.embeddings_ = self._unit(series)
        self.sentences_ = [
            [normalise_sentence(s) for s in sentences] for sentences in segment_sentences
        ]
        return self

    def describe(self, features: np.ndarray, k: int = 5) -> Retrieved:
        query = self._unit(resample(features, self.n_steps)[None])[0]
        similarity = self.embeddings_ @ query
        nearest = np.argsort(-similarity, kind="stable")[: self.n_neighbours].tolist()
        return _vote(nearest, self.sentences_, k)
