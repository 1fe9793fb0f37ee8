"""Tasks: the next clip, playback time and subject word for an annotator."""

from __future__ import annotations

from fastapi import APIRouter, Request

from app.annotation import tasks as task_service
from app.annotation.schemas import TaskPublic, TaskSkipCreate, TaskSkipPublic
from app.api.deps import AnnotatorUser, SessionDep

router = APIRouter()


@router.get("/tasks/next", response_model=TaskPublic)
def read_next_task(request: Request, session: SessionDep, user: AnnotatorUser) -> TaskPublic:
    """The clip most in need of sentences for you, a playback time and a subject word."""
    settings = request.app.state.settings
    return task_service.next_task(
        session=session,
        user=user,
        subject_words=settings.subject_words,
        media_dir=settings.media_dir,
        models_dir=settings.models_dir,
    )


@router.post("/tasks/skip", response_model=TaskSkipPublic, status_code=201)
def skip_task(body: TaskSkipCreate, session: SessionDep, user: AnnotatorUser) -> TaskSkipPublic:
    """Pass on a task: its clip is not offered to you again until your other clips are done."""
    return task_service.skip_task(session=session, user=user, skip_in=body)
