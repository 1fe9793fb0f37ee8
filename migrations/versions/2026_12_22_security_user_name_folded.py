"""user names unique whatever their case (users.name_folded)

Revision ID: 20261222_name_folded
Revises: 20261215_scale_user_counts
Create Date: 2026-12-22 18:00:00

"Admin" could be made beside "admin" (issue 17). The lower-cased name gets a unique index; the
column is filled from the names present (sign-in still takes a name as it was made). Names that
differ only in case stop the upgrade, each named: remove one of each first.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "20261222_name_folded"
down_revision: str | None = "20261215_scale_user_counts"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    connection = op.get_bind()
    clashes = connection.execute(
        sa.text("SELECT lower(name), count(*) FROM users GROUP BY lower(name) HAVING count(*) > 1")
    ).all()
    if clashes:
        names = ", ".join(folded for folded, _ in clashes)
        raise RuntimeError(f"user names that differ only in case: {names}; rename one of each")
    # A plain ADD COLUMN (no batch copy of the table, which the sessions and tokens refer to).
    op.add_column("users", sa.Column("name_folded", sa.String(length=64), nullable=True))
    op.execute("UPDATE users SET name_folded = lower(name)")
    op.create_index(op.f("ix_users_name_folded"), "users", ["name_folded"], unique=True)


def downgrade() -> None:
    op.drop_index(op.f("ix_users_name_folded"), table_name="users")
    # ALTER TABLE ... DROP COLUMN (SQLite 3.35+), not a batch copy: dropping the old table
    # would cascade to the sessions and tokens that refer to it.
    op.drop_column("users", "name_folded")
