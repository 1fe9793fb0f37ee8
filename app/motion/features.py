"""Per-frame motion features: a rig-, size-, rate- and heading-independent description of a pose.

Pipeline (:func:`extract_features`):

1. Forward kinematics of the 16 key joints (and their ancestors) at the clip's own rate.
2. Up axis read from the motion (Y-up and Z-up files alike), positions rotated to a Y-up frame.
3. Body scale: trunk length (pelvis to head) plus mean leg length (hip to ankle), summed along
   the hierarchy from median bone lengths, so a giant and a child give the same features.
4. A Gaussian low-pass of ``smoothing_s`` seconds, then linear resampling to ``config.fps``, so
   30 and 60 fps recordings of one motion give the same features.
5. The heading: the facing direction from the hip and shoulder lines projected on the floor.
   Everything is expressed in this frame (x = left, y = up, z = forward), so walking north and
   walking east look the same; the yaw is unwrapped, so crossing +-180 degrees is seamless.

Feature layout (``feature_names()``; 73 dims, or 61 without velocities):

==========  ====  =================================================================================
block       dims  meaning
==========  ====  =================================================================================
rel_pos     45    15 non-pelvis key joints minus the pelvis, heading frame, / body scale;
                  ``rel_pos.<joint>.{left,up,fwd}``
root        5     ``root.v_fwd``, ``root.v_left``, ``root.v_up``: pelvis velocity (body scales / s);
                  ``root.height``: pelvis above the clip's floor (body scales);
                  ``root.yaw_rate``: rad/s, positive = turning left (anticlockwise seen from above)
angle       11    ``angle.{l,r}_elbow``, ``angle.{l,r}_knee``: flexion, 0 = straight, 0..pi;
                  ``angle.{l,r}_shoulder``: upper arm against the trunk-down line, 0..pi;
                  ``angle.{l,r}_hip``: thigh against the trunk-down line, 0..pi;
                  ``angle.trunk_pitch`` (+ = leaning forward), ``angle.trunk_roll`` (+ = leaning
                  left), -pi/2..pi/2; ``angle.trunk_twist``: shoulder line against hip line about
                  the vertical, + = shoulders turned left
vel         12    (optional) time derivative of ``rel_pos`` of wrists and ankles, body scales / s
==========  ====  =================================================================================
"""

from __future__ import annotations

import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from app.motion.skeleton import (
    KEY_JOINTS,
    POSITION_MODES,
    bone_path,
    detect_up_axis,
    forward_kinematics,
    map_key_joints,
)

if TYPE_CHECKING:
    from app.motion.bvh import Motion

log = logging.getLogger(__name__)

UP_AXES = frozenset({"x", "y", "z", "-x", "-y", "-z"})
_REL_JOINTS: tuple[str, ...] = KEY_JOINTS[1:]
_VEL_JOINTS: tuple[str, ...] = ("l_wrist", "r_wrist", "l_ankle", "r_ankle")
_COMPONENTS: tuple[str, ...] = ("left", "up", "fwd")
_ROOT_NAMES: tuple[str, ...] = (
    "root.v_fwd",
    "root.v_left",
    "root.v_up",
    "root.height",
    "root.yaw_rate",
)
_ANGLE_NAMES: tuple[str, ...] = (
    "angle.l_elbow",
    "angle.r_elbow",
    "angle.l_knee",
    "angle.r_knee",
    "angle.l_shoulder",
    "angle.r_shoulder",
    "angle.l_hip",
    "angle.r_hip",
    "angle.trunk_pitch",
    "angle.trunk_roll",
    "angle.trunk_twist",
)
# Frames whose floor-projected hip+shoulder line is shorter than this fraction of its median
# length (lying on one side) take their heading by interpolation from their neighbours.
_MIN_ACROSS_FRACTION = 0.15
# The floor is this percentile of the lower ankle's height over the clip (robust to jumps).
_FLOOR_PERCENTILE = 5.0


