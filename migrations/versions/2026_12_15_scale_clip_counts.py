"""clip counts kept by triggers, task-order indexes, annotations by (annotator, clip), rejected

Revision ID: 20261215_scale_clip_counts
Revises: 20261215_sessions
Create Date: 2026-12-15 14:00:00

Adds clips.n_annotations, n_usable_annotations, need, annotations_rev (kept by triggers on
annotations: see app/annotation/clip_counters.py, whose SQL is copied here as it was) and
task_key (a
random tie-break key; existing clips get a multiplicative hash of their id), fills the counts
from the rows present, and indexes the task order.
"""

from __future__ import annotations

from collections.abc import Sequence

import sqlalchemy as sa
from alembic import op

revision: str = "20261215_scale_clip_counts"
down_revision: str | None = "20261215_sessions"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

TRIGGERS = (
    "trg_annotations_counts_insert",
    "trg_annotations_counts_delete",
    "trg_annotations_counts_update",
)
USABLE = "(CASE WHEN {row}.status <> 'rejected' THEN 1 ELSE 0 END)"


def _need(n_usable: str, greatest: str) -> str:
    return f"1.0 / (1.0 + ({n_usable}) / {greatest}(duration_s, 1.0))"


def _adjust(row: str, sign: str, greatest: str) -> str:
    usable = USABLE.format(row=row)
    return (
        f"UPDATE clips SET n_annotations = n_annotations {sign} 1, "
        f"n_usable_annotations = n_usable_annotations {sign} {usable}, "
        f"need = {_need(f'n_usable_annotations {sign} {usable}', greatest)}, "
        f"annotations_rev = annotations_rev + 1 "
        f"WHERE id = {row}.clip_id"
    )


def _trigger_statements(postgres: bool) -> list[str]:
    if not postgres:
        return [
            "CREATE TRIGGER trg_annotations_counts_insert AFTER INSERT ON annotations "
            f"BEGIN {_adjust('NEW', '+', 'max')}; END",
            "CREATE TRIGGER trg_annotations_counts_delete AFTER DELETE ON annotations "
            f"BEGIN {_adjust('OLD', '-', 'max')}; END",
            "CREATE TRIGGER trg_annotations_counts_update "
            "AFTER UPDATE OF status, sentence, clip_id ON annotations "
            f"BEGIN {_adjust('OLD', '-', 'max')}; {_adjust('NEW', '+', 'max')}; END",
        ]
    function = f"""
CREATE OR REPLACE FUNCTION clip_counts_on_annotation() RETURNS trigger AS $$
BEGIN
  IF TG_OP = 'DELETE' OR TG_OP = 'UPDATE' THEN
    {_adjust("OLD", "-", "GREATEST")};
  END IF;
  IF TG_OP = 'INSERT' OR TG_OP = 'UPDATE' THEN
    {_adjust("NEW", "+", "GREATEST")};
  END IF;
  RETURN NULL;
END
$$ LANGUAGE plpgsql"""
    return [
        function,
        "CREATE TRIGGER trg_annotations_counts_insert AFTER INSERT ON annotations "
        "FOR EACH ROW EXECUTE FUNCTION clip_counts_on_annotation()",
        "CREATE TRIGGER trg_annotations_counts_delete AFTER DELETE ON annotations "
        "FOR EACH ROW EXECUTE FUNCTION clip_counts_on_annotation()",
        "CREATE TRIGGER trg_annotations_counts_update "
        "AFTER UPDATE OF status, sentence, clip_id ON annotations "
        "FOR EACH ROW EXECUTE FUNCTION clip_counts_on_annotation()",
    ]


def upgrade() -> None:
    postgres = op.get_bind().dialect.name == "postgresql"
    greatest = "GREATEST" if postgres else "max"
    # Plain ADD COLUMN (no batch copy): a recreated annotations table would lose its triggers.
    op.add_column(
        "clips", sa.Column("n_annotations", sa.Integer(), server_default="0", nullable=False)
    )
    op.add_column(
        "clips", sa.Column("n_usable_annotations", sa.Integer(), server_default="0", nullable=False)
    )
    op.add_column("clips", sa.Column("need", sa.Double(), server_default="1", nullable=False))
    op.add_column(
        "clips", sa.Column("annotations_rev", sa.Integer(), server_default="0", nullable=False)
    )
    op.add_column("clips", sa.Column("task_key", sa.Integer(), server_default="0", nullable=False))
    op.execute("UPDATE clips SET task_key = (id * 2654435761) % 2147483648")
    usable = USABLE.format(row="a")
    n_usable = f"(SELECT coalesce(sum({usable}), 0) FROM annotations a WHERE a.clip_id = clips.id)"
    op.execute(
        "UPDATE clips SET n_annotations = "
        "(SELECT count(*) FROM annotations a WHERE a.clip_id = clips.id), "
        f"n_usable_annotations = {n_usable}, need = {_need(n_usable, greatest)}"
    )
    op.create_index("ix_clips_task_order", "clips", ["render_status", "need", "task_key", "id"])
    op.create_index("ix_clips_task_key", "clips", ["render_status", "task_key", "id"])
    op.create_index("ix_annotations_annotator_clip", "annotations", ["annotator_id", "clip_id"])
    op.drop_index("ix_annotations_annotator_id", table_name="annotations")
    rejected = sa.text("status = 'rejected'")
    op.create_index(
        "ix_annotations_rejected",
        "annotations",
        ["id"],
        postgresql_where=rejected,
        sqlite_where=rejected,
    )
    for statement in _trigger_statements(postgres):
        op.execute(statement)


def downgrade() -> None:
    postgres = op.get_bind().dialect.name == "postgresql"
    for name in TRIGGERS:
        op.execute(f"DROP TRIGGER IF EXISTS {name}" + (" ON annotations" if postgres else ""))
    if postgres:
        op.execute("DROP FUNCTION IF EXISTS clip_counts_on_annotation()")
    op.drop_index("ix_annotations_rejected", table_name="annotations")
    op.create_index("ix_annotations_annotator_id", "annotations", ["annotator_id"])
    op.drop_index("ix_annotations_annotator_clip", table_name="annotations")
    op.drop_index("ix_clips_task_key", table_name="clips")
    op.drop_index("ix_clips_task_order", table_name="clips")
    with op.batch_alter_table("clips") as batch_op:
        for column in ("task_key", "annotations_rev", "need", "n_usable_annotations"):
            batch_op.drop_column(column)
        batch_op.drop_column("n_annotations")
