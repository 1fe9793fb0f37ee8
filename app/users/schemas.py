"""Users, sign-in and API tokens as the API shows them (never a password hash or token digest)."""

from __future__ import annotations

from datetime import UTC, datetime
from typing import Annotated, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, StrictBool

from app.bounds import Name, Text


def _as_utc(value: datetime) -> datetime:
    # SQLite hands back naive datetimes (stored as UTC); PostgreSQL aware ones. Same JSON for both.
    return value.replace(tzinfo=UTC) if value.tzinfo is None else value.astimezone(UTC)


UtcDatetime = Annotated[datetime, AfterValidator(_as_utc)]

# Long enough for any passphrase; short enough that hashing one cannot be used to burn CPU.
PASSWORD_MAX_CHARS = 1024


class UserPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    name: str
    role: str
    is_active: bool
    created_at: UtcDatetime


class UserCreate(BaseModel):
    # The service strips spaces, then wants letters, digits, '-', '_' or '.'.
    name: str = Field(max_length=64, json_schema_extra={"pattern": r"^\s*[A-Za-z0-9._-]+\s*$"})
    # Checked by the service against ROLES, so a bad role gets the one-line error shape.
    role: str = Field(
        max_length=16, json_schema_extra={"enum": ["admin", "annotator", "researcher"]}
    )
    # None: an API-only account that signs in with tokens, never with a password.
    password: str | None = Field(
        default=None, max_length=PASSWORD_MAX_CHARS, json_schema_extra={"minLength": 8}
    )


class UserUpdate(BaseModel):
    role: str | None = Field(
        default=None,
        max_length=16,
        json_schema_extra={"enum": ["admin", "annotator", "researcher"]},
    )
    is_active: StrictBool | None = None  # true/false, not 0/1 or "yes"
    password: str | None = Field(
        default=None, max_length=PASSWORD_MAX_CHARS, json_schema_extra={"minLength": 8}
    )


class LoginRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")  # as the documented schema says

    name: Text = Field(max_length=64)
    password: str = Field(max_length=PASSWORD_MAX_CHARS)
    # Needed, and then set, when ``password`` is the one README's first command sets.
    new_password: str | None = Field(
        default=None, max_length=PASSWORD_MAX_CHARS, json_schema_extra={"minLength": 8}
    )


class LoginResult(BaseModel):
    user: UserPublic
    # Send it back as the X-CSRF-Token header on every cookie-authenticated POST/PATCH/DELETE.
    csrf_token: str


class Me(BaseModel):
    user: UserPublic
    # Null for bearer-token requests, which need no CSRF token.
    csrf_token: str | None
    auth: Literal["cookie", "token"]


class TokenCreate(BaseModel):
    name: Name = Field(default="token", min_length=1, max_length=64)


class TokenPublic(BaseModel):
    model_config = ConfigDict(from_attributes=True)

    id: int
    user_id: int
    name: str
    created_at: UtcDatetime
    last_used_at: UtcDatetime | None
    revoked: bool


class TokenIssued(TokenPublic):
    # The bearer token in clear; shown in this response only (the database keeps its SHA-256).
    token: str


class SessionPublic(BaseModel):
    """A browser session as an admin sees it (never its secret or CSRF token)."""

    model_config = ConfigDict(from_attributes=True)

    id: int
    user_id: int
    created_at: UtcDatetime
    last_seen_at: UtcDatetime
    expires_at: UtcDatetime
    revoked_at: UtcDatetime | None
    active: bool = Field(description="neither revoked nor expired")
    address: str | None
    user_agent: str | None


class SessionsRevoked(BaseModel):
    n_revoked: int = Field(description="Live sessions that were ended")
