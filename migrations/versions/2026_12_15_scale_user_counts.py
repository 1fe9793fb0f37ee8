"""each user's sentence count kept by triggers (users.n_annotations)

Revision ID: 20261215_scale_user_counts
Revises: 20261215_search_trigram_index
Create Date: 2026-12-15 16:30:00

The task choice counted the annotator's sentences on every request (12 ms for an annotator with
120,000 on PostgreSQL); the count now sits on the user row, kept by triggers on annotations (the
SQL of app/users/counters.py, copied here as it was), filled from the rows present.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "20261215_scale_user_counts"
down_revision: str | None = "20261215_search_trigram_index"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

TRIGGERS = (
    "trg_annotations_user_count_insert",
    "trg_annotations_user_count_delete",
    "trg_annotations_user_count_update",
)


def _adjust(row: str, sign: str) -> str:
    return f"UPDATE users SET n_annotations = n_annotations {sign} 1 WHERE id = {row}.annotator_id"


def _trigger_statements(postgres: bool) -> list[str]:
    if not postgres:
        return [
            "CREATE TRIGGER trg_annotations_user_count_insert AFTER INSERT ON annotations "
            f"BEGIN {_adjust('NEW', '+')}; END",
            "CREATE TRIGGER trg_annotations_user_count_delete AFTER DELETE ON annotations "
            f"BEGIN {_adjust('OLD', '-')}; END",
            "CREATE TRIGGER trg_annotations_user_count_update AFTER UPDATE OF annotator_id "
            f"ON annotations BEGIN {_adjust('OLD', '-')}; {_adjust('NEW', '+')}; END",
        ]
    function = f"""
CREATE OR REPLACE FUNCTION user_count_on_annotation() RETURNS trigger AS $$
BEGIN
  IF TG_OP = 'DELETE' OR TG_OP = 'UPDATE' THEN
    {_adjust("OLD", "-")};
  END IF;
  IF TG_OP = 'INSERT' OR TG_OP = 'UPDATE' THEN
    {_adjust("NEW", "+")};
  END IF;
  RETURN NULL;
END
$$ LANGUAGE plpgsql"""
    return [
        function,
        "CREATE TRIGGER trg_annotations_user_count_insert AFTER INSERT ON annotations "
        "FOR EACH ROW EXECUTE FUNCTION user_count_on_annotation()",
        "CREATE TRIGGER trg_annotations_user_count_delete AFTER DELETE ON annotations "
        "FOR EACH ROW EXECUTE FUNCTION user_count_on_annotation()",
        "CREATE TRIGGER trg_annotations_user_count_update AFTER UPDATE OF annotator_id "
        "ON annotations FOR EACH ROW EXECUTE FUNCTION user_count_on_annotation()",
    ]


def upgrade() -> None:
    postgres = op.get_bind().dialect.name == "postgresql"
    op.add_column(
        "users", sa.Column("n_annotations", sa.Integer(), nullable=False, server_default="0")
    )
    op.execute(
        "UPDATE users SET n_annotations = "
        "(SELECT count(*) FROM annotations a WHERE a.annotator_id = users.id)"
    )
    for statement in _trigger_statements(postgres):
        op.execute(statement)


def downgrade() -> None:
    postgres = op.get_bind().dialect.name == "postgresql"
    for name in TRIGGERS:
        op.execute(f"DROP TRIGGER IF EXISTS {name}" + (" ON annotations" if postgres else ""))
    if postgres:
        op.execute("DROP FUNCTION IF EXISTS user_count_on_annotation()")
    with op.batch_alter_table("users") as batch:
        batch.drop_column("n_annotations")
