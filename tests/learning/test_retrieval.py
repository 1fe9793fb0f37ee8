import numpy as np
import pytest

from app.learning.retrieval import NearestNeighbourDescriber, summary


def test_retrieval_answers_the_nearest_segments_most_frequent_sentences(rng):
    still = [rng.normal(0, 0.01, size=(20, 3)) for _ in range(4)]
    moving = [np.cumsum(rng.normal(1, 0.1, size=(20, 3)), axis=0) for _ in range(4)]
    sentences = [["A person stands.", "He stands still."]] * 4 + [["A person walks."]] * 4
    peer = NearestNeighbourDescriber(n_neighbours=3).fit(still + moving, sentences)
    query = np.cumsum(rng.normal(1, 0.1, size=(25, 3)), axis=0)
    retrieved = peer.describe(query, k=2)
    assert retrieved.sentences == ["a person walks"]
    assert set(retrieved.neighbours) <= {4, 5, 6, 7}
    assert peer.describe(still[0], k=2).sentences == ["a person stands", "he stands still"]


def test_summary_is_mean_std_and_mean_absolute_velocity():
    x = np.array([[0.0], [1.0], [3.0]])
    np.testing.assert_allclose(summary(x, fps=2.0), [4 / 3, np.std([0, 1, 3]), 3.0])


def test_retrieval_rejects_mismatched_training_data():
    with pytest.raises(ValueError, match="as many sentence lists as segments"):
        NearestNeighbourDescriber().fit([np.zeros((2, 2))], [])
