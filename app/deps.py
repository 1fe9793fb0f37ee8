"""Request dependencies every edge needs, defined once: the database session and the settings.

``app/api`` and ``app/web`` both use these (and ``app/auth.py`` for who is asking).

Both are ``async``: FastAPI runs a plain ``def`` dependency in the threadpool, and a hop to a
thread and back costs more than these do (on a busy server, ~1 ms of handing over the GIL per
hop). Making a session does not connect; only giving back a connection it still holds (an
error before the commit) is database work, and that goes to the threadpool.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from typing import Annotated

from fastapi import Depends, Request
from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool
from starlette.requests import HTTPConnection

from app.config import Settings


def _roll_back_and_close(session: Session) -> None:
    try:
        session.rollback()
    finally:
        session.close()


async def get_session(request: Request) -> AsyncIterator[Session]:
    """One session per request: committed by the service, rolled back on error, always closed."""
    session: Session = request.app.state.session_factory()
    try:
        yield session
    except BaseException:
        await run_in_threadpool(_roll_back_and_close, session)
        raise
    if session.in_transaction():
        # A route that read without committing: the connection goes back (a rollback).
        await run_in_threadpool(session.close)
    else:
        session.close()


SessionDep = Annotated[Session, Depends(get_session)]


def request_settings(request: Request) -> Settings:
    """The app's settings, for code that has the request but is not a dependency itself."""
    settings: Settings = request.app.state.settings
    return settings


async def app_settings(request: Request) -> Settings:
    return request_settings(request)


SettingsDep = Annotated[Settings, Depends(app_settings)]


def app_root(request: HTTPConnection) -> str:
    """The prefix a proxy strips before forwarding (``/ms``), ``""`` at the site root.

    Inside a Mount the scope's ``root_path`` grows by the mount's path; ``app_root_path``
    keeps the application's own, so this answers the same everywhere.
    """
    scope = request.scope
    root = scope.get("app_root_path", scope.get("root_path", ""))
    return str(root or "").rstrip("/")
