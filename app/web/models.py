"""The models page (researchers): train, follow a run's progress, compare runs, activate a version.

The page is a shell; static/js/models.js reads and changes everything through the JSON API
(``/api/v1/training-runs``, ``/api/v1/models``), so the page and API clients see the same data.
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import Response

from app.api.deps import SessionDep
from app.web.context import forbidden, page_user, render, sign_in_redirect

router = APIRouter(include_in_schema=False)

ROLE = "researcher"


@router.get("/models")
def models_page(request: Request, session: SessionDep) -> Response:
    user = page_user(request, session)
    if user is None:
        return sign_in_redirect(request)
    if not user.has_role(ROLE):
        return forbidden(request, user, ROLE)
    return render(request, "models.html", user)
