"""Where an imported sentence or segment came from (issue 20)

Revision ID: 20261224_import_source
Revises: 20261224_gold_index
Create Date: 2026-12-24 02:30:00

``annotations.source`` and ``segments.source``: "<format>:<file name>" for rows brought in by
``app.interchange`` (KIT, HumanML3D, a pairs CSV ...), NULL for rows made here.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "20261224_import_source"
down_revision: str | None = "20261224_gold_index"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.add_column("annotations", sa.Column("source", sa.String(200), nullable=True))
    op.add_column("segments", sa.Column("source", sa.String(200), nullable=True))


def downgrade() -> None:
    op.drop_column("segments", "source")
    op.drop_column("annotations", "source")
