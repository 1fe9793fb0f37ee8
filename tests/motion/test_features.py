"""Feature extractor: layout, invariances (heading, size, rate, mirror, up axis), real clips."""

from __future__ import annotations

import dataclasses
import re
import time

import numpy as np
import pytest

from app.motion.bvh import Joint, Motion, read_bvh
from app.motion.features import (
    FeatureConfig,
    extract_features,
    feature_names,
    n_output_frames,
    slice_segment,
)
from app.motion.skeleton import RigMappingError

NAMES = feature_names()
COL = {name: i for i, name in enumerate(NAMES)}
ROOT_ROT = ("Xposition", "Yposition", "Zposition", "Yrotation", "Xrotation", "Zrotation")
ROT3 = ("Zrotation", "Xrotation", "Yrotation")

# name, parent, offset (cm); Y-up, facing +Z, the body's left on +X.
WALKER = [
    ("Hips", None, (0, 0, 0)),
    ("Spine", "Hips", (0, 20, 0)),
    ("Chest", "Spine", (0, 15, 0)),
    ("Neck", "Chest", (0, 15, 0)),
    ("Head", "Neck", (0, 10, 0)),
    ("LeftArm", "Chest", (18, 12, 0)),
    ("LeftForeArm", "LeftArm", (0, -28, 0)),
    ("LeftHand", "LeftForeArm", (0, -25, 0)),
    ("RightArm", "Chest", (-18, 12, 0)),
    ("RightForeArm", "RightArm", (0, -28, 0)),
    ("RightHand", "RightForeArm", (0, -25, 0)),
    ("LeftUpLeg", "Hips", (9, -5, 0)),
    ("LeftLeg", "LeftUpLeg", (0, -42, 0)),
    ("LeftFoot", "LeftLeg", (0, -40, 0)),
    ("RightUpLeg", "Hips", (-9, -5, 0)),
    ("RightLeg", "RightUpLeg", (0, -42, 0)),
    ("RightFoot", "RightLeg", (0, -40, 0)),
]


def wrap_degrees(angle: np.ndarray) -> np.ndarray:
    return (angle + 180.0) % 360.0 - 180.0


def make_walker(
    duration_s: float = 4.0,
    fps: float = 60.0,
    *,
    yaw0_deg: float = 0.0,
    turn_deg_per_s: float = 0.0,
    speed: float = 120.0,
    scale: float = 1.0,
) -> Motion:
    """A walking figure: gait swing on hips, knees and arms; the root follows its heading."""
    t = np.arange(int(round(duration_s * fps))) / fps
    phase = 2 * np.pi * 1.0 * t
    yaw = np.deg2rad(yaw0_deg + turn_deg_per_s * t)
    # the walk along the heading, forward = (sin yaw, 0, cos yaw), integrated in closed form
    omega = np.deg2rad(turn_deg_per_s)
    yaw_start = np.deg2rad(yaw0_deg)
    if omega == 0.0:
        x, z = speed * t * np.sin(yaw_start), speed * t * np.cos(yaw_start)
    else:
        x = speed / omega * (np.cos(yaw_start) - np.cos(yaw))
        z = speed / omega * (np.sin(yaw) - np.sin(yaw_start))
    y = 90.0 + 2.0 * np.cos(2 * phase)
    swing = 25.0 * np.sin(phase)
    knee = 20.0 * (1 - np.cos(phase))
    rot = {
        "LeftUpLeg": (0 * t, swing, 0 * t),
        "RightUpLeg": (0 * t, -swing, 0 * t),
        "LeftLeg": (0 * t, knee, 0 * t),
        "RightLeg": (0 * t, 20.0 * (1 + np.cos(phase)), 0 * t),
        "LeftArm": (-10 + 0 * t, -swing, 0 * t),
        "RightArm": (10 + 0 * t, swing, 0 * t),
        "LeftForeArm": (0 * t, -15 + 0 * t, 0 * t),
        "RightForeArm": (0 * t, -15 + 0 * t, 0 * t),
        "Spine": (2 * np.sin(phase), 3 + 0 * t, 0 * t),
    }
    names = [n for n, _, _ in WALKER]
    joints, columns, offsets = [], [], []
    n_cols = 0
    for name, parent, offset in WALKER:
        if parent is None:
            channels = ROOT_ROT
            columns.append(np.stack([x * scale, y * scale, z * scale, wrap_degrees(np.rad2deg(yaw)),
                                     0 * t, 0 * t], 1))  # fmt: skip
            off = np.zeros(3)
        else:
            channels = ROT3
            columns.append(np.stack(rot.get(name, (0 * t, 0 * t, 0 * t)), 1))
            off = np.asarray(offset, float) * scale
        offsets.append(n_cols)
        n_cols += len(channels)
        joints.append(Joint(name, -1 if parent is None else names.index(parent), off, channels))
    # End Sites after their parents would break depth-first order; the tips are not needed.
    return Motion(tuple(joints), 1.0 / fps, np.concatenate(columns, axis=1), tuple(offsets))


