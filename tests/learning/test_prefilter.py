"""HMMBank's prefilter and shortlist: exact for small banks, keeps the best symbol of large ones."""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from app.demo.synthetic import DEMO_SENTENCES, make_motion
from app.learning.describer import Describer
from app.learning.describer_config import PRESETS
from app.learning.hmm_bank import HMMBank
from app.learning.neighbours import ANYWHERE_SHARES
from app.motion.features import extract_features
from tests.utils.learning import random_bank, synthetic_sequences


def family_bank(rng: np.random.Generator, n_families: int, per_family: int) -> HMMBank:
    """Left-to-right symbols in families of close siblings (means 0.3 sd apart): the hard case
    for a prefilter, where many symbols nearly tie with the best."""
    base = random_bank(rng, n_families, 8, 6).to_arrays()
    source = np.repeat(np.arange(n_families), per_family)
    means = base["means"][source] + 0.3 * np.sqrt(base["covars"][source]) * rng.standard_normal(
        (len(source), 8, 6)
    )
    return HMMBank.from_arrays(
        {
            "startprob": base["startprob"][source],
            "transmat": base["transmat"][source],
            "means": means,
            "covars": base["covars"][source],
        }
    )


def sample(bank: HMMBank, symbol: int, n_frames: int, rng: np.random.Generator) -> np.ndarray:
    state, frames = 0, []
    for _ in range(n_frames):
        frames.append(
            bank.means_[symbol, state]
            + np.sqrt(bank.covars_[symbol, state]) * rng.standard_normal(bank.n_features_)
        )
        state = int(rng.choice(bank.n_states, p=bank.transmat_[symbol, state]))
    return np.array(frames)


@pytest.mark.parametrize("implementation", ["numpy", "compiled", "hmmlearn"])
def test_shortlist_of_the_whole_bank_is_full_scoring(implementation: str, rng) -> None:
    bank = random_bank(rng, 40, 5, 4)
    X = rng.standard_normal((30, 4))
    full = bank.score(X, implementation=implementation)
    for n in (40, 41, 1000):
        assert sorted(bank.shortlist(X, n).tolist()) == list(range(40))
        got = bank.score(X, implementation=implementation, shortlist=n)
        np.testing.assert_array_equal(got, full)


@pytest.mark.parametrize("implementation", ["numpy", "compiled"])
def test_shortlisted_symbols_score_as_in_full_scoring(implementation: str, rng) -> None:
    bank = random_bank(rng, 300, 6, 5)
    X = rng.standard_normal((40, 5))
    full = bank.score(X, implementation=implementation)
    got = bank.score(X, implementation=implementation, shortlist=25)
    kept = np.flatnonzero(np.isfinite(got))
    assert kept.size == 25
    assert set(kept.tolist()) == set(bank.shortlist(X, 25).tolist())
    np.testing.assert_allclose(got[kept], full[kept], rtol=1e-12)
    symbols = np.array([7, 3, 299, 3, 0])
    np.testing.assert_allclose(
        bank.score_symbols(X, symbols, implementation=implementation), full[symbols], rtol=1e-12
    )


@pytest.mark.parametrize("topology", ["left-to-right", "ergodic"])
def test_prefilter_over_every_frame_bounds_the_log_likelihood(topology: str, rng) -> None:
    """Transitions cost nothing and any allowed state order is taken: an upper bound."""
    bank = random_bank(rng, 60, 6, 4, topology=topology)
    for n_frames in (1, 7, 30):
        X = 1.5 * rng.standard_normal((n_frames, 4))
        bound = n_frames * bank.prefilter(X, frames=n_frames)
        exact = bank.score(X)
        # float32 emissions: allow their rounding, nothing more.
        assert np.all(bound >= exact - 1e-4 * np.abs(exact) - 1e-3)


def test_prefilter_follows_left_to_right_order(rng) -> None:
    """A clip that visits a symbol's states backwards scores lower than forwards."""
    means = np.array([[0.0, 0.0], [10.0, 10.0]])[None]
    arrays = {
        "startprob": np.array([[1.0, 0.0]]),
        "transmat": np.array([[[0.5, 0.5], [0.0, 1.0]]]),
        "means": means,
        "covars": np.ones((1, 2, 2)),
    }
    bank = HMMBank.from_arrays(arrays)
    forwards = np.repeat(means[0], 5, axis=0)
    backwards = forwards[::-1]
    assert bank.prefilter(forwards, frames=10)[0] > bank.prefilter(backwards, frames=10)[0] + 10


