"""Apply the Alembic migrations to a database (serve does this on start)."""

from __future__ import annotations

from typing import TYPE_CHECKING

from alembic import command
from alembic.config import Config

from app.resources import resource_path

if TYPE_CHECKING:
    from sqlalchemy.engine import Connection


def alembic_config(url: str | None = None) -> Config:
    """The shipped alembic.ini and migrations; ``url`` is the database to migrate."""
    config = Config(str(resource_path("alembic.ini")))
    config.set_main_option("script_location", str(resource_path("migrations")))
    if url is not None:
        config.set_main_option("sqlalchemy.url", url.replace("%", "%%"))
    return config


def upgrade(url: str, revision: str = "head") -> None:
    command.upgrade(alembic_config(url), revision)


def head_revisions() -> frozenset[str]:
    """The revisions the shipped migrations end at (one, while the chain stays linear)."""
    from alembic.script import ScriptDirectory

    return frozenset(ScriptDirectory.from_config(alembic_config()).get_heads())


def current_revisions(connection: Connection) -> frozenset[str]:
    """The revisions the database says it is at (empty for a database never migrated)."""
    from alembic.runtime.migration import MigrationContext

    return frozenset(MigrationContext.configure(connection).get_current_heads())
