"""Users, passwords (argon2) and API tokens."""

from __future__ import annotations

import hashlib
import os
import re
import secrets
from collections.abc import Mapping
from dataclasses import dataclass
from datetime import UTC, datetime, timedelta
from typing import cast

import sqlalchemy as sa
from argon2 import PasswordHasher, profiles
from argon2.exceptions import InvalidHashError, VerificationError
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from app.db import get_or_404, sqlite_writer, utcnow
from app.db_driver import DriverConnection
from app.errors import Conflict, InvalidInput
from app.users import sessions as session_service
from app.users.models import ROLES, ApiToken, User

# Passwords are hashed with argon2id at argon2-cffi's defaults (RFC 9106's low-memory profile:
# 64 MiB, 3 passes, about 0.1 s). The test suite makes thousands of throw-away accounts and
# sets CHEAP_HASHES_ENV: then the cheapest parameters hash. Every hash carries its parameters,
# so it verifies either way; `serve` refuses to listen beyond loopback with it set.
CHEAP_HASHES_ENV = "MOTIONSCRIBE_INSECURE_CHEAP_PASSWORD_HASHES"


def cheap_hashes(environ: Mapping[str, str] = os.environ) -> bool:
    """Whether ``environ`` asks for the test suite's cheap password hashes."""
    return environ.get(CHEAP_HASHES_ENV) == "1"


def password_hasher(environ: Mapping[str, str] = os.environ) -> PasswordHasher:
    if cheap_hashes(environ):
        return PasswordHasher.from_parameters(profiles.CHEAPEST)
    return PasswordHasher()


_hasher = password_hasher()
# The admin password README's first command sets: public, so it signs in only to be replaced.
SETUP_PASSWORD = "change-me-now"
TOKEN_PREFIX = "ms_"
TOKEN_USE_RESOLUTION = timedelta(minutes=1)


