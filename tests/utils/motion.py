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