def with_new_root(motion: Motion, channel: str, value: float) -> Motion:
    """Put the whole clip under an extra root with one constant rotation channel (degrees)."""
    root = Joint("World", -1, np.zeros(3), (channel,))
    joints = (root,) + tuple(dataclasses.replace(j, parent=j.parent + 1) for j in motion.joints)
    frames = np.concatenate([np.full((motion.n_frames, 1), value), motion.frames], axis=1)
    return Motion(
        joints, motion.frame_time, frames, (0,) + tuple(c + 1 for c in motion.channel_offsets)
    )


def scaled(motion: Motion, factor: float) -> Motion:
    frames = np.array(motion.frames)
    joints = []
    for j, c0 in zip(motion.joints, motion.channel_offsets, strict=True):
        for c, name in enumerate(j.channels):
            if name.endswith("position"):
                frames[:, c0 + c] *= factor
        joints.append(dataclasses.replace(j, offset=j.offset * factor))
    return Motion(tuple(joints), motion.frame_time, frames, motion.channel_offsets)


def mirrored(motion: Motion) -> Motion:
    """Reflect x -> -x (Y-up clips) and swap left/right names: a left turn becomes a right one.

    With M = diag(-1, 1, 1): M Rx(a) M = Rx(a), M Ry(a) M = Ry(-a), M Rz(a) M = Rz(-a).
    """
    frames = np.array(motion.frames)
    joints = []
    swap = {"L": "R", "R": "L", "Left": "Right", "Right": "Left"}
    for j, c0 in zip(motion.joints, motion.channel_offsets, strict=True):
        for c, name in enumerate(j.channels):
            if name in ("Xposition", "Yrotation", "Zrotation"):
                frames[:, c0 + c] *= -1
        name = re.sub(r"(?<![A-Za-z])(L|R)(?![A-Za-z])|Left|Right", lambda m: swap[m[0]], j.name)
        joints.append(dataclasses.replace(j, name=name, offset=j.offset * [-1, 1, 1]))
    return Motion(tuple(joints), motion.frame_time, frames, motion.channel_offsets)


def test_feature_names_document_every_column():
    assert len(NAMES) == 73 and len(set(NAMES)) == 73
    assert len(feature_names(FeatureConfig(include_velocities=False))) == 61
    assert NAMES[:3] == ("rel_pos.spine.left", "rel_pos.spine.up", "rel_pos.spine.fwd")
    assert "root.yaw_rate" in NAMES and "vel.r_ankle.fwd" == NAMES[-1]


def test_extract_features_shape_and_rate():
    motion = make_walker(duration_s=4.0, fps=60.0)  # 240 frames, last at 3.9833 s
    features = extract_features(motion)
    assert features.dtype == np.float64 and np.isfinite(features).all()
    assert features.shape == (60, 73) == (n_output_frames(240, 1 / 60, 15.0), len(NAMES))
    assert extract_features(motion, FeatureConfig(fps=30.0)).shape == (120, 73)
    short = extract_features(motion, FeatureConfig(include_velocities=False))
    np.testing.assert_array_equal(short, features[:, :61])


def test_extract_features_walker_values():
    features = extract_features(make_walker(speed=120.0))
    body = (20 + 15 + 15 + 10) + (42 + 40)  # trunk (hips to head) + leg (hip to ankle), cm
    middle = features[5:-5]
    np.testing.assert_allclose(middle[:, COL["root.v_fwd"]], 120.0 / body, rtol=0.02)
    np.testing.assert_allclose(middle[:, COL["root.v_left"]], 0.0, atol=0.01)
    np.testing.assert_allclose(features[:, COL["root.yaw_rate"]], 0.0, atol=1e-9)
    np.testing.assert_allclose(features[:, COL["rel_pos.head.up"]], 60 / body, rtol=0.01)
    # The left hip is on the body's left, the head above the pelvis; elbows bent by 15 deg.
    assert np.all(features[:, COL["rel_pos.l_hip.left"]] > 0)
    assert np.all(features[:, COL["rel_pos.r_hip.left"]] < 0)
    np.testing.assert_allclose(features[:, COL["angle.l_elbow"]], np.deg2rad(15), atol=1e-3)
    assert np.all(features[:, COL["angle.l_knee"]] >= 0)
    # a 1 Hz gait sampled at 15 fps repeats every 15 frames
    np.testing.assert_allclose(features[15:30], features[30:45], atol=1e-3)


