"""Segment boundaries suggested by a clip's motion: deep velocity minima and change points.

The analysis reads the clip's BVH once and is cached by content (a clip's file never changes), so
the segment page and bulk pairing ask for it freely.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np

from app.clips.models import Clip
from app.clips.motion_input import motion_input
from app.errors import NotFound
from app.motion.boundaries import body_speed, suggest_boundaries
from app.motion.bvh import read_bvh
from app.motion.features import FeatureConfig, extract_features

log = logging.getLogger(__name__)

FEATURES = FeatureConfig()
CACHE_CLIPS = 64


@dataclass(frozen=True)
class ClipBoundaries:
    frames: list[int]  # suggested cuts as frames of the clip's own rate, increasing
    speed: list[float]  # smoothed whole-body speed, one value per curve frame
    curve_fps: float


@lru_cache(maxsize=CACHE_CLIPS)
def _analyse(path: str, sha256: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(boundaries in s, speed curve) of one BVH file; keyed by content, so safe to cache."""
    with motion_input(f"clip file {Path(path).name} cannot be analysed"):
        motion = read_bvh(path)
        features = extract_features(motion, FEATURES)
    boundaries = suggest_boundaries(features, FEATURES.fps)
    speed = body_speed(features, FEATURES.fps)
    log.debug("boundaries of %s: %d", sha256[:12], len(boundaries))
    return tuple(boundaries), tuple(np.round(speed, 4).tolist())


def suggested_boundaries(*, clip: Clip, media_dir: Path) -> ClipBoundaries:
    """The clip's suggested boundaries, or NotFound when its BVH file is missing."""
    path = media_dir / clip.bvh_path
    if not path.is_file():
        raise NotFound(f"clip {clip.id}: its BVH file is missing from the media directory")
    boundaries, speed = _analyse(str(path.resolve()), clip.sha256)
    frames = [min(clip.n_frames, math.floor(t * clip.fps + 0.5)) for t in boundaries]
    return ClipBoundaries(frames=frames, speed=list(speed), curve_fps=FEATURES.fps)
