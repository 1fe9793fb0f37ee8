"""Tasks: the next clip, playback time and subject word for an annotator."""

from __future__ import annotations

from fastapi import APIRouter

from app.annotation import task_settings
from app.annotation import tasks as task_service
from app.annotation.schemas import TaskClip, TaskPublic, TaskSkipCreate, TaskSkipPublic
from app.api.deps import AnnotatorUser, SessionDep, SettingsDep
from app.clips.schemas import clip_poster_url, clip_video_url
from app.routing import GuardedRoute
from app.training.serving import task_model

router = APIRouter(route_class=GuardedRoute)


def task_public(task: task_service.Task) -> TaskPublic:
    """The task as the API shows it, with the clip's video and poster URLs."""
    clip = task.clip
    return TaskPublic(
        clip_id=clip.id,
        time_s=task.time_s,
        subject=task.subject,
        segment_id=task.segment_id,
        reason=task.reason,
        score=task.score,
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
    task = task_service.choose_task(
        session=session,
        user=user,
        subject_words=settings.subject_words,
        model=model,
        policy=policy,
    )
    return task_public(task)


@router.post("/tasks/skip", response_model=TaskSkipPublic, status_code=201)
def skip_task(body: TaskSkipCreate, session: SessionDep, user: AnnotatorUser) -> TaskSkipPublic:
    """Pass on a task: its clip is not offered to you again until your other clips are done."""
    return task_service.skip_task(session=session, user=user, skip_in=body)
