"""Within-symbol neighbours: a merged symbol's mass goes to the segments nearest the motion,
as sharply as held-out groups say."""

from __future__ import annotations

import numpy as np
import pytest

from app.learning.meanings import MeaningTable, phrase_tables
from app.learning.neighbours import (
    ANYWHERE_SHARES,
    WithinSymbolNeighbours,
    among_scored,
    blend,
    fit_temperature,
    lead_rows,
)
from app.learning.recognition import DescriptorModel

KICK, RUN, BOW = (1,), (2,), (3,)
SUBJECT = (0,)


def meaning_of(rest: tuple[int, ...]) -> tuple[str, ...]:
    return tuple(str(i) for i in rest)


def _merged_symbol() -> tuple[np.ndarray, np.ndarray, DescriptorModel]:
    # Symbol 0 merged a kick (descriptor near 0) and a run (near 10); symbol 1 is two bows.
    descriptors = np.array([[0.0, 0.0], [10.0, 0.0], [5.0, 8.0], [5.2, 8.1]])
    symbols = np.array([0, 0, 1, 1])
    return descriptors, symbols, DescriptorModel().fit(descriptors, symbols)


def test_mass_stays_with_each_symbol_and_goes_to_the_nearest_of_its_segments():
    descriptors, symbols, model = _merged_symbol()
    neighbours = WithinSymbolNeighbours(descriptors, symbols, model, temperature=1.0)
    weights = neighbours.posterior(np.array([0.8, 0.2]), np.array([9.5, 0.0]), n_top=2)
    assert weights.sum() == pytest.approx(1.0)
    assert weights[:2].sum() == pytest.approx(0.8) and weights[2:].sum() == pytest.approx(0.2)
    assert weights[1] > 0.7  # the run, nearest the motion
    # An infinite temperature is the symbol's even spread: the symbol table's own evidence.
    even = WithinSymbolNeighbours(descriptors, symbols, model, temperature=float("inf"))
    assert even.posterior(np.array([0.8, 0.2]), np.array([9.5, 0.0]), 2) == pytest.approx(
        [0.4, 0.4, 0.1, 0.1]
    )
    # Only the n_top most probable symbols' segments are weighed.
    assert neighbours.posterior(np.array([0.8, 0.2]), np.array([9.5, 0.0]), 1)[2:].sum() == 0.0


def test_a_merged_symbols_meanings_follow_the_motion_not_the_symbols_even_split():
    descriptors, symbols, model = _merged_symbol()
    said = [[(SUBJECT, KICK)], [(SUBJECT, RUN)], [(SUBJECT, BOW)], [(SUBJECT, BOW)]]
    per_segment = MeaningTable(phrase_tables(said, [0, 1, 2, 3], 4, meaning_of), meaning_of)
    per_symbol = MeaningTable(phrase_tables(said, symbols.tolist(), 2, meaning_of), meaning_of)
    posterior = np.array([0.9, 0.1])
    neighbours = WithinSymbolNeighbours(descriptors, symbols, model, temperature=1.0)
    near_run = neighbours.posterior(posterior, np.array([9.8, 0.2]), 2)
    near_kick = neighbours.posterior(posterior, np.array([0.3, -0.1]), 2)
    # By symbol, kick and run tie at 0.45 whatever the motion; by neighbours they do not.
    assert per_symbol.evidence(meaning_of(KICK), posterior) == pytest.approx(0.45)
    assert per_symbol.evidence(meaning_of(RUN), posterior) == pytest.approx(0.45)
    assert per_segment.evidence(meaning_of(RUN), near_run) > 0.6
    assert per_segment.evidence(meaning_of(KICK), near_kick) > 0.6
    ranked = per_segment.rank(near_run, 3, int(np.count_nonzero(near_run)))
    assert [key for key, _ in ranked] == [meaning_of(RUN), meaning_of(KICK), meaning_of(BOW)]
    # A pure symbol's meaning keeps its evidence: the bows' segments both said it.
    assert per_segment.evidence(meaning_of(BOW), near_run) == pytest.approx(0.1)


