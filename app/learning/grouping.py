"""Motion symbols from the crowd: group segments whose sentences agree.

The paper gives every segment its own symbol. Pooling segments that share a meaning gives each
HMM many performances to learn from, which the prototype found decisive across sessions. No
labels are given: the sentences say which segments mean the same. Each segment becomes a TF-IDF
vector of its sentences' words (words every segment uses, "a", "person", weigh nothing), and
average-linkage clustering on cosine distance cuts the tree at ``distance_threshold``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy.cluster.hierarchy import fcluster, linkage

GROUPINGS = frozenset({"per-segment", "sentences"})


def tfidf_vectors(segment_tokens: Sequence[Sequence[Sequence[str]]]) -> np.ndarray:
    """TF-IDF of each segment's pooled sentences, rows L2-normalised.

    Parameters
    ----------
    segment_tokens : per segment, its sentences as token lists

    Returns
    -------
    array, shape (n_segments, n_words)
    """
    words = sorted({w for sentences in segment_tokens for s in sentences for w in s})
    index = {w: i for i, w in enumerate(words)}
    tf = np.zeros((len(segment_tokens), len(words)))
    for row, sentences in enumerate(segment_tokens):
        for sentence in sentences:
            for w in sentence:
                tf[row, index[w]] += 1.0
        tf[row] /= max(1, sum(len(s) for s in sentences))
    document_frequency = (tf > 0).sum(axis=0)
    idf = np.log(len(segment_tokens) / np.maximum(document_frequency, 1))
    vectors = tf * idf
    norms = np.linalg.norm(vectors, axis=1, keepdims=True)
    return vectors / np.where(norms > 0, norms, 1.0)


def group_segments(
    segment_tokens: Sequence[Sequence[Sequence[str]]],
    *,
    method: str = "sentences",
    distance_threshold: float = 0.6,
) -> np.ndarray:
    """Symbol index of every segment.

    Returns
    -------
    array of int, shape (n_segments,)
        Symbols numbered 0..n_symbols-1 in order of first appearance.
    """
    if method not in GROUPINGS:
        raise ValueError(f"grouping must be one of {sorted(GROUPINGS)} (got {method!r})")
    n = len(segment_tokens)
    if method == "per-segment" or n < 2:
        return np.arange(n)
    vectors = tfidf_vectors(segment_tokens)
    empty = ~vectors.any(axis=1)
    # A segment whose words all occur everywhere has a zero vector; keep it on its own.
    vectors[empty, 0] = 1.0
    tree = linkage(vectors, method="average", metric="cosine")
    raw = fcluster(tree, t=distance_threshold, criterion="distance")
    _, first = np.unique(raw, return_index=True)
    order = {label: rank for rank, label in enumerate(raw[np.sort(first)])}
    return np.array([order[label] for label in raw])
