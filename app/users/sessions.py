"""Server-side browser sessions: create on sign-in, look up per request, revoke.

A session is valid while it is neither revoked nor expired and its user is active. The lookup
is one indexed query (the unique SHA-256 of the cookie's secret) and nothing is cached, so a
revocation takes effect on the very next request, in every process.
"""

from __future__ import annotations

import hashlib
import secrets
from datetime import UTC, datetime, timedelta

from sqlalchemy import delete, select, update
from sqlalchemy.orm import Session, joinedload

from app.db import get_or_404, utcnow
from app.users.models import User, UserSession

# last_seen_at is written at most this often: a write on every request would serialise SQLite.
LAST_SEEN_RESOLUTION = timedelta(minutes=1)


def digest(secret: str) -> str:
    return hashlib.sha256(secret.encode()).hexdigest()


def _aware(value: datetime) -> datetime:
    # SQLite hands back naive datetimes (stored as UTC); PostgreSQL aware ones.
    return value.replace(tzinfo=UTC) if value.tzinfo is None else value


def create(
    *,
    session: Session,
    user: User,
    max_age_s: float,
    address: str | None = None,
    user_agent: str | None = None,
) -> tuple[UserSession, str]:
    """(row, secret): a new session for ``user``; the secret goes into the cookie only."""
    now = utcnow()
    # The user's sessions that have run out are of no use to anyone: drop them here.
    # (Not matched against rows already in the Session: SQLite's are naive, now is aware.)
    session.execute(
        delete(UserSession)
        .where(UserSession.user_id == user.id, UserSession.expires_at < now)
        .execution_options(synchronize_session=False)
    )
    secret = secrets.token_urlsafe(32)
    row = UserSession(
        user_id=user.id,
        token_sha256=digest(secret),
        csrf_token=secrets.token_urlsafe(24),
        created_at=now,
        last_seen_at=now,
        expires_at=now + timedelta(seconds=max_age_s),
        address=(address or None) and address[:64],
        user_agent=(user_agent or None) and user_agent[:200],
    )
    session.add(row)
    session.commit()
    return row, secret


def lookup(*, session: Session, secret: str) -> UserSession | None:
    """The live session for a cookie's secret (with its user loaded), or None."""
    row = session.scalar(
        select(UserSession)
        .options(joinedload(UserSession.user))
        .where(UserSession.token_sha256 == digest(secret))
    )
    if row is None or row.revoked_at is not None or not row.user.is_active:
        return None
    now = utcnow()
    if _aware(row.expires_at) <= now:
        return None
    if now - _aware(row.last_seen_at) > LAST_SEEN_RESOLUTION:
        row.last_seen_at = now
        session.commit()
    return row


def is_live(row: UserSession) -> bool:
    return row.revoked_at is None and _aware(row.expires_at) > utcnow()


def revoke(*, session: Session, session_id: int) -> UserSession:
    """End one session (idempotent); NotFound if there is no such session."""
    row = get_or_404(session, UserSession, session_id, "session")
    if row.revoked_at is None:
        row.revoked_at = utcnow()
        session.commit()
    return row


def revoke_all(*, session: Session, user_id: int, commit: bool = True) -> int:
    """End every live session of a user (password change, deactivation); how many there were."""
    result = session.execute(
        update(UserSession)
        .where(UserSession.user_id == user_id, UserSession.revoked_at.is_(None))
        .values(revoked_at=utcnow())
    )
    if commit:
        session.commit()
    return int(result.rowcount or 0)  # type: ignore[attr-defined]


def list_for_user(*, session: Session, user_id: int) -> list[UserSession]:
    """The user's sessions, newest first (revoked ones too, until they expire)."""
    return list(
        session.scalars(
            select(UserSession)
            .where(UserSession.user_id == user_id)
            .order_by(UserSession.id.desc())
        )
    )
