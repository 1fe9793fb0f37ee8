"""The clips page (researchers): the library with posters and live render status, filters and
search by words in sentences, and upload of several BVH files at once.

The first page of clips comes with the HTML (as JSON for static/js/clips.js, which renders it);
after that the script reads and uploads through the JSON API (``/api/v1/clips``).
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import Response

from app.annotation import clip_library
from app.auth import ResearcherPage
from app.clips.models import RENDER_STATUSES
from app.deps import SessionDep, SettingsDep
from app.errors import InvalidInput
from app.routing import GuardedRoute
from app.web.context import render

router = APIRouter(include_in_schema=False, route_class=GuardedRoute)

PAGE_SIZE = 60
# Display order of the render-status filter.
STATUS_ORDER = ("pending", "rendering", "ready", "failed")


@router.get("/clips")
def clips_page(
    request: Request,
    user: ResearcherPage,
    session: SessionDep,
    settings: SettingsDep,
    q: str = "",
    render_status: str = "",
    flagged: bool = False,
    order: str = "oldest",
) -> Response:
    status = render_status if render_status in RENDER_STATUSES else ""
    order = order if order in clip_library.CLIP_ORDERS else "oldest"
    error = None
    try:
        found = clip_library.search(
            session=session,
            q=q or None,
            render_status=status or None,
            flagged=flagged,
            limit=PAGE_SIZE,
            order=order,
        )
    except InvalidInput as e:
        found, error = clip_library.ClipSearch([], 0), str(e)
    initial = clip_library.publish(session=session, clips=found.clips)
    return render(
        request,
        "clips.html",
        user,
        initial={
            "clips": [c.model_dump(mode="json") for c in initial],
            "total": found.total,
            "total_at_least": found.at_least,
            "page_size": PAGE_SIZE,
            "upload_max_bytes": settings.upload_max_bytes,
        },
        q=q,
        render_status=status,
        flagged=flagged,
        order=order,
        statuses=STATUS_ORDER,
        search_error=error,
    )
