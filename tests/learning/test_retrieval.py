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


def test_the_descriptor_peer_answers_the_nearest_segment_in_the_motion_descriptors():
    from app.demo.synthetic import make_motion
    from app.motion.features import extract_features

    rng = np.random.default_rng(3)
    actions = ["walk", "wave", "squat"]
    features = [
        extract_features(make_motion(a, rng=rng, duration_s=3.0)) for a in actions for _ in "ab"
    ]
    sentences = [[f"A person does a {a}."] for a in actions for _ in "ab"]
    peer = NearestNeighbourDescriber(1, fps=15.0, representation="descriptors")  # features: 15 fps
    peer.fit(features, sentences)
    for action in actions:
        query = extract_features(make_motion(action, rng=rng, duration_s=3.0))
        retrieved = peer.describe(query, k=3)
        assert retrieved.sentences == [f"a person does a {action}"]  # one neighbour's sentences
        assert len(retrieved.neighbours) == 1
    with pytest.raises(ValueError, match="representation"):
        NearestNeighbourDescriber(representation="pixels")


def test_summary_is_mean_std_and_mean_absolute_velocity():
    x = np.array([[0.0], [1.0], [3.0]])
    np.testing.assert_allclose(summary(x, fps=2.0), [4 / 3, np.std([0, 1, 3]), 3.0])


def test_retrieval_rejects_mismatched_training_data():
    with pytest.raises(ValueError, match="as many sentence lists as segments"):
        NearestNeighbourDescriber().fit([np.zeros((2, 2))], [])


def test_resample_stretches_each_feature_to_the_asked_steps():
    from app.learning.retrieval import resample

    x = np.array([[0.0, 10.0], [1.0, 20.0], [2.0, 30.0]])
    np.testing.assert_allclose(resample(x, 5), [[0, 0.5, 1, 1.5, 2], [10, 15, 20, 25, 30]])
    np.testing.assert_allclose(resample(x[:1], 3), [[0, 0, 0], [10, 10, 10]])


def test_rocket_peer_finds_segments_of_the_same_shape_whatever_their_length(rng):
    from app.learning.retrieval import RocketNeighbourDescriber

    def swing(n):  # one limb swinging back and forth (periodic)
        t = np.linspace(0, 4 * np.pi, n)
        return np.column_stack([np.sin(t), np.cos(t), 0.1 * t]) + rng.normal(0, 0.05, (n, 3))

    def reach(n):  # one movement out and back, once
        t = np.linspace(0, 1, n)
        return np.column_stack([np.exp(-((t - 0.5) ** 2) / 0.02), 0 * t, t]) + rng.normal(
            0, 0.05, (n, 3)
        )

    segments = [swing(40 + 7 * i) for i in range(4)] + [reach(30 + 9 * i) for i in range(4)]
    sentences = [["A person swings an arm."]] * 4 + [["A person reaches out once."]] * 4
    peer = RocketNeighbourDescriber(n_neighbours=3).fit(segments, sentences)
    assert peer.describe(swing(90), k=1).sentences == ["a person swings an arm"]
    retrieved = peer.describe(reach(25), k=1)
    assert retrieved.sentences == ["a person reaches out once"]
    assert set(retrieved.neighbours) <= {4, 5, 6, 7}
    with pytest.raises(ValueError, match="as many sentence lists as segments"):
        RocketNeighbourDescriber().fit(segments, sentences[:2])
