"""Each user's number of sentences, kept by database triggers on ``annotations``.

``users.n_annotations`` follows every insert and delete of an ``annotations`` row (and a change
of its annotator), so the task choice reads one row instead of counting a heavy annotator's
100,000 sentences on every request (12 ms on PostgreSQL). Triggers rather than service code, as
for the clip counts (``app/annotation/clip_counters.py``): every way a row changes keeps it right.

The migration ``20261215_scale_user_counts`` installs the same SQL (migrations keep their own
copy). A migration that recreates ``annotations`` on SQLite (batch mode) must install them again.
"""

from __future__ import annotations

from sqlalchemy import text
from sqlalchemy.engine import Connection

from app.db import create_triggers, drop_triggers, present_triggers

TRIGGER_NAMES = (
    "trg_annotations_user_count_insert",
    "trg_annotations_user_count_delete",
    "trg_annotations_user_count_update",
)


def _adjust(row: str, sign: str) -> str:
    return f"UPDATE users SET n_annotations = n_annotations {sign} 1 WHERE id = {row}.annotator_id"


def sqlite_statements() -> list[str]:
    return [
        "CREATE TRIGGER trg_annotations_user_count_insert AFTER INSERT ON annotations "
        f"BEGIN {_adjust('NEW', '+')}; END",
        "CREATE TRIGGER trg_annotations_user_count_delete AFTER DELETE ON annotations "
        f"BEGIN {_adjust('OLD', '-')}; END",
        "CREATE TRIGGER trg_annotations_user_count_update AFTER UPDATE OF annotator_id "
        f"ON annotations BEGIN {_adjust('OLD', '-')}; {_adjust('NEW', '+')}; END",
    ]


def postgresql_statements() -> list[str]:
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


def install(connection: Connection) -> None:
    """Create the triggers (they must not exist yet)."""
    create_triggers(connection, sqlite=sqlite_statements(), postgresql=postgresql_statements())


def drop(connection: Connection) -> None:
    """Drop the triggers (bulk loads: insert, ``recount``, ``install`` again)."""
    drop_triggers(connection, "annotations", TRIGGER_NAMES)


def recount(connection: Connection) -> None:
    """Recompute every user's count from the ``annotations`` rows (one statement)."""
    connection.execute(
        text(
            "UPDATE users SET n_annotations = "
            "(SELECT count(*) FROM annotations a WHERE a.annotator_id = users.id)"
        )
    )


def installed(connection: Connection) -> set[str]:
    """The names of the counting triggers present in the database."""
    return present_triggers(connection, "annotations", TRIGGER_NAMES)
