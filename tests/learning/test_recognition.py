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
    # Ranks tie (0: 2 + 0, 1: 1 + 2). In its own standard deviations the descriptor model
    # prefers 1 by 1.30 + 1.14, the HMMs 0 by only 1.22: the stronger preference wins.
    assert np.argmax(fused) == 1
    assert np.argmax(rank_fusion(descriptor, descriptor)) == 1


def test_rank_fusion_ties_go_to_the_expert_more_sure_in_its_own_spread():
    # Ranks tie between symbols 0 and 1 (2 + 1 each). The HMMs put 0 far above the rest of
    # their scores; the descriptor model barely prefers 1: symbol 0 wins the tie, where the
    # descriptor model alone used to break every tie.
    hmm = np.array([0.0, -10.0, -11.0])
    descriptor = np.array([-1.0, -0.9, -20.0])
    assert np.argmax(rank_fusion(hmm, descriptor)) == 0
    assert np.argmax(rank_fusion(descriptor, hmm)) == 0  # the same whichever comes first
    # The tie-break only orders ties: far below the one rank that separates Borda counts.
    fused = rank_fusion(hmm, descriptor)
    assert 0.0 < fused[0] - fused[1] < 0.01


def test_fit_temperature_recovers_the_temperature_that_made_the_labels(rng):
    true_temperature = 2.5
    scores, truth = [], []
    for _ in range(4000):
        s = rng.normal(0, 1, size=5)
        scores.append(s)
        truth.append(int(rng.choice(5, p=softmax(s, true_temperature))))
    fitted = fit_temperature(scores, truth, bounds=(1e-3, 10.0))
    assert fitted == pytest.approx(true_temperature, rel=0.1)


def test_rank_fusion_counts_a_third_expert_like_the_first_two():
    hmm = np.array([0.0, -1.0, -2.0])  # symbol 0
    descriptor = np.array([-2.0, -0.1, -1.0])  # symbol 1, then 2
    rocket = np.array([0.1, 0.9, 0.5])  # symbol 1
    assert np.argmax(rank_fusion(hmm, descriptor, rocket)) == 1
    np.testing.assert_allclose(
        rank_fusion(hmm, descriptor, rocket) - rank_fusion(hmm, descriptor), [0.0, 2.0, 1.0]
    )


ROCKET_ACTIONS = ("bow", "dash", "walk-back", "byebye")


def test_rocket_expert_names_the_action_of_unseen_styles_on_real_clips(shared_data):
    """Bandai-1: ten styles of four actions to learn from, the other five styles to name."""
    from app.learning.recognition import RocketExpert
    from app.motion.features import FeatureConfig
    from app.training.dataset import clip_features

    train, train_symbols, test, test_symbols = [], [], [], []
    for symbol, action in enumerate(ROCKET_ACTIONS):
        clips = sorted((shared_data / "bandai-1").glob(f"dataset-1_{action}_*.bvh"))
        assert len(clips) == 15, action
        for k, path in enumerate(clips):
            features = clip_features(path, FeatureConfig())
            (train if k < 10 else test).append(features)
            (train_symbols if k < 10 else test_symbols).append(symbol)
    expert = RocketExpert(random_state=0).fit(train, np.array(train_symbols))
    named = [int(np.argmax(expert.score(f))) for f in test]
    assert np.mean(np.array(named) == np.array(test_symbols)) >= 0.8, named
    # A saved expert (plain arrays) scores as the fitted one.
    loaded = RocketExpert.from_arrays(expert.to_arrays())
    np.testing.assert_allclose(loaded.score(test[0]), expert.score(test[0]), rtol=1e-6)


def test_rocket_expert_refuses_mismatched_input():
    from app.learning.recognition import RocketExpert

    with pytest.raises(ValueError, match="one symbol per sequence"):
        RocketExpert().fit([np.zeros((20, 3))], np.array([0, 1]))