def test_the_nearest_segments_of_any_symbol_vote_and_a_share_of_the_posterior_goes_to_them():
    descriptors, symbols, model = _merged_symbol()
    neighbours = WithinSymbolNeighbours(descriptors, symbols, model, temperature=1.0)
    motion = np.array([5.1, 7.9])  # a bow, which the recognisers put in symbol 0
    recognised = np.array([0.9, 0.1])
    near = neighbours.anywhere(motion, n_nearest=2)
    assert near.sum() == pytest.approx(1.0)
    assert near[:2].sum() == 0.0  # only the 2 nearest segments, the bows, whatever their symbol
    assert neighbours.anywhere(motion, n_nearest=1).tolist() == [0.0, 0.0, 1.0, 0.0]
    vote = neighbours.vote(motion, n_symbols=2)
    assert vote.sum() == pytest.approx(1.0) and vote[1] > 0.99
    assert blend(recognised, vote, 0.0) is recognised  # no share: the recognisers alone
    blended = blend(recognised, vote, 0.5)
    assert blended == pytest.approx(0.5 * recognised + 0.5 * vote) and blended.sum() == 1.0
    assert int(np.argmax(blended)) == 1
    # The first meaning is chosen by the symbol whose rows weigh most: the bows', once blended.
    within = neighbours.posterior(recognised, motion, 2)
    assert lead_rows(symbols, within) == {0, 1}
    assert lead_rows(symbols, neighbours.posterior(blended, motion, 2)) == {2, 3}
    # The share travels with the model; arrays saved before it existed read 0.
    neighbours.anywhere_share = 0.5
    arrays = neighbours.to_arrays()
    assert WithinSymbolNeighbours.from_arrays(arrays).anywhere_share == 0.5
    del arrays["anywhere_share"]
    assert WithinSymbolNeighbours.from_arrays(arrays).anywhere_share == 0.0
    assert 0.0 in ANYWHERE_SHARES  # the folds may always keep the recognisers alone
    assert 1.0 not in ANYWHERE_SHARES  # the vote alone would rule out symbols no near segment holds


def test_the_vote_cannot_bring_back_a_symbol_the_prefilter_ruled_out():
    """A large bank scores a shortlist; the others score -inf and keep no posterior, even when
    the nearest training segment is theirs."""
    scores = np.array([1.0, -np.inf, 0.5, -np.inf])
    vote = np.array([0.1, 0.6, 0.1, 0.2])
    kept = among_scored(vote, scores)
    assert kept == pytest.approx([0.5, 0.0, 0.5, 0.0])
    recognised = np.array([0.7, 0.0, 0.3, 0.0])
    blended = blend(recognised, kept, 0.5)
    assert blended[[1, 3]].tolist() == [0.0, 0.0] and blended.sum() == pytest.approx(1.0)
    # No scored symbol has a vote: the recognisers' posterior stands as it is.
    nobody = among_scored(np.array([0.0, 0.7, 0.0, 0.3]), scores)
    assert nobody.tolist() == [0.0, 0.0, 0.0, 0.0]
    assert blend(recognised, nobody, 0.5) is recognised


def test_round_trip_and_bad_input():
    descriptors, symbols, model = _merged_symbol()
    neighbours = WithinSymbolNeighbours(descriptors, symbols, model, temperature=1.0)
    again = WithinSymbolNeighbours.from_arrays(neighbours.to_arrays())
    query, posterior = np.array([3.0, 1.0]), np.array([0.6, 0.4])
    assert again.posterior(posterior, query, 2) == pytest.approx(
        neighbours.posterior(posterior, query, 2)
    )
    with pytest.raises(ValueError, match="temperature"):
        WithinSymbolNeighbours(descriptors, symbols, model, temperature=0.0)
    with pytest.raises(ValueError, match="descriptors"):
        WithinSymbolNeighbours(descriptors[:3], symbols, model, temperature=1.0)


def _two_motions_in_one_symbol(rng: np.random.Generator, meanings_follow_motion: bool):
    """One symbol of 40 segments from 8 groups: half near (0, 0), half near (6, 0)."""
    near_zero = np.arange(40) % 2 == 0
    descriptors = np.where(near_zero[:, None], 0.0, 6.0) * np.array([1.0, 0.0])
    descriptors = descriptors + rng.normal(0.0, 1.0, (40, 2))
    descriptors = np.vstack([descriptors, rng.normal(20.0, 1.0, (4, 2))])  # a second symbol
    symbols = np.array([0] * 40 + [1] * 4)
    groups = [f"g{i % 8}" for i in range(44)]
    if meanings_follow_motion:
        said = [("kick",) if z else ("run",) for z in near_zero]
    else:
        said = [("kick",) if rng.random() < 0.5 else ("run",) for _ in near_zero]
    meanings = [{key: 1.0} for key in said] + [{("bow",): 1.0}] * 4
    return descriptors, symbols, groups, meanings


def test_the_temperature_is_finite_only_where_near_segments_say_the_same():
    rng = np.random.default_rng(0)
    print("seed 0")
    descriptors, symbols, groups, meanings = _two_motions_in_one_symbol(rng, True)
    model = DescriptorModel().fit(descriptors, symbols)
    assert np.isfinite(fit_temperature(descriptors, symbols, groups, meanings, model))
    descriptors, symbols, groups, meanings = _two_motions_in_one_symbol(rng, False)
    model = DescriptorModel().fit(descriptors, symbols)
    assert fit_temperature(descriptors, symbols, groups, meanings, model) == float("inf")
    # One group only: nothing to hold out, so every segment weighs the same.
    assert fit_temperature(descriptors, symbols, ["g"] * 44, meanings, model) == float("inf")


