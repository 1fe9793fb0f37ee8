"""User accounts and their API tokens (admin only)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, status

from app.auth import AdminUser
from app.bounds import MAX_DB_INT, DbInt
from app.deps import SessionDep
from app.routing import GuardedRoute
from app.users import service as user_service
from app.users import sessions as session_service
from app.users.models import UserSession
from app.users.schemas import (
    SessionPublic,
    SessionsRevoked,
    TokenCreate,
    TokenIssued,
    TokenPublic,
    UserCreate,
    UserPublic,
    UserUpdate,
)

router = APIRouter(route_class=GuardedRoute)


@router.get("/users")
def read_users(
    _admin: AdminUser,
    session: SessionDep,
    offset: Annotated[int, Query(ge=0, le=MAX_DB_INT)] = 0,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> list[UserPublic]:
    """List users, oldest first."""
    users = user_service.list_all(session=session, offset=offset, limit=limit)
    return [UserPublic.model_validate(u) for u in users]


@router.post("/users", status_code=status.HTTP_201_CREATED)
def create_user(_admin: AdminUser, session: SessionDep, body: UserCreate) -> UserPublic:
    """Create a user with a role (annotator, researcher, admin) and optionally a password."""
    user = user_service.create(
        session=session, name=body.name, role=body.role, password=body.password
    )
    return UserPublic.model_validate(user)


@router.patch("/users/{user_id}")
def update_user(
    _admin: AdminUser, session: SessionDep, user_id: DbInt, body: UserUpdate
) -> UserPublic:
    """Change a user's role, active flag or password (a new password or a deactivation ends
    the user's browser sessions)."""
    user = user_service.get(session=session, user_id=user_id)
    user = user_service.update(
        session=session,
        user=user,
        role=body.role,
        is_active=body.is_active,
        password=body.password,
    )
    return UserPublic.model_validate(user)


@router.post("/users/{user_id}/tokens", status_code=status.HTTP_201_CREATED)
def create_token(
    _admin: AdminUser, session: SessionDep, user_id: DbInt, body: TokenCreate | None = None
) -> TokenIssued:
    """Issue an API token for a user; the token is in this response only."""
    user = user_service.get(session=session, user_id=user_id)
    row, token = user_service.create_token(
        session=session, user=user, name=(body or TokenCreate()).name
    )
    return TokenIssued(**TokenPublic.model_validate(row).model_dump(), token=token)


@router.get("/users/{user_id}/tokens")
def read_tokens(_admin: AdminUser, session: SessionDep, user_id: DbInt) -> list[TokenPublic]:
    """List a user's API tokens (names and dates, never the secrets)."""
    user = user_service.get(session=session, user_id=user_id)
    return [
        TokenPublic.model_validate(t) for t in user_service.list_tokens(session=session, user=user)
    ]


@router.delete("/tokens/{token_id}", status_code=status.HTTP_204_NO_CONTENT)
def revoke_token(_admin: AdminUser, session: SessionDep, token_id: DbInt) -> None:
    """Revoke an API token; requests that send it get 401 from then on."""
    user_service.revoke_token(session=session, token_id=token_id)


def _session_public(row: UserSession) -> SessionPublic:
    return SessionPublic.model_validate(
        {
            **{k: getattr(row, k) for k in SessionPublic.model_fields if k != "active"},
            "active": session_service.is_live(row),
        }
    )


@router.get("/users/{user_id}/sessions")
def read_sessions(_admin: AdminUser, session: SessionDep, user_id: DbInt) -> list[SessionPublic]:
    """List a user's browser sessions, newest first (ended ones too, until they expire)."""
    user = user_service.get(session=session, user_id=user_id)
    rows = session_service.list_for_user(session=session, user_id=user.id)
    return [_session_public(row) for row in rows]


@router.post("/users/{user_id}/sessions/revoke")
def revoke_sessions(_admin: AdminUser, session: SessionDep, user_id: DbInt) -> SessionsRevoked:
    """Sign a user out everywhere: every live session of theirs ends at once."""
    user = user_service.get(session=session, user_id=user_id)
    return SessionsRevoked(n_revoked=session_service.revoke_all(session=session, user_id=user.id))


@router.delete("/sessions/{session_id}", status_code=status.HTTP_204_NO_CONTENT)
def revoke_session(_admin: AdminUser, session: SessionDep, session_id: DbInt) -> None:
    """End one browser session; its cookie gets 401 from the next request on."""
    session_service.revoke(session=session, session_id=session_id)
