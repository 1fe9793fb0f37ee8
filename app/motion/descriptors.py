"""What people name about a motion segment: where it goes, how it turns, which side moves.

Per-frame features (``app.motion.features``) describe poses in the body's own heading frame, so
they are the same whether a walk heads north or east, but they also forget where a segment is
going relative to where it started. People name exactly that ("turns left", "walks backwards",
"steps to the right"), and which limb moves ("waves with the left hand", "with both hands").

:func:`trajectory` integrates the pelvis velocity and yaw rate from a segment's first frame:
heading change (radians, + = turned left) and displacement in the segment's initial heading
frame (body scales; + = forward / to the left). :func:`segment_descriptor` summarises a segment
in ``DESCRIPTOR_NAMES`` order: these few named numbers are what the learner tests when it decides
whether two groups of segments move differently (``app.learning.grouping``) and what its
segment-level recognition model sees.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from app.motion.features import FeatureConfig, feature_names

TRAJECTORY_NAMES: tuple[str, ...] = ("traj.turn", "traj.fwd", "traj.left")

DESCRIPTOR_NAMES: tuple[str, ...] = (
    "turn",  # heading change over the segment, rad, + = left
    "travel_fwd",  # displacement along the initial heading, body scales
    "travel_left",  # displacement to the initial left, body scales
    "net_speed",  # |displacement| / duration, body scales / s
    "mean_v_fwd",
    "mean_v_left",
    "height_range",  # pelvis height range (jumps, squats, sitting down)
    "height_mean",
    "l_wrist_speed",  # mean speed of each wrist and ankle relative to the pelvis
    "r_wrist_speed",
    "l_ankle_speed",
    "r_ankle_speed",
    "l_wrist_raise",  # highest wrist above its shoulder, body scales
    "r_wrist_raise",
    "l_elbow",  # mean elbow flexion
    "r_elbow",
    "l_knee_max",
    "r_knee_max",
    "l_shoulder_max",  # largest upper-arm lift against the trunk
    "r_shoulder_max",
    "l_hip_max",
    "r_hip_max",
    "pitch_max",  # trunk leaning forward (bows)
    "pitch_mean",
    "twist_range",
    "duration_s",
)


def _resolutions() -> tuple[float, ...]:
    """The smallest difference in each descriptor that tells two motions apart, for the
    learner's moderated motion tests (``app.learning.grouping``): about what two performances
    of one motion differ by at least, however still most motions hold that descriptor."""
    resolution = {"duration_s": 0.2}  # s
    for name in ("turn", "twist_range", "pitch_max", "pitch_mean"):
        resolution[name] = 0.05  # rad, about 3 degrees
    for name in ("travel_fwd", "travel_left", "net_speed", "mean_v_fwd", "mean_v_left"):
        resolution[name] = 0.05  # body scales, or body scales per second
    for name in ("height_range", "height_mean"):
        resolution[name] = 0.02  # body scales
    for side in "lr":
        resolution[f"{side}_wrist_speed"] = resolution[f"{side}_ankle_speed"] = 0.05
        resolution[f"{side}_wrist_raise"] = 0.02  # body scales
        for joint in ("elbow", "knee_max", "shoulder_max", "hip_max"):
            resolution[f"{side}_{joint}"] = 0.05  # rad
    return tuple(resolution[name] for name in DESCRIPTOR_NAMES)


DESCRIPTOR_RESOLUTION = _resolutions()

_NAMES = feature_names(FeatureConfig())
_COLUMN = {name: i for i, name in enumerate(_NAMES)}
N_FEATURES = len(_NAMES)


def _column(features: NDArray[np.float64], name: str) -> NDArray[np.float64]:
    return features[:, _COLUMN[name]]


def _check(features: NDArray[np.float64]) -> None:
    if features.ndim != 2 or features.shape[1] < N_FEATURES - 12:
        raise ValueError(
            f"features must have shape (n_frames, {N_FEATURES}) as extract_features makes them "
            f"(got {features.shape})"
        )
    if len(features) < 1:
        raise ValueError("a segment needs at least one frame")


def trajectory(features: NDArray[np.float64], fps: float) -> NDArray[np.float64]:
    """Heading change and displacement since the segment's first frame.

    Parameters
    ----------
    features : array, shape (n_frames, n_features), from ``extract_features``
    fps : the features' frame rate

    Returns
    -------
    array, shape (n_frames, 3)
        Columns ``TRAJECTORY_NAMES``: turn (rad, + = left), forward and leftward displacement in
        the first frame's heading frame (body scales); all zero on the first frame.
    """
    _check(features)
    dt = 1.0 / fps
    yaw_rate = _column(features, "root.yaw_rate")
    # Left-rectangle integration: frame k has moved by what frames 0..k-1 did.
    turn = np.concatenate([[0.0], np.cumsum(yaw_rate[:-1]) * dt])
    v_fwd, v_left = _column(features, "root.v_fwd"), _column(features, "root.v_left")
    c, s = np.cos(turn), np.sin(turn)
    # The heading frame has turned by `turn` (anticlockwise seen from above, towards the left).
    fwd0 = c * v_fwd - s * v_left
    left0 = s * v_fwd + c * v_left
    travel_fwd = np.concatenate([[0.0], np.cumsum(fwd0[:-1]) * dt])
    travel_left = np.concatenate([[0.0], np.cumsum(left0[:-1]) * dt])
    return np.stack([turn, travel_fwd, travel_left], axis=1)


def with_trajectory(features: NDArray[np.float64], fps: float) -> NDArray[np.float64]:
    """``features`` with the three trajectory columns appended, shape (n_frames, n + 3)."""
    return np.concatenate([features, trajectory(features, fps)], axis=1)


def _limb_speed(features: NDArray[np.float64], joint: str, fps: float) -> float:
    position = np.stack(
        [_column(features, f"rel_pos.{joint}.{c}") for c in ("left", "up", "fwd")], axis=1
    )
    if len(position) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(position, axis=0), axis=1).mean() * fps)


def segment_descriptor(features: NDArray[np.float64], fps: float) -> NDArray[np.float64]:
    """The named summary of one segment, shape (len(DESCRIPTOR_NAMES),)."""
    _check(features)
    end = trajectory(features, fps)[-1]  # from the first frame to the last
    duration = len(features) / fps
    values: dict[str, float] = {
        "turn": float(end[0]),
        "travel_fwd": float(end[1]),
        "travel_left": float(end[2]),
        "net_speed": float(np.hypot(end[1], end[2]) / max(duration, 1.0 / fps)),
        "mean_v_fwd": float(_column(features, "root.v_fwd").mean()),
        "mean_v_left": float(_column(features, "root.v_left").mean()),
        "height_range": float(np.ptp(_column(features, "root.height"))),
        "height_mean": float(_column(features, "root.height").mean()),
        "pitch_max": float(_column(features, "angle.trunk_pitch").max()),
        "pitch_mean": float(_column(features, "angle.trunk_pitch").mean()),
        "twist_range": float(np.ptp(_column(features, "angle.trunk_twist"))),
        "duration_s": float(duration),
    }
    for side in "lr":
        values[f"{side}_wrist_speed"] = _limb_speed(features, f"{side}_wrist", fps)
        values[f"{side}_ankle_speed"] = _limb_speed(features, f"{side}_ankle", fps)
        raise_ = _column(features, f"rel_pos.{side}_wrist.up") - _column(
            features, f"rel_pos.{side}_shoulder.up"
        )
        values[f"{side}_wrist_raise"] = float(raise_.max())
        values[f"{side}_elbow"] = float(_column(features, f"angle.{side}_elbow").mean())
        values[f"{side}_knee_max"] = float(_column(features, f"angle.{side}_knee").max())
        values[f"{side}_shoulder_max"] = float(_column(features, f"angle.{side}_shoulder").max())
        values[f"{side}_hip_max"] = float(_column(features, f"angle.{side}_hip").max())
    return np.array([values[name] for name in DESCRIPTOR_NAMES])