@pytest.mark.slow
@pytest.mark.shared_data
def test_a_small_real_crowds_top_sentences_name_the_right_motion_more_often(shared_data):
    """Real clips, a small real crowd (30 clips x 2 sentences, as bench_accuracy.py draws it):
    its symbols merge walks in different directions and other actions; weighing the merged
    symbols' segments by closeness makes the top sentence describe the test clip's action
    (label acc) more often on every draw."""
    import sys
    from pathlib import Path

    from app.learning.describer_config import PRESETS
    from app.motion.features import FeatureConfig
    from app.training.dataset import load_segment_features, read_pairs
    from app.training.evaluating import evaluate_split

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
    from bench_accuracy import small_crowd

    segments = read_pairs(shared_data / "crowd-kit" / "bandai-1-pairs.csv", split_column="split")
    trimmed, draws = small_crowd(segments)
    features = load_segment_features(trimmed, shared_data / "bandai-1", FeatureConfig())
    # Ranks do not need the calibration; the nearest segments of any symbol are the next test's.
    quick = PRESETS["default"].replace(probability_folds=0, anywhere_vote=False)
    configs = [
        quick.replace(name="neighbours"),
        quick.replace(name="even", within_symbol_neighbours=False),
    ]
    gains = []
    for train, test in draws:
        with_neighbours, even = evaluate_split(trimmed, features, train, test, configs, k=5)
        gains.append(
            (with_neighbours.report.label_accuracy or 0.0) - (even.report.label_accuracy or 0.0)
        )
    print("label acc gains per draw:", gains)
    assert min(gains) > 0.0 and float(np.mean(gains)) >= 0.08, gains


@pytest.mark.slow
@pytest.mark.shared_data
def test_a_small_real_crowd_gains_from_the_nearest_segments_vote(shared_data):
    """Real clips, the small real crowd again: with two or three performances an action, the
    recognisers put about 1 test clip in 5 in a symbol without its action. The held-out folds
    give the nearest segments' vote a share of the posterior on every draw, and the top
    sentence names the right action (label acc) more often over the draws, and on no draw less
    often. The size of the gain moves with the machine (0.07 on one, 0.04 on another: the fits'
    floating point, which two sentences a clip turn into different choices); more than 2 of
    the 90 test clips is asked."""
    import sys
    from pathlib import Path

    from app.learning.describer_config import PRESETS
    from app.motion.features import FeatureConfig
    from app.training.dataset import load_segment_features, read_pairs
    from app.training.evaluating import evaluate_split

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
    from bench_accuracy import small_crowd

    segments = read_pairs(shared_data / "crowd-kit" / "bandai-1-pairs.csv", split_column="split")
    trimmed, draws = small_crowd(segments)
    features = load_segment_features(trimmed, shared_data / "bandai-1", FeatureConfig())
    default = PRESETS["default"]
    assert default.anywhere_vote
    configs = [default, default.replace(name="recognisers alone", anywhere_vote=False)]
    gains, shares = [], []
    models: dict = {}
    for train, test in draws:
        voted, alone = evaluate_split(
            trimmed,
            features,
            train,
            test,
            configs,
            k=5,
            on_model=lambda name, model: models.__setitem__(name, model),
        )
        shares.append(models[default.name].describer.neighbours.anywhere_share)
        gains.append((voted.report.label_accuracy or 0.0) - (alone.report.label_accuracy or 0.0))
    print("shares:", shares, "label acc gains per draw:", gains)
    assert min(shares) > 0.0, shares
    assert min(gains) >= 0.0 and float(np.mean(gains)) > 2 / 90, gains


def test_the_votes_share_is_the_one_under_which_held_out_symbols_are_likeliest():
    from app.learning._describer_fit import _vote_share

    # The recognisers give each held-out segment's own symbol 0.2; the vote is sure and right
    # on most segments but gives 0 on one: a share, not all of it.
    mostly_right = [(0.2, 1.0)] * 8 + [(0.2, 0.0)] * 2
    assert 0.0 < _vote_share(mostly_right, ANYWHERE_SHARES) < 1.0
    # A vote that adds nothing the recognisers do not say keeps the recognisers alone.
    assert _vote_share([(0.6, 0.6)] * 5, ANYWHERE_SHARES) == 0.0
    assert _vote_share([(0.9, 0.1)] * 5, ANYWHERE_SHARES) == 0.0
    assert _vote_share([], ANYWHERE_SHARES) == 0.0
