"""Request dependencies of the JSON routes: the session, the settings, the current user, roles.

Authentication and role checks live in :mod:`app.auth` (shared with the pages); they are
re-exported here so every route imports its dependencies from one place.
"""

from __future__ import annotations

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

__all__ = [
    "AdminUser",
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
