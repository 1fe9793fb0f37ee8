"""Request dependencies, defined once: the session, the current user, role checks.

A request is authenticated by ``Authorization: Bearer <token>`` (API clients) or by the signed
session cookie (browsers). Cookie-authenticated requests that change state must carry the
session's CSRF token in ``X-CSRF-Token`` (or the ``csrf_token`` form field, checked by the page).
"""

from __future__ import annotations

import secrets
from collections.abc import Callable, Iterator
from typing import Annotated, Any

from fastapi import Depends, Request, Response
from itsdangerous import BadSignature, URLSafeTimedSerializer
from sqlalchemy.orm import Session

from app import ratelimit
from app.config import Settings
from app.db import session_scope
from app.errors import AppError
from app.users import service as user_service
from app.users.models import User

SESSION_COOKIE = "ms_session"
SESSION_MAX_AGE_S = 14 * 24 * 3600
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})


class Unauthorized(AppError):
    status_code = 401
    headers = {"WWW-Authenticate": "Bearer"}


class Forbidden(AppError):
    status_code = 403


def get_session(request: Request) -> Iterator[Session]:
    yield from session_scope(request.app.state.session_factory)


SessionDep = Annotated[Session, Depends(get_session)]


def app_settings(request: Request) -> Settings:
    settings: Settings = request.app.state.settings
    return settings


SettingsDep = Annotated[Settings, Depends(app_settings)]


def client_ip(request: Request) -> str | None:
    """The client's address: the one place rate limits, logs and audits take it from.

    ``serve`` runs uvicorn with its proxy-headers handling: when the peer is one of
    ``--forwarded-allow-ips``, uvicorn has already replaced the peer address with the client's
    from ``X-Forwarded-For`` (and the scheme with ``X-Forwarded-Proto``); from anyone else those
    headers are ignored, so a client cannot choose its own address.
    """
    return request.client.host if request.client else None


def serializer(request: Request) -> URLSafeTimedSerializer:
    return URLSafeTimedSerializer(request.app.state.settings.secret_key, salt="ms-session")


def new_session_cookie(request: Request, user: User) -> tuple[str, str]:
    """(cookie value, csrf token) for a freshly signed-in user."""
    csrf = secrets.token_urlsafe(24)
    return serializer(request).dumps({"uid": user.id, "csrf": csrf}), csrf


def set_session_cookie(request: Request, response: Response, user: User) -> str:
    """Sign ``user`` in on ``response``; returns the session's CSRF token."""
    value, csrf = new_session_cookie(request, user)
    response.set_cookie(
        SESSION_COOKIE,
        value,
        max_age=SESSION_MAX_AGE_S,
        path="/",
        httponly=True,
        samesite="lax",
        secure=request.url.scheme == "https",
    )
    return csrf


def clear_session_cookie(request: Request, response: Response) -> None:
    response.delete_cookie(
        SESSION_COOKIE,
        path="/",
        httponly=True,
        samesite="lax",
        secure=request.url.scheme == "https",
    )


def read_session_cookie(request: Request) -> dict[str, Any] | None:
    raw = request.cookies.get(SESSION_COOKIE)
    if not raw:
        return None
    try:
        data = serializer(request).loads(raw, max_age=SESSION_MAX_AGE_S)
    except BadSignature:
        return None
    return data if isinstance(data, dict) else None


def optional_user(request: Request, session: SessionDep) -> User | None:
    header = request.headers.get("authorization", "")
    if header:
        scheme, _, token = header.partition(" ")
        if scheme.lower() != "bearer" or not token:
            raise Unauthorized("Authorization header must be 'Bearer <token>'")
        user = user_service.user_for_token(session=session, token=token.strip())
        if user is None:
            raise Unauthorized("invalid or revoked API token")
        request.state.auth = "token"
        request.state.user_id = user.id  # for the access log
        return user
    data = read_session_cookie(request)
    if data is None:
        return None
    user = session.get(User, data.get("uid"))
    if user is None or not user.is_active:
        return None
    if request.method not in SAFE_METHODS:
        sent = request.headers.get("x-csrf-token", "")
        if not sent or not secrets.compare_digest(sent, str(data.get("csrf", ""))):
            raise Forbidden("missing or wrong CSRF token")
    request.state.auth = "cookie"
    request.state.csrf = data.get("csrf")
    request.state.user_id = user.id  # for the access log
    return user


def current_user(user: Annotated[User | None, Depends(optional_user)]) -> User:
    if user is None:
        raise Unauthorized("sign in or send a bearer token")
    return user


CurrentUser = Annotated[User, Depends(current_user)]


def require_role(role: str) -> Callable[[User], User]:
    def check(user: CurrentUser) -> User:
        if not user.has_role(role):
            raise Forbidden(f"this needs the {role} role (you are {user.role})")
        return user

    return check


AnnotatorUser = Annotated[User, Depends(require_role("annotator"))]
ResearcherUser = Annotated[User, Depends(require_role("researcher"))]
AdminUser = Annotated[User, Depends(require_role("admin"))]


def annotation_rate_limit(user: AnnotatorUser, settings: SettingsDep) -> User:
    """The signed-in annotator, after counting one submission against their rate limit."""
    ratelimit.limit_annotations(user, settings)
    return user


# For routes that accept sentences: the user, rate limited (429 + Retry-After; admins exempt).
AnnotationSubmitter = Annotated[User, Depends(annotation_rate_limit)]