@dataclass(frozen=True)
class FeatureConfig:
    """Switches of :func:`extract_features`.

    Attributes
    ----------
    fps : float
        Output frame rate.
    joint_map : mapping of str to str, optional
        Key joint -> rig joint name overrides for :func:`~app.motion.skeleton.map_key_joints`.
    smoothing_s : float, optional
        Standard deviation (seconds) of the Gaussian low-pass applied to joint positions before
        resampling; ``None`` means half an output frame (``0.5 / fps``); 0 disables it.
    include_velocities : bool
        Append the 12 wrist/ankle velocity dims.
    up_axis : {"x", "y", "z", "-x", "-y", "-z"}, optional
        The file's up axis; ``None`` detects it from the motion.
    position_mode : {"auto", "absolute", "relative"}
        How BVH position channels combine with OFFSETs (see ``forward_kinematics``).
    """

    fps: float = 15.0
    joint_map: Mapping[str, str] | None = None
    smoothing_s: float | None = None
    include_velocities: bool = True
    up_axis: str | None = None
    position_mode: str = "auto"

    def __post_init__(self) -> None:
        if not (math.isfinite(self.fps) and self.fps > 0):
            raise ValueError(f"fps must be a positive number (got {self.fps!r})")
        if self.smoothing_s is not None and not (
            math.isfinite(self.smoothing_s) and self.smoothing_s >= 0
        ):
            raise ValueError(f"smoothing_s must be >= 0 or None (got {self.smoothing_s!r})")
        if self.up_axis is not None and self.up_axis not in UP_AXES:
            raise ValueError(f"up_axis must be one of {sorted(UP_AXES)} (got {self.up_axis!r})")
        if self.position_mode not in POSITION_MODES:
            raise ValueError(
                f"position_mode must be one of {sorted(POSITION_MODES)} "
                f"(got {self.position_mode!r})"
            )

    @property
    def effective_smoothing_s(self) -> float:
        return 0.5 / self.fps if self.smoothing_s is None else self.smoothing_s


# Bump when a feature's meaning changes (its computation, units or frame) without its name: the
# model files made with the old meaning are refused then (see `feature_layout`).
FEATURE_SEMANTICS_VERSION = 1


def feature_layout(config: FeatureConfig = FeatureConfig()) -> str:
    """A fingerprint of what each feature column means: its names in order and the semantics
    version. A model file records it; one made with another layout is refused, not misread."""
    import hashlib

    names = ",".join(feature_names(config))
    return hashlib.sha256(f"{FEATURE_SEMANTICS_VERSION}:{names}".encode()).hexdigest()[:16]


def feature_names(config: FeatureConfig = FeatureConfig()) -> tuple[str, ...]:
    """Names of the feature dims, in column order (see the module docstring for meanings)."""
    names = [f"rel_pos.{j}.{c}" for j in _REL_JOINTS for c in _COMPONENTS]
    names += _ROOT_NAMES
    names += _ANGLE_NAMES
    if config.include_velocities:
        names += [f"vel.{j}.{c}" for j in _VEL_JOINTS for c in _COMPONENTS]
    return tuple(names)


def n_output_frames(n_frames: int, frame_time: float, fps: float) -> int:
    """Output frames at ``fps`` whose times ``k / fps`` lie within the recorded span."""
    last_time = (n_frames - 1) * frame_time
    return int(math.floor(last_time * fps + 1e-6)) + 1


