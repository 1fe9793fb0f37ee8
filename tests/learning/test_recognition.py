import numpy as np
import pytest

from app.learning.recognition import DescriptorModel, fit_temperature, rank_fusion, softmax


def test_descriptor_model_prefers_the_nearest_centre_and_tolerates_one_wild_descriptor(rng):
    centres = np.array([[0.0, 0.0, 0.0, 0.0], [3.0, 3.0, 3.0, 3.0]])
    symbols = np.repeat([0, 1], 20)
    descriptors = centres[symbols] + rng.normal(0, 0.3, size=(40, 4))
    model = DescriptorModel().fit(descriptors, symbols)
    assert np.argmax(model.score(np.array([0.2, -0.1, 0.1, 0.0]))) == 0
    assert np.argmax(model.score(np.array([2.9, 3.1, 3.0, 2.8]))) == 1
    # Symbol 1 in every way but one descriptor far off (a frozen arm): still symbol 1 with the
    # heavy tails, and symbol 0 for a Gaussian.
    wild = np.array([3.0, 3.0, 3.0, -30.0])
    assert np.argmax(model.score(wild)) == 1
    assert np.argmax(DescriptorModel(nu=1e6).fit(descriptors, symbols).score(wild)) == 0


def test_descriptor_model_round_trips_arrays(rng):
    model = DescriptorModel().fit(rng.normal(size=(6, 3)), np.array([0, 0, 1, 1, 2, 2]))
    loaded = DescriptorModel.from_arrays(model.to_arrays())
    x = rng.normal(size=3)
    np.testing.assert_array_equal(loaded.score(x), model.score(x))


def test_descriptor_model_refuses_a_symbol_without_segments():
    with pytest.raises(ValueError, match="symbol 1 has no segment"):
        DescriptorModel().fit(np.zeros((2, 2)), np.array([0, 2]))


def test_rank_fusion_lets_neither_expert_overrule_by_scale():
    hmm = np.array([0.0, -1000.0, -2000.0])  # overconfident for symbol 0
    descriptor = np.array([-5.0, -0.1, -3.0])  # prefers symbol 1
    fused = rank_fusion(hmm, descriptor)
    # Ranks tie (0: 2 + 0, 1: 1 + 2): the descriptor model breaks the tie.
    assert np.argmax(fused) == 1
    assert np.argmax(rank_fusion(descriptor, descriptor)) == 1


def test_fit_temperature_recovers_the_temperature_that_made_the_labels(rng):
    true_temperature = 2.5
    scores, truth = [], []
    for _ in range(4000):
        s = rng.normal(0, 1, size=5)
        scores.append(s)
        truth.append(int(rng.choice(5, p=softmax(s, true_temperature))))
    fitted = fit_temperature(scores, truth, bounds=(1e-3, 10.0))
    assert fitted == pytest.approx(true_temperature, rel=0.1)
