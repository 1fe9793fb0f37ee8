"""Segments: frame ranges of a clip linked to the sentences that describe them (researchers)."""

from __future__ import annotations

from fastapi import APIRouter, Response

from app.annotation import service as annotation_service
from app.annotation.schemas import SegmentCreate, SegmentPublic, SegmentUpdate
from app.api.deps import ResearcherUser, SessionDep, SettingsDep
from app.bounds import DbInt
from app.routing import GuardedRoute
from app.training import runs as run_service

router = APIRouter(route_class=GuardedRoute)


@router.post("/clips/{clip_id}/segments", response_model=SegmentPublic, status_code=201)
def create_segment(
    clip_id: DbInt,
    body: SegmentCreate,
    settings: SettingsDep,
    session: SessionDep,
    user: ResearcherUser,
) -> SegmentPublic:
    """Mark [start_s, end_s) of a clip as a segment (exact frames) and link sentences to it."""
    return annotation_service.create_segment(
        session=session,
        clip_id=clip_id,
        author=user,
        segment_in=body,
        on_links_changed=run_service.auto_run_trigger(settings.auto_train_threshold),
    )


@router.get("/clips/{clip_id}/segments", response_model=list[SegmentPublic])
def read_segments(clip_id: DbInt, session: SessionDep, user: ResearcherUser) -> list[SegmentPublic]:
    """A clip's segments by start, with linked sentences and overlap warnings."""
    return annotation_service.list_segments(session=session, clip_id=clip_id)


@router.get("/segments/{segment_id}", response_model=SegmentPublic)
def read_segment(segment_id: DbInt, session: SessionDep, user: ResearcherUser) -> SegmentPublic:
    """One segment with its linked sentences and warnings."""
    return annotation_service.get_segment(session=session, segment_id=segment_id)


@router.patch("/segments/{segment_id}", response_model=SegmentPublic)
def update_segment(
    segment_id: DbInt,
    body: SegmentUpdate,
    settings: SettingsDep,
    session: SessionDep,
    user: ResearcherUser,
) -> SegmentPublic:
    """Change a segment's bounds and replace, add or remove its linked sentences."""
    return annotation_service.update_segment(
        session=session,
        segment_id=segment_id,
        segment_in=body,
        on_links_changed=run_service.auto_run_trigger(settings.auto_train_threshold),
    )


@router.delete("/segments/{segment_id}", status_code=204)
def delete_segment(segment_id: DbInt, session: SessionDep, user: ResearcherUser) -> Response:
    """Delete a segment (its sentences stay)."""
    annotation_service.delete_segment(session=session, segment_id=segment_id)
    return Response(status_code=204)