def extract_features(motion: Motion, config: FeatureConfig = FeatureConfig()) -> np.ndarray:
    """Per-frame features of a clip at ``config.fps``.

    Parameters
    ----------
    motion : Motion
    config : FeatureConfig

    Returns
    -------
    array, shape (n_out_frames, n_dims), float64
        Row k describes time ``k / config.fps``; ``n_out_frames`` covers the clip
        (:func:`n_output_frames`), ``n_dims == len(feature_names(config))``.

    Raises
    ------
    RigMappingError
        If the key joints cannot be found on the rig.
    ValueError
        If the clip has no frames or its skeleton has no size.
    """
    if motion.n_frames < 1:
        raise ValueError("motion has no frames")
    key = map_key_joints(motion.joint_names, config.joint_map)
    parents = [j.parent for j in motion.joints]
    key_idx = [key[k] for k in KEY_JOINTS]
    # Joints on the hierarchy paths that define the body scale (ancestors of key joints).
    trunk_path = bone_path(parents, key["pelvis"], key["head"])
    leg_paths = [bone_path(parents, key[f"{s}_hip"], key[f"{s}_ankle"]) for s in "lr"]
    bone_joints = sorted({j for p in [trunk_path, *leg_paths] for j in p})
    bone_parents = sorted({parents[j] for j in bone_joints})
    wanted = list(dict.fromkeys(key_idx + bone_joints + bone_parents))
    column = {j: c for c, j in enumerate(wanted)}

    positions, _ = forward_kinematics(motion, joints=wanted, position_mode=config.position_mode)
    bone_length = {
        j: float(
            np.median(
                np.linalg.norm(positions[:, column[j]] - positions[:, column[parents[j]]], axis=-1)
            )
        )
        for j in bone_joints
    }
    trunk = sum(bone_length[j] for j in trunk_path)
    legs = [sum(bone_length[j] for j in p) for p in leg_paths]
    scale = trunk + 0.5 * (legs[0] + legs[1])
    if not (math.isfinite(scale) and scale > 1e-9):
        raise ValueError(
            f"skeleton has no size: trunk length {trunk}, leg lengths {legs} (all OFFSETs zero?)"
        )

    kp = positions[:, [column[j] for j in key_idx]]  # (n_frames, 16, 3), KEY_JOINTS order
    up = _up_vector(config.up_axis, kp)
    kp = kp @ rotation_to_y_up(up).T

    sigma = config.effective_smoothing_s / motion.frame_time
    kp = smooth_keeping_trends(kp, sigma)
    n_out = n_output_frames(motion.n_frames, motion.frame_time, config.fps)
    kp = resample_linear(kp, motion.frame_time, config.fps, n_out) / scale
    return _pose_features(kp, config)


def _up_vector(up_axis: str | None, kp: NDArray[np.float64]) -> NDArray[np.float64]:
    if up_axis is None:
        k = {name: i for i, name in enumerate(KEY_JOINTS)}
        feet = 0.5 * (kp[:, k["l_ankle"]] + kp[:, k["r_ankle"]])
        return detect_up_axis(kp[:, k["head"]], feet)
    up = np.zeros(3)
    up["xyz".index(up_axis[-1])] = -1.0 if up_axis.startswith("-") else 1.0
    return up


def rotation_to_y_up(up: NDArray[np.float64]) -> NDArray[np.float64]:
    """Proper rotation B with ``B @ up == [0, 1, 0]`` (Rodrigues' shortest arc)."""
    target = np.array([0.0, 1.0, 0.0])
    c = float(up @ target)
    if c < -1.0 + 1e-12:
        return np.diag([1.0, -1.0, -1.0])  # half turn about X
    v = np.cross(up, target)
    vx = np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
    rotation: NDArray[np.float64] = np.eye(3) + vx + vx @ vx / (1.0 + c)
    return rotation


def smooth_keeping_trends(values: NDArray[np.float64], sigma: float) -> NDArray[np.float64]:
    """Gaussian low-pass along axis 0 (sigma in samples) that keeps trends at the clip ends.

    The clip is extended by point reflection about each end sample (``2 x[0] - x[k]``, as
    ``filtfilt``'s odd padding), so a steady walk or turn keeps its speed up to the last frame
    instead of being flattened by constant padding.
    """
    n = values.shape[0]
    if sigma <= 1e-3 or n < 2:
        return values
    radius = min(int(4.0 * sigma + 0.5) + 1, n - 1)
    head = 2.0 * values[:1] - values[radius:0:-1]
    tail = 2.0 * values[-1:] - values[-2 : -radius - 2 : -1]
    padded = np.concatenate([head, values, tail], axis=0)
    smooth = gaussian_filter_nearest(padded, sigma)
    return smooth[radius : radius + n]


