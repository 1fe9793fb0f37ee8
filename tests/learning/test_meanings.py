"""The meaning table (support, evidence, ranking) and the meaning calibration."""

from __future__ import annotations

import numpy as np
import pytest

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
