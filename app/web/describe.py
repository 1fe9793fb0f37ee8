"""The describe page (any signed-in user): describe an uploaded BVH clip or a library clip.

The page is a shell; static/js/describe.js posts the file to ``POST /api/v1/describe``. A library
clip is described by fetching its stored BVH from the clips API (``CLIP_BVH_ROUTE``) and posting
those bytes.

The describe API names the training segments behind each recognised symbol by id;
``/describe/segments/{id}`` sends a researcher on to that segment on its clip's segment page.
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import RedirectResponse, Response

from app.annotation import segments as segment_service
from app.auth import AnnotatorPage, ResearcherPage
from app.deps import SessionDep
from app.errors import NotFound
from app.routing import GuardedRoute
from app.training.serving import MAX_K
from app.users.models import User
from app.web.context import render
from app.web.templating import site_path

router = APIRouter(include_in_schema=False, route_class=GuardedRoute)

API_PREFIX = "/api/v1"
CLIP_BVH_ROUTE = f"{API_PREFIX}/clips/{{clip_id}}/bvh"
DEFAULT_K = 5
SEGMENT_ROLE = "researcher"  # the segment page's role


def _page(
    request: Request, user: User, status_code: int = 200, notice: str | None = None
) -> Response:
    return render(
        request,
        "describe.html",
        user,
        status_code=status_code,
        notice=notice,
        clip_bvh_url=CLIP_BVH_ROUTE,
        default_k=DEFAULT_K,
        max_k=MAX_K,
        link_segments=user.has_role(SEGMENT_ROLE),
    )


@router.get("/describe")
def describe_page(request: Request, user: AnnotatorPage) -> Response:
    return _page(request, user)


@router.get("/describe/segments/{segment_id}")
def open_segment(
    request: Request, user: ResearcherPage, session: SessionDep, segment_id: int
) -> Response:
    """A symbol's training segment on its clip's segment page."""
    try:
        segment = segment_service.get_segment(session=session, segment_id=segment_id)
    except NotFound:
        notice = (
            f"Segment {segment_id} no longer exists (it was deleted after the model was trained)."
        )
        return _page(request, user, status_code=404, notice=notice)
    return RedirectResponse(
        site_path(request, f"/clips/{segment.clip_id}/segment#segment-{segment.id}"),
        status_code=303,
    )
