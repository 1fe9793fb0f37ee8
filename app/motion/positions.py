"""Motion given as joint positions (HumanML3D's arrays) as a BVH skeleton of position channels.

HumanML3D (Guo et al., CVPR 2022) ships each motion's joints as an array of ``frames x 22 x 3``
world positions (``new_joints/<id>.npy``): SMPL's first 22 joints in its order
(``HUMANML3D_JOINTS``), metres, y up, 20 fps. MotionScribe's motion is a BVH
(:class:`~app.motion.bvh.Motion`); an array becomes one whose every joint carries three
*position* channels, the joint's offset from its parent in each frame, and no rotation: forward
kinematics gives back exactly the positions of the array, so everything after the reader
(rendering, features, segmenting, training, describing) treats it as any other clip.

Every descriptor MotionScribe computes comes from joint *positions* (``app.motion.features``:
positions relative to the pelvis in the heading frame, root velocity and yaw rate, elbow/knee
flexion and shoulder/hip/trunk angles between bone vectors), so none needs the rotations an array
lacks: the heading is read from the hip and shoulder lines, the angles from the bones' directions.
What a position array cannot say (a bone's twist about its own axis) no descriptor uses.
"""

from __future__ import annotations

import io
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from app.motion.bvh import Joint, Motion

HUMANML3D_JOINTS: tuple[str, ...] = (
    "pelvis",
    "left_hip",
    "right_hip",
    "spine1",
    "left_knee",
    "right_knee",
    "spine2",
    "left_ankle",
    "right_ankle",
    "spine3",
    "left_foot",
    "right_foot",
    "neck",
    "left_collar",
    "right_collar",
    "head",
    "left_shoulder",
    "right_shoulder",
    "left_elbow",
    "right_elbow",
    "left_wrist",
    "right_wrist",
)
HUMANML3D_PARENTS: tuple[int, ...] = (
    -1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19
)  # fmt: skip
HUMANML3D_FPS = 20.0
POSITION_CHANNELS = ("Xposition", "Yposition", "Zposition")
NPY_SUFFIX = ".npy"
NPY_MAGIC = b"\x93NUMPY"


class PositionsError(ValueError):
    """A joint-position array that cannot be a motion; the message says why."""


def read_npy(data: bytes, *, max_frames: int | None = None) -> NDArray[np.float64]:
    """A HumanML3D joint array from ``.npy`` bytes: ``frames x 22 x 3`` finite numbers.

    Read without pickles (an ``.npy`` may hold Python objects; those are refused), the shape
    checked from the header before the data is converted.
    """
    if not data.startswith(NPY_MAGIC):
        raise PositionsError("not a NumPy .npy file (it does not start as one)")
    try:
        array = np.load(io.BytesIO(data), allow_pickle=False)
    except ValueError as e:
        if "pickle" in str(e):
            raise PositionsError(
                "not a NumPy .npy array of numbers: it holds Python objects, which are not read"
            ) from None
        raise PositionsError(f"not a NumPy .npy array of numbers: {e}") from None
    except (OSError, EOFError) as e:
        raise PositionsError(f"not a NumPy .npy file: {e}") from None
    if not isinstance(array, np.ndarray):
        raise PositionsError("not a single NumPy array (an .npz archive?)")
    n_joints = len(HUMANML3D_JOINTS)
    if array.ndim != 3 or array.shape[1:] != (n_joints, 3):
        raise PositionsError(
            f"the array has shape {tuple(array.shape)}; HumanML3D's joint positions are "
            f"frames x {n_joints} x 3"
        )
    if not np.issubdtype(array.dtype, np.number) or np.issubdtype(array.dtype, np.complexfloating):
        raise PositionsError(f"the array holds {array.dtype}, not real numbers")
    if array.shape[0] < 2:
        raise PositionsError(f"the motion has {array.shape[0]} frame(s); need at least 2")
    if max_frames is not None and array.shape[0] > max_frames:
        raise PositionsError(f"the motion has {array.shape[0]} frames; the limit is {max_frames}")
    positions = np.asarray(array, dtype=np.float64)
    if not np.isfinite(positions).all():
        frame, joint, _ = np.argwhere(~np.isfinite(positions))[0]
        raise PositionsError(f"frame {frame}, joint {HUMANML3D_JOINTS[joint]}: not a finite number")
    return positions


def _depth_first(parents: Sequence[int]) -> list[int]:
    children: list[list[int]] = [[] for _ in parents]
    for j, p in enumerate(parents):
        if p >= 0:
            children[p].append(j)
    order, todo = [], [0]
    while todo:
        j = todo.pop()
        order.append(j)
        todo.extend(reversed(children[j]))
    return order


def positions_to_motion(
    positions: NDArray[np.float64],
    *,
    fps: float = HUMANML3D_FPS,
    names: Sequence[str] = HUMANML3D_JOINTS,
    parents: Sequence[int] = HUMANML3D_PARENTS,
) -> Motion:
    """A Motion whose forward kinematics are ``positions`` (frames x joints x 3).

    Each joint's OFFSET is its median offset from its parent (the bone as it usually is) and
    its three position channels the offset in each frame, so bones may stretch as the array's
    do; the root's channels are its world position. Leaves get an End Site on their bone's line.
    """
    n_frames, n_joints, _ = positions.shape
    if len(names) != n_joints or len(parents) != n_joints:
        raise PositionsError(
            f"{n_joints} joints, but {len(names)} names and {len(parents)} parents"
        )
    order = _depth_first(parents)
    placed: dict[int, int] = {}  # array joint -> its index among the Motion's joints
    joints: list[Joint] = []
    columns: list[NDArray[np.float64]] = []
    channel_offsets: list[int] = []
    n_channels = 0
    has_child = {p for p in parents if p >= 0}
    for old in order:
        parent = parents[old]
        local = positions[:, old] - (positions[:, parent] if parent >= 0 else 0.0)
        offset = np.median(local, axis=0) if parent >= 0 else np.zeros(3)
        placed[old] = len(joints)
        joints.append(
            Joint(
                name=names[old],
                parent=-1 if parent < 0 else placed[parent],
                offset=offset,
                channels=POSITION_CHANNELS,
            )
        )
        channel_offsets.append(n_channels)
        n_channels += 3
        columns.append(local)
        if old not in has_child:
            bone = offset if np.linalg.norm(offset) > 0 else np.array([0.0, 0.05, 0.0])
            joints.append(
                Joint(
                    name=f"{names[old]}_End",
                    parent=len(joints) - 1,
                    offset=0.25 * bone,
                    channels=(),
                    is_end_site=True,
                )
            )
            channel_offsets.append(n_channels)
    frames = np.concatenate(columns, axis=1).reshape(n_frames, n_channels)
    return Motion(
        joints=tuple(joints),
        frame_time=1.0 / fps,
        frames=frames,
        channel_offsets=tuple(channel_offsets),
    )


# The joints of an array's motion in their (depth-first) BVH order, End Sites left out: how a
# stored clip is recognised as one that came from positions.
HUMANML3D_BVH_JOINTS: tuple[str, ...] = tuple(
    HUMANML3D_JOINTS[i] for i in _depth_first(HUMANML3D_PARENTS)
)
