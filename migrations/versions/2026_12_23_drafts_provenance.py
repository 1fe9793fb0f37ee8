"""Model drafts: each clip's drafted timeline, sentences' and segments' provenance (issue 18)

Revision ID: 20261223_drafts
Revises: 20261223_clip_uncertainty
Create Date: 2026-12-23 19:00:00

The worker's uncertainty job also writes the active model's timeline of each clip
(``clips.drafts``: pieces with their top sentence), which the annotate page offers as a draft
and the segment page as proposed segments. Each sentence records where it came from
(``annotations.provenance``: typed, draft-accepted, draft-edited) and the model version whose
draft the annotator saw (``annotations.draft_model``); rows written before are ``typed``.
``task_settings.draft_mode`` is the admin's choice of when drafts are shown. Segments record
whether they were drawn by hand or a proposed segment accepted or adjusted
(``segments.provenance``, ``segments.draft_model``); proposals a researcher turned down are kept
in ``segment_draft_rejections`` so they are not proposed again.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "20261223_drafts"
down_revision: str | None = "20261223_clip_uncertainty"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # Plain ADD COLUMNs (no batch copy): other tables refer to clips and annotations.
    op.add_column("clips", sa.Column("drafts", sa.JSON(), nullable=True))
    op.add_column(
        "annotations",
        sa.Column("provenance", sa.String(length=16), server_default="typed", nullable=False),
    )
    op.add_column("annotations", sa.Column("draft_model", sa.Integer(), nullable=True))
    op.add_column(
        "task_settings",
        sa.Column("draft_mode", sa.String(length=16), server_default="off", nullable=False),
    )
    op.add_column(
        "segments",
        sa.Column("provenance", sa.String(length=16), server_default="drawn", nullable=False),
    )
    op.add_column("segments", sa.Column("draft_model", sa.Integer(), nullable=True))
    op.create_table(
        "segment_draft_rejections",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("clip_id", sa.Integer(), nullable=False),
        sa.Column("model_version", sa.Integer(), nullable=False),
        sa.Column("start_frame", sa.Integer(), nullable=False),
        sa.Column("end_frame", sa.Integer(), nullable=False),
        sa.Column("rejected_by", sa.Integer(), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["clip_id"], ["clips.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["rejected_by"], ["users.id"], ondelete="SET NULL"),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index("ix_segment_draft_rejections_clip_id", "segment_draft_rejections", ["clip_id"])


def downgrade() -> None:
    op.drop_table("segment_draft_rejections")
    op.drop_column("segments", "draft_model")
    op.drop_column("segments", "provenance")
    op.drop_column("task_settings", "draft_mode")
    op.drop_column("annotations", "draft_model")
    op.drop_column("annotations", "provenance")
    op.drop_column("clips", "drafts")
