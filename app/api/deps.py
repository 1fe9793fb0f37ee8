"""Request dependencies of the JSON routes: the session, the settings, the current user, roles.

Authentication and role checks live in :mod:`app.auth` (shared with the pages); they are
re-exported here so every route imports its dependencies from one place.
"""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Request

from app import ratelimit
from app.auth import (
    AdminUser,
    AnnotatorUser,
    CurrentUser,
    Forbidden,
    ResearcherUser,
    Unauthorized,
    client_ip,
    optional_user,
    require_role,
)
from app.deps import SessionDep, SettingsDep, app_settings, get_session
from app.users.models import User

__all__ = [
    "AdminUser",
    "AnnotationSubmitter",
    "AnnotatorUser",
    "CurrentUser",
    "Forbidden",
    "ResearcherUser",
    "SessionDep",
    "SettingsDep",
    "Unauthorized",
    "app_settings",
    "client_ip",
    "get_session",
    "optional_user",
    "require_role",
]


def annotation_rate_limit(request: Request, user: AnnotatorUser, settings: SettingsDep) -> User:
    """The signed-in annotator, after counting one submission against their rate limit."""
    ratelimit.limit_annotations(
        request.app.state.rate_limiter,
        user_id=user.id,
        role=user.role,
        per_minute=settings.annotations_per_minute,
    )
    return user


# For routes that accept sentences: the user, rate limited (429 + Retry-After; admins exempt).
AnnotationSubmitter = Annotated[User, Depends(annotation_rate_limit)]
