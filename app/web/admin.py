"""The admin page: users and roles, API tokens, dataset statistics and exports.

The page is a shell; static/js/admin.js works through the JSON API (``/api/v1/users``,
``/api/v1/tokens``, ``/api/v1/stats``, ``/api/v1/export/...``), which checks the role again.
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import Response

from app.auth import AdminPage
from app.routing import GuardedRoute
from app.users.models import ROLE_RANK
from app.web.context import render

router = APIRouter(include_in_schema=False, route_class=GuardedRoute)


@router.get("/admin")
def admin_page(request: Request, user: AdminPage) -> Response:
    roles = sorted(ROLE_RANK, key=ROLE_RANK.__getitem__)
    return render(request, "admin.html", user, roles=roles)