def test_prefilter_ignores_padding_states(fitted_padded) -> None:
    bank, X = fitted_padded
    short = int(np.argmin(bank.n_states_))
    n = int(bank.n_states_[short])
    alone = HMMBank.from_arrays(
        {name: value[None] for name, value in bank.symbol_parameters(short).items()}
    )
    # The padding states (mean 0, unit variance) would fit a clip of zeros best.
    zeros = np.zeros((12, X.shape[1]))
    assert n < bank.n_states
    np.testing.assert_allclose(
        bank.prefilter(zeros, frames=12)[short], alone.prefilter(zeros, frames=12)[0], rtol=1e-5
    )


@pytest.fixture(scope="module")
def fitted_padded() -> tuple[HMMBank, np.ndarray]:
    rng = np.random.default_rng(11)
    X, lengths, symbols = synthetic_sequences(rng, [[40, 50], [5, 6], [45]], n_features=3)
    return HMMBank(8, n_iter=5, random_state=0).fit(X, lengths, symbols), X


def test_shortlist_keeps_the_best_symbol_of_a_large_bank(rng) -> None:
    """2000 symbols in families of 20 near-twins; clips drawn from random symbols."""
    bank = family_bank(rng, 100, 20)
    for symbol in rng.choice(bank.n_symbols_, 25, replace=False):
        X = sample(bank, int(symbol), int(rng.integers(15, 60)), rng)
        full = bank.score(X)
        best = int(np.argmax(full))
        assert best in bank.shortlist(X, 50).tolist()
        got = bank.score(X, shortlist=50)
        assert int(np.argmax(got)) == best
        assert got[best] == pytest.approx(full[best], rel=1e-12)


def test_shortlist_is_ordered_by_prefilter_and_breaks_ties_by_index(rng) -> None:
    bank = random_bank(rng, 10, 3, 2).to_arrays()
    for name in ("means", "covars"):
        bank[name] = np.repeat(bank[name][:1], 10, axis=0)  # ten identical symbols
    twins = HMMBank.from_arrays(bank)
    X = rng.standard_normal((9, 2))
    assert twins.shortlist(X, 4).tolist() == [0, 1, 2, 3]
    other = random_bank(rng, 50, 3, 2)
    scores = other.prefilter(X)
    order = other.shortlist(X, 50)
    assert np.all(np.diff(scores[order]) <= 0)


def test_merged_states_prefilter(rng) -> None:
    """Merging states: exact when every group holds identical states, ignored when it would
    not merge anything or the bank is not left-to-right."""
    arrays = random_bank(rng, 30, 8, 3).to_arrays()
    for name in ("means", "covars"):
        arrays[name] = np.repeat(arrays[name][:, ::2], 2, axis=1)  # states 2i and 2i + 1 alike
    bank = HMMBank.from_arrays(arrays)
    X = rng.standard_normal((25, 3))
    full = bank.prefilter(X, frames=25)
    np.testing.assert_allclose(bank.prefilter(X, frames=25, states=4), full, rtol=1e-5)
    assert not np.allclose(bank.prefilter(X, frames=25, states=2), full, rtol=1e-3)
    np.testing.assert_array_equal(bank.prefilter(X, frames=25, states=8), full)
    np.testing.assert_array_equal(bank.prefilter(X, frames=25, states=50), full)
    ergodic = random_bank(rng, 10, 4, 3, topology="ergodic")
    np.testing.assert_array_equal(ergodic.prefilter(X, states=2), ergodic.prefilter(X))


def test_merged_states_keep_padded_symbols_apart(fitted_padded) -> None:
    bank, X = fitted_padded
    bank.prefilter(X, states=3)
    merged = bank._merged[3]
    assert merged.n_states_.tolist() == np.minimum(bank.n_states_, 3).tolist()
    assert np.all(merged.means_[merged.n_states_ < 3, 2] == 0.0)
    got = bank.prefilter(np.zeros((9, X.shape[1])), frames=9, states=3)
    assert np.all(np.isfinite(got))


def test_merged_states_shortlist_keeps_the_best_symbol(rng) -> None:
    """Merged states approximate motion whose consecutive states are alike (a smooth path
    through pose space, as fitted on real motion); families of near-twins as above."""
    bank = family_bank(rng, 100, 20).to_arrays()
    smooth = np.cumsum(0.5 * rng.standard_normal((100, 8, 6)), axis=1)
    bank["means"] = np.repeat(smooth, 20, axis=0) + 0.3 * rng.standard_normal((2000, 8, 6))
    bank = HMMBank.from_arrays(bank)
    for symbol in rng.choice(bank.n_symbols_, 15, replace=False):
        X = sample(bank, int(symbol), int(rng.integers(15, 60)), rng)
        best = int(np.argmax(bank.score(X)))
        assert best in bank.shortlist(X, 100, states=4).tolist()
        assert int(np.argmax(bank.score(X, shortlist=100, prefilter_states=4))) == best


