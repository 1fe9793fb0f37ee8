"""Segment descriptors on real clips: turns, travel direction and which hand moves."""

from __future__ import annotations

import numpy as np
import pytest

from app.motion.descriptors import DESCRIPTOR_NAMES, segment_descriptor, trajectory
from app.motion.features import FeatureConfig, feature_names
from app.training.dataset import clip_features

FPS = FeatureConfig().fps
INDEX = {name: i for i, name in enumerate(DESCRIPTOR_NAMES)}


def describe(shared_data, path: str) -> dict[str, float]:
    values = segment_descriptor(clip_features(shared_data / path, FeatureConfig()), FPS)
    return {name: float(values[i]) for name, i in INDEX.items()}


def mirrored(features: np.ndarray) -> np.ndarray:
    """The same motion seen in a mirror: left and right limbs swapped, leftward negated."""
    names = list(feature_names(FeatureConfig()))
    index = {n: i for i, n in enumerate(names)}
    out = features.copy()
    for i, name in enumerate(names):
        source = name.replace(".l_", ".TMP_").replace(".r_", ".l_").replace(".TMP_", ".r_")
        out[:, i] = features[:, index[source]]
    negate = [n for n in names if n.endswith(".left")]
    negate += ["root.v_left", "root.yaw_rate", "angle.trunk_roll", "angle.trunk_twist"]
    for name in negate:
        out[:, index[name]] *= -1.0
    return out


@pytest.mark.shared_data
def test_left_and_right_turns_have_opposite_signs(shared_data):
    # CMU 6/10: forward dribble with 90-degree left turns; 6/11: with right turns.
    left = describe(shared_data, "cmu/006_10.bvh")["turn"]
    right = describe(shared_data, "cmu/006_11.bvh")["turn"]
    assert left > np.pi and right < -np.pi  # several quarter turns each way


@pytest.mark.shared_data
def test_travel_direction_relative_to_the_start(shared_data):
    left = describe(shared_data, "bandai-1/dataset-1_walk-left_normal_001.bvh")
    right = describe(shared_data, "bandai-1/dataset-1_walk-right_normal_001.bvh")
    back = describe(shared_data, "bandai-1/dataset-1_walk-back_normal_001.bvh")
    walk = describe(shared_data, "bandai-1/dataset-1_walk_normal_001.bvh")
    assert left["travel_left"] > 0.5 and right["travel_left"] < -0.5
    assert back["travel_fwd"] < -0.5 < 0.5 < walk["travel_fwd"]
    assert abs(walk["turn"]) < 0.5 and abs(back["turn"]) < 0.5


@pytest.mark.shared_data
def test_one_hand_and_both_hands_waves_differ(shared_data):
    bye = clip_features(shared_data / "bandai-1/dataset-1_bye_normal_001.bvh", FeatureConfig())
    right_hand = segment_descriptor(bye, FPS)
    left_hand = segment_descriptor(mirrored(bye), FPS)
    both = describe(shared_data, "bandai-1/dataset-1_byebye_normal_001.bvh")
    r, lw = INDEX["r_wrist_speed"], INDEX["l_wrist_speed"]
    assert right_hand[r] > 4 * right_hand[lw]  # the right hand waves, the left hangs
    assert left_hand[lw] > 4 * left_hand[r]  # and its mirror image waves the left
    assert left_hand[lw] == pytest.approx(right_hand[r])
    assert both["l_wrist_speed"] > 0.5 * both["r_wrist_speed"] > 0.05  # both hands move
    assert both["l_wrist_raise"] > right_hand[INDEX["l_wrist_raise"]] + 0.2


def test_trajectory_integrates_turn_and_travel_from_the_first_frame():
    names = feature_names(FeatureConfig())
    features = np.zeros((31, len(names)))
    column = {n: i for i, n in enumerate(names)}
    features[:, column["root.yaw_rate"]] = np.pi / 2  # a quarter turn to the left per second
    features[:, column["root.v_fwd"]] = 1.0  # one body scale per second, straight ahead
    path = trajectory(features, fps=15.0)
    assert path[0].tolist() == [0.0, 0.0, 0.0]
    turn, forward, left = path[-1]
    assert turn == pytest.approx(np.pi, abs=1e-9)  # 30 steps of 1/15 s
    # A half circle of radius 2/pi body scales ends 4/pi to the left, level with the start
    # (rectangle-rule integration is off by about one step, 1/15 body scale).
    assert forward == pytest.approx(0.0, abs=0.1) and left == pytest.approx(4 / np.pi, abs=0.1)


def test_segment_descriptor_rejects_foreign_feature_layouts():
    with pytest.raises(ValueError, match="features must have shape"):
        segment_descriptor(np.zeros((5, 7)), 15.0)
