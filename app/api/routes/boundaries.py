"""Segment boundary suggestions computed from a clip's motion (for the segment page)."""

from __future__ import annotations

import logging
from functools import lru_cache
from pathlib import Path

import numpy as np
from fastapi import APIRouter
from pydantic import BaseModel, Field

from app.api.deps import ResearcherUser, SessionDep, SettingsDep
from app.clips import service as clip_service
from app.errors import InvalidInput, NotFound
from app.motion.boundaries import METHOD, body_speed, suggest_boundaries
from app.motion.bvh import BVHParseError, read_bvh
from app.motion.features import FeatureConfig, extract_features
from app.motion.skeleton import RigMappingError

log = logging.getLogger(__name__)
router = APIRouter()

FEATURES = FeatureConfig()
CACHE_CLIPS = 64


class BoundariesPublic(BaseModel):
    clip_id: int
    fps: float = Field(description="The clip's own frame rate")
    boundaries_s: list[float] = Field(description="Suggested cut times, seconds, increasing")
    frames: list[int] = Field(description="The same, as the nearest frames of the clip")
    method: str = Field(description="How they were found (see app/motion/boundaries.py)")
    speed: list[float] = Field(description="Smoothed whole-body speed, one value per curve frame")
    curve_fps: float = Field(description="Rate of the speed curve")


@lru_cache(maxsize=CACHE_CLIPS)
def _analyse(path: str, sha256: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """(boundaries in s, speed curve) of one BVH file; keyed by content, so safe to cache."""
    try:
        motion = read_bvh(path)
        features = extract_features(motion, FEATURES)
    except (BVHParseError, RigMappingError) as e:
        raise InvalidInput(f"clip file {Path(path).name} cannot be analysed: {e}") from None
    boundaries = suggest_boundaries(features, FEATURES.fps)
    speed = body_speed(features, FEATURES.fps)
    log.debug("boundaries of %s: %d", sha256[:12], len(boundaries))
    return tuple(boundaries), tuple(np.round(speed, 4).tolist())


@router.get("/clips/{clip_id}/boundaries")
def read_clip_boundaries(
    _user: ResearcherUser, session: SessionDep, settings: SettingsDep, clip_id: int
) -> BoundariesPublic:
    """Boundaries suggested by the motion: deep velocity minima and change points."""
    clip = clip_service.get(session=session, clip_id=clip_id)
    path = settings.media_dir / clip.bvh_path
    if not path.is_file():
        raise NotFound(f"clip {clip.id}: its BVH file is missing from the media directory")
    boundaries, speed = _analyse(str(path.resolve()), clip.sha256)
    frames = [min(clip.n_frames, int(np.floor(t * clip.fps + 0.5))) for t in boundaries]
    return BoundariesPublic(
        clip_id=clip.id,
        fps=clip.fps,
        boundaries_s=[f / clip.fps for f in frames],
        frames=frames,
        method=METHOD,
        speed=list(speed),
        curve_fps=FEATURES.fps,
    )
