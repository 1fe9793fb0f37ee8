"""Rotation helpers shared by forward kinematics and the feature extractor (all vectorised)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

AXES = frozenset({"X", "Y", "Z"})


def axis_rotation(axis: str, angle_rad: NDArray[np.float64]) -> NDArray[np.float64]:
    """Right-handed rotation matrices about one coordinate axis.

    Parameters
    ----------
    axis : {"X", "Y", "Z"}
    angle_rad : array, shape (n,)

    Returns
    -------
    array, shape (n, 3, 3)
        ``R @ v`` rotates column vector ``v`` counter-clockwise by the angle when looking down
        the axis towards the origin.
    """
    if axis not in AXES:
        raise ValueError(f"axis must be one of X, Y, Z (got {axis!r})")
    c = np.cos(angle_rad)
    s = np.sin(angle_rad)
    out = np.zeros((angle_rad.shape[0], 3, 3))
    i = "XYZ".index(axis)
    j, k = (i + 1) % 3, (i + 2) % 3
    # R[i,i] = 1; the (j, k) block is the 2-D rotation [[c, -s], [s, c]] (cyclic order keeps it
    # right-handed for every axis).
    out[:, i, i] = 1.0
    out[:, j, j] = c
    out[:, j, k] = -s
    out[:, k, j] = s
    out[:, k, k] = c
    return out


def euler_to_matrix(angles_deg: NDArray[np.float64], axes: str) -> NDArray[np.float64]:
    """Compose BVH Euler channels as BVH does: ``R = R_a1 @ R_a2 @ R_a3`` (intrinsic order).

    Parameters
    ----------
    angles_deg : array, shape (n, len(axes))
        One column per axis, in degrees.
    axes : str
        Axis letters in channel order, e.g. ``"ZXY"``.

    Returns
    -------
    array, shape (n, 3, 3)
    """
    n = angles_deg.shape[0]
    if angles_deg.ndim != 2 or angles_deg.shape[1] != len(axes):
        raise ValueError(
            f"angles_deg must have shape (n, {len(axes)}) for axes {axes!r} "
            f"(got {angles_deg.shape})"
        )
    rot = np.broadcast_to(np.eye(3), (n, 3, 3)).copy()
    radians = np.deg2rad(angles_deg)
    for col, axis in enumerate(axes):
        rot = rot @ axis_rotation(axis, radians[:, col])
    return rot
