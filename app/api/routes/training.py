"""Training runs: queue one, list them, follow one's progress (researchers)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response, status

from app.auth import ResearcherUser
from app.bounds import MAX_DB_INT, DbInt
from app.deps import SessionDep
from app.routing import GuardedRoute
from app.training import runs as run_service
from app.training import triggers as run_triggers
from app.training.schemas import TrainingRunCreate, TrainingRunPublic

router = APIRouter(route_class=GuardedRoute)


@router.post(
    "/training-runs",
    status_code=status.HTTP_201_CREATED,
    responses={200: {"description": "A run with this config is already queued: that run"}},
)
def create_training_run(
    user: ResearcherUser,
    session: SessionDep,
    response: Response,
    body: TrainingRunCreate | None = None,
) -> TrainingRunPublic:
    """Queue a training run on every segment with linked sentences (409 if there is none);
    while a run with the same config is queued, the answer is that run (200), not a second."""
    run, created = run_triggers.request_run(
        session=session, requested_by=user.id, config=(body or TrainingRunCreate()).config
    )
    if not created:
        response.status_code = status.HTTP_200_OK
    return TrainingRunPublic.model_validate(run)


@router.get("/training-runs")
def read_training_runs(
    _user: ResearcherUser,
    session: SessionDep,
    offset: Annotated[int, Query(ge=0, le=MAX_DB_INT)] = 0,
    limit: Annotated[int, Query(ge=1, le=1000)] = 100,
) -> list[TrainingRunPublic]:
    """List training runs, newest first."""
    runs = run_service.list_runs(session=session, offset=offset, limit=limit)
    return [TrainingRunPublic.model_validate(r) for r in runs]


@router.get("/training-runs/{run_id}")
def read_training_run(
    _user: ResearcherUser, session: SessionDep, run_id: DbInt
) -> TrainingRunPublic:
    """One run: status, stage, progress (0..1), timings, metrics and error."""
    return TrainingRunPublic.model_validate(run_service.get_run(session=session, run_id=run_id))