@pytest.mark.parametrize("yaw0", [90.0, 180.0, -135.0])
def test_extract_features_heading_invariant(yaw0):
    # Walking north and walking east: the same walk, turned about the vertical.
    base = extract_features(make_walker(turn_deg_per_s=20.0))
    turned = extract_features(make_walker(yaw0_deg=yaw0, turn_deg_per_s=20.0))
    np.testing.assert_allclose(turned, base, atol=1e-6)


@pytest.mark.shared_data
@pytest.mark.parametrize(
    "clip", ["bandai-1/dataset-1_walk-left_tired_001.bvh", "cmu/006_10.bvh", "cmu/002_01.bvh"]
)
def test_extract_features_real_clip_heading_invariant(shared_data, clip):
    motion = read_bvh(shared_data / clip)
    base = extract_features(motion)
    turned = extract_features(with_new_root(motion, "Yrotation", 123.0))
    np.testing.assert_allclose(turned, base, atol=1e-7)


def test_extract_features_turn_direction_and_mirror():
    left = extract_features(make_walker(turn_deg_per_s=45.0))
    right = extract_features(make_walker(turn_deg_per_s=-45.0))
    yaw_rate = COL["root.yaw_rate"]
    np.testing.assert_allclose(left[:, yaw_rate], np.deg2rad(45.0), rtol=1e-3)
    np.testing.assert_allclose(right[:, yaw_rate], -np.deg2rad(45.0), rtol=1e-3)
    np.testing.assert_allclose(
        extract_features(mirrored(make_walker(turn_deg_per_s=45.0)))[:, yaw_rate],
        right[:, yaw_rate],
        rtol=1e-3,
    )


@pytest.mark.shared_data
def test_extract_features_real_mirrored_turn_flips_yaw_rate(shared_data):
    # CMU 6/10: "basketball - forward dribble, 90-degree left turns"
    motion = read_bvh(shared_data / "cmu/006_10.bvh")
    features = extract_features(motion)
    mirror = extract_features(mirrored(motion))
    yaw_rate, v_left, v_fwd = COL["root.yaw_rate"], COL["root.v_left"], COL["root.v_fwd"]
    total_turn = np.rad2deg(features[:, yaw_rate].sum() / 15.0)
    assert 300 < total_turn < 420  # four left turns of about 90 degrees
    np.testing.assert_allclose(mirror[:, yaw_rate], -features[:, yaw_rate], atol=1e-6)
    np.testing.assert_allclose(mirror[:, v_left], -features[:, v_left], atol=1e-6)
    np.testing.assert_allclose(mirror[:, v_fwd], features[:, v_fwd], atol=1e-6)
    np.testing.assert_allclose(
        mirror[:, COL["rel_pos.r_wrist.left"]], -features[:, COL["rel_pos.l_wrist.left"]], atol=1e-6
    )


def test_extract_features_yaw_crossing_180_has_no_jump():
    # Yaw channel runs 150 -> 210 deg, written wrapped: ... 179, -179 ...
    crossing = make_walker(yaw0_deg=150.0, turn_deg_per_s=15.0)
    yaw_column = crossing.frames[:, 3]
    assert yaw_column.max() > 170 and yaw_column.min() < -170
    features = extract_features(crossing)
    reference = extract_features(make_walker(yaw0_deg=0.0, turn_deg_per_s=15.0))
    np.testing.assert_allclose(features, reference, atol=1e-6)
    np.testing.assert_allclose(features[:, COL["root.yaw_rate"]], np.deg2rad(15.0), rtol=1e-3)


@pytest.mark.parametrize("factor", [0.01, 2.5])
def test_extract_features_body_size_invariant(factor):
    base = extract_features(make_walker())
    np.testing.assert_allclose(extract_features(scaled(make_walker(), factor)), base, atol=1e-9)


@pytest.mark.shared_data
def test_extract_features_real_clip_size_invariant(shared_data):
    motion = read_bvh(shared_data / "bandai-1/dataset-1_run_masculinity_001.bvh")
    np.testing.assert_allclose(
        extract_features(scaled(motion, 0.37)), extract_features(motion), atol=1e-9
    )


