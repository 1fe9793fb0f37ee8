"""Throw-away PostgreSQL databases on the test server ($MOTIONSCRIBE_TEST_POSTGRES_URL)."""

from __future__ import annotations

import os

POSTGRES_URL_ENV = "MOTIONSCRIBE_TEST_POSTGRES_URL"
DEFAULT_POSTGRES_URL = "postgresql+psycopg://postgres@127.0.0.1:5432/test"


def postgres_admin_url() -> str:
    return os.environ.get(POSTGRES_URL_ENV, DEFAULT_POSTGRES_URL)


def fresh_postgres_database() -> str | None:
    """Create a throw-away database for this test session; None if no server answers."""
    import uuid

    from sqlalchemy import create_engine, text
    from sqlalchemy.engine import make_url
    from sqlalchemy.exc import OperationalError

    admin_url = make_url(postgres_admin_url())
    name = f"motionscribe_test_{uuid.uuid4().hex[:10]}"
    try:
        engine = create_engine(admin_url, isolation_level="AUTOCOMMIT")
        with engine.connect() as connection:
            connection.execute(text(f'CREATE DATABASE "{name}"'))
        engine.dispose()
    except OperationalError:
        return None
    return admin_url.set(database=name).render_as_string(hide_password=False)


def drop_postgres_database(url: str) -> None:
    from sqlalchemy import create_engine, text
    from sqlalchemy.engine import make_url

    name = make_url(url).database
    engine = create_engine(make_url(postgres_admin_url()), isolation_level="AUTOCOMMIT")
    with engine.connect() as connection:
        connection.execute(text(f'DROP DATABASE IF EXISTS "{name}" WITH (FORCE)'))
    engine.dispose()


def empty_all_tables(engine) -> None:
    """Every table of the schema emptied (children first) and the id sequences reset: a new
    instance on the same migrated database, far faster than migrating another."""
    from sqlalchemy import text

    from app.annotation import task_settings
    from app.models import metadata

    task_settings.clear_cache()  # its cached admin choice would outlive the emptied table

    tables = [t.name for t in reversed(metadata.sorted_tables)]
    with engine.begin() as connection:
        if engine.dialect.name == "postgresql":
            # DELETE, children first, and the sequences back to 1: on a few rows 20 times faster
            # than TRUNCATE, which rewrites every table's files (once per PostgreSQL test).
            for table in tables:
                connection.execute(text(f"DELETE FROM {table}"))
            connection.execute(
                text("SELECT setval(c.oid::regclass, 1, false) FROM pg_class c WHERE relkind = 'S'")
            )
        else:
            for table in tables:
                connection.execute(text(f"DELETE FROM {table}"))
            connection.execute(text("DELETE FROM sqlite_sequence")) if _has_sqlite_sequence(
                connection
            ) else None


def _has_sqlite_sequence(connection) -> bool:
    from sqlalchemy import text

    return bool(
        connection.execute(text("SELECT 1 FROM sqlite_master WHERE name='sqlite_sequence'")).first()
    )
