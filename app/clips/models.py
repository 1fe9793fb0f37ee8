"""Uploaded motion clips and their rendered media."""

from __future__ import annotations

import random
from datetime import datetime
from typing import Any

from sqlalchemy import JSON, ForeignKey, Index, String, false, text
from sqlalchemy.orm import Mapped, mapped_column

from app.db import Base, utcnow

RENDER_STATUSES = frozenset({"pending", "rendering", "ready", "failed"})
TASK_KEY_BITS = 31  # task_key is uniform in [0, 2**31): fits PostgreSQL's integer


def new_task_key() -> int:
    return random.getrandbits(TASK_KEY_BITS)


class Clip(Base):
    """A clip, with the counts the task choice orders by.

    ``n_annotations``, ``n_usable_annotations`` (not rejected), ``need`` and
    ``annotations_rev`` are kept by database triggers on ``annotations``
    (app/annotation/clip_counters.py),
    so every write path (the API, bulk imports, cascades from deleting a user) keeps them right
    and choosing a task is an index walk instead of a count over every clip.
    """

    __tablename__ = "clips"
    __table_args__ = (
        # The task order: neediest first (read backwards), then a rotation over task_key.
        Index("ix_clips_task_order", "render_status", "need", "task_key", "id"),
        # Random windows of clips (the model-scored sample) by status.
        Index("ix_clips_task_key", "render_status", "task_key", "id"),
        # The "uncertain" task strategy: most uncertain first (read backwards), after the
        # coverage floor: fewest sentences first, then round the ring.
        Index("ix_clips_uncertainty", "render_status", "uncertainty", "id"),
        Index("ix_clips_coverage", "render_status", "n_usable_annotations", "task_key", "id"),
        # The few gold clips: /tasks/next asks "any gold?" without a scan (app.annotation.gold).
        Index(
            "ix_clips_gold",
            "id",
            postgresql_where=text("is_gold"),
            sqlite_where=text("is_gold = 1"),  # how SQLite spells a true boolean
        ),
    )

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
    n_annotations: Mapped[int] = mapped_column(default=0, server_default="0")
    n_usable_annotations: Mapped[int] = mapped_column(default=0, server_default="0")
    # 1 / (1 + usable sentences per second, durations under 1 s as 1 s): task_scoring.need_score.
    need: Mapped[float] = mapped_column(default=1.0, server_default="1")
    # Bumped by every insert, edit, review or delete of the clip's sentences (cache keys).
    annotations_rev: Mapped[int] = mapped_column(default=0, server_default="0")
    task_key: Mapped[int] = mapped_column(default=new_task_key, server_default="0")
    # 1 - P(the active model's top sentence is right), written by the worker's uncertainty job
    # for the model version ``uncertainty_model`` (None: not yet computed for any).
    uncertainty: Mapped[float | None] = mapped_column(default=None)
    uncertainty_model: Mapped[int | None] = mapped_column(default=None)
    # The motion symbol the model recognised, and the clip's usable sentences at that time: the
    # task choice spreads the crowd over motions and discounts doubts answered since.
    uncertainty_symbol: Mapped[int | None] = mapped_column(default=None)
    uncertainty_n: Mapped[int | None] = mapped_column(default=None)
    # Gold: an admin vouches for its approved sentences; new annotators qualify on such clips
    # and every annotator's sentences there are compared with them (app.annotation.gold).
    is_gold: Mapped[bool] = mapped_column(default=False, server_default=false())
    # The same model's timeline of the clip, written with the uncertainty: pieces
    # ``{start_s, end_s, sentence, predicate, probability}`` offered as drafts (None: none yet).
    drafts: Mapped[list[dict[str, Any]] | None] = mapped_column(JSON, default=None)
