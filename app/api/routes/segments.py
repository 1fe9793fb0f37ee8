"""Segments: frame ranges of a clip linked to the sentences that describe them (researchers)."""

from __future__ import annotations

from typing import Annotated, Literal

from fastapi import APIRouter, Query, Response

from app.annotation import segment_drafts
from app.annotation import segments as segment_service
from app.annotation.schemas import (
    ProposedBounds,
    SegmentCreate,
    SegmentDraftPublic,
    SegmentPublic,
    SegmentUpdate,
)
from app.auth import ResearcherUser
from app.bounds import DbInt
from app.deps import SessionDep, SettingsDep
from app.routing import GuardedRoute
from app.training import triggers as run_triggers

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
    return segment_service.create_segment(
        session=session,
        clip_id=clip_id,
        author=user,
        segment_in=body,
        on_links_changed=run_triggers.auto_run_trigger(settings.auto_train_threshold),
    )


@router.get("/clips/{clip_id}/segments", response_model=list[SegmentPublic])
def read_segments(clip_id: DbInt, session: SessionDep, user: ResearcherUser) -> list[SegmentPublic]:
    """A clip's segments by start, with linked sentences and overlap warnings."""
    return segment_service.list_segments(session=session, clip_id=clip_id)


@router.get("/clips/{clip_id}/segment-drafts", response_model=list[SegmentDraftPublic])
def read_segment_drafts(
    clip_id: DbInt,
    session: SessionDep,
    user: ResearcherUser,
    order: Annotated[
        Literal["time", "uncertain"],
        Query(description="in time order, or the pieces the model is least sure of first"),
    ] = "time",
) -> list[SegmentDraftPublic]:
    """The active model's proposed segments of the clip (its timeline, as the worker stored
    it), less those already marked or rejected; each suggests the unlinked sentences inside it.
    Accept one by creating a segment with it as ``draft``."""
    return segment_drafts.list_segment_drafts(session=session, clip_id=clip_id, order=order)


@router.post("/clips/{clip_id}/segment-drafts/rejections", status_code=204)
def reject_segment_draft(
    clip_id: DbInt, body: ProposedBounds, session: SessionDep, user: ResearcherUser
) -> Response:
    """Turn down a proposed segment: this model version does not propose it again."""
    segment_drafts.reject_segment_draft(session=session, clip_id=clip_id, user=user, draft=body)
    return Response(status_code=204)


@router.get("/segments/{segment_id}", response_model=SegmentPublic)
def read_segment(segment_id: DbInt, session: SessionDep, user: ResearcherUser) -> SegmentPublic:
    """One segment with its linked sentences and warnings."""
    return segment_service.get_segment(session=session, segment_id=segment_id)


@router.patch("/segments/{segment_id}", response_model=SegmentPublic)
def update_segment(
    segment_id: DbInt,
    body: SegmentUpdate,
    settings: SettingsDep,
    session: SessionDep,
    user: ResearcherUser,
) -> SegmentPublic:
    """Change a segment's bounds and replace, add or remove its linked sentences."""
    return segment_service.update_segment(
        session=session,
        segment_id=segment_id,
        segment_in=body,
        on_links_changed=run_triggers.auto_run_trigger(settings.auto_train_threshold),
    )


@router.delete("/segments/{segment_id}", status_code=204)
def delete_segment(segment_id: DbInt, session: SessionDep, user: ResearcherUser) -> Response:
    """Delete a segment (its sentences stay)."""
    segment_service.delete_segment(session=session, segment_id=segment_id)
    return Response(status_code=204)
