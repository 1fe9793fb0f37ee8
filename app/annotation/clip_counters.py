"""The per-clip counts the task choice orders by, kept by database triggers.

``clips.n_annotations`` (every sentence), ``clips.n_usable_annotations`` (not rejected),
``clips.need`` = 1 / (1 + n_usable / max(duration_s, 1)) (``task_scoring.need_score``) and
``clips.annotations_rev`` (bumped by every change to the clip's sentences) follow each insert,
delete, and change of status, sentence or clip of an ``annotations`` row. Triggers rather than
service code, so that every way a row changes keeps them right: the API, the review routes,
bulk inserts, and the cascades when a user or a clip is deleted.

The migration ``20261215_scale_clip_counts`` installs the same SQL (migrations keep their own
copy: they must not change when this module does). A migration that recreates the
``annotations`` table on SQLite (Alembic's batch mode) drops its triggers and must install them
again; ``tests/annotation/test_clip_counters.py`` notices when they are missing.
"""

from __future__ import annotations

from sqlalchemy import text
from sqlalchemy.engine import Connection

from app.annotation.models import USABLE_STATUSES
from app.db import create_triggers, drop_triggers, present_triggers

TRIGGER_NAMES = (
    "trg_annotations_counts_insert",
    "trg_annotations_counts_delete",
    "trg_annotations_counts_update",
)
# A usable sentence (USABLE_STATUSES, the one rule), as the triggers' SQL spells it.
_USABLE = (
    "(CASE WHEN {row}.status IN ("
    + ", ".join(f"'{status}'" for status in sorted(USABLE_STATUSES))
    + ") THEN 1 ELSE 0 END)"
)


def _need(n_usable: str, greatest: str) -> str:
    # Same arithmetic as task_scoring.need_score, in double precision on both databases.
    return f"1.0 / (1.0 + ({n_usable}) / {greatest}(duration_s, 1.0))"


def _adjust(row: str, sign: str, greatest: str) -> str:
    """UPDATE of the clip of ``row`` (NEW or OLD) counting it in (+) or out (-)."""
    usable = _USABLE.format(row=row)
    return (
        f"UPDATE clips SET n_annotations = n_annotations {sign} 1, "
        f"n_usable_annotations = n_usable_annotations {sign} {usable}, "
        f"need = {_need(f'n_usable_annotations {sign} {usable}', greatest)}, "
        f"annotations_rev = annotations_rev + 1 "
        f"WHERE id = {row}.clip_id"
    )


def sqlite_statements() -> list[str]:
    return [
        f"CREATE TRIGGER trg_annotations_counts_insert AFTER INSERT ON annotations "
        f"BEGIN {_adjust('NEW', '+', 'max')}; END",
        f"CREATE TRIGGER trg_annotations_counts_delete AFTER DELETE ON annotations "
        f"BEGIN {_adjust('OLD', '-', 'max')}; END",
        f"CREATE TRIGGER trg_annotations_counts_update "
        f"AFTER UPDATE OF status, sentence, clip_id ON annotations "
        f"BEGIN {_adjust('OLD', '-', 'max')}; {_adjust('NEW', '+', 'max')}; END",
    ]


def postgresql_statements() -> list[str]:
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


def install(connection: Connection) -> None:
    """Create the triggers (they must not exist yet)."""
    create_triggers(connection, sqlite=sqlite_statements(), postgresql=postgresql_statements())


def drop(connection: Connection) -> None:
    """Drop the triggers (bulk loads: insert, ``recount``, ``install`` again)."""
    drop_triggers(connection, "annotations", TRIGGER_NAMES)


def recount(connection: Connection) -> None:
    """Recompute every clip's counts from the ``annotations`` rows (one statement)."""
    greatest = "GREATEST" if connection.dialect.name == "postgresql" else "max"
    usable = _USABLE.format(row="a")
    n_all = "(SELECT count(*) FROM annotations a WHERE a.clip_id = clips.id)"
    n_usable = f"(SELECT coalesce(sum({usable}), 0) FROM annotations a WHERE a.clip_id = clips.id)"
    connection.execute(
        text(
            f"UPDATE clips SET n_annotations = {n_all}, n_usable_annotations = {n_usable}, "
            f"need = {_need(n_usable, greatest)}, annotations_rev = annotations_rev + 1"
        )
    )


def installed(connection: Connection) -> set[str]:
    """The names of the counting triggers present in the database."""
    return present_triggers(connection, "annotations", TRIGGER_NAMES)
