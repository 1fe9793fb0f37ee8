"""The meaning table (support, evidence, ranking) and the meaning calibration."""

from __future__ import annotations

import numpy as np
import pytest

from app.learning._describer_arrays import _phrase_arrays, _phrases_from_arrays
from app.learning.evaluation import expected_calibration_error
from app.learning.meanings import (
    MeaningCalibration,
    MeaningTable,
    ShownMeaning,
    calibration_inputs,
    phrase_tables,
    top_indices,
)

# Word ids stand for words; a meaning here is just the rest's ids as strings.
KICK, RUN, DASH, PUNCH, BOW = (1,), (2,), (3,), (4,), (5,)
SUBJECT = (0,)


def meaning_of(rest: tuple[int, ...]) -> tuple[str, ...]:
    return tuple(str(i) for i in rest)


def test_support_is_the_share_of_a_symbols_segments_that_said_the_meaning():
    # Symbol 0 merged four motions (one segment each, two sentences each); symbol 1 is pure.
    segments = [
        [(SUBJECT, KICK), (SUBJECT, KICK)],
        [(SUBJECT, RUN), (SUBJECT, RUN)],
        [(SUBJECT, DASH), (SUBJECT, RUN)],
        [(SUBJECT, PUNCH), (SUBJECT, PUNCH)],
        [(SUBJECT, BOW), (SUBJECT, BOW)],
        [(SUBJECT, BOW), (SUBJECT, BOW)],
    ]
    tables = phrase_tables(segments, [0, 0, 0, 0, 1, 1], 2, meaning_of)
    support = {p.rest: p.support for p in tables[0]}
    assert support == {KICK: 0.25, RUN: 0.5, DASH: 0.25, PUNCH: 0.25}
    assert [(p.rest, p.weight, p.support) for p in tables[1]] == [(BOW, 2.0, 1.0)]

    table = MeaningTable(tables, meaning_of)
    sure_of_symbol_0 = np.array([0.9, 0.1])
    # Contradictory meanings of the merged symbol cannot all be high: each is at most its share.
    evidence = {m: table.evidence(meaning_of(m), sure_of_symbol_0) for m in (KICK, RUN, PUNCH)}
    assert evidence == pytest.approx({KICK: 0.225, RUN: 0.45, PUNCH: 0.225})
    assert table.evidence(meaning_of(BOW), sure_of_symbol_0) == pytest.approx(0.1)
    assert table.evidence(("never", "said"), sure_of_symbol_0) == 0.0
    assert table.strongest_owner(meaning_of(RUN), sure_of_symbol_0) == 0
    assert table.strongest_owner(("never", "said"), sure_of_symbol_0) is None
    # Ranked by how likely the crowd would say each: run (0.9 x 1.5 / 4), then kick and punch
    # (0.9 x 1 / 4, tied: the shorter, then the first key), ahead of bow (0.1) and dash.
    ranked = table.rank(sure_of_symbol_0, 3, 2)
    assert [key for key, _ in ranked] == [meaning_of(RUN), meaning_of(KICK), meaning_of(PUNCH)]
    assert [key for key, _ in table.rank(sure_of_symbol_0, 9, 2, visible={("5",)})] == [("5",)]


def _draw(n: int, rng: np.random.Generator) -> tuple[list[ShownMeaning], list[bool]]:
    """Shown meanings whose chance of being right is a known function of their inputs."""
    shown, correct = [], []
    for _ in range(n):
        evidence, top = rng.uniform(0.05, 0.95), rng.uniform(0.3, 0.99)
        z = 1.5 * np.log(evidence / (1 - evidence)) + 0.7 * np.log(top / (1 - top)) - 1.5
        shown.append(ShownMeaning(evidence, top))
        correct.append(bool(rng.uniform() < 1 / (1 + np.exp(-z))))
    return shown, correct


