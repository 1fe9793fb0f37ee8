"""Uploaded motion clips and their rendered media."""

from __future__ import annotations

from datetime import datetime

from sqlalchemy import ForeignKey, String
from sqlalchemy.orm import Mapped, mapped_column

from app.db import Base, utcnow

RENDER_STATUSES = frozenset({"pending", "rendering", "ready", "failed"})


class Clip(Base):
    __tablename__ = "clips"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(255))
    sha256: Mapped[str] = mapped_column(String(64), unique=True)
    rig: Mapped[str] = mapped_column(String(64))  # e.g. "bandai", "iclone", "other"
    n_joints: Mapped[int]
    fps: Mapped[float]
    n_frames: Mapped[int]
    duration_s: Mapped[float]
    # Paths relative to the media directory.
    bvh_path: Mapped[str] = mapped_column(String(512))
    video_path: Mapped[str | None] = mapped_column(String(512), default=None)
    poster_path: Mapped[str | None] = mapped_column(String(512), default=None)
    render_status: Mapped[str] = mapped_column(String(16), default="pending")
    render_error: Mapped[str | None] = mapped_column(default=None)
    uploaded_by: Mapped[int | None] = mapped_column(
        ForeignKey("users.id", ondelete="SET NULL"), default=None
    )
    created_at: Mapped[datetime] = mapped_column(default=utcnow)
    # Broken-video reports (skips with reason broken_video) before this time are dealt with.
    reports_cleared_at: Mapped[datetime | None] = mapped_column(default=None)
