"""Segment boundary suggestions computed from a clip's motion (for the segment page)."""

from __future__ import annotations

from fastapi import APIRouter
from pydantic import BaseModel, Field

from app.auth import ResearcherUser
from app.bounds import DbInt
from app.clips import boundaries as boundary_service
from app.clips import service as clip_service
from app.deps import SessionDep, SettingsDep
from app.motion.boundaries import METHOD
from app.routing import GuardedRoute

router = APIRouter(route_class=GuardedRoute)


class BoundariesPublic(BaseModel):
    clip_id: int
    fps: float = Field(description="The clip's own frame rate")
    boundaries_s: list[float] = Field(description="Suggested cut times, seconds, increasing")
    frames: list[int] = Field(description="The same, as the nearest frames of the clip")
    method: str = Field(description="How they were found (see app/motion/boundaries.py)")
    speed: list[float] = Field(description="Smoothed whole-body speed, one value per curve frame")
    curve_fps: float = Field(description="Rate of the speed curve")


@router.get("/clips/{clip_id}/boundaries")
def read_clip_boundaries(
    _user: ResearcherUser, session: SessionDep, settings: SettingsDep, clip_id: DbInt
) -> BoundariesPublic:
    """Boundaries suggested by the motion: deep velocity minima and change points."""
    clip = clip_service.get(session=session, clip_id=clip_id)
    found = boundary_service.suggested_boundaries(clip=clip, media_dir=settings.media_dir)
    return BoundariesPublic(
        clip_id=clip.id,
        fps=clip.fps,
        boundaries_s=[f / clip.fps for f in found.frames],
        frames=found.frames,
        method=METHOD,
        speed=found.speed,
        curve_fps=found.curve_fps,
    )
