"""The migrations build exactly the schema the models declare, on SQLite and PostgreSQL.

An index or column added to a model without a migration (or the other way round) would work in
tests that create tables from the models and fail on a real upgraded database.
"""

from __future__ import annotations

from alembic.autogenerate import compare_metadata
from alembic.migration import MigrationContext
from sqlalchemy import create_engine

from app.models import metadata

# Search structures made by raw SQL in migrations, which the models do not declare on purpose.
RAW_SQL_OBJECTS = ("annotation_search", "ix_annotations_sentence_trgm")


def _name(diff) -> str:
    kind, obj = diff[0], diff[1]
    return f"{kind} {getattr(obj, 'name', obj)}"


def test_upgraded_database_matches_the_models(database_url):
    engine = create_engine(database_url)
    try:
        with engine.connect() as connection:
            context = MigrationContext.configure(connection, opts={"compare_type": True})
            diffs = [
                _name(d) if isinstance(d, tuple) else repr(d)
                for d in compare_metadata(context, metadata)
            ]
    finally:
        engine.dispose()
    unexpected = [d for d in diffs if not any(raw in d for raw in RAW_SQL_OBJECTS)]
    assert unexpected == [], unexpected


def test_gold_clips_have_their_partial_index():
    clips = metadata.tables["clips"]
    assert "ix_clips_gold" in {index.name for index in clips.indexes}
