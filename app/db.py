"""Engine, sessions and the declarative base. SQLite gets WAL and foreign keys on connect."""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from typing import Any, TypeVar

from sqlalchemy import JSON, DateTime, MetaData, create_engine, event, text
from sqlalchemy.engine import Connection, Engine
from sqlalchemy.orm import DeclarativeBase, Session, sessionmaker

from app.errors import NotFound

_Row = TypeVar("_Row")

# Stable constraint names, so Alembic migrations can refer to them on every backend.
NAMING = {
    "ix": "ix_%(column_0_label)s",
    "uq": "uq_%(table_name)s_%(column_0_name)s",
    "ck": "ck_%(table_name)s_%(constraint_name)s",
    "fk": "fk_%(table_name)s_%(column_0_name)s_%(referred_table_name)s",
    "pk": "pk_%(table_name)s",
}


class Base(DeclarativeBase):
    metadata = MetaData(naming_convention=NAMING)
    type_annotation_map = {dict[str, Any]: JSON, datetime: DateTime(timezone=True)}


def utcnow() -> datetime:
    return datetime.now(UTC)


# One lock per SQLite file for this process's hot write transactions (see sqlite_writer).
_SQLITE_WRITERS: dict[str, threading.Lock] = {}
_SQLITE_WRITERS_LOCK = threading.Lock()


@contextmanager
def sqlite_writer(engine: Engine) -> Iterator[None]:
    """Around a short write transaction: on SQLite, this process's writers queue on a lock.

    SQLite has one writer at a time; a writer that finds the file locked polls it, sleeping
    1, 2, 5, 10... ms between tries, so under a crowd of threads a few wait far longer than the
    writes take. Queued on a lock they are woken as soon as the writer before them commits.
    (Writers of other processes, and writes not wrapped in this, still poll: correctness never
    depends on the lock.) On other databases it does nothing.
    """
    if engine.dialect.name != "sqlite":
        yield
        return
    key = str(engine.url)
    with _SQLITE_WRITERS_LOCK:
        lock = _SQLITE_WRITERS.setdefault(key, threading.Lock())
    with lock:
        yield


def make_engine(url: str, **kwargs: Any) -> Engine:
    if url.startswith("sqlite"):
        engine = create_engine(
            url, connect_args={"check_same_thread": False, "timeout": 30}, **kwargs
        )

        @event.listens_for(engine, "connect")
        def _sqlite_pragmas(dbapi_connection: Any, _record: Any) -> None:
            cursor = dbapi_connection.cursor()
            cursor.execute("PRAGMA journal_mode=WAL")
            cursor.execute("PRAGMA foreign_keys=ON")
            cursor.execute("PRAGMA synchronous=NORMAL")
            cursor.execute("PRAGMA busy_timeout=30000")
            cursor.close()

        return engine
    return create_engine(url, pool_pre_ping=True, **kwargs)


def make_session_factory(engine: Engine) -> sessionmaker[Session]:
    return sessionmaker(engine, expire_on_commit=False)


def get_or_404(session: Session, model: type[_Row], ident: int, what: str) -> _Row:
    """The row of ``model`` with primary key ``ident``, or NotFound("{what} {ident} not found")."""
    row = session.get(model, ident)
    if row is None:
        raise NotFound(f"{what} {ident} not found")
    return row


# --- triggers: the counts kept on rows (app/annotation/clip_counters.py, app/users/counters.py)


def create_triggers(connection: Connection, *, sqlite: list[str], postgresql: list[str]) -> None:
    """Run the backend's CREATE statements (the triggers must not exist yet)."""
    postgres = connection.dialect.name == "postgresql"
    for statement in postgresql if postgres else sqlite:
        connection.execute(text(statement))


def drop_triggers(connection: Connection, table: str, names: tuple[str, ...]) -> None:
    """Drop the named triggers on ``table`` where present."""
    on = f" ON {table}" if connection.dialect.name == "postgresql" else ""
    for name in names:
        connection.execute(text(f"DROP TRIGGER IF EXISTS {name}{on}"))


def present_triggers(connection: Connection, table: str, names: tuple[str, ...]) -> set[str]:
    """Which of the named triggers exist on ``table``."""
    if connection.dialect.name == "postgresql":
        query = text("SELECT tgname FROM pg_trigger WHERE tgrelid = CAST(:t AS regclass)")
    else:
        query = text("SELECT name FROM sqlite_master WHERE type = 'trigger' AND tbl_name = :t")
    return {row[0] for row in connection.execute(query, {"t": table})} & set(names)
