"""Bulk pairing: whole-clip segments, segments at suggested boundaries, sentences linked to the
segment they were written in, for one clip or many (researchers)."""

from __future__ import annotations

from fastapi import APIRouter

from app.annotation import bulk_pairing
from app.annotation.schemas import BulkPairingCreate, PairingCreate, PairingResult
from app.auth import ResearcherUser
from app.bounds import DbInt
from app.deps import SessionDep, SettingsDep
from app.routing import GuardedRoute
from app.training import triggers as run_triggers

router = APIRouter(route_class=GuardedRoute)


@router.post("/clips/{clip_id}/pairing", response_model=PairingResult)
def pair_clip(
    clip_id: DbInt,
    body: PairingCreate,
    session: SessionDep,
    settings: SettingsDep,
    user: ResearcherUser,
) -> PairingResult:
    """Apply pairing actions to one clip; the result lists what was created and linked."""
    return bulk_pairing.pair_clips(
        session=session,
        clip_ids=[clip_id],
        actions=body.actions,
        author=user,
        media_dir=settings.media_dir,
        on_links_changed=run_triggers.auto_run_trigger(settings.auto_train_threshold),
    )[0]


@router.post("/pairing", response_model=list[PairingResult])
def pair_clips(
    body: BulkPairingCreate, session: SessionDep, settings: SettingsDep, user: ResearcherUser
) -> list[PairingResult]:
    """Apply pairing actions to each of several clips, all or nothing."""
    return bulk_pairing.pair_clips(
        session=session,
        clip_ids=body.clip_ids,
        actions=body.actions,
        author=user,
        media_dir=settings.media_dir,
        on_links_changed=run_triggers.auto_run_trigger(settings.auto_train_threshold),
    )
