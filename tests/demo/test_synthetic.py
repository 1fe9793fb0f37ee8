"""Synthetic clips: valid BVH with the Bandai names, distinct and varied actions; round trips."""

from __future__ import annotations

import numpy as np
import pytest

from app.demo.synthetic import (
    ACTIONS,
    DEMO_SENTENCES,
    JOINT_NAMES,
    ROOT_CHANNELS,
    ROTATION_CHANNELS,
    STYLES,
    euler_zxy_to_matrix,
    make_clip,
    make_motion,
    matrix_to_euler_zxy,
)
from app.motion.bvh import parse_bvh, read_bvh, write_bvh

BANDAI_NAMES = {
    "Hips",
    "Spine",
    "Chest",
    "Neck",
    "Head",
    *(f"{part}_{side}" for side in "LR" for part in ("Shoulder", "UpperArm", "LowerArm", "Hand")),
    *(f"{part}_{side}" for side in "LR" for part in ("UpperLeg", "LowerLeg", "Foot", "Toes")),
}


def root_matrices(motion) -> np.ndarray:
    """Root rotations rebuilt here from the channel values: Rz @ Rx @ Ry, shape (n, 3, 3)."""

    def rot(axis: str, degrees: np.ndarray) -> np.ndarray:
        a = np.deg2rad(degrees)
        c, s, o, z = np.cos(a), np.sin(a), np.ones_like(a), np.zeros_like(a)
        m = {
            "X": [[o, z, z], [z, c, -s], [z, s, c]],
            "Y": [[c, z, s], [z, o, z], [-s, z, c]],
            "Z": [[c, -s, z], [s, c, z], [z, z, o]],
        }[axis]
        return np.moveaxis(np.array(m), [0, 1], [-2, -1])

    def values(ch: str) -> np.ndarray:
        return motion.channel_values(0, ch)

    return (
        rot("Z", values("Zrotation"))
        @ rot("X", values("Xrotation"))
        @ rot("Y", values("Yrotation"))
    )


def facing(motion) -> np.ndarray:
    """Unit forward direction (body +Z) per frame in the ground plane, shape (n, 2) as (x, z)."""
    forward = root_matrices(motion)[:, :, 2]
    xz = forward[:, [0, 2]]
    return xz / np.linalg.norm(xz, axis=1, keepdims=True)


def root_path(motion) -> np.ndarray:
    return np.stack([motion.channel_values(0, c) for c in ROOT_CHANNELS[:3]], axis=1)


@pytest.mark.parametrize("action", sorted(ACTIONS))
def test_make_clip_parses_for_every_action(action: str, rng, tmp_path) -> None:
    text = make_clip(action, rng=rng)
    motion = parse_bvh(text)
    path = tmp_path / f"{action}.bvh"
    path.write_text(text)
    np.testing.assert_array_equal(read_bvh(path).frames, motion.frames)
    real = [j for j in motion.joints if not j.is_end_site]
    assert {j.name for j in real} == BANDAI_NAMES
    assert tuple(j.name for j in real) == JOINT_NAMES
    assert sum(j.is_end_site for j in motion.joints) == 5
    assert real[0].channels == ROOT_CHANNELS
    assert all(j.channels == ROTATION_CHANNELS for j in real[1:])
    assert motion.frames.shape[1] == 6 + 3 * 20
    assert motion.fps == pytest.approx(30.0)
    assert 1.5 < motion.duration_s < 5.0
    # Y up, centimetres: the root is at hip height, the head end well above it.
    assert 50.0 < np.median(motion.channel_values(0, "Yposition")) < 120.0
    head_end = motion.joints[motion.joint_index("Head_End")]
    assert head_end.offset[1] > 10.0


@pytest.mark.parametrize("style", sorted(STYLES))
def test_make_motion_every_style(style: str, rng) -> None:
    motion = make_motion("walk", rng=rng, style=style, fps=60.0, duration_s=2.0)
    assert motion.n_frames == 120
    assert motion.frame_time == pytest.approx(1 / 60)


def test_make_clip_same_seed_same_text() -> None:
    first = make_clip("wave", rng=np.random.default_rng(7))
    assert make_clip("wave", rng=np.random.default_rng(7)) == first
    assert make_clip("wave", rng=np.random.default_rng(8)) != first


def test_make_motion_clips_of_one_action_differ(rng) -> None:
    clips = [make_motion("walk", rng=rng, duration_s=3.0) for _ in range(3)]
    heights = {round(float(c.joints[JOINT_NAMES.index("LowerLeg_L")].offset[1]), 3) for c in clips}
    assert len(heights) == 3  # body proportions vary
    headings = [facing(c)[0] for c in clips]
    assert not np.allclose(headings[0], headings[1])
    hip = [c.channel_values("UpperLeg_L", "Xrotation") for c in clips]
    assert not np.allclose(hip[0], hip[1])


