"""trigram index for the word search over sentences (pg_trgm GIN; SQLite FTS5 trigram table)

Revision ID: 20261215_search_trigram_index
Revises: 20261215_scale_stats_snapshots
Create Date: 2026-12-15 16:10:00

PostgreSQL: the pg_trgm extension (trusted since PostgreSQL 13) and a GIN index gin_trgm_ops on
annotations.sentence, which ILIKE '%word%' uses. SQLite (3.34 or newer): annotation_search, an
FTS5 external-content table with the trigram tokenizer over annotations(sentence), filled from
the rows present and kept by triggers. See app/annotation/search_index.py, whose SQL is copied
here as it was (migrations must not change when that module does).
"""

from __future__ import annotations

from collections.abc import Sequence

from alembic import op

revision: str = "20261215_search_trigram_index"
down_revision: str | None = "20261215_scale_stats_snapshots"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None

TRIGGERS = (
    "trg_annotation_search_insert",
    "trg_annotation_search_delete",
    "trg_annotation_search_update",
)
DELETE = (
    "INSERT INTO annotation_search(annotation_search, rowid, sentence) "
    "VALUES ('delete', OLD.id, OLD.sentence)"
)
INSERT = "INSERT INTO annotation_search(rowid, sentence) VALUES (NEW.id, NEW.sentence)"


def upgrade() -> None:
    if op.get_bind().dialect.name == "postgresql":
        op.execute("CREATE EXTENSION IF NOT EXISTS pg_trgm")
        op.execute(
            "CREATE INDEX ix_annotations_sentence_trgm ON annotations "
            "USING gin (sentence gin_trgm_ops)"
        )
        return
    op.execute(
        "CREATE VIRTUAL TABLE annotation_search USING fts5(sentence, content='annotations', "
        "content_rowid='id', tokenize='trigram')"
    )
    op.execute("INSERT INTO annotation_search(annotation_search) VALUES ('rebuild')")
    op.execute(
        f"CREATE TRIGGER trg_annotation_search_insert AFTER INSERT ON annotations "
        f"BEGIN {INSERT}; END"
    )
    op.execute(
        f"CREATE TRIGGER trg_annotation_search_delete AFTER DELETE ON annotations "
        f"BEGIN {DELETE}; END"
    )
    op.execute(
        f"CREATE TRIGGER trg_annotation_search_update AFTER UPDATE OF sentence ON annotations "
        f"BEGIN {DELETE}; {INSERT}; END"
    )


def downgrade() -> None:
    if op.get_bind().dialect.name == "postgresql":
        # The extension stays: other objects may use it, and dropping it needs more rights.
        op.execute("DROP INDEX IF EXISTS ix_annotations_sentence_trgm")
        return
    for name in TRIGGERS:
        op.execute(f"DROP TRIGGER IF EXISTS {name}")
    op.execute("DROP TABLE IF EXISTS annotation_search")
