import numpy as np
import pytest

from app.learning.grouping import group_segments, tfidf_vectors
from app.learning.text import tokenize


def tokens_of(*segments):
    return [[tokenize(s) for s in sentences] for sentences in segments]


def test_group_segments_pools_agreeing_sentences():
    segments = tokens_of(
        ["A person walks forward.", "He is walking forward."],
        ["Someone walks forward.", "A person walks forward slowly."],
        ["A person waves a hand.", "He waves goodbye."],
        ["Someone waves goodbye.", "A person waves."],
        ["A person bows politely."],
    )
    symbols = group_segments(segments, method="sentences", distance_threshold=0.7)
    assert symbols[0] == symbols[1]
    assert symbols[2] == symbols[3]
    assert len({symbols[0], symbols[2], symbols[4]}) == 3
    assert symbols.tolist()[0] == 0  # numbered in order of first appearance


def test_group_segments_per_segment_is_identity():
    segments = tokens_of(["a person walks"], ["a person walks"])
    np.testing.assert_array_equal(group_segments(segments, method="per-segment"), [0, 1])


def test_group_segments_rejects_unknown_method():
    with pytest.raises(ValueError, match="grouping must be one of"):
        group_segments(tokens_of(["a b c"]), method="kmeans")


def test_tfidf_vectors_ignore_words_every_segment_uses():
    vectors = tfidf_vectors(tokens_of(["a person walks"], ["a person runs"]))
    assert vectors.shape == (2, 4)
    np.testing.assert_allclose(np.linalg.norm(vectors, axis=1), 1.0)
    assert float(vectors[0] @ vectors[1]) == pytest.approx(0.0)
