"""Synthetic motions with a known answer."""

from __future__ import annotations

import numpy as np

from app.demo.synthetic import make_motion
from app.motion.bvh import Motion


def walk_then_squat(
    seed: int,
    *,
    fps: float = 30.0,
    walk_s: float = 4.0,
    squat_s: float = 3.5,
    blend_s: float = 0.25,
) -> tuple[Motion, float]:
    """A walk followed by a squat on one body, cross-faded over ``blend_s``; (motion, junction s).

    Both parts come from the same seed, so the body (bone lengths) and heading agree; the squat's
    root is moved to where the walk ends, and the channels are blended linearly across the seam.
    """
    walk = make_motion("walk", rng=np.random.default_rng(seed), fps=fps, duration_s=walk_s)
    squat = make_motion("squat", rng=np.random.default_rng(seed), fps=fps, duration_s=squat_s)
    a, b = walk.frames.copy(), squat.frames.copy()
    b[:, [0, 2]] += a[-1, [0, 2]] - b[0, [0, 2]]
    n = max(1, int(round(blend_s * fps)))
    w = np.linspace(0.0, 1.0, n)[:, None]
    frames = np.concatenate([a[:-n], (1 - w) * a[-n:] + w * b[:n], b[n:]])
    junction_s = (len(a) - n / 2) / fps
    return Motion(walk.joints, walk.frame_time, frames, walk.channel_offsets), junction_s


def humanml3d_array(motion: Motion, *, fps: float = 20.0, metres_per_unit: float = 0.01):
    """HumanML3D-style joint positions (frames x 22 x 3, y up, metres) of a BVH motion by
    forward kinematics, resampled to ``fps``: the 16 key joints where they are, the six SMPL
    joints our rigs name differently between their neighbours (spine1, spine3, the collars) or
    ahead of the ankles (the feet)."""
    from app.motion.positions import HUMANML3D_JOINTS
    from app.motion.skeleton import forward_kinematics, map_key_joints

    keys = map_key_joints(motion.joint_names)
    positions, _ = forward_kinematics(motion)
    at = {key: positions[:, j] for key, j in keys.items()}
    smpl = {
        "pelvis": at["pelvis"],
        "left_hip": at["l_hip"],
        "right_hip": at["r_hip"],
        "spine1": 0.5 * (at["pelvis"] + at["spine"]),
        "left_knee": at["l_knee"],
        "right_knee": at["r_knee"],
        "spine2": at["spine"],
        "left_ankle": at["l_ankle"],
        "right_ankle": at["r_ankle"],
        "spine3": 0.5 * (at["spine"] + at["neck"]),
        "left_foot": at["l_ankle"]
        + 0.3 * (at["l_ankle"] - at["l_knee"]) * [1, 0, 1]
        + [0, -1.0, 0],
        "right_foot": at["r_ankle"]
        + 0.3 * (at["r_ankle"] - at["r_knee"]) * [1, 0, 1]
        + [0, -1.0, 0],
        "neck": at["neck"],
        "left_collar": 0.5 * (at["neck"] + at["l_shoulder"]),
        "right_collar": 0.5 * (at["neck"] + at["r_shoulder"]),
        "head": at["head"],
        "left_shoulder": at["l_shoulder"],
        "right_shoulder": at["r_shoulder"],
        "left_elbow": at["l_elbow"],
        "right_elbow": at["r_elbow"],
        "left_wrist": at["l_wrist"],
        "right_wrist": at["r_wrist"],
    }
    joints = np.stack([smpl[name] for name in HUMANML3D_JOINTS], axis=1) * metres_per_unit
    t_in = np.arange(motion.n_frames) * motion.frame_time
    t_out = np.arange(0.0, t_in[-1] + 1e-9, 1.0 / fps)
    flat = joints.reshape(motion.n_frames, -1)
    resampled = np.stack([np.interp(t_out, t_in, flat[:, c]) for c in range(flat.shape[1])], 1)
    return resampled.reshape(len(t_out), len(HUMANML3D_JOINTS), 3).astype(np.float32)