def test_make_motion_actions_are_recognisable(rng) -> None:
    """Leave-one-out nearest centroid on simple clip statistics finds the action.

    Joint-angle spread and mean per channel, plus three whole-body figures (speed along the
    facing direction, net turn, root height range) weighted x4, since each summarises the clip.
    """

    def describe(motion) -> np.ndarray:
        rot = motion.frames[:, 6:]  # the root's Euler angles depend on the random heading
        path = root_path(motion)
        direction = facing(motion)
        travel = path[-1] - path[0]
        along = (travel[0] * direction[0, 0] + travel[2] * direction[0, 1]) / motion.duration_s
        turn = np.degrees(
            np.arctan2(
                direction[0, 0] * direction[-1, 1] - direction[0, 1] * direction[-1, 0],
                direction[0] @ direction[-1],
            )
        )
        return np.concatenate([rot.std(0), rot.mean(0), [along, turn, np.ptp(path[:, 1])]])

    actions = sorted(ACTIONS)
    per_action = 4
    X = np.array([describe(make_motion(a, rng=rng)) for a in actions for _ in range(per_action)])
    y = np.repeat(np.arange(len(actions)), per_action)
    X = (X - X.mean(0)) / (X.std(0) + 1e-9)
    X[:, -3:] *= 4.0
    correct = 0
    for i in range(len(X)):
        keep = np.arange(len(X)) != i
        centroids = np.array([X[keep & (y == k)].mean(0) for k in range(len(actions))])
        correct += int(np.argmin(np.linalg.norm(centroids - X[i], axis=1)) == y[i])
    assert correct / len(X) >= 0.95, correct


def test_make_motion_walk_moves_forward_and_walk_back_backward(rng) -> None:
    for action, sign in (("walk", 1.0), ("walk-back", -1.0), ("run", 1.0)):
        motion = make_motion(action, rng=rng, duration_s=3.0)
        path = root_path(motion)
        travel = (path[-1] - path[0])[[0, 2]]
        assert np.linalg.norm(travel) > 100.0, action
        assert sign * (travel @ facing(motion)[0]) > 0.9 * np.linalg.norm(travel), action


def test_make_motion_turns_change_heading(rng) -> None:
    for action, sign in (("turn-left", 1.0), ("turn-right", -1.0)):
        direction = facing(make_motion(action, rng=rng))
        first, last = direction[0], direction[-1]
        # Seen from above (+Y), turning left is counter-clockwise from +Z towards +X.
        cross = first[1] * last[0] - first[0] * last[1]
        angle = np.degrees(np.arctan2(cross, first @ last))
        assert 70.0 < sign * angle < 190.0, (action, angle)


def test_make_motion_wave_raises_right_arm_only(rng) -> None:
    motion = make_motion("wave", rng=rng)
    right = motion.channel_values("UpperArm_R", "Zrotation")
    left = motion.channel_values("UpperArm_L", "Zrotation")
    assert right.min() < -80.0  # abducted (negative Z on the right side)
    assert np.abs(left).max() < 30.0
    elbow = motion.channel_values("LowerArm_R", "Xrotation")
    middle = elbow[len(elbow) // 3 : 2 * len(elbow) // 3]
    assert np.ptp(middle) > 25.0  # the waving oscillation


def test_make_motion_vertical_actions(rng) -> None:
    def height(action: str) -> np.ndarray:
        return make_motion(action, rng=rng).channel_values(0, "Yposition")

    jump = height("jump")
    assert jump.max() - np.median(jump) > 15.0
    squat = height("squat")
    assert np.ptp(squat) > 15.0 > np.ptp(height("wave"))
    bow = make_motion("bow", rng=rng)
    assert bow.channel_values("Spine", "Xrotation").max() > 10.0
    kick = make_motion("kick", rng=rng)
    assert (-kick.channel_values("UpperLeg_R", "Xrotation")).max() > 55.0
    assert (-kick.channel_values("UpperLeg_L", "Xrotation")).max() < 20.0


def test_make_motion_rejects_bad_arguments(rng) -> None:
    with pytest.raises(ValueError, match="unknown action 'fly'"):
        make_motion("fly", rng=rng)
    with pytest.raises(ValueError, match="unknown style"):
        make_motion("walk", rng=rng, style="sleepy")
    with pytest.raises(ValueError, match="duration_s"):
        make_motion("walk", rng=rng, duration_s=0.0)
    with pytest.raises(ValueError, match="fps"):
        make_motion("walk", rng=rng, fps=0.0)


def test_euler_zxy_round_trip(rng) -> None:
    angles = np.column_stack(
        [rng.uniform(-179, 179, 200), rng.uniform(-89, 89, 200), rng.uniform(-179, 179, 200)]
    )
    matrices = euler_zxy_to_matrix(angles)
    np.testing.assert_allclose(matrix_to_euler_zxy(matrices), angles, atol=1e-8)
    np.testing.assert_allclose(
        matrices @ np.swapaxes(matrices, 1, 2),
        np.broadcast_to(np.eye(3), matrices.shape),
        atol=1e-12,
    )


def test_demo_sentences_cover_actions() -> None:
    assert set(DEMO_SENTENCES) == set(ACTIONS)
    for action, sentences in DEMO_SENTENCES.items():
        assert len(sentences) >= 3, action
        assert len(set(sentences)) == len(sentences), action
        assert all(len(s.split()) >= 3 and s == s.strip() for s in sentences), action


@pytest.mark.parametrize("relative", ["bandai-1/dataset-1_walk_normal_001.bvh", "cmu/002_01.bvh"])
def test_write_bvh_round_trips_real_files(shared_data, relative: str) -> None:
    original = read_bvh(shared_data / relative)
    again = parse_bvh(write_bvh(original))
    assert again.joint_names == original.joint_names
    assert [j.parent for j in again.joints] == [j.parent for j in original.joints]
    assert [j.channels for j in again.joints] == [j.channels for j in original.joints]
    assert [j.is_end_site for j in again.joints] == [j.is_end_site for j in original.joints]
    np.testing.assert_allclose(
        np.array([j.offset for j in again.joints]),
        np.array([j.offset for j in original.joints]),
        rtol=1e-9,
        atol=1e-12,
    )
    assert again.channel_offsets == original.channel_offsets
    assert again.frame_time == pytest.approx(original.frame_time, rel=1e-9)
    np.testing.assert_allclose(again.frames, original.frames, rtol=1e-9, atol=1e-12)
