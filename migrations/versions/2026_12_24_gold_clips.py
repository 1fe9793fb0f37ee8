"""Gold clips: clips whose approved sentences an admin vouches for (issue 19 item 11)

Revision ID: 20261224_gold
Revises: 20261224_review_history
Create Date: 2026-12-24 00:30:00

New annotators first do ``MOTIONSCRIBE_GOLD_TASKS`` tasks on gold clips and are told how their
sentence compares with the approved ones; the Admin page shows each annotator's agreement on
gold clips. Existing clips are not gold.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "20261224_gold"
down_revision: str | None = "20261224_review_history"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    op.add_column(
        "clips", sa.Column("is_gold", sa.Boolean(), server_default=sa.false(), nullable=False)
    )


def downgrade() -> None:
    op.drop_column("clips", "is_gold")
