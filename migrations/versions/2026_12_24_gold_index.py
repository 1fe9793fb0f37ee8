"""A partial index on gold clips, so /tasks/next's "any gold clip?" reads no table

Revision ID: 20261224_gold_index
Revises: 20261224_gold
Create Date: 2026-12-24 02:00:00

``app.annotation.gold.next_gold_clip`` runs on every task request; without this index it scans
every clip for the (usually zero) gold ones.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "20261224_gold_index"
down_revision: str | None = "20261224_gold"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.create_index(
        "ix_clips_gold",
        "clips",
        ["id"],
        postgresql_where=sa.text("is_gold"),
        sqlite_where=sa.text("is_gold = 1"),
    )


def downgrade() -> None:
    op.drop_index("ix_clips_gold", table_name="clips")
