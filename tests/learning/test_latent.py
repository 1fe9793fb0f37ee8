from __future__ import annotations

import io

import numpy as np
import pytest
import scipy.sparse as sp

from app.learning.latent import MotionLanguageModel, count_words


def assert_log_likelihood_increasing(log_likelihoods: np.ndarray) -> None:
    # Differences below rounding of L itself are noise at convergence.
    slack = 1e-10 * np.abs(log_likelihoods).max()
    diffs = np.diff(log_likelihoods)
    assert np.all(diffs >= -slack), f"log-likelihood decreased: min step {diffs.min()}"


def structured_counts(rng: np.random.Generator, n_symbols: int, n_words: int) -> np.ndarray:
    """Counts from a true latent model, with many zeros."""
    topics = rng.dirichlet(np.full(n_words, 0.2), size=4)
    mix = rng.dirichlet(np.full(4, 0.5), size=n_symbols)
    return rng.poisson(30 * mix @ topics).astype(np.float64)


def dense_em_reference(counts, p_ls, p_wl, n_iter):
    """Eqs. (16)-(17) with the full (n_symbols, n_latent, n_words) posterior."""
    lls = []
    for _ in range(n_iter):
        joint = p_ls[:, :, None] * p_wl[None, :, :]  # (l, s, w)
        q = joint.sum(axis=1)
        lls.append(float(np.sum(counts[counts > 0] * np.log(q[counts > 0]))))
        post = joint / np.where(q > 0, q, 1.0)[:, None, :]  # eq. (16); 0 where n = 0
        weighted = counts[:, None, :] * post
        p_wl = weighted.sum(axis=0)
        p_wl /= p_wl.sum(axis=1, keepdims=True)  # eq. (17)
        p_ls = weighted.sum(axis=2)
        p_ls /= p_ls.sum(axis=1, keepdims=True)
    return p_ls, p_wl, np.array(lls)


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("n_latent", [1, 3, 8])
def test_fit_log_likelihood_non_decreasing(seed: int, n_latent: int) -> None:
    print(f"random seed: {seed}")
    rng = np.random.default_rng(seed)
    counts = structured_counts(rng, 12, 40)
    model = MotionLanguageModel(n_latent, n_iter=150, tol=0.0, random_state=seed).fit(counts)
    assert model.n_iter_ >= 2
    assert_log_likelihood_increasing(model.log_likelihoods_)


def test_fit_random_counts_log_likelihood_non_decreasing(rng: np.random.Generator) -> None:
    counts = rng.poisson(0.7, size=(30, 200)).astype(np.float64)
    model = MotionLanguageModel(10, n_iter=100, tol=0.0, random_state=rng).fit(counts)
    assert_log_likelihood_increasing(model.log_likelihoods_)


def test_fit_one_step_matches_hand_worked_example() -> None:
    counts = np.array([[3.0, 1.0], [1.0, 2.0]])
    init = (np.array([[0.6, 0.4], [0.3, 0.7]]), np.array([[0.8, 0.2], [0.3, 0.7]]))
    model = MotionLanguageModel(2, n_iter=1).fit(counts, init=init)
    # Q = P(s|l) P(w|s) summed over s: [[0.60, 0.40], [0.45, 0.55]]
    expected_ll = 3 * np.log(0.6) + np.log(0.4) + np.log(0.45) + 2 * np.log(0.55)
    np.testing.assert_allclose(model.log_likelihoods_, [expected_ll])
    # Posteriors (16): (0,0) 0.8/0.2, (0,1) 0.3/0.7, (1,0) 8/15, 7/15, (1,1) 6/55, 49/55.
    np.testing.assert_allclose(
        model.p_latent_given_symbol_, [[2.7 / 4, 1.3 / 4], [124 / 495, 371 / 495]]
    )
    np.testing.assert_allclose(
        model.p_word_given_latent_, [[968 / 1139, 171 / 1139], [352 / 1171, 819 / 1171]]
    )


