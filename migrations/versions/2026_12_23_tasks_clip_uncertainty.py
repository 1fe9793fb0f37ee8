"""clips.uncertainty and task_settings for the task strategies (issue 18)

Revision ID: 20261223_clip_uncertainty
Revises: 20261222_name_folded
Create Date: 2026-12-23 17:00:00

The worker writes each clip's uncertainty under the active model (and which model it was); the
indexes let ``/tasks/next`` walk the most uncertain clips first, and the clips under the coverage
floor (fewest sentences first), without reading every clip. ``task_settings`` holds the
strategy an admin chose (one row; none: the server's settings).
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "20261223_clip_uncertainty"
down_revision: str | None = "20261222_name_folded"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    # Plain ADD COLUMNs, no batch copy: annotations, segments and skips refer to clips.
    op.add_column("clips", sa.Column("uncertainty", sa.Double(), nullable=True))
    op.add_column("clips", sa.Column("uncertainty_model", sa.Integer(), nullable=True))
    op.add_column("clips", sa.Column("uncertainty_symbol", sa.Integer(), nullable=True))
    op.add_column("clips", sa.Column("uncertainty_n", sa.Integer(), nullable=True))
    op.create_table(
        "task_settings",
        sa.Column("id", sa.Integer(), nullable=False),
        sa.Column("strategy", sa.String(length=32), nullable=False),
        sa.Column("coverage_floor", sa.Integer(), nullable=False),
        sa.Column("updated_by", sa.Integer(), nullable=True),
        sa.Column("updated_at", sa.DateTime(timezone=True), nullable=False),
        sa.ForeignKeyConstraint(["updated_by"], ["users.id"], ondelete="SET NULL"),
        sa.PrimaryKeyConstraint("id"),
    )
    op.create_index("ix_clips_uncertainty", "clips", ["render_status", "uncertainty", "id"])
    op.create_index(
        "ix_clips_coverage", "clips", ["render_status", "n_usable_annotations", "task_key", "id"]
    )


def downgrade() -> None:
    op.drop_table("task_settings")
    op.drop_index("ix_clips_coverage", table_name="clips")
    op.drop_index("ix_clips_uncertainty", table_name="clips")
    op.drop_column("clips", "uncertainty_n")
    op.drop_column("clips", "uncertainty_symbol")
    op.drop_column("clips", "uncertainty_model")
    op.drop_column("clips", "uncertainty")
