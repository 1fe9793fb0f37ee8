"""The index behind the word search over annotations' sentences (``GET /clips?q=``).

Each search word is a case-insensitive substring of a sentence, which a B-tree cannot serve, so
each backend gets a trigram index:

- PostgreSQL: ``pg_trgm`` and a GIN index ``gin_trgm_ops`` on ``annotations.sentence``; the
  planner uses it for ``sentence ILIKE '%word%'`` by itself.
- SQLite: ``annotation_search``, an FTS5 external-content table (``tokenize='trigram'``) over
  ``annotations(sentence)`` kept in step by triggers. FTS5 serves ``LIKE`` only without an
  ``ESCAPE`` clause, so the search asks it with ``MATCH`` and a quoted phrase (a substring of at
  least 3 characters, wildcards literal) and re-checks each candidate with the plain ``ILIKE``:
  the index only narrows the rows, the answer is the one the plain scan gives.

The migration ``20261215_search_trigram_index`` installs the same SQL (its own copy). Neither
object is in the models' metadata: ``include_object`` keeps Alembic's comparison off them. A
migration that recreates ``annotations`` on SQLite (batch mode) drops the triggers and must
install them again and ``rebuild``.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import Integer, column, table, text
from sqlalchemy.engine import Connection

SEARCH_TABLE = "annotation_search"
PG_INDEX = "ix_annotations_sentence_trgm"
# Trigrams: a shorter word has none, so it cannot use the index (plain scan instead).
MIN_INDEXED_CHARS = 3
TRIGGER_NAMES = (
    "trg_annotation_search_insert",
    "trg_annotation_search_delete",
    "trg_annotation_search_update",
)

# The FTS5 table as queries see it: rowid is the annotation's id.
search_table = table(SEARCH_TABLE, column("rowid", Integer), column(SEARCH_TABLE))

_DELETE = (
    f"INSERT INTO {SEARCH_TABLE}({SEARCH_TABLE}, rowid, sentence) "
    "VALUES ('delete', OLD.id, OLD.sentence)"
)
_INSERT = f"INSERT INTO {SEARCH_TABLE}(rowid, sentence) VALUES (NEW.id, NEW.sentence)"


def sqlite_trigger_statements() -> list[str]:
    return [
        f"CREATE TRIGGER trg_annotation_search_insert AFTER INSERT ON annotations "
        f"BEGIN {_INSERT}; END",
        f"CREATE TRIGGER trg_annotation_search_delete AFTER DELETE ON annotations "
        f"BEGIN {_DELETE}; END",
        f"CREATE TRIGGER trg_annotation_search_update AFTER UPDATE OF sentence ON annotations "
        f"BEGIN {_DELETE}; {_INSERT}; END",
    ]


def sqlite_table_statement() -> str:
    return (
        f"CREATE VIRTUAL TABLE {SEARCH_TABLE} USING fts5(sentence, content='annotations', "
        f"content_rowid='id', tokenize='trigram')"
    )


def postgresql_index_statement() -> str:
    return f"CREATE INDEX {PG_INDEX} ON annotations USING gin (sentence gin_trgm_ops)"


def phrase(word: str) -> str:
    """``word`` as an FTS5 phrase: every character literal (a quote is doubled)."""
    return '"' + word.replace('"', '""') + '"'


def drop(connection: Connection) -> None:
    """Drop the index and (SQLite) its triggers, for a bulk load; ``install`` afterwards."""
    if connection.dialect.name == "postgresql":
        connection.execute(text(f"DROP INDEX IF EXISTS {PG_INDEX}"))
        return
    for name in TRIGGER_NAMES:
        connection.execute(text(f"DROP TRIGGER IF EXISTS {name}"))
    connection.execute(text(f"DROP TABLE IF EXISTS {SEARCH_TABLE}"))


def install(connection: Connection) -> None:
    """Create the index over the rows present (after ``drop``; the extension must exist)."""
    if connection.dialect.name == "postgresql":
        connection.execute(text(postgresql_index_statement()))
        return
    connection.execute(text(sqlite_table_statement()))
    connection.execute(text(f"INSERT INTO {SEARCH_TABLE}({SEARCH_TABLE}) VALUES ('rebuild')"))
    for statement in sqlite_trigger_statements():
        connection.execute(text(statement))


def include_object(
    obj: Any, name: str | None, type_: str, reflected: bool, compare_to: Any
) -> bool:
    """Alembic's filter: the search index is the migration's, not the models' (it would
    otherwise be dropped by autogenerate, with the FTS5 shadow tables)."""
    if type_ == "table" and name is not None and name.startswith(SEARCH_TABLE):
        return False
    return not (type_ == "index" and name == PG_INDEX)