@pytest.mark.parametrize("bad", [0, -3, 2.5, True, "10", None])
def test_bad_shortlist_sizes_raise(bad, rng) -> None:
    bank = random_bank(rng, 5, 3, 2)
    X = rng.standard_normal((6, 2))
    with pytest.raises(ValueError, match="n must be a positive int"):
        bank.shortlist(X, bad)
    if bad is not None:  # None means no shortlist in score()
        with pytest.raises(ValueError, match="shortlist must be a positive int"):
            bank.score(X, shortlist=bad)


def test_bad_prefilter_arguments_raise(rng) -> None:
    bank = random_bank(rng, 5, 3, 2)
    X = rng.standard_normal((6, 2))
    with pytest.raises(ValueError, match="frames must be a positive int"):
        bank.prefilter(X, frames=0)
    with pytest.raises(ValueError, match="frames must be a positive int"):
        bank.score(X, shortlist=2, prefilter_frames=-1)
    with pytest.raises(ValueError, match="states must be a positive int"):
        bank.prefilter(X, states=0)
    with pytest.raises(ValueError, match="X has 3 features but the bank was fit with 2"):
        bank.shortlist(np.zeros((4, 3)), 2)
    with pytest.raises(ValueError, match="implementation must be one of"):
        bank.score(X, shortlist=2, implementation="fast")
    with pytest.raises(ValueError, match="not fitted"):
        HMMBank().prefilter(X)
    with pytest.raises(ValueError, match=r"symbols must be in 0\.\.4 \(got \[5, -1\]\)"):
        bank.score_symbols(X, [1, 5, -1])
    with pytest.raises(ValueError, match="non-empty 1-D array of ints"):
        bank.score_symbols(X, [])
    with pytest.raises(ValueError, match="non-empty 1-D array of ints"):
        bank.score_symbols(X, [0.5])


@pytest.mark.parametrize("preset", ["paper", "default"])
def test_describer_recognises_among_the_shortlist(preset: str) -> None:
    """Per-segment symbols with a shortlist of 6 of 24: the same best symbol as scoring them
    all, and no symbol outside the shortlist is listed or weighted."""
    rng = np.random.default_rng(3)
    actions = ("walk", "wave", "squat", "bow", "kick", "jump")
    segments, sentences = [], []
    for action in actions:
        for _ in range(4):
            segments.append(extract_features(make_motion(action, rng=rng, duration_s=2.0)))
            sentences.append(list(DEMO_SENTENCES[action][:2]))
    config = PRESETS[preset].replace(
        grouping="per-segment", n_states=5, n_iter=3, shortlist=6, prefilter_from=20
    )
    describer = Describer(config).fit(segments, sentences)
    assert describer.n_symbols == 24
    if describer.neighbours is not None:
        # The nearest segments' vote at its largest share: still no mass outside the shortlist.
        describer.neighbours.anywhere_share = max(ANYWHERE_SHARES)
    full = config.replace(shortlist=0)
    too_few = config.replace(prefilter_from=25)
    for action in actions:
        clip = extract_features(make_motion(action, rng=rng, duration_s=2.0))
        log_likelihoods = describer.symbol_log_likelihoods(clip)
        assert np.sum(np.isfinite(log_likelihoods)) == 6
        description = describer.describe(clip, k=5)
        assert all(np.isfinite(ll) for _, ll in description.symbols)
        _, posterior = describer.symbol_posterior(clip)
        assert np.all(posterior[~np.isfinite(log_likelihoods)] == 0.0)
        describer.config = full
        reference = describer.describe(clip, k=5)
        describer.config = too_few  # a bank smaller than prefilter_from is scored in full
        assert np.all(np.isfinite(describer.symbol_log_likelihoods(clip)))
        describer.config = config
        best = reference.symbols[0][0]
        assert np.isfinite(log_likelihoods[best])
        assert description.symbols[0][0] == best


def test_describer_config_refuses_a_bad_shortlist() -> None:
    config = PRESETS["default"].replace(shortlist=-1)
    with pytest.raises(ValueError, match="shortlist must be an int >= 0"):
        Describer(config).fit([np.zeros((10, 73))], [["a person walks"]])
    config = PRESETS["default"].replace(prefilter_from=-2)
    with pytest.raises(ValueError, match="prefilter_from must be an int >= 0"):
        Describer(config).fit([np.zeros((10, 73))], [["a person walks"]])
    config = PRESETS["default"].replace(prefilter_states=1.5)
    with pytest.raises(ValueError, match="prefilter_states must be an int >= 0"):
        Describer(config).fit([np.zeros((10, 73))], [["a person walks"]])


