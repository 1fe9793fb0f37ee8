"""Loaded by ``schemathesis run`` (SCHEMATHESIS_HOOKS): every request as the admin ``root``.

The fuzzer may revoke the admin's token, deactivate or demote the admin (once it has created a
second admin), or change its password; before each request this puts the admin back and hands
out a valid token, straight in the database (``MOTIONSCRIBE_FUZZ_DATABASE_URL``), so the run
keeps testing as an admin instead of collecting 401s.
"""

from __future__ import annotations

import os

import schemathesis
from sqlalchemy import create_engine, update
from sqlalchemy.orm import sessionmaker

import app.models  # noqa: F401  (every table)
from app.users import service as user_service
from app.users.models import User

_engine = create_engine(os.environ["MOTIONSCRIBE_FUZZ_DATABASE_URL"])
_sessions = sessionmaker(_engine, expire_on_commit=False)
_token: list[str] = []


def _admin_token() -> str:
    with _sessions() as session:
        session.execute(
            update(User).where(User.name == "root").values(role="admin", is_active=True)
        )
        session.commit()
        if _token and user_service.user_for_token(session=session, token=_token[0]) is not None:
            return _token[0]
        user = user_service.get_by_name(session=session, name="root")
        assert user is not None, "create the admin 'root' first"
        _token[:] = [user_service.issue_token(session=session, user=user, name="fuzz")]
        return _token[0]


@schemathesis.auth(refresh_interval=None)
class AdminToken:
    def get(self, case, ctx):
        return _admin_token()

    def set(self, case, data, ctx):
        case.headers = case.headers or {}
        case.headers["Authorization"] = f"Bearer {data}"
