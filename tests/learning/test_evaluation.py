import math

import numpy as np
import pytest

from app.learning.evaluation import (
    accuracy_at_k,
    corpus_bleu,
    evaluate_sentences,
    first_correct_rank,
    rouge_l,
)


def words(s: str) -> list[str]:
    return s.split()


def test_first_correct_rank_finds_any_reference():
    hyps = [words("a person is"), words("a person walks"), words("he walks")]
    refs = [words("he walks"), words("a person walks")]
    assert first_correct_rank(hyps, refs) == 2
    assert first_correct_rank(hyps[:1], refs) is None


def test_accuracy_at_k_is_cumulative():
    acc = accuracy_at_k([1, 3, None, 2], k=3)
    np.testing.assert_allclose(acc, [0.25, 0.5, 0.75])


def test_corpus_bleu_identical_is_one():
    hyp = [words("a person walks forward slowly")]
    assert corpus_bleu(hyp, [hyp]) == pytest.approx(1.0)


def test_corpus_bleu_hand_worked():
    # hypothesis 6 words, reference 6 words; precisions 5/6, 3/5, 2/4, 1/3; no brevity penalty.
    hyp = words("the person walks to the door")
    ref = words("the person walks to a door")
    # 1-grams: the,person,walks,to,the,door -> clipped: the(1 of 2),person,walks,to,door = 5/6
    # 2-grams: the person, person walks, walks to, to the, the door -> 3/5
    # 3-grams: 2/4 (the person walks, person walks to); 4-grams: 1/3
    expected = math.exp(np.mean(np.log([5 / 6, 3 / 5, 2 / 4, 1 / 3])))
    assert corpus_bleu([hyp], [[ref]]) == pytest.approx(expected)


def test_corpus_bleu_brevity_penalty():
    hyp = words("a person walks forward")
    ref = words("a person walks forward very slowly")
    assert corpus_bleu([hyp], [[ref]]) == pytest.approx(math.exp(1 - 6 / 4))


def test_rouge_l_hand_worked():
    # LCS("a person walks", "a tall person walks fast") = 3 -> R = 3/5, P = 3/3
    r, p, beta = 3 / 5, 1.0, 1.2
    expected = (1 + beta**2) * r * p / (r + beta**2 * p)
    assert rouge_l(words("a person walks"), [words("a tall person walks fast")]) == pytest.approx(
        expected
    )
    assert rouge_l(words("x"), [words("y")]) == 0.0


def test_evaluate_sentences_reports_all_metrics():
    report = evaluate_sentences(
        top_k=[[words("a person walks"), words("he runs")], [words("he bows")]],
        references=[[words("he runs")], [words("he waves")]],
        k=2,
        symbol_correct=[True, False],
    )
    assert report.accuracy_at_k == (0.0, 0.5)
    assert report.symbol_accuracy == 0.5
    assert 0.0 <= report.bleu4 <= 1.0 and 0.0 < report.rouge_l < 1.0


def test_label_index_takes_the_majority_label_of_the_nearest_sentences():
    from app.learning.evaluation import LabelIndex

    index = LabelIndex(
        [("walk", "forward"), ("walk", "forward"), ("walk", "forward"), ("run",), ("wave",)],
        ["walk", "walk", "walk-left", "run", "bye"],
    )
    assert index.label_of(("walk", "forward")) == "walk"  # same meaning: 2 walk vs 1
    assert index.label_of(("run", "fast")) == "run"  # no same meaning: most words in common
    assert index.label_of(("dance",)) in {"walk", "run", "bye", "walk-left"}


def test_distinct_at_k_and_calibration_error_by_hand():
    from app.learning.evaluation import distinct_at_k, expected_calibration_error

    tops = [[("walk",), ("walk",), ("run",)], [("a",), ("b",), ("c",)]]
    assert distinct_at_k(tops, 3) == pytest.approx((2 / 3 + 1) / 2)
    # Bin 0.9: 2 of 2 right; bin 0.3: 0 of 2 right: |1 - .9| * .5 + |0 - .3| * .5 = 0.2
    assert expected_calibration_error([0.9, 0.9, 0.3, 0.3], [True, True, False, False]) == (
        pytest.approx(0.2)
    )


def test_brier_reliability_and_flag_rates_by_hand():
    from app.learning.evaluation import brier_score, flag_rates, reliability_bins

    p, hit = [0.9, 0.9, 0.3, 0.35], [True, False, False, False]
    assert brier_score(p, hit) == pytest.approx((0.01 + 0.81 + 0.09 + 0.1225) / 4)
    bins = reliability_bins(p, hit)
    assert [(b.low, b.n) for b in bins] == [(0.3, 2), (0.9, 2)]
    assert bins[0].mean_probability == pytest.approx(0.325) and bins[0].accuracy == 0.0
    assert bins[1].accuracy == 0.5
    # not_sure flagged one of the three wrong answers and the one right answer.
    assert flag_rates([True, False, True, False], hit) == (pytest.approx(1 / 3), 1.0)
    assert flag_rates([False], [True]) == (None, 0.0)
    with pytest.raises(ValueError, match="outcomes"):
        brier_score([0.5], [])


def test_report_scores_every_shown_sentence_and_the_flags():
    from app.learning.evaluation import evaluate_sentences

    report = evaluate_sentences(
        [[["a", "b"], ["c"]], [["d"], ["e"]]],
        [[["a", "b"]], [["x"]]],
        2,
        label_correct=[True, False],
        top_probabilities=[0.8, 0.6],
        shown_probabilities=[[0.8, 0.1], [0.6, 0.5]],
        shown_correct=[[True, False], [False, True]],
        not_sure=[False, True],
    )
    assert report.calibration_error == pytest.approx((0.2 + 0.6) / 2)
    assert report.brier_top_k == pytest.approx((0.04 + 0.01 + 0.36 + 0.25) / 4)
    assert sum(b.n for b in report.reliability_top_k) == 4
    assert (report.not_sure_wrong, report.not_sure_right) == (1.0, 0.0)
    assert report.as_dict()["reliability_top"][0]["n"] == 1