def test_calibration_learns_how_often_held_out_meanings_were_right():
    rng = np.random.default_rng(7)
    train, train_correct = _draw(3000, rng)
    test, test_correct = _draw(3000, rng)
    calibration = MeaningCalibration().fit(train, train_correct)
    predicted = calibration.predict(test).tolist()
    # Evidence taken at face value is off; the fitted probabilities are calibrated on new draws.
    raw = [m.evidence for m in test]
    assert expected_calibration_error(raw, test_correct) > 0.05
    assert expected_calibration_error(predicted, test_correct) < 0.03
    # The slopes are found (logistic regression's estimate, within sampling error).
    assert calibration.coef_ == pytest.approx([1.5, 0.7], abs=0.25)
    assert calibration.intercept_ == pytest.approx(-1.5, abs=0.3)
    restored = MeaningCalibration.from_arrays(calibration.to_arrays())
    assert restored.predict(test) == pytest.approx(calibration.predict(test))


def test_calibration_with_one_outcome_says_the_shrunk_rate_and_inputs_are_checked():
    shown = [ShownMeaning(0.5, 0.9)] * 8
    always = MeaningCalibration().fit(shown, [True] * 8)
    assert always.predict(shown[:1])[0] == pytest.approx(0.9)  # (8 + 1) / (8 + 2)
    with pytest.raises(ValueError, match="non-empty"):
        MeaningCalibration().fit([], [])
    with pytest.raises(ValueError, match="matching"):
        MeaningCalibration().fit(shown, [True])
    arrays = always.to_arrays()
    arrays["coef"] = arrays["coef"][:1]
    with pytest.raises(ValueError, match="slopes"):
        MeaningCalibration.from_arrays(arrays)
    # Evidence of 0 or 1 is clipped before its logit: finite inputs, a probability out.
    assert np.isfinite(calibration_inputs([ShownMeaning(0.0, 1.0)])).all()


def test_top_indices_is_the_stable_sorts_head():
    rng = np.random.default_rng(3)
    print("seed 3")
    for _ in range(200):
        values = rng.integers(0, 5, size=int(rng.integers(1, 40))).astype(float) / 4
        n = int(rng.integers(0, len(values) + 3))
        want = np.argsort(-values, kind="stable")[:n]
        assert top_indices(values, n).tolist() == want.tolist()


def test_calibration_with_closeness_learns_its_slope_and_round_trips():
    rng = np.random.default_rng(11)
    print("seed 11")
    shown, correct = [], []
    for _ in range(3000):
        evidence, top, closeness = rng.uniform(0.05, 0.95), rng.uniform(0.3, 0.99), -rng.uniform()
        z = np.log(evidence / (1 - evidence)) + 2.0 * closeness + 0.5
        shown.append(ShownMeaning(evidence, top, closeness))
        correct.append(bool(rng.uniform() < 1 / (1 + np.exp(-z))))
    calibration = MeaningCalibration(with_closeness=True).fit(shown, correct)
    assert calibration.coef_ == pytest.approx([1.0, 0.0, 2.0], abs=0.3)
    restored = MeaningCalibration.from_arrays(calibration.to_arrays())
    assert restored.with_closeness
    assert restored.predict(shown[:50]) == pytest.approx(calibration.predict(shown[:50]))
    # A calibration saved without the closeness (two slopes) still loads, and ignores it.
    plain = MeaningCalibration().fit(shown, correct)
    again = MeaningCalibration.from_arrays(plain.to_arrays())
    assert not again.with_closeness
    assert again.predict(shown[:50]) == pytest.approx(plain.predict(shown[:50]))


IS_RUNNING, RUN_FORWARD = (9, 2), (2, 3)
A, B, C, D = (0,), (10,), (11,), (12,)


def meaning_without_is(rest: tuple[int, ...]) -> tuple[str, ...]:
    """As phrasing.meaning_key drops forms of "be": "is running" and "runs" are one meaning."""
    return tuple(str(i) for i in rest if i != 9)


