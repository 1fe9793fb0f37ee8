"""Clips as the API shows them."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated

from pydantic import AfterValidator, BaseModel

from app.clips.models import Clip


def _as_utc(value: datetime) -> datetime:
    # SQLite hands back naive datetimes (stored as UTC); PostgreSQL aware ones. Same JSON for both.
    return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


UtcDatetime = Annotated[datetime, AfterValidator(_as_utc)]

API_PREFIX = "/api/v1"


class ClipPublic(BaseModel):
    id: int
    name: str
    sha256: str
    rig: str
    n_joints: int
    fps: float
    n_frames: int
    duration_s: float
    # pending -> rendering -> ready | failed; video_url and poster_url are set once ready.
    render_status: str
    render_error: str | None
    video_url: str | None
    poster_url: str | None
    uploaded_by: int | None
    created_at: UtcDatetime
    n_annotations: int
    n_segments: int

    @classmethod
    def from_clip(cls, clip: Clip, *, n_annotations: int, n_segments: int) -> ClipPublic:
        base = f"{API_PREFIX}/clips/{clip.id}"
        return cls(
            id=clip.id,
            name=clip.name,
            sha256=clip.sha256,
            rig=clip.rig,
            n_joints=clip.n_joints,
            fps=clip.fps,
            n_frames=clip.n_frames,
            duration_s=clip.duration_s,
            render_status=clip.render_status,
            render_error=clip.render_error,
            video_url=f"{base}/video" if clip.video_path else None,
            poster_url=f"{base}/poster" if clip.poster_path else None,
            uploaded_by=clip.uploaded_by,
            created_at=clip.created_at,
            n_annotations=n_annotations,
            n_segments=n_segments,
        )
