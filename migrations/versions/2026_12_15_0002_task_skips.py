"""task skips

Revision ID: 0002
Revises: 0001
Create Date: 2026-12-15 11:15:35.188517
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "0002"
down_revision: str | None = "0001"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_table(
        "task_skips",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("annotator_id", sa.Integer(), nullable=False),
        sa.Column("clip_id", sa.Integer(), nullable=False),
        sa.Column("time_s", sa.Double(), nullable=False),
        sa.Column("reason", sa.String(length=32), nullable=True),
        sa.Column("comment", sa.String(length=1000), nullable=True),
        sa.Column("created_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(
            ["annotator_id"],
            ["users.id"],
            name=op.f("fk_task_skips_annotator_id_users"),
            ondelete="CASCADE",
        ),
        sa.ForeignKeyConstraint(
            ["clip_id"], ["clips.id"], name=op.f("fk_task_skips_clip_id_clips"), ondelete="CASCADE"
        ),
        sa.PrimaryKeyConstraint("id", name=op.f("pk_task_skips")),
    )
    with op.batch_alter_table("task_skips", schema=None) as batch_op:
        batch_op.create_index(
            "ix_task_skips_annotator_clip", ["annotator_id", "clip_id"], unique=False
        )
        batch_op.create_index(batch_op.f("ix_task_skips_clip_id"), ["clip_id"], unique=False)


def downgrade() -> None:
    with op.batch_alter_table("task_skips", schema=None) as batch_op:
        batch_op.drop_index(batch_op.f("ix_task_skips_clip_id"))
        batch_op.drop_index("ix_task_skips_annotator_clip")

    op.drop_table("task_skips")
