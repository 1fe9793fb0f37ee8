"""Tasks: the next clip, playback time and subject word for an annotator."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query

from app.annotation import gold as gold_service
from app.annotation import service as annotation_service
from app.annotation import task_settings
from app.annotation import tasks as task_service
from app.annotation.drafts import DraftMode
from app.annotation.schemas import (
    DraftPublic,
    TaskClip,
    TaskPublic,
    TaskSkipCreate,
    TaskSkipPublic,
)
from app.auth import AnnotatorUser
from app.bounds import DbInt, Text
from app.clips.schemas import clip_poster_url, clip_video_url
from app.deps import SessionDep, SettingsDep
from app.routing import GuardedRoute
from app.training.serving import task_model

router = APIRouter(route_class=GuardedRoute)


def task_public(task: task_service.Task, draft_mode: DraftMode = "off") -> TaskPublic:
    """The task as the API shows it, with the clip's video and poster URLs."""
    clip = task.clip
    return TaskPublic(
        clip_id=clip.id,
        time_s=task.time_s,
        subject=task.subject,
        segment_id=task.segment_id,
        reason=task.reason,
        score=task.score,
        gold=task.gold,
        clip=TaskClip(
            id=clip.id,
            name=clip.name,
            fps=clip.fps,
            n_frames=clip.n_frames,
            duration_s=clip.duration_s,
            render_status=clip.render_status,
            video_url=clip_video_url(clip.id),
            poster_url=clip_poster_url(clip.id),
        ),
        draft_mode=draft_mode,
    )


@router.get("/tasks/next", response_model=TaskPublic)
def read_next_task(session: SessionDep, settings: SettingsDep, user: AnnotatorUser) -> TaskPublic:
    """The clip most in need of sentences for you, a playback time and a subject word."""
    model = task_model(
        session=session, models_dir=settings.models_dir, media_dir=settings.media_dir
    )
    policy = task_settings.task_policy(
        session=session,
        strategy=settings.task_strategy,
        coverage_floor=settings.task_coverage_floor,
    )
    # Annotators (not researchers trying the page) qualify on gold clips first.
    gold_tasks = 0 if user.has_role("researcher") else settings.gold_tasks
    due = gold_service.next_gold_clip(session=session, user=user, gold_tasks=gold_tasks)
    if due is not None:  # a new annotator qualifies on gold clips first
        task = task_service.gold_task(
            session=session,
            user=user,
            clip_id=due[0],
            n_done=due[1],
            gold_tasks=settings.gold_tasks,
            subject_words=settings.subject_words,
            policy=policy,
        )
    else:
        task = task_service.choose_task(
            session=session,
            user=user,
            subject_words=settings.subject_words,
            model=model,
            policy=policy,
        )
    return task_public(task, task_settings.draft_mode(session=session, default=settings.draft_mode))


@router.get("/clips/{clip_id}/draft", response_model=DraftPublic)
def read_draft(
    clip_id: DbInt,
    time_s: Annotated[float, Query(ge=0, le=1e9, description="Playback time, seconds")],
    session: SessionDep,
    settings: SettingsDep,
    _user: AnnotatorUser,
    subject: Annotated[Text | None, Query(max_length=64)] = None,
) -> DraftPublic:
    """The active model's sentence for the motion at ``time_s``, as a draft to accept, edit or
    discard (409 while an admin has drafts off, 404 while the worker has not drafted the clip).
    Send it back as the annotation's ``draft``: it decides the sentence's provenance."""
    return annotation_service.read_draft(
        session=session,
        clip_id=clip_id,
        time_s=time_s,
        subject=subject,
        mode=task_settings.draft_mode(session=session, default=settings.draft_mode),
    )


@router.post("/tasks/skip", response_model=TaskSkipPublic, status_code=201)
def skip_task(body: TaskSkipCreate, session: SessionDep, user: AnnotatorUser) -> TaskSkipPublic:
    """Pass on a task: its clip is not offered to you again until your other clips are done."""
    return task_service.skip_task(session=session, user=user, skip_in=body)
