"""Users, passwords (argon2) and API tokens."""

from __future__ import annotations

import hashlib
import secrets

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db import utcnow
from app.errors import Conflict, InvalidInput, NotFound
from app.users.models import ROLES, ApiToken, User

_hasher = PasswordHasher()
TOKEN_PREFIX = "ms_"


def _token_digest(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def create(*, session: Session, name: str, role: str, password: str | None = None) -> User:
    name = name.strip()
    if (
        not name
        or len(name) > 64
        or not name.replace("-", "").replace("_", "").replace(".", "").isalnum()
    ):
        raise InvalidInput("user name must be 1-64 letters, digits, '-', '_' or '.'")
    if role not in ROLES:
        raise InvalidInput(f"role must be one of {', '.join(sorted(ROLES))} (got {role!r})")
    if password is not None and len(password) < 8:
        raise InvalidInput("password must have at least 8 characters")
    if session.scalar(select(User).where(User.name == name)) is not None:
        raise Conflict(f"user {name!r} already exists")
    user = User(name=name, role=role, password_hash=_hasher.hash(password) if password else None)
    session.add(user)
    session.commit()
    return user


def get(*, session: Session, user_id: int) -> User:
    user = session.get(User, user_id)
    if user is None:
        raise NotFound(f"user {user_id} not found")
    return user


def get_by_name(*, session: Session, name: str) -> User | None:
    return session.scalar(select(User).where(User.name == name))


def authenticate(*, session: Session, name: str, password: str) -> User | None:
    """The user if name and password match, else None (same answer for unknown names)."""
    user = get_by_name(session=session, name=name)
    if user is None or not user.is_active or user.password_hash is None:
        _hasher.hash(password)  # spend the same time as a real check
        return None
    try:
        _hasher.verify(user.password_hash, password)
    except (VerificationError, InvalidHashError):
        return None
    return user


def set_password(*, session: Session, user: User, password: str) -> None:
    if len(password) < 8:
        raise InvalidInput("password must have at least 8 characters")
    user.password_hash = _hasher.hash(password)
    session.commit()


def issue_token(*, session: Session, user: User, name: str = "token") -> str:
    """A new bearer token; only its digest is stored, so this is the one time it is seen."""
    token = TOKEN_PREFIX + secrets.token_urlsafe(32)
    session.add(ApiToken(user_id=user.id, name=name[:64], token_sha256=_token_digest(token)))
    session.commit()
    return token


def user_for_token(*, session: Session, token: str) -> User | None:
    row = session.scalar(select(ApiToken).where(ApiToken.token_sha256 == _token_digest(token)))
    if row is None or row.revoked or not row.user.is_active:
        return None
    row.last_used_at = utcnow()
    session.commit()
    return row.user


def revoke_token(*, session: Session, token_id: int) -> None:
    row = session.get(ApiToken, token_id)
    if row is None:
        raise NotFound(f"token {token_id} not found")
    row.revoked = True
    session.commit()