def test_fit_matches_dense_reference_em(rng: np.random.Generator) -> None:
    counts = structured_counts(rng, 7, 25)
    p_ls0 = rng.dirichlet(np.ones(4), size=7)
    p_wl0 = rng.dirichlet(np.ones(25), size=4)
    model = MotionLanguageModel(4, n_iter=25, tol=0.0).fit(counts, init=(p_ls0, p_wl0))
    p_ls, p_wl, lls = dense_em_reference(counts, p_ls0, p_wl0, 25)
    np.testing.assert_allclose(model.log_likelihoods_, lls, rtol=1e-12)
    np.testing.assert_allclose(model.p_latent_given_symbol_, p_ls, atol=1e-12)
    np.testing.assert_allclose(model.p_word_given_latent_, p_wl, atol=1e-12)


def test_probabilities_sum_to_one(rng: np.random.Generator) -> None:
    counts = structured_counts(rng, 9, 30)
    model = MotionLanguageModel(5, n_iter=50, random_state=rng).fit(counts)
    np.testing.assert_allclose(model.p_latent_given_symbol_.sum(axis=1), 1.0)
    np.testing.assert_allclose(model.p_word_given_latent_.sum(axis=1), 1.0)
    np.testing.assert_allclose(np.exp(model.log_word_given_symbol()).sum(axis=1), 1.0)
    np.testing.assert_allclose(np.exp(model.log_word_given_mixture(rng.random(9))).sum(), 1.0)
    assert np.all(model.p_latent_given_symbol_ >= 0) and np.all(model.p_word_given_latent_ >= 0)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fit_approaches_empirical_distribution_with_enough_latent_states(seed: int) -> None:
    print(f"random seed: {seed}")
    counts = np.random.default_rng(3).poisson(2.0, size=(6, 30)).astype(np.float64)
    empirical = counts / counts.sum(axis=1, keepdims=True)
    best_ll = float(np.sum(counts[counts > 0] * np.log(empirical[counts > 0])))
    n_tokens = counts.sum()
    # n_latent = 2 n_symbols: EM reaches the empirical distributions.
    model = MotionLanguageModel(12, n_iter=2000, tol=1e-10, random_state=seed).fit(counts)
    np.testing.assert_allclose(model.word_given_symbol(), empirical, atol=1e-4)
    # n_latent = n_symbols can represent them exactly, but EM may stop near a local optimum.
    model = MotionLanguageModel(6, n_iter=2000, tol=1e-10, random_state=seed).fit(counts)
    assert (best_ll - model.log_likelihoods_[-1]) / n_tokens < 0.02
    np.testing.assert_allclose(model.word_given_symbol(), empirical, atol=0.05)


def test_fit_sparse_counts_equal_dense(rng: np.random.Generator) -> None:
    counts = structured_counts(rng, 10, 50)
    dense = MotionLanguageModel(4, n_iter=30, random_state=5).fit(counts)
    sparse = MotionLanguageModel(4, n_iter=30, random_state=5).fit(sp.csr_matrix(counts))
    np.testing.assert_allclose(sparse.log_likelihoods_, dense.log_likelihoods_)
    np.testing.assert_allclose(sparse.log_word_given_symbol(), dense.log_word_given_symbol())


def test_fit_stops_at_tol_and_flags_convergence(rng: np.random.Generator) -> None:
    counts = structured_counts(rng, 8, 20)
    model = MotionLanguageModel(3, n_iter=5000, tol=1e-4, random_state=0).fit(counts)
    assert model.converged_ and model.n_iter_ < 5000
    last = np.diff(model.log_likelihoods_)[-1]
    assert last < 1e-4 * counts.sum()
    capped = MotionLanguageModel(3, n_iter=3, tol=0.0, random_state=0).fit(counts)
    assert capped.n_iter_ == 3 and not capped.converged_


def test_smoothing_gives_unseen_words_mass() -> None:
    counts = np.array([[5.0, 0.0, 1.0, 0.0], [0.0, 4.0, 0.0, 0.0]])  # word 3 never counted
    plain = MotionLanguageModel(2, random_state=0).fit(counts)
    assert np.isneginf(plain.log_word_given_symbol()[:, 3]).all()
    smooth = MotionLanguageModel(2, smoothing=0.5, random_state=0).fit(counts)
    log_p = smooth.log_word_given_symbol()
    assert np.all(np.isfinite(log_p))
    np.testing.assert_allclose(np.exp(log_p).sum(axis=1), 1.0)
    # The seen words keep most of the mass.
    assert np.exp(log_p[1, 1]) > 0.7


