"""app.db_driver: Core statements on the driver's connection store and read back exactly what
SQLAlchemy's own execution does, on both databases, and refuse what they cannot run alike."""

from __future__ import annotations

from datetime import UTC, datetime

import pytest
import sqlalchemy as sa
from sqlalchemy.dialects import postgresql, sqlite

from app.annotation.models import Annotation
from app.annotation.service import SUBMITTED_COLUMNS
from app.db_driver import compile_for, driver_connection
from app.users.models import ApiToken
from tests.utils import make_user
from tests.utils.clips import add_clip

ANNOTATIONS = Annotation.__table__
TOKENS = ApiToken.__table__

INSERT = (
    sa.insert(ANNOTATIONS)
    .values({name: sa.bindparam(name) for name in SUBMITTED_COLUMNS})
    .returning(ANNOTATIONS.c.id, ANNOTATIONS.c.created_at)
)
READ_BACK = sa.select(ANNOTATIONS.c.created_at, ANNOTATIONS.c.time_s).where(
    ANNOTATIONS.c.id == sa.bindparam("id")
)


def test_a_row_written_on_the_driver_reads_back_through_sqlalchemy(app, settings):
    factory = app.state.session_factory
    user, _ = make_user(factory)
    clip_id, user_id = add_clip(factory, settings).id, user.id
    when = datetime(2026, 12, 15, 18, 30, 1, 123456, tzinfo=UTC)
    values = {
        "clip_id": clip_id,
        "annotator_id": user_id,
        "time_s": 1.25,
        "subject": "a person",
        "sentence": "a person walks forward.",
        "status": "pending",
        "provenance": "draft-edited",
        "draft_model": 3,
        "created_at": when,
        "updated_at": when,
    }
    with driver_connection(app.state.engine) as connection:
        new_id, returned_at = connection.one(INSERT, values)
        connection.commit()
    with factory() as session:
        stored = session.get(Annotation, new_id)
        assert stored is not None
        assert stored.time_s == 1.25
        assert (stored.provenance, stored.draft_model) == ("draft-edited", 3)
        assert stored.created_at.replace(tzinfo=UTC) == when
        # SQLAlchemy's own read of the same row gives the same values as the driver's.
        expected = session.execute(READ_BACK, {"id": new_id}).one()
    with driver_connection(app.state.engine) as connection:
        assert connection.one(READ_BACK, {"id": new_id}) == tuple(expected)
        assert connection.scalar(READ_BACK, {"id": new_id + 1000}) is None
    assert _naive(returned_at) == _naive(when)


def test_nothing_is_kept_without_a_commit(app, settings):
    factory = app.state.session_factory
    user, _ = make_user(factory)
    clip_id, user_id = add_clip(factory, settings).id, user.id
    now = datetime.now(UTC)
    values = {
        "clip_id": clip_id,
        "annotator_id": user_id,
        "time_s": 0.5,
        "subject": "a person",
        "sentence": "a person walks forward.",
        "status": "pending",
        "provenance": "typed",
        "draft_model": None,
        "created_at": now,
        "updated_at": now,
    }
    with pytest.raises(RuntimeError), driver_connection(app.state.engine) as connection:
        connection.one(INSERT, values)
        raise RuntimeError("the request failed after the insert")
    with driver_connection(app.state.engine) as connection:
        connection.one(INSERT, values)  # closed without commit: rolled back by the pool
    with factory() as session:
        assert session.scalar(sa.select(sa.func.count()).select_from(Annotation)) == 0


def test_an_update_reports_the_rows_it_changed(app):
    statement = (
        sa.update(TOKENS).where(TOKENS.c.id == sa.bindparam("token_id")).values(revoked=True)
    )
    with driver_connection(app.state.engine) as connection:
        assert connection.run(statement, {"token_id": 987654}) == 0


@pytest.mark.parametrize(
    "dialect", [sqlite.dialect(), postgresql.dialect()], ids=["qmark", "pyformat"]
)
def test_literals_and_repeated_binds_go_where_the_sql_names_them(dialect):
    statement = sa.select(
        (sa.bindparam("x", type_=sa.Integer) + 1).label("a"),
        (sa.bindparam("x", type_=sa.Integer) * 2).label("b"),
    )
    compiled = compile_for(statement, dialect)
    parameters = compiled.parameters({"x": 5})
    if compiled.positional:
        assert list(parameters) == [5, 1, 5, 2]
    else:
        assert parameters == {"x": 5, "param_1": 1, "param_2": 2}


def test_an_insert_leaving_a_python_default_unset_is_refused():
    # created_at has default=utcnow: SQLAlchemy would fill it in, the driver would store NULL.
    statement = sa.insert(ANNOTATIONS).values(
        clip_id=sa.bindparam("clip_id"), annotator_id=sa.bindparam("annotator_id")
    )
    with pytest.raises(ValueError, match="annotations.created_at.*Python-side default"):
        compile_for(statement, sqlite.dialect())


def test_an_update_leaving_an_onupdate_unset_is_refused():
    statement = sa.update(ANNOTATIONS).values(status=sa.bindparam("status"))
    with pytest.raises(ValueError, match="annotations.updated_at.*onupdate"):
        compile_for(statement, sqlite.dialect())


def test_an_expanding_bind_is_refused():
    statement = sa.select(ANNOTATIONS.c.id).where(
        ANNOTATIONS.c.id.in_(sa.bindparam("ids", expanding=True))
    )
    with pytest.raises(ValueError, match="expanding"):
        compile_for(statement, sqlite.dialect())


def _naive(value: datetime) -> datetime:
    return value.astimezone(UTC).replace(tzinfo=None) if value.tzinfo else value