@pytest.mark.shared_data
@pytest.mark.parametrize("clip", ["cmu/005_01.bvh", "cmu/006_10.bvh"])
def test_extract_features_30_and_60_fps_agree(shared_data, clip):
    motion = read_bvh(shared_data / clip)
    half = Motion(motion.joints, 2 * motion.frame_time, motion.frames[::2], motion.channel_offsets)
    full, low = extract_features(motion), extract_features(half)
    n = min(len(full), len(low))
    assert abs(len(full) - len(low)) <= 1
    diff = np.abs(full[:n] - low[:n])
    spread = full.std(axis=0) + 1e-3
    # typical disagreement is a few percent of a dim's spread, the worst frame well under half
    assert np.median(diff / spread) < 0.02
    assert (diff / spread).max() < 0.5, NAMES[int(np.argmax((diff / spread).max(axis=0)))]


def test_extract_features_30_and_60_fps_agree_synthetic():
    fast = extract_features(make_walker(fps=60.0, turn_deg_per_s=30.0))
    slow = extract_features(make_walker(fps=30.0, turn_deg_per_s=30.0))
    n = min(len(fast), len(slow))
    assert np.all(np.abs(fast[:n] - slow[:n]) < 0.05 * fast.std(axis=0) + 2e-3)


def test_extract_features_z_up_matches_y_up():
    walker = make_walker(turn_deg_per_s=10.0)
    z_up = with_new_root(walker, "Xrotation", 90.0)  # Rx(90) takes +Y to +Z
    base = extract_features(walker)
    np.testing.assert_allclose(extract_features(z_up), base, atol=1e-9)
    np.testing.assert_allclose(extract_features(z_up, FeatureConfig(up_axis="z")), base, atol=1e-9)
    upside = with_new_root(walker, "Xrotation", 180.0)
    np.testing.assert_allclose(extract_features(upside), base, atol=1e-9)


def test_extract_features_joint_map_for_unknown_rig():
    walker = make_walker()
    renamed = Motion(
        tuple(dataclasses.replace(j, name=f"jnt{i:02d}") for i, j in enumerate(walker.joints)),
        walker.frame_time,
        walker.frames,
        walker.channel_offsets,
    )
    with pytest.raises(RigMappingError, match="--joint-map"):
        extract_features(renamed)
    key_names = {
        "pelvis": "Hips", "spine": "Chest", "neck": "Neck", "head": "Head",
        "l_shoulder": "LeftArm", "r_shoulder": "RightArm", "l_elbow": "LeftForeArm",
        "r_elbow": "RightForeArm", "l_wrist": "LeftHand", "r_wrist": "RightHand",
        "l_hip": "LeftUpLeg", "r_hip": "RightUpLeg", "l_knee": "LeftLeg", "r_knee": "RightLeg",
        "l_ankle": "LeftFoot", "r_ankle": "RightFoot",
    }  # fmt: skip
    order = [n for n, _, _ in WALKER]
    joint_map = {k: f"jnt{order.index(v):02d}" for k, v in key_names.items()}
    np.testing.assert_array_equal(
        extract_features(renamed, FeatureConfig(joint_map=joint_map)), extract_features(walker)
    )


def test_extract_features_two_keys_on_one_joint():
    # A rig without a spine joint: the user maps the spine onto the pelvis.
    features = extract_features(make_walker(), FeatureConfig(joint_map={"spine": "Hips"}))
    assert np.isfinite(features).all()
    np.testing.assert_array_equal(features[:, :3], 0.0)  # rel_pos.spine.*
    np.testing.assert_allclose(features[:, 3:], extract_features(make_walker())[:, 3:])


def test_extract_features_single_frame():
    walker = make_walker()
    one = Motion(walker.joints, walker.frame_time, walker.frames[:1], walker.channel_offsets)
    features = extract_features(one)
    assert features.shape == (1, 73) and np.isfinite(features).all()
    np.testing.assert_array_equal(features[0, COL["root.v_fwd"]], 0.0)


def test_extract_features_rejects_empty_and_sizeless():
    walker = make_walker()
    empty = Motion(walker.joints, walker.frame_time, walker.frames[:0], walker.channel_offsets)
    with pytest.raises(ValueError, match="no frames"):
        extract_features(empty)
    with pytest.raises(ValueError, match="no size"):
        extract_features(scaled(walker, 0.0))


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"fps": 0.0}, "fps"),
        ({"smoothing_s": -1.0}, "smoothing_s"),
        ({"up_axis": "w"}, "up_axis"),
        ({"position_mode": "both"}, "position_mode"),
    ],
)
def test_feature_config_rejects_bad_values(kwargs, match):
    with pytest.raises(ValueError, match=match):
        FeatureConfig(**kwargs)