def gaussian_filter_nearest(values: NDArray[np.float64], sigma: float) -> NDArray[np.float64]:
    """Gaussian low-pass along axis 0 as ``scipy.ndimage.gaussian_filter1d(values, sigma,
    axis=0, mode="nearest")`` computes it (taps to 4 sigma), in numpy alone: importing
    scipy.ndimage costs a quarter of a second that describing one clip should not pay.
    """
    radius = int(4.0 * sigma + 0.5)
    taps = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    taps /= taps.sum()
    n = values.shape[0]
    padded = np.concatenate(
        [np.repeat(values[:1], radius, axis=0), values, np.repeat(values[-1:], radius, axis=0)]
    )
    out = np.zeros_like(values, dtype=np.float64)
    for offset, weight in enumerate(taps):
        out += weight * padded[offset : offset + n]
    return out


def resample_linear(
    values: NDArray[np.float64], frame_time: float, fps: float, n_out: int
) -> NDArray[np.float64]:
    """Linear interpolation along axis 0 from ``frame_time`` spacing to times ``k / fps``."""
    n = values.shape[0]
    src = np.arange(n_out) / fps / frame_time  # fractional source index of each output frame
    # 1e-9: an output time on a source frame (2.9999999 for 3) takes that frame, not its neighbour.
    i0 = np.clip(np.floor(src + 1e-9).astype(np.int64), 0, n - 1)
    i1 = np.minimum(i0 + 1, n - 1)
    w = np.clip(src - i0, 0.0, 1.0).reshape((-1,) + (1,) * (values.ndim - 1))
    resampled: NDArray[np.float64] = (1.0 - w) * values[i0] + w * values[i1]
    return resampled


