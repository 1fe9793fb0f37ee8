"""The annotators' instructions with good and bad examples (admins edit them)."""

from __future__ import annotations

from fastapi import APIRouter

from app.annotation import guidance as guidance_service
from app.annotation.schemas import GuidancePublic, GuidanceUpdate
from app.auth import AdminUser, AnnotatorUser
from app.deps import SessionDep
from app.routing import GuardedRoute

router = APIRouter(route_class=GuardedRoute)


@router.get("/guidance", response_model=GuidancePublic)
def read_guidance(session: SessionDep, _user: AnnotatorUser) -> GuidancePublic:
    """The instructions and examples the annotate page shows."""
    return guidance_service.get_guidance(session=session)


@router.put("/guidance", response_model=GuidancePublic)
def update_guidance(body: GuidanceUpdate, session: SessionDep, user: AdminUser) -> GuidancePublic:
    """Replace the instructions and the good and bad examples."""
    return guidance_service.update_guidance(session=session, editor=user, guidance_in=body)
