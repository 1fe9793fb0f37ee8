"""Boundary suggestions: hand-worked cases, the walk -> squat junction, and input checks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from app.demo.synthetic import make_motion
from app.motion.boundaries import body_speed, change_score, suggest_boundaries
from app.motion.features import FeatureConfig, extract_features
from tests.utils.motion import walk_then_squat

FEATURE_FPS = 15.0


@pytest.mark.parametrize(
    ("seed", "fps", "walk_s", "squat_s"),
    [(0, 30.0, 4.0, 3.5), (3, 60.0, 3.2, 3.0), (7, 30.0, 4.6, 2.8), (11, 60.0, 3.6, 3.8)],
)
def test_suggest_boundaries_finds_walk_squat_junction(seed, fps, walk_s, squat_s):
    motion, junction = walk_then_squat(seed, fps=fps, walk_s=walk_s, squat_s=squat_s)
    features = extract_features(motion, FeatureConfig(fps=FEATURE_FPS))
    boundaries = np.array(suggest_boundaries(features, FEATURE_FPS))
    print(f"seed {seed}: junction {junction:.3f} s, boundaries {boundaries.round(3)}")
    assert boundaries.size > 0
    assert np.min(np.abs(boundaries - junction)) <= 0.35
    # Nothing inside the steady walk (its start is allowed a little settling).
    assert not np.any((boundaries > 0.5) & (boundaries < junction - 0.6))


def test_suggest_boundaries_steady_walk_none():
    for seed in range(4):
        features = extract_features(
            make_motion("walk", rng=np.random.default_rng(seed)), FeatureConfig(fps=FEATURE_FPS)
        )
        assert suggest_boundaries(features, FEATURE_FPS) == [], f"seed {seed}"


def test_change_score_step_hand_worked():
    # One dim stepping from 0 to 1 at row 40 of 80: z-scores are -1 then +1, every window on
    # either side has zero variance (floored at 0.05), so at the step
    # J = 1/2 [1 + 1 - 2 + (2^2)(1/0.05 + 1/0.05)] = 80, and 0 where both windows are flat.
    x = np.zeros((80, 1))
    x[40:] = 1.0
    score = change_score(x, 10.0, window_s=0.8, var_floor=0.05)
    assert score[40] == pytest.approx(80.0)
    assert score[20] == pytest.approx(0.0)
    assert np.argmax(score) == 40
    assert suggest_boundaries(x, 10.0) == [4.0]


def test_body_speed_linear_ramp_hand_worked():
    # x = t on [0, T): z = (t - mean) / std with std = T sqrt(1 - 1/n^2) / sqrt(12) for n
    # samples, so the speed is 1 / std everywhere (differences of a line are exact).
    n, fps = 50, 10.0
    x = (np.arange(n) / fps)[:, None]
    std = float(np.std(x))
    speed = body_speed(x, fps, smooth_s=0.1)
    np.testing.assert_allclose(speed, 1.0 / std, rtol=1e-9)
    assert std == pytest.approx((n / fps) * math.sqrt(1 - 1 / n**2) / math.sqrt(12))


def test_suggest_boundaries_pause_is_velocity_minimum():
    # Circular motion (constant speed) that slows to a stop at 3 s and picks up again: the mean
    # and spread around the pause are symmetric, so the suggestion comes from the speed minimum.
    fps = 20.0
    t = np.arange(int(6 * fps)) / fps
    amplitude = 1.0 - 0.95 * np.exp(-(((t - 3.0) / 0.35) ** 2))
    phase = 2 * np.pi * 1.5 * np.cumsum(amplitude) / fps
    x = np.stack([np.cos(phase), np.sin(phase)], axis=1)
    speed = body_speed(x, fps)
    assert abs(np.argmin(speed[10:-10]) + 10 - 3.0 * fps) <= 1
    boundaries = suggest_boundaries(x, fps)
    assert any(abs(b - 3.0) <= 0.1 for b in boundaries), boundaries


def test_suggest_boundaries_respects_min_gap_and_ends():
    motion, _ = walk_then_squat(1)
    features = extract_features(motion, FeatureConfig(fps=FEATURE_FPS))
    duration = (len(features) - 1) / FEATURE_FPS
    for gap in (0.3, 0.8, 1.5):
        boundaries = suggest_boundaries(features, FEATURE_FPS, min_gap_s=gap)
        assert boundaries == sorted(boundaries)
        assert all(b >= gap - 1e-9 and b <= duration - gap + 1e-9 for b in boundaries)
        assert all(np.diff(boundaries) >= gap - 1e-9)
        # Frame times: multiples of the feature rate.
        assert all(abs(b * FEATURE_FPS - round(b * FEATURE_FPS)) < 1e-9 for b in boundaries)


def test_suggest_boundaries_short_or_constant_clip_empty():
    assert suggest_boundaries(np.zeros((2, 5)), 15.0) == []
    assert suggest_boundaries(np.ones((100, 5)), 15.0) == []
    assert np.all(body_speed(np.ones((30, 3)), 15.0) == 0)


@pytest.mark.parametrize(
    ("features", "fps", "kwargs", "message"),
    [
        (np.zeros(10), 15.0, {}, r"shape \(n_frames, n_dims\), got \(10,\)"),
        (np.full((10, 2), np.nan), 15.0, {}, "finite, got nan at"),
        (np.zeros((10, 2)), 0.0, {}, "fps must be a positive number .got 0.0"),
        (np.zeros((10, 2)), 15.0, {"min_gap_s": -1.0}, "min_gap_s must be a number >= 0 .got -1.0"),
    ],
)
def test_suggest_boundaries_rejects_bad_input(features, fps, kwargs, message):
    with pytest.raises(ValueError, match=message):
        suggest_boundaries(features, fps, **kwargs)
