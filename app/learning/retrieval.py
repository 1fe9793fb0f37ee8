"""The peer every learnt describer must beat: nearest-neighbour retrieval of sentences.

What a user could write in an afternoon: summarise each segment by the mean, the standard
deviation and the mean absolute frame-to-frame velocity of its features, standardise the
summaries over the training segments, take the ``n_neighbours`` nearest training segments
(Euclidean) and answer their most frequent sentences (ties go to the nearer neighbour).
``motionscribe evaluate`` runs it beside the configured describers on the same split.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from app.learning.text import normalise_sentence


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


class NearestNeighbourDescriber:
    """k-nearest-neighbour retrieval over segment summaries (module docstring)."""

    def __init__(self, n_neighbours: int = 5, fps: float = 15.0) -> None:
        if n_neighbours < 1:
            raise ValueError(f"n_neighbours must be at least 1 (got {n_neighbours})")
        self.n_neighbours = n_neighbours
        self.fps = fps

    def fit(
        self, segment_features: Sequence[np.ndarray], segment_sentences: Sequence[Sequence[str]]
    ) -> NearestNeighbourDescriber:
        if len(segment_features) != len(segment_sentences) or not segment_features:
            raise ValueError(
                f"need as many sentence lists as segments, at least one "
                f"(got {len(segment_features)} and {len(segment_sentences)})"
            )
        summaries = np.array([summary(f, self.fps) for f in segment_features])
        self.mean_ = summaries.mean(axis=0)
        scale = summaries.std(axis=0)
        self.scale_ = np.where(scale > 1e-12, scale, 1.0)
        self.summaries_ = (summaries - self.mean_) / self.scale_
        self.sentences_ = [
            [normalise_sentence(s) for s in sentences] for sentences in segment_sentences
        ]
        return self

    def describe(self, features: np.ndarray, k: int = 5) -> Retrieved:
        query = (summary(features, self.fps) - self.mean_) / self.scale_
        distances = np.linalg.norm(self.summaries_ - query, axis=1)
        nearest = np.argsort(distances, kind="stable")[: self.n_neighbours].tolist()
        votes: Counter[str] = Counter()
        first_seen: dict[str, int] = {}
        for rank, neighbour in enumerate(nearest):
            for sentence in self.sentences_[neighbour]:
                votes[sentence] += 1
                first_seen.setdefault(sentence, rank)
        ranked = sorted(votes, key=lambda s: (-votes[s], first_seen[s]))
        return Retrieved(sentences=ranked[:k], neighbours=nearest)
