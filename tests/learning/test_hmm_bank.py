"""HMMBank: fitting invariants, agreement with hmmlearn, parallel backends, input checks."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from hmmlearn.hmm import GaussianHMM
from threadpoolctl import threadpool_info

from app.learning import _kernels
from app.learning.hmm_bank import HMMBank
from tests.utils.learning import random_bank, synthetic_sequences

SCORING = ("numpy", "compiled")


def hmmlearn_scores(bank: HMMBank, X: np.ndarray) -> np.ndarray:
    return np.array([bank.to_hmmlearn(k).score(X) for k in range(bank.n_symbols_)])


@pytest.fixture(scope="module")
def fitted() -> tuple[HMMBank, np.ndarray, np.ndarray, np.ndarray]:
    """5 symbols, 8 states; symbol 3 only has 6-frame sequences (6 states + 2 padding)."""
    rng = np.random.default_rng(7)
    X, lengths, symbols = synthetic_sequences(
        rng, [[40, 55], [60], [35, 45, 50], [6, 7], [48]], n_features=6
    )
    bank = HMMBank(8, n_iter=15, random_state=3).fit(X, lengths, symbols)
    return bank, X, lengths, symbols


@pytest.mark.parametrize("implementation", SCORING)
@pytest.mark.parametrize("topology", ["left-to-right", "ergodic"])
def test_score_random_bank_matches_hmmlearn(implementation: str, topology: str, rng) -> None:
    # 150 symbols: more than one block of symbols, scored on parallel threads.
    bank = random_bank(rng, 150, 6, 5, topology=topology)
    X = rng.standard_normal((40, 5))
    expected = hmmlearn_scores(bank, X)
    got = bank.score(X, implementation=implementation)
    assert got.shape == (150,) and got.dtype == np.float64
    np.testing.assert_allclose(got, expected, rtol=1e-6)
    np.testing.assert_allclose(bank.score(X, implementation="hmmlearn"), expected, rtol=1e-12)


@pytest.mark.parametrize("implementation", SCORING)
def test_score_clip_far_from_bank_matches_hmmlearn(implementation: str, rng) -> None:
    # Far from every state the forward variables of a symbol's states differ by thousands of
    # nats: a scaled (linear-space) forward pass loses states that later carry the mass.
    arrays = random_bank(rng, 20, 10, 8).to_arrays()
    arrays["covars"][:] = 0.01
    bank = HMMBank.from_arrays(arrays)
    X = 3.0 * rng.standard_normal((60, 8))
    expected = hmmlearn_scores(bank, X)
    assert expected.max() < -1e4
    np.testing.assert_allclose(bank.score(X, implementation=implementation), expected, rtol=1e-6)


@pytest.mark.parametrize("implementation", SCORING)
def test_score_fitted_bank_matches_hmmlearn_on_every_sequence(implementation: str, fitted) -> None:
    bank, X, lengths, _ = fitted
    expected = np.stack(
        [hmmlearn_scores(bank, seq) for seq in np.split(X, np.cumsum(lengths)[:-1])]
    )
    got = bank.score_many(X, lengths, implementation=implementation)
    np.testing.assert_allclose(got, expected, rtol=1e-6)
    np.testing.assert_allclose(bank.score(X[: lengths[0]], implementation=implementation), got[0])


def test_score_concurrent_calls_agree_and_restore_blas_threads(rng) -> None:
    bank = random_bank(rng, 200, 5, 4)
    X = rng.standard_normal((30, 4))
    expected = bank.score(X, implementation="numpy")

    def blas_threads() -> list[int]:
        return [i["num_threads"] for i in threadpool_info() if i["user_api"] == "blas"]

    before = blas_threads()
    with ThreadPoolExecutor(4) as pool:
        results = list(pool.map(lambda _: bank.score(X), range(8)))
    for got in results:
        np.testing.assert_allclose(got, expected, rtol=1e-12)
    assert blas_threads() == before


def test_score_padded_symbol_equals_its_unpadded_model(fitted) -> None:
    bank, X, lengths, _ = fitted
    assert bank.n_states_.tolist() == [8, 8, 8, 6, 8]
    # Padding states: never entered.
    assert np.all(bank.startprob_[3, 6:] == 0) and np.all(bank.transmat_[3, :, 6:][:6] == 0)
    padded = GaussianHMM(n_components=8, covariance_type="diag", init_params="")
    padded.startprob_, padded.transmat_ = bank.startprob_[3], bank.transmat_[3]
    padded.means_, padded.covars_ = bank.means_[3], bank.covars_[3]
    trimmed = bank.to_hmmlearn(3)
    assert trimmed.n_components == 6
    clip = X[: lengths[0]]
    for implementation in ("hmmlearn", *SCORING):
        got = bank.score(clip, implementation=implementation)[3]
        assert got == pytest.approx(padded.score(clip), rel=1e-9)
        assert got == pytest.approx(trimmed.score(clip), rel=1e-9)


def test_fit_ranks_each_training_sequence_under_its_symbol(fitted) -> None:
    bank, X, lengths, symbols = fitted
    assert np.array_equal(bank.score_many(X, lengths).argmax(axis=1), symbols)


def test_fit_log_likelihood_never_decreases(rng) -> None:
    X, lengths, symbols = synthetic_sequences(rng, [[50, 60, 70]], n_features=4)
    bank = HMMBank(6, n_iter=30, tol=1e-9).fit(X, lengths, symbols)
    history = bank.log_likelihoods_[0]
    assert history.size == bank.n_iter_[0] >= 5
    assert np.all(np.diff(history) >= -1e-8 * np.abs(history[1:]))
    # The reported history is of the parameters before each M-step; the final ones are better.
    assert bank.score_many(X, lengths, implementation="hmmlearn").sum() >= history[-1] - 1e-6


def test_fit_keeps_left_to_right_zeros(fitted) -> None:
    bank = fitted[0]
    n = bank.n_states
    allowed = np.eye(n, dtype=bool) | np.eye(n, k=1, dtype=bool)
    assert np.all(bank.transmat_[:, ~allowed] == 0)
    assert np.all(bank.startprob_[:, 1:] == 0) and np.all(bank.startprob_[:, 0] == 1)
    # Every real state can still move on (no state collapsed into a dead end).
    for k, used in enumerate(bank.n_states_):
        np.testing.assert_allclose(bank.transmat_[k].sum(axis=1), 1.0)
        assert np.all(np.diag(bank.transmat_[k], 1)[: used - 1] > 0)


def test_fit_floors_variances_at_min_covar(rng) -> None:
    X, lengths, symbols = synthetic_sequences(rng, [[30, 30]], n_features=3)
    X[:, 0] = 1.0  # a constant feature: maximum likelihood variance 0
    bank = HMMBank(4, min_covar=1e-3).fit(X, lengths, symbols)
    assert bank.covars_.min() == pytest.approx(1e-3)
    assert np.all(np.isfinite(bank.score_many(X, lengths)))


def test_fit_ergodic_topology(rng) -> None:
    X, lengths, symbols = synthetic_sequences(rng, [[40, 50], [45]], n_features=4)
    bank = HMMBank(4, topology="ergodic", n_iter=10).fit(X, lengths, symbols)
    assert not bank._banded
    expected = hmmlearn_scores(bank, X[:40])
    for implementation in SCORING:
        got = bank.score(X[:40], implementation=implementation)
        np.testing.assert_allclose(got, expected, rtol=1e-6)


def test_fit_records_per_symbol_seconds(fitted) -> None:
    bank = fitted[0]
    assert bank.fit_seconds_.shape == (5,) and np.all(bank.fit_seconds_ > 0)


def test_arrays_round_trip(fitted) -> None:
    bank, X, lengths, _ = fitted
    arrays = bank.to_arrays()
    copy = HMMBank.from_arrays(arrays, n_iter=3)
    for name, value in arrays.items():
        np.testing.assert_array_equal(copy.to_arrays()[name], value)
    assert copy.n_iter == 3 and copy.n_states == bank.n_states
    np.testing.assert_array_equal(copy.score_many(X, lengths), bank.score_many(X, lengths))


def test_fit_with_two_jobs_equals_one_job(fitted) -> None:
    bank, X, lengths, symbols = fitted
    parallel = HMMBank(8, n_iter=15, random_state=3, n_jobs=2).fit(X, lengths, symbols)
    for name, value in bank.to_arrays().items():
        if name != "fit_seconds":
            np.testing.assert_array_equal(parallel.to_arrays()[name], value, err_msg=name)


def test_fit_on_dask_cluster_equals_joblib(fitted, capsys) -> None:
    distributed = pytest.importorskip("distributed")
    bank, X, lengths, symbols = fitted
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=":0"
    ) as cluster:
        remote = HMMBank(
            8, n_iter=15, random_state=3, scheduler_address=cluster.scheduler_address, progress=True
        ).fit(X, lengths, symbols)
    for name, value in bank.to_arrays().items():
        if name != "fit_seconds":
            np.testing.assert_array_equal(remote.to_arrays()[name], value, err_msg=name)
    assert "5/5" in capsys.readouterr().err  # the tqdm bar counted every symbol


def test_fit_progress_bar_counts_symbols(fitted, capsys) -> None:
    _, X, lengths, symbols = fitted
    HMMBank(8, n_iter=2, progress=True).fit(X, lengths, symbols)
    assert "5/5" in capsys.readouterr().err


def test_fit_generator_random_state_is_reproducible(rng) -> None:
    X, lengths, symbols = synthetic_sequences(rng, [[1, 1], [20]], n_features=2)
    a, b = (
        HMMBank(5, n_iter=2, random_state=np.random.default_rng(5)).fit(X, lengths, symbols)
        for _ in range(2)
    )
    assert a.n_states_.tolist() == [2, 5]  # single-frame sequences: the minimum of 2 states
    np.testing.assert_array_equal(a.means_, b.means_)


def test_logaddexp_kernel_matches_numpy(rng) -> None:
    x = rng.uniform(-200, 200, 20000)
    y = x + rng.uniform(-50, 50, x.size)
    x[:50], y[25:75] = -np.inf, -np.inf
    got = np.array([_kernels._logaddexp(a, b) for a, b in zip(x, y, strict=True)])
    expected = np.logaddexp(x, y)
    assert np.array_equal(np.isneginf(got), np.isneginf(expected))
    finite = np.isfinite(expected)
    np.testing.assert_allclose(got[finite], expected[finite], rtol=0, atol=1e-13)
    d = np.linspace(-_kernels.FAR, 0, 5001)
    g = np.array([_kernels._logaddexp(v, 0.0) for v in d])
    np.testing.assert_allclose(g, np.logaddexp(d, 0.0), rtol=0, atol=5e-16)


# ---------------------------------------------------------------------- bad inputs


def test_fit_lengths_not_summing_to_frames_raises(rng) -> None:
    X = rng.standard_normal((30, 3))
    with pytest.raises(ValueError, match=r"lengths sum to 29 but X has 30 frames"):
        HMMBank(3).fit(X, [10, 19], [0, 1])


def test_fit_negative_symbol_raises(rng) -> None:
    X = rng.standard_normal((30, 3))
    with pytest.raises(ValueError, match=r"symbols must be >= 0 \(got \[-2\]\)"):
        HMMBank(3).fit(X, [10, 20], [0, -2])


def test_fit_symbols_with_a_gap_raises(rng) -> None:
    X = rng.standard_normal((30, 3))
    with pytest.raises(ValueError, match=r"cover 0\.\.2; no sequence has symbols \[1\]"):
        HMMBank(3).fit(X, [10, 20], [0, 2])


def test_fit_symbols_length_mismatch_raises(rng) -> None:
    X = rng.standard_normal((30, 3))
    with pytest.raises(ValueError, match=r"one entry per sequence \(2\) \(got shape \(3,\)\)"):
        HMMBank(3).fit(X, [10, 20], [0, 1, 1])


def test_fit_nan_in_X_raises(rng) -> None:
    X = rng.standard_normal((30, 3))
    X[17, 1] = np.nan
    with pytest.raises(ValueError, match=r"1 non-finite values \(NaN/inf\) in rows \[17\]"):
        HMMBank(3).fit(X, [10, 20], [0, 1])


def test_fit_bad_hyperparameter_raises(rng) -> None:
    X = rng.standard_normal((30, 3))
    with pytest.raises(ValueError, match=r"topology must be one of .* \(got 'circular'\)"):
        HMMBank(3, topology="circular").fit(X, [30], [0])
    with pytest.raises(ValueError, match=r"covariance_type must be one of .* \(got 'full'\)"):
        HMMBank(3, covariance_type="full").fit(X, [30], [0])


def test_score_wrong_feature_count_raises(rng) -> None:
    bank = random_bank(rng, 3, 4, 5)
    with pytest.raises(ValueError, match=r"X has 4 features but the bank was fit with 5"):
        bank.score(rng.standard_normal((10, 4)))


def test_score_nan_raises(rng) -> None:
    bank = random_bank(rng, 3, 4, 5)
    X = rng.standard_normal((10, 5))
    X[3, 0] = np.inf
    with pytest.raises(ValueError, match=r"in rows \[3\]"):
        bank.score(X)


def test_score_many_lengths_mismatch_raises(rng) -> None:
    bank = random_bank(rng, 3, 4, 5)
    with pytest.raises(ValueError, match=r"lengths sum to 12 but X has 10 frames"):
        bank.score_many(rng.standard_normal((10, 5)), [6, 6])


def test_score_unknown_implementation_raises(rng) -> None:
    bank = random_bank(rng, 3, 4, 5)
    with pytest.raises(ValueError, match=r"implementation must be one of .* \(got 'cuda'\)"):
        bank.score(rng.standard_normal((10, 5)), implementation="cuda")


def test_score_unfitted_raises(rng) -> None:
    with pytest.raises(ValueError, match="not fitted"):
        HMMBank().score(rng.standard_normal((10, 5)))


def test_from_arrays_rows_not_summing_to_one_raises(rng) -> None:
    arrays = random_bank(rng, 2, 3, 2).to_arrays()
    arrays["transmat"][1, 2, 2] = 0.5
    with pytest.raises(ValueError, match=r"transmat rows must sum to 1 \(got sums \[0\.5\] at"):
        HMMBank.from_arrays(arrays)


def test_from_arrays_bad_shape_raises(rng) -> None:
    arrays = random_bank(rng, 2, 3, 2).to_arrays()
    arrays["covars"] = arrays["covars"][:, :, :1]
    with pytest.raises(ValueError, match=r"covars must have shape \(2, 3, 2\) \(got \(2, 3, 1\)\)"):
        HMMBank.from_arrays(arrays)


@pytest.mark.parametrize("topology", ["left-to-right", "left-to-right-skip", "ergodic"])
def test_topologies_shape_the_transitions_and_score_like_hmmlearn(rng, topology) -> None:
    lengths = np.array([40, 35, 45, 38])
    X = rng.normal(size=(int(lengths.sum()), 3)) + np.linspace(0, 3, int(lengths.sum()))[:, None]
    bank = HMMBank(5, n_iter=4, topology=topology, random_state=0).fit(
        X, lengths, np.array([0, 0, 1, 1])
    )
    T = bank.transmat_[0]
    jump = np.subtract.outer(np.arange(5), np.arange(5))  # i - j
    if topology == "ergodic":
        assert np.any(T[jump > 0] > 0.0)  # a way back
    else:
        assert bank.startprob_[0].tolist() == [1.0, 0.0, 0.0, 0.0, 0.0]
        assert np.all(T[jump > 0] == 0.0)  # never back
        furthest = 2 if topology == "left-to-right-skip" else 1
        assert np.all(T[jump < -furthest] == 0.0)
        if topology == "left-to-right-skip":
            assert T[0, 2] > 0.0
    np.testing.assert_allclose(
        bank.score(X[:40], implementation="numpy"),
        bank.score(X[:40], implementation="hmmlearn"),
        rtol=1e-9,
    )


def test_describer_config_refuses_an_unknown_topology() -> None:
    from app.learning.describer import Describer
    from app.learning.describer_config import PRESETS

    with pytest.raises(ValueError, match="topology must be one of"):
        Describer(PRESETS["default"].replace(topology="circular")).fit(
            [np.zeros((5, 73))], [["a person walks"]]
        )
