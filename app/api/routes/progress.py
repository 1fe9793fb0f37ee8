"""An annotator's own progress: counts, level, the weekly leaderboard, thanks at milestones."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from app.annotation import progress as progress_service
from app.annotation.progress import ProgressPublic
from app.auth import CurrentUser
from app.deps import SessionDep
from app.routing import GuardedRoute

router = APIRouter(route_class=GuardedRoute)


@router.get("/progress")
def read_progress(
    user: CurrentUser,
    session: SessionDep,
    utc_offset_min: Annotated[
        int,
        Query(
            ge=progress_service.MIN_UTC_OFFSET_MIN,
            le=progress_service.MAX_UTC_OFFSET_MIN,
            description="Your time zone's offset east of UTC in minutes, for 'today'",
        ),
    ] = 0,
) -> ProgressPublic:
    """Your sentences today and in total, your level, and the top annotators of the week."""
    return progress_service.get_progress(session=session, user=user, utc_offset_min=utc_offset_min)
