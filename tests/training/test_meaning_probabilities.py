"""Probabilities per meaning on a real crowd: fitted on held-out folds, calibrated on new clips.

Trains on the KIT annotators' sentences for the Bandai-1 clips (crowd-kit's own split) and
describes its 30 held-out clips, whose styles the training never saw.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.learning.describer_config import PRESETS
from app.motion.features import FeatureConfig
from app.training import evaluating, trained_model
from app.training.dataset import load_segment_features, read_pairs

pytestmark = [pytest.mark.slow, pytest.mark.shared_data]


@pytest.fixture(scope="module")
def crowd(shared_data):
    segments = read_pairs(shared_data / "crowd-kit" / "bandai-1-pairs.csv", split_column="split")
    features = load_segment_features(segments, shared_data / "bandai-1", FeatureConfig())
    train = [i for i, s in enumerate(segments) if s.split != "test"]
    test = [i for i, s in enumerate(segments) if s.split == "test"]
    return segments, features, train, test


def test_shown_probabilities_are_calibrated_on_clips_of_new_styles(crowd, tmp_path):
    segments, features, train, test = crowd
    # Without the nearest segments' vote, whose share the same folds choose (it would change
    # the sentences too): this test is about the figures alone.
    recognisers = PRESETS["default"].replace(anywhere_vote=False)
    [calibrated] = evaluating.evaluate_split(
        segments, features, train, test, [recognisers], k=5, n_jobs=2
    )
    [raw] = evaluating.evaluate_split(
        segments,
        features,
        train,
        test,
        [recognisers.replace(name="raw", probability_folds=0)],
        k=5,
        n_jobs=2,
    )
    # Same sentences either way: the calibration changes only the figures shown.
    assert calibrated.ranks == raw.ranks
    assert calibrated.report.label_accuracy == raw.report.label_accuracy
    # The evidence taken at face value is far off over the top 5; the fitted figures are not.
    assert raw.report.calibration_error_top_k > 0.3
    assert calibrated.report.calibration_error_top_k < 0.1
    assert calibrated.report.brier_top_k < raw.report.brier_top_k


@pytest.fixture(scope="module")
def model(crowd):
    """``default`` trained on the crowd's training clips."""
    segments, features, train, _ = crowd
    return trained_model.train_model(
        [segments[i] for i in train],
        [features[i] for i in train],
        PRESETS["default"],
        FeatureConfig(),
        n_jobs=2,
    )


def test_figures_differ_by_meaning_and_survive_save_and_load(crowd, model, tmp_path):
    _, features, _, test = crowd
    assert model.describer.calibration is not None
    spread = []
    for i in test[:10]:
        figures = [p for _, p in model.describer.describe(features[i], 5).sentences]
        assert all(0.0 <= p <= 1.0 for p in figures)
        spread.append(max(figures) - min(figures))
    # Not one figure per symbol: the meanings of every description get different figures
    # (0.02-0.10 apart with the nearest segments' vote, which narrowed the mean below 0.05).
    assert min(spread) > 0.01 and np.mean(spread) > 0.04, spread
    path = trained_model.save_trained_model(tmp_path / "model.msm", model)
    loaded = trained_model.load_trained_model(path)
    for i in test[:3]:
        again, before = (m.describer.describe(features[i], 5) for m in (loaded, model))
        # The same answer; log-likelihoods to the last bits (summation order may differ).
        assert [t for t, _ in again.sentences] == [t for t, _ in before.sentences]
        assert [p for _, p in again.sentences] == pytest.approx(
            [p for _, p in before.sentences], rel=1e-9
        )
        assert again.not_sure == before.not_sure
        assert [s for s, _ in again.symbols] == [s for s, _ in before.symbols]
        assert [ll for _, ll in again.symbols] == pytest.approx(
            [ll for _, ll in before.symbols], rel=1e-12
        )
        assert again.weights == pytest.approx(before.weights, rel=1e-9)
    # Each training clip's doubt as its calibration fold saw it travels with the model.
    assert loaded.describer.held_out_uncertainty == pytest.approx(
        model.describer.held_out_uncertainty, nan_ok=True
    )


def test_a_training_clips_held_out_doubt_is_what_a_model_without_it_says(crowd, model):
    """The uncertainty of a clip the model trained on flatters it (its own sentences are in the
    table); its calibration fold's figure, from a model that never saw it, does not."""
    _, features, train, _ = crowd
    held_out = model.describer.held_out_uncertainty
    assert held_out is not None and held_out.shape == (len(train),)
    seen = ~np.isnan(held_out)
    assert seen.mean() > 0.9  # a clip is left out only when its symbol has no other clip
    assert np.all((held_out[seen] >= 0.0) & (held_out[seen] <= 1.0))
    in_sample = np.array([model.describer.describe(features[i], 1).uncertainty for i in train])
    assert held_out[seen].mean() > in_sample[seen].mean() + 0.02  # 0.15 against 0.11