@pytest.mark.shared_data
@pytest.mark.parametrize(
    ("clip", "sign"),
    [
        ("bandai-1/dataset-1_walk_normal_001.bvh", 1),
        ("bandai-1/dataset-1_walk-back_musical_001.bvh", -1),
        ("cmu/005_01.bvh", 1),  # "walk"
        ("cmu/006_06.bvh", -1),  # "basketball - backward dribble"
    ],
)
def test_extract_features_real_walk_direction(shared_data, clip, sign):
    features = extract_features(read_bvh(shared_data / clip))
    v_fwd = features[:, COL["root.v_fwd"]]
    assert sign * v_fwd.mean() > 0.3  # body heights per second
    assert abs(features[:, COL["root.v_left"]].mean()) < 0.2
    assert 0.5 < features[:, COL["root.height"]].mean() < 0.7


@pytest.mark.shared_data
def test_extract_features_real_sidestep_direction(shared_data):
    left = extract_features(read_bvh(shared_data / "bandai-1/dataset-1_walk-left_normal_001.bvh"))
    right = extract_features(read_bvh(shared_data / "bandai-1/dataset-1_walk-right_normal_001.bvh"))
    assert left[:, COL["root.v_left"]].mean() > 0.1
    assert right[:, COL["root.v_left"]].mean() < -0.1


@pytest.mark.shared_data
def test_extract_features_rigs_agree_on_a_standing_body(shared_data):
    # Trunk and legs are normalised away, so two unrelated rigs look alike when walking.
    bandai = extract_features(read_bvh(shared_data / "bandai-1/dataset-1_walk_normal_001.bvh"))
    cmu = extract_features(read_bvh(shared_data / "cmu/005_01.bvh"))
    for name in ("rel_pos.head.up", "rel_pos.l_ankle.up", "root.height"):
        assert abs(bandai[:, COL[name]].mean() - cmu[:, COL[name]].mean()) < 0.05, name


@pytest.mark.shared_data
def test_extract_features_long_clip_is_fast(shared_data):
    motion = read_bvh(shared_data / "cmu/001_01.bvh")  # 1376 frames at 60 fps
    reps = -(-3600 // motion.n_frames)
    long = Motion(
        motion.joints, motion.frame_time, np.tile(motion.frames, (reps, 1))[:3600],
        motion.channel_offsets,
    )  # fmt: skip
    start = time.perf_counter()
    features = extract_features(long)
    elapsed = time.perf_counter() - start
    print(f"extract_features on 60 s at 60 fps: {elapsed * 1000:.0f} ms")
    assert features.shape == (900, 73)
    assert elapsed < 2.0  # generous for a shared machine; typically ~0.05 s


def test_slice_segment_selects_times_in_half_open_interval():
    features = np.arange(30.0)[:, None]  # 2 s at 15 fps
    np.testing.assert_array_equal(slice_segment(features, 15.0, 0.2, 1.0)[:, 0], np.arange(3, 15))
    assert slice_segment(features, 15.0, None, None).shape == (30, 1)
    assert slice_segment(features, 15.0, 1.0, None)[0, 0] == 15
    assert slice_segment(features, 15.0, None, 99.0).shape == (30, 1)  # clipped at the end


@pytest.mark.parametrize(
    ("start", "end", "match"),
    [(-0.5, 1.0, "start"), (1.0, 0.5, "after"), (5.0, 6.0, "selects no frame")],
)
def test_slice_segment_rejects_bad_bounds(start, end, match):
    with pytest.raises(ValueError, match=match):
        slice_segment(np.zeros((30, 2)), 15.0, start, end)


@pytest.mark.parametrize("sigma", [0.4, 1.0, 3.7, 9.0])
def test_gaussian_filter_nearest_agrees_with_scipy(sigma):
    from scipy.ndimage import gaussian_filter1d

    from app.motion.features import gaussian_filter_nearest

    values = np.random.default_rng(3).normal(size=(120, 4, 3))
    np.testing.assert_allclose(
        gaussian_filter_nearest(values, sigma),
        gaussian_filter1d(values, sigma, axis=0, mode="nearest"),
        atol=1e-12,
    )
