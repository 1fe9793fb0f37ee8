"""The task strategy: how /tasks/next picks a clip, and when the annotate page offers model
drafts (admins choose both on the Admin page)."""

from __future__ import annotations

from fastapi import APIRouter

from app.annotation import task_settings
from app.annotation.schemas import TaskStrategyPublic, TaskStrategyUpdate
from app.auth import AdminUser
from app.deps import SessionDep, SettingsDep
from app.routing import GuardedRoute
from app.training.versions import active_version_id

router = APIRouter(route_class=GuardedRoute)


@router.get("/task-strategy", response_model=TaskStrategyPublic)
def read_task_strategy(
    session: SessionDep, settings: SettingsDep, _user: AdminUser
) -> TaskStrategyPublic:
    """The strategy in force, and how many clips the active model has scored for it."""
    return task_settings.get_task_strategy(
        session=session,
        strategy=settings.task_strategy,
        coverage_floor=settings.task_coverage_floor,
        draft_mode=settings.draft_mode,
        active=active_version_id(session),
    )


@router.put("/task-strategy", response_model=TaskStrategyPublic)
def update_task_strategy(
    body: TaskStrategyUpdate, session: SessionDep, settings: SettingsDep, user: AdminUser
) -> TaskStrategyPublic:
    """Choose the strategy (and the draft mode); it applies from the next task handed out."""
    return task_settings.update_task_strategy(
        session=session,
        editor=user,
        strategy_in=body,
        draft_mode=settings.draft_mode,
        active=active_version_id(session),
    )