def test_concurrent_first_prefilters_agree_and_build_once(rng) -> None:
    bank = random_bank(rng, 200, 6, 4)
    X = rng.standard_normal((20, 4))
    with ThreadPoolExecutor(4) as pool:
        merged = list(pool.map(lambda _: bank.prefilter(X, states=3), range(8)))
        full = list(pool.map(lambda _: bank.prefilter(X), range(8)))
    for got in merged[1:]:
        np.testing.assert_array_equal(got, merged[0])
    for got in full[1:]:
        np.testing.assert_array_equal(got, full[0])
    assert list(bank._merged) == [3]


def test_a_bank_over_read_only_arrays_shares_them_and_its_prefilter_weights(rng) -> None:
    """A bank loaded from memory-mapped arrays keeps them (no private copy) and takes the
    prefilter's weights from them instead of building its own."""
    bank = random_bank(rng, 300, 6, 5)
    X = rng.standard_normal((40, 5))
    arrays = bank.to_arrays(prefilter=True)
    assert arrays["prefilter_weights"].dtype == np.float32
    assert arrays["prefilter_weights"].shape == (6, 300, 11)
    for array in arrays.values():
        array.flags.writeable = False  # as a read-only memory map is
    shared = HMMBank.from_arrays(arrays)
    assert np.shares_memory(shared.means_, arrays["means"])
    assert np.shares_memory(shared._prefilter_weights, arrays["prefilter_weights"])
    np.testing.assert_array_equal(shared.prefilter(X), bank.prefilter(X))
    np.testing.assert_array_equal(shared.score(X, shortlist=20), bank.score(X, shortlist=20))
    np.testing.assert_array_equal(shared.score(X), bank.score(X))
    wrong = {**arrays, "prefilter_weights": arrays["prefilter_weights"][:, :10]}
    with pytest.raises(ValueError, match="prefilter_weights must have shape"):
        HMMBank.from_arrays(wrong)


def test_a_shortlisted_score_does_not_build_the_whole_banks_scoring_parameters(rng) -> None:
    """The stacked float64 weights of every symbol (~350 MB at 15,000 symbols) are built only
    by a call that scores every symbol, never by a shortlist's."""
    bank = HMMBank.from_arrays(random_bank(rng, 300, 6, 5).to_arrays())
    X = rng.standard_normal((40, 5))
    bank.score(X, shortlist=20)
    assert bank._blocks is None
    bank.score(X)
    assert bank._blocks is not None


def test_a_saved_prefiltered_describer_describes_alike_when_memory_mapped(tmp_path) -> None:
    """Through the model file (arrays memory-mapped, prefilter weights stored), the same
    symbols and sentences as the describer that was saved."""
    from app.motion.features import FeatureConfig
    from app.training import model_file
    from app.training.dataset import PairsSegment
    from app.training.trained_model import load_trained_model, save_trained_model, train_model

    rng = np.random.default_rng(5)
    actions = ("walk", "wave", "squat", "bow", "kick", "jump")
    segments, features = [], []
    for action in actions:
        for i in range(4):
            features.append(extract_features(make_motion(action, rng=rng, duration_s=2.0)))
            segments.append(
                PairsSegment(f"{action}{i}.bvh", None, None, DEMO_SENTENCES[action][:2])
            )
    config = PRESETS["default"].replace(
        grouping="per-segment", n_states=5, n_iter=3, shortlist=6, prefilter_from=20
    )
    model = train_model(segments, features, config, FeatureConfig())
    path = save_trained_model(tmp_path / "m.msm", model)
    with_weights, _ = model_file.load_model(path)
    assert "bank.prefilter_weights" in with_weights
    previous = model_file.MAP_FROM_BYTES
    model_file.MAP_FROM_BYTES = 1  # map every array of this small model
    try:
        loaded = load_trained_model(path)
    finally:
        model_file.MAP_FROM_BYTES = previous
    assert not loaded.describer.bank.means_.flags.writeable
    for action in actions:
        clip = extract_features(make_motion(action, rng=rng, duration_s=2.0))
        got, want = loaded.describer.describe(clip, k=5), model.describer.describe(clip, k=5)
        assert got.symbols == want.symbols
        assert got.sentences == want.sentences
