"""Model versions: list them, choose the active one (researchers)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from app.auth import ResearcherUser
from app.bounds import MAX_DB_INT, DbInt
from app.deps import SessionDep, SettingsDep
from app.routing import GuardedRoute
from app.training import versions as version_service
from app.training.schemas import ModelVersionPublic

router = APIRouter(route_class=GuardedRoute)


@router.get("/models")
def read_models(
    _user: ResearcherUser,
    session: SessionDep,
    offset: Annotated[int, Query(ge=0, le=MAX_DB_INT)] = 0,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> list[ModelVersionPublic]:
    """List model versions, newest first; exactly one is active once a run succeeded."""
    versions = version_service.list_versions(session=session, offset=offset, limit=limit)
    return [ModelVersionPublic.model_validate(v) for v in versions]


@router.post("/models/{version_id}/activate")
def activate_model(
    _user: ResearcherUser, settings: SettingsDep, session: SessionDep, version_id: DbInt
) -> ModelVersionPublic:
    """Make this version the one describe uses (the previous one is deactivated)."""
    version = version_service.activate(
        session=session, version_id=version_id, models_dir=settings.models_dir
    )
    return ModelVersionPublic.model_validate(version)