def test_by_wording_ranks_and_writes_the_sentence_most_often_written_word_for_word():
    # Three segments of one symbol, five sentences each: "runs forward" twice, always after
    # subject A; the meaning "runs" three times, in two wordings after three subjects.
    segment = [(A, RUN_FORWARD), (A, RUN_FORWARD), (B, IS_RUNNING), (C, RUN), (D, IS_RUNNING)]
    tables = phrase_tables([segment] * 3, [0, 0, 0], 1, meaning_without_is)
    shares = {p.rest: (p.subject, p.subject_share) for p in tables[0]}
    assert shares == {RUN: (C, 1.0), IS_RUNNING: (B, 0.5), RUN_FORWARD: (A, 1.0)}

    table = MeaningTable(tables, meaning_without_is)
    sure = np.array([1.0])
    # By meaning: "runs" (0.6 of the sentences) first, in its most common rest "is running"
    # after that rest's first-written most common subject.
    by_meaning = table.rank(sure, 2, 1)
    assert [(key, phrase.subject, phrase.rest) for key, phrase in by_meaning] == [
        (("2",), B, IS_RUNNING),
        (("2", "3"), A, RUN_FORWARD),
    ]
    # Word for word, "A runs forward" is written by 0.4 of the crowd, "B is running" and "C
    # runs" by 0.2 each: shrunk by one segment's worth towards the crowd's overall share
    # (0.6), "runs" keeps (0.6 + 0.6) / (1.8 + 1) of its 0.6 and "runs forward" (1.2 + 0.6) /
    # (1.2 + 1) of its 0.4, so "runs forward" leads; "runs" is written "C runs" (the shorter
    # rest of two equally common whole sentences).
    assert table.concentration() == pytest.approx({("2",): 1.2 / 2.8, ("2", "3"): 1.8 / 2.2})
    by_wording = table.rank(sure, 2, 1, by_wording=True)
    assert [(key, phrase.subject, phrase.rest) for key, phrase in by_wording] == [
        (("2", "3"), A, RUN_FORWARD),
        (("2",), C, RUN),
    ]
    # With a subject asked for (describe --subject), only the rest is the crowd's: "is running"
    # is its most common, (1.2 + 0.8) / (1.8 + 1) of "runs", against (1.2 + 0.8) / (1.2 + 1).
    assert table.concentration(whole_sentence=False) == pytest.approx(
        {("2",): 2.0 / 2.8, ("2", "3"): 2.0 / 2.2}
    )
    by_rest = table.rank(sure, 2, 1, by_wording=True, whole_sentence=False)
    assert [(key, phrase.rest) for key, phrase in by_rest] == [
        (("2",), IS_RUNNING),
        (("2", "3"), RUN_FORWARD),
    ]
    # The evidence (the shown probability's input) is about the meaning either way.
    assert table.evidence(("2",), sure) == pytest.approx(1.0)

    # Saved and loaded with the model, shares and all.
    arrays = _phrase_arrays("phrases", tables)
    assert _phrases_from_arrays(arrays, "phrases", 1) == tables
    del arrays["phrases.subject_share"]  # a model saved before shares were kept
    assert {p.subject_share for p in _phrases_from_arrays(arrays, "phrases", 1)[0]} == {1.0}


@pytest.mark.slow
@pytest.mark.shared_data
def test_real_crowds_top_sentence_matches_a_reference_more_often_by_whole_sentence(shared_data):
    """Real clips and the real crowd, its four style folds: written and ranked by the whole
    sentence the crowd writes most often word for word, the top sentence is one of the test
    clip's own references (acc@1) more often on every fold, and names the right action (label
    acc) as often."""
    import sys
    from pathlib import Path

    from app.learning.describer_config import PRESETS
    from app.motion.features import FeatureConfig
    from app.training.dataset import load_segment_features, read_pairs
    from app.training.evaluating import evaluate_split

    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
    from bench_accuracy import folds_by_style

    segments = read_pairs(shared_data / "crowd-kit" / "bandai-1-pairs.csv", split_column="split")
    features = load_segment_features(segments, shared_data / "bandai-1", FeatureConfig())
    quick = PRESETS["default"].replace(probability_folds=0)  # ranks do not need the calibration
    configs = [
        quick.replace(name="whole sentence", rank_by_wording=True),
        quick.replace(name="meaning", rank_by_wording=False),
    ]
    gains, label_gains = [], []
    for train, test in folds_by_style(segments):
        by_sentence, by_meaning = evaluate_split(segments, features, train, test, configs, k=5)
        gains.append(by_sentence.report.accuracy_at_k[0] - by_meaning.report.accuracy_at_k[0])
        label_gains.append(
            (by_sentence.report.label_accuracy or 0.0) - (by_meaning.report.label_accuracy or 0.0)
        )
    print("acc@1 gains per fold:", gains, "label acc gains:", label_gains)
    assert min(gains) > 0.0 and float(np.mean(gains)) >= 0.04, gains
    assert min(label_gains) >= 0.0, label_gains