def _angle_between(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unsigned angle (0..pi) between vectors along the last axis; atan2 keeps it accurate."""
    cross = np.linalg.norm(np.cross(a, b), axis=-1)
    angle: NDArray[np.float64] = np.arctan2(cross, np.sum(a * b, axis=-1))
    return angle


def _heading_yaw(kp: NDArray[np.float64]) -> NDArray[np.float64]:
    """Unwrapped facing angle about +Y per frame, shape (n,).

    yaw = 0 faces +Z; positive yaw turns the facing towards +X (left of a +Z-facing body in a
    right-handed Y-up frame), i.e. anticlockwise seen from above.
    """
    k = {name: i for i, name in enumerate(KEY_JOINTS)}
    across = (kp[:, k["l_hip"]] - kp[:, k["r_hip"]]) + (
        kp[:, k["l_shoulder"]] - kp[:, k["r_shoulder"]]
    )
    # forward = left x up, for left = (ax, 0, az): (-az, 0, ax)
    fwd_x, fwd_z = -across[:, 2], across[:, 0]
    norm = np.hypot(fwd_x, fwd_z)
    good = norm > _MIN_ACROSS_FRACTION * max(float(np.median(norm)), 1e-12)
    if not np.any(good):
        log.warning("no frame shows a horizontal hip/shoulder line; heading fixed at 0")
        return np.zeros(kp.shape[0])
    yaw_good = np.unwrap(np.arctan2(fwd_x[good], fwd_z[good]))
    if np.all(good):
        return yaw_good
    frames = np.arange(kp.shape[0])
    return np.interp(frames, frames[good], yaw_good)


def _pose_features(kp: NDArray[np.float64], config: FeatureConfig) -> NDArray[np.float64]:
    """Features from resampled, Y-up, body-scaled key-joint positions (n, 16, 3)."""
    n = kp.shape[0]
    dt = 1.0 / config.fps
    k = {name: i for i, name in enumerate(KEY_JOINTS)}
    yaw = _heading_yaw(kp)
    c, s = np.cos(yaw)[:, None], np.sin(yaw)[:, None]

    def to_heading(v: NDArray[np.float64]) -> NDArray[np.float64]:
        """World (Y-up) vectors (n, m, 3) -> heading frame (left, up, fwd)."""
        left = c * v[..., 0] - s * v[..., 2]
        fwd = s * v[..., 0] + c * v[..., 2]
        return np.stack([left, v[..., 1], fwd], axis=-1)

    def d_dt(x: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.gradient(x, dt, axis=0) if n > 1 else np.zeros_like(x)

    pelvis = kp[:, k["pelvis"]]
    rel = to_heading(kp[:, 1:] - pelvis[:, None, :])  # (n, 15, 3)

    velocity = to_heading(d_dt(pelvis)[:, None, :])[:, 0]
    ankle_height = np.minimum(kp[:, k["l_ankle"], 1], kp[:, k["r_ankle"], 1])
    floor = float(np.percentile(ankle_height, _FLOOR_PERCENTILE))
    root = np.stack(
        [
            velocity[:, 2],
            velocity[:, 0],
            velocity[:, 1],
            pelvis[:, 1] - floor,
            d_dt(yaw),
        ],
        axis=1,
    )

    def p(name: str) -> NDArray[np.float64]:
        return rel[:, k[name] - 1] if name != "pelvis" else np.zeros((n, 3))

    trunk_down = p("pelvis") - p("neck")
    trunk_len = np.maximum(np.linalg.norm(trunk_down, axis=-1), 1e-12)
    trunk_up_unit = -trunk_down / trunk_len[:, None]
    hip_line = p("l_hip") - p("r_hip")
    shoulder_line = p("l_shoulder") - p("r_shoulder")
    # signed angle about +up from the hip line to the shoulder line, using (left, fwd) = (x, z);
    # the yaw convention (x towards +z positive) makes "shoulders turned left" positive.
    twist = np.arctan2(
        hip_line[:, 2] * shoulder_line[:, 0] - hip_line[:, 0] * shoulder_line[:, 2],
        hip_line[:, 0] * shoulder_line[:, 0] + hip_line[:, 2] * shoulder_line[:, 2],
    )
    angles = [
        _angle_between(p(f"{sd}_elbow") - p(f"{sd}_shoulder"), p(f"{sd}_wrist") - p(f"{sd}_elbow"))
        for sd in "lr"
    ]
    angles += [
        _angle_between(p(f"{sd}_knee") - p(f"{sd}_hip"), p(f"{sd}_ankle") - p(f"{sd}_knee"))
        for sd in "lr"
    ]
    angles += [_angle_between(p(f"{sd}_elbow") - p(f"{sd}_shoulder"), trunk_down) for sd in "lr"]
    angles += [_angle_between(p(f"{sd}_knee") - p(f"{sd}_hip"), trunk_down) for sd in "lr"]
    angles += [
        np.arcsin(np.clip(trunk_up_unit[:, 2], -1.0, 1.0)),
        np.arcsin(np.clip(trunk_up_unit[:, 0], -1.0, 1.0)),
        twist,
    ]
    blocks = [rel.reshape(n, -1), root, np.stack(angles, axis=1)]
    if config.include_velocities:
        vel_idx = [k[j] - 1 for j in _VEL_JOINTS]
        blocks.append(d_dt(rel[:, vel_idx]).reshape(n, -1))
    return np.ascontiguousarray(np.concatenate(blocks, axis=1), dtype=np.float64)


def slice_segment(
    features: np.ndarray, fps: float, start_s: float | None, end_s: float | None
) -> np.ndarray:
    """Rows of ``features`` whose times ``k / fps`` lie in ``[start_s, end_s)``.

    Parameters
    ----------
    features : array, shape (n_frames, n_dims)
    fps : float
        The rate the features were extracted at.
    start_s, end_s : float or None
        Segment bounds in seconds; ``None`` means the start / end of the clip. An end past the
        clip is clipped to it.

    Returns
    -------
    array, shape (n_segment_frames, n_dims)
        A view; at least one row.

    Raises
    ------
    ValueError
        If the bounds are negative, reversed, or select no frame.
    """
    if not fps > 0:
        raise ValueError(f"fps must be positive (got {fps!r})")
    n = features.shape[0]
    i0 = 0 if start_s is None else int(math.ceil(start_s * fps - 1e-6))
    i1 = n if end_s is None else min(n, int(math.ceil(end_s * fps - 1e-6)))
    if start_s is not None and start_s < 0:
        raise ValueError(f"segment start must be >= 0 s (got {start_s})")
    if start_s is not None and end_s is not None and end_s <= start_s:
        raise ValueError(f"segment end must be after its start (got {start_s} s to {end_s} s)")
    if i1 <= i0:
        raise ValueError(
            f"segment {start_s} s to {end_s} s selects no frame of a {n}-frame clip "
            f"({n / fps:.3f} s at {fps:g} fps)"
        )
    return features[i0:i1]
