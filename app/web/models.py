"""The models page (researchers): train, follow a run's progress, compare runs, activate a version.

The page is a shell; static/js/models.js reads and changes everything through the JSON API
(``/api/v1/training-runs``, ``/api/v1/models``), so the page and API clients see the same data.
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import Response

from app.auth import ResearcherPage
from app.routing import GuardedRoute
from app.web.context import render

router = APIRouter(include_in_schema=False, route_class=GuardedRoute)


@router.get("/models")
def models_page(request: Request, user: ResearcherPage) -> Response:
    return render(request, "models.html", user)
