"""The segment page (researchers): a clip's video over a timeline drawn to scale, where
segments are marked by keys or by dragging, adjusted, linked to sentences and checked.

The page carries the clip; static/js/segment.js loads segments, sentences and the boundary
suggestions from the JSON API and changes them there (``/api/v1/clips/{id}/segments``,
``/api/v1/segments/{id}``, ``/api/v1/clips/{id}/boundaries``).
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import Response

from app.annotation import clip_library
from app.auth import ResearcherPage
from app.clips import service as clip_service
from app.deps import SessionDep
from app.errors import NotFound
from app.routing import GuardedRoute
from app.web.context import render

router = APIRouter(include_in_schema=False, route_class=GuardedRoute)


@router.get("/clips/{clip_id}/segment")
def segment_page(
    request: Request, user: ResearcherPage, session: SessionDep, clip_id: int
) -> Response:
    try:
        clip = clip_service.get(session=session, clip_id=clip_id)
    except NotFound as e:
        return render(request, "segment.html", user, status_code=404, clip=None, missing=str(e))
    public = clip_library.publish(session=session, clips=[clip])[0]
    return render(request, "segment.html", user, clip=public.model_dump(mode="json"))
