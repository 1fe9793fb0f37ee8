"""Clips as the API shows them."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated

from pydantic import AfterValidator, BaseModel, Field

from app.clips.models import Clip


def _as_utc(value: datetime) -> datetime:
    # SQLite hands back naive datetimes (stored as UTC); PostgreSQL aware ones. Same JSON for both.
    return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


UtcDatetime = Annotated[datetime, AfterValidator(_as_utc)]

API_PREFIX = "/api/v1"


def clip_video_url(clip_id: int) -> str:
    """Where the API serves a clip's rendered video."""
    return f"{API_PREFIX}/clips/{clip_id}/video"


def clip_poster_url(clip_id: int) -> str:
    """Where the API serves a clip's poster frame."""
    return f"{API_PREFIX}/clips/{clip_id}/poster"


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
    n_broken_reports: int = Field(
        default=0, description="Annotators who reported the video broken (since last cleared)"
    )
    flagged_broken: bool = Field(
        default=False, description="Reported broken by several annotators: needs a look"
    )
    uncertainty: float | None = Field(
        default=None,
        description="1 - the probability of the best sentence of the model version "
        "uncertainty_model for the whole clip (the uncertain task strategy asks about the "
        "highest first); null before a model has scored the clip",
    )
    uncertainty_model: int | None = None

    @classmethod
    def from_clip(
        cls,
        clip: Clip,
        *,
        n_annotations: int,
        n_segments: int,
        n_broken_reports: int = 0,
        flag_at: int = 2,
    ) -> ClipPublic:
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
            video_url=clip_video_url(clip.id) if clip.video_path else None,
            poster_url=clip_poster_url(clip.id) if clip.poster_path else None,
            uploaded_by=clip.uploaded_by,
            created_at=clip.created_at,
            n_annotations=n_annotations,
            n_segments=n_segments,
            n_broken_reports=n_broken_reports,
            flagged_broken=n_broken_reports >= flag_at,
            uncertainty=clip.uncertainty,
            uncertainty_model=clip.uncertainty_model,
        )


class ClipReport(BaseModel):
    """An annotator's skip of the clip's task: the reason, the comment, when."""

    id: int
    annotator: str
    reason: str | None
    comment: str | None
    time_s: float
    created_at: UtcDatetime
    open: bool = Field(description="Written after the reports were last cleared")