def _token_digest(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


# ASCII only, as the API schema says: str.isalnum() also took "ａｄｍｉｎ" (full-width) and
# "аdmin" (Cyrillic а), which look like "admin". Unique whatever the case (users.name_folded).
USER_NAME = re.compile(r"[A-Za-z0-9._-]{1,64}")


def create(*, session: Session, name: str, role: str, password: str | None = None) -> User:
    name = name.strip()
    if USER_NAME.fullmatch(name) is None:
        raise InvalidInput("user name must be 1-64 ASCII letters, digits, '-', '_' or '.'")
    if role not in ROLES:
        raise InvalidInput(f"role must be one of {', '.join(sorted(ROLES))} (got {role!r})")
    if password is not None and len(password) < 8:
        raise InvalidInput("password must have at least 8 characters")
    existing = session.scalar(select(User).where(User.name_folded == name.lower()))
    if existing is not None:
        raise Conflict(f"user {existing.name!r} already exists")
    user = User(name=name, role=role, password_hash=_hasher.hash(password) if password else None)
    session.add(user)
    try:
        session.commit()
    except IntegrityError:
        # Two creations of one name racing: the unique constraint decides, the loser is told.
        session.rollback()
        raise Conflict(f"user {name!r} already exists") from None
    return user


def list_all(*, session: Session, offset: int = 0, limit: int = 100) -> list[User]:
    return list(session.scalars(select(User).order_by(User.id).offset(offset).limit(limit)))


def _n_other_active_admins(session: Session, user: User) -> int:
    query = select(func.count()).where(
        User.role == "admin", User.is_active.is_(True), User.id != user.id
    )
    return int(session.scalar(query) or 0)


def update(
    *,
    session: Session,
    user: User,
    role: str | None = None,
    is_active: bool | None = None,
    password: str | None = None,
) -> User:
    """Change a user's role, active flag or password (None leaves a field as it is).

    Refuses to demote or deactivate the last active admin, which would leave nobody able to
    manage users except through the command line. A new password or a deactivation ends every
    browser session of the user and revokes every API token (whoever held the old password, or
    a token made with it, is out); reactivating brings neither back.
    """
    if role is not None and role not in ROLES:
        raise InvalidInput(f"role must be one of {', '.join(sorted(ROLES))} (got {role!r})")
    if password is not None and len(password) < 8:
        raise InvalidInput("password must have at least 8 characters")
    loses_admin = (
        user.role == "admin"
        and user.is_active
        and ((role is not None and role != "admin") or is_active is False)
    )
    if loses_admin and _n_other_active_admins(session, user) == 0:
        raise Conflict(f"{user.name} is the last active admin; make another admin first")
    if role is not None:
        user.role = role
    if is_active is not None:
        user.is_active = is_active
    if password is not None:
        user.password_hash = _hasher.hash(password)
    if password is not None or is_active is False:
        _sign_out_everywhere(session, user)
    session.commit()
    return user


def _sign_out_everywhere(session: Session, user: User) -> None:
    """End every browser session and revoke every API token of ``user`` (not committed)."""
    session_service.revoke_all(session=session, user_id=user.id, commit=False)
    session.execute(
        sa.update(ApiToken)
        .where(ApiToken.user_id == user.id, ApiToken.revoked.is_(False))
        .values(revoked=True)
    )


def get(*, session: Session, user_id: int) -> User:
    return get_or_404(session, User, user_id, "user")


def get_by_name(*, session: Session, name: str) -> User | None:
    """The user of that name (exactly); None for a name no user could have, which is not looked
    up (PostgreSQL refuses a NUL in a query's text)."""
    if USER_NAME.fullmatch(name) is None:
        return None
    return session.scalar(select(User).where(User.name == name))


# What an unknown name, or an account without a password, is checked against: one argon2
# verification whatever the account's state, so the time does not tell them apart.
_NO_PASSWORD_HASH = _hasher.hash(secrets.token_urlsafe(32))


@dataclass(frozen=True)
class PasswordCheck:
    user: User | None  # the user, when the name and password match an active account
    deactivated: bool = False  # the right password for an account an admin switched off


def check_password(*, session: Session, name: str, password: str) -> PasswordCheck:
    """Exactly one argon2 verification, for any name: an unknown one, an active or a
    deactivated account. Only the right password learns that an account is deactivated."""
    user = get_by_name(session=session, name=name)
    stored = user.password_hash if user is not None and user.password_hash else None
    try:
        matches = bool(_hasher.verify(stored or _NO_PASSWORD_HASH, password))
    except (VerificationError, InvalidHashError):
        matches = False
    if user is None or stored is None or not matches:
        return PasswordCheck(user=None)
    if not user.is_active:
        return PasswordCheck(user=None, deactivated=True)
    return PasswordCheck(user=user)


def set_password(*, session: Session, user: User, password: str) -> None:
    """A new password; every browser session and API token of the user ends."""
    if len(password) < 8:
        raise InvalidInput("password must have at least 8 characters")
    user.password_hash = _hasher.hash(password)
    _sign_out_everywhere(session, user)
    session.commit()


def create_token(*, session: Session, user: User, name: str = "token") -> tuple[ApiToken, str]:
    """(row, token): a new bearer token; only its digest is stored, so this is the one time
    it is seen."""
    token = TOKEN_PREFIX + secrets.token_urlsafe(32)
    row = ApiToken(
        user_id=user.id, name=name.strip()[:64] or "token", token_sha256=_token_digest(token)
    )
    session.add(row)
    session.commit()
    return row, token


def issue_token(*, session: Session, user: User, name: str = "token") -> str:
    """A new bearer token (see ``create_token``)."""
    return create_token(session=session, user=user, name=name)[1]


def list_tokens(*, session: Session, user: User) -> list[ApiToken]:
    return list(
        session.scalars(select(ApiToken).where(ApiToken.user_id == user.id).order_by(ApiToken.id))
    )


# Built once: every API request runs it.
_TOKEN_USER = (
    select(User, ApiToken.id, ApiToken.revoked, ApiToken.last_used_at)
    .join(ApiToken, ApiToken.user_id == User.id)
    .where(ApiToken.token_sha256 == sa.bindparam("digest"))
)


_USERS = cast(sa.Table, User.__table__)
_TOKENS = cast(sa.Table, ApiToken.__table__)
_TOKEN_OWNER = (
    select(
        _USERS.c.id,
        _USERS.c.name,
        _USERS.c.role,
        _USERS.c.is_active,
        _TOKENS.c.id.label("token_id"),
        _TOKENS.c.revoked,
        _TOKENS.c.last_used_at,
    )
    .select_from(_TOKENS.join(_USERS, _TOKENS.c.user_id == _USERS.c.id))
    .where(_TOKENS.c.token_sha256 == sa.bindparam("digest"))
)


def token_owner(*, connection: DriverConnection, token: str) -> User | None:
    """:func:`user_for_token` for the submission route (:mod:`app.db_driver`), which only needs
    to know who is asking (id, name, role): one Core statement, no ORM loading. The User is a
    plain, unattached object: reading its columns works, changing it or following its
    relationships does not. A recorded use is committed at once (on SQLite, under this
    process's writer lock, which the caller's own write takes later: never the other way)."""
    found = connection.first(_TOKEN_OWNER, {"digest": _token_digest(token)})
    if found is None:
        return None
    user_id, name, role, is_active, token_id, revoked, last_used_at = found
    if revoked or not is_active:
        return None
    now = utcnow()
    if _use_is_news(last_used_at, now):
        with sqlite_writer(connection.engine):
            connection.run(_RECORD_USE, {"token_id": token_id, "now": now})
            connection.commit()
    return User(id=user_id, name=name, role=role, is_active=True)


_RECORD_USE = (
    sa.update(_TOKENS)
    .where(_TOKENS.c.id == sa.bindparam("token_id"))
    .values(last_used_at=sa.bindparam("now", type_=_TOKENS.c.last_used_at.type))
)


def _use_is_news(last: datetime | None, now: datetime) -> bool:
    # Record use at most once a minute: a write on every request would serialise SQLite.
    if last is not None and last.tzinfo is None:  # SQLite hands back naive UTC
        last = last.replace(tzinfo=UTC)
    return last is None or now - last > TOKEN_USE_RESOLUTION


def _record_use(session: Session, token_id: int, last: datetime | None) -> None:
    now = utcnow()
    if _use_is_news(last, now):
        session.execute(_RECORD_USE, {"token_id": token_id, "now": now})
        session.commit()


def user_for_token(*, session: Session, token: str) -> User | None:
    # One query for the token and its user (every API request asks).
    found = session.execute(_TOKEN_USER, {"digest": _token_digest(token)}).first()
    if found is None:
        return None
    user, token_id, revoked, last = found
    if revoked or not user.is_active:
        return None
    _record_use(session, token_id, last)
    user_row: User = user
    return user_row


def revoke_token(*, session: Session, token_id: int) -> None:
    row = get_or_404(session, ApiToken, token_id, "token")
    row.revoked = True
    session.commit()