def test_symbol_without_counts_gets_average_distribution() -> None:
    counts = np.array([[6.0, 0.0, 0.0], [0.0, 6.0, 0.0], [0.0, 0.0, 0.0]])
    model = MotionLanguageModel(2, n_iter=300, random_state=1).fit(counts)
    p = model.word_given_symbol()
    np.testing.assert_allclose(p[2], counts.sum(axis=0) / counts.sum(), atol=1e-6)


def test_log_word_given_mixture_weights_symbol_distributions(rng: np.random.Generator) -> None:
    counts = structured_counts(rng, 5, 15)
    model = MotionLanguageModel(3, random_state=0).fit(counts)
    p = model.word_given_symbol()
    np.testing.assert_allclose(np.exp(model.log_word_given_mixture(np.eye(5)[2])), p[2])
    weights = np.array([2.0, 0.0, 1.0, 0.0, 1.0])
    expected = weights @ p / weights.sum()
    np.testing.assert_allclose(np.exp(model.log_word_given_mixture(weights)), expected)
    with pytest.raises(ValueError, match="shape"):
        model.log_word_given_mixture(np.ones(4))
    with pytest.raises(ValueError, match="non-negative"):
        model.log_word_given_mixture(-np.ones(5))


def test_log_likelihood_of_training_counts_matches_last_step(rng: np.random.Generator) -> None:
    counts = structured_counts(rng, 6, 20)
    model = MotionLanguageModel(3, n_iter=400, tol=1e-12, random_state=0).fit(counts)
    np.testing.assert_allclose(model.log_likelihood(counts), model.log_likelihoods_[-1], rtol=1e-8)


def test_to_arrays_round_trip(rng: np.random.Generator) -> None:
    counts = structured_counts(rng, 6, 20)
    model = MotionLanguageModel(3, random_state=0).fit(counts)
    buffer = io.BytesIO()
    np.savez(buffer, **model.to_arrays())
    buffer.seek(0)
    with np.load(buffer, allow_pickle=False) as arrays:
        loaded = MotionLanguageModel.from_arrays(dict(arrays))
    assert loaded.n_latent == 3
    np.testing.assert_array_equal(loaded.log_word_given_symbol(), model.log_word_given_symbol())
    np.testing.assert_array_equal(loaded.log_likelihoods_, model.log_likelihoods_)
    with pytest.raises(ValueError, match="does not match"):
        MotionLanguageModel.from_arrays(model.to_arrays(), n_latent=4)


def test_fit_rejects_invalid_counts_and_hyperparameters() -> None:
    with pytest.raises(ValueError, match="non-negative"):
        MotionLanguageModel(2).fit(np.array([[1.0, -1.0]]))
    with pytest.raises(ValueError, match="at least one word"):
        MotionLanguageModel(2).fit(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="n_latent"):
        MotionLanguageModel(0).fit(np.ones((2, 2)))
    with pytest.raises(ValueError, match="shape"):
        MotionLanguageModel(2).fit(np.ones((2, 2)), init=(np.ones((2, 3)) / 3, np.ones((2, 2)) / 2))
    with pytest.raises(ValueError, match="not fitted"):
        MotionLanguageModel(2).log_word_given_symbol()


def test_count_words_counts_per_symbol() -> None:
    counts = count_words([0, 1, 0], [[3, 4, 3], [5], []], n_symbols=2, n_words=6)
    np.testing.assert_array_equal(counts, [[0, 0, 0, 2, 1, 0], [0, 0, 0, 0, 0, 1]])
    with pytest.raises(ValueError, match="symbols must lie"):
        count_words([2], [[3]], n_symbols=2, n_words=6)
    with pytest.raises(ValueError, match="word ids"):
        count_words([0], [[6]], n_symbols=2, n_words=6)
    with pytest.raises(ValueError, match="sentences"):
        count_words([0, 1], [[3]], n_symbols=2, n_words=6)
