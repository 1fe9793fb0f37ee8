"""Review history: every verdict, verdict undone, edit and fix of a sentence (issue 19 item 9)

Revision ID: 20261224_review_history
Revises: 20261223_drafts
Create Date: 2026-12-24 00:00:00

``annotation_events`` keeps, per sentence, who approved or rejected it (with the reason), who
took a verdict back, and who changed its text (the old and the new sentence), so a verdict can
be changed or undone and the review page shows the whole story. Sentences reviewed before have
no history; their last verdict stays on the annotation row as before.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "20261224_review_history"
down_revision: str | None = "20261223_drafts"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "annotation_events",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("annotation_id", sa.Integer(), nullable=False),
        sa.Column("kind", sa.String(length=16), nullable=False),
        sa.Column("actor_id", sa.Integer(), nullable=True),
        sa.Column("old_status", sa.String(length=16), nullable=True),
        sa.Column("new_status", sa.String(length=16), nullable=True),
        sa.Column("reason", sa.String(length=500), nullable=True),
        sa.Column("old_sentence", sa.String(length=1000), nullable=True),
        sa.Column("new_sentence", sa.String(length=1000), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["annotation_id"], ["annotations.id"], ondelete="CASCADE"),
        sa.ForeignKeyConstraint(["actor_id"], ["users.id"], ondelete="SET NULL"),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index("ix_annotation_events_annotation_id", "annotation_events", ["annotation_id"])


def downgrade() -> None:
    op.drop_table("annotation_events")
