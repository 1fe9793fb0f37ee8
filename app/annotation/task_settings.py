"""Which task strategy ``/tasks/next`` follows, and when the annotate page offers model drafts:
the Admin page's choice, else the server's."""

from __future__ import annotations

import threading
import time
from typing import cast

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from app.annotation.drafts import DraftMode
from app.annotation.models import TaskSettings
from app.annotation.schemas import TaskStrategyPublic, TaskStrategyUpdate
from app.annotation.task_scoring import TaskPolicy
from app.clips.models import Clip
from app.users.models import User


def _row(session: Session) -> TaskSettings | None:
    return session.scalar(select(TaskSettings).order_by(TaskSettings.id).limit(1))


# The admin's choice as this process last read it, per database: /tasks/next is the hottest
# route, and a choice made in another web process may take CACHE_S to arrive.
CACHE_S = 5.0
_cache: dict[str, tuple[float, tuple[str, int, str] | None]] = {}
_cache_lock = threading.Lock()


def clear_cache() -> None:
    """Forget the choices read (a database emptied under a running process, as tests do)."""
    with _cache_lock:
        _cache.clear()


def _database(session: Session) -> str:
    return str(session.get_bind().engine.url)


def _saved(session: Session) -> tuple[str, int, str] | None:
    """(strategy, coverage_floor, draft_mode) as an admin saved them, read at most every
    ``CACHE_S`` seconds per process; None: never saved."""
    key, now = _database(session), time.monotonic()
    with _cache_lock:
        cached = _cache.get(key)
    if cached is None or now - cached[0] > CACHE_S:
        row = _row(session)
        saved = (row.strategy, row.coverage_floor, row.draft_mode) if row is not None else None
        cached = (now, saved)
        with _cache_lock:
            _cache[key] = cached
    return cached[1]


def task_policy(*, session: Session, strategy: str, coverage_floor: int) -> TaskPolicy:
    """The policy of ``/tasks/next``: the admin's choice if one was saved, else the given
    server settings."""
    saved = _saved(session)
    if saved is not None:
        strategy, coverage_floor, _ = saved
    return TaskPolicy(strategy=strategy, coverage_floor=coverage_floor)


def draft_mode(*, session: Session, default: DraftMode) -> DraftMode:
    """When the annotate page offers model drafts: the admin's choice, else ``default``."""
    saved = _saved(session)
    return cast(DraftMode, saved[2]) if saved is not None else default


def get_task_strategy(
    *,
    session: Session,
    strategy: str,
    coverage_floor: int,
    draft_mode: DraftMode,
    active: int | None,
) -> TaskStrategyPublic:
    """The strategy and draft mode in force (the server's ``strategy``, ``coverage_floor`` and
    ``draft_mode`` unless an admin saved them) and how many rendered clips the active model
    version ``active`` has scored."""
    row = _row(session)
    editor = session.get(User, row.updated_by) if row and row.updated_by is not None else None
    ready = Clip.render_status == "ready"
    n_clips = session.scalar(select(func.count()).select_from(Clip).where(ready)) or 0
    n_scored = 0
    if active is not None:
        n_scored = (
            session.scalar(
                select(func.count())
                .select_from(Clip)
                .where(ready, Clip.uncertainty_model == active, Clip.uncertainty.is_not(None))
            )
            or 0
        )
    return TaskStrategyPublic(
        strategy=row.strategy if row else strategy,  # type: ignore[arg-type]
        coverage_floor=row.coverage_floor if row else coverage_floor,
        draft_mode=cast(DraftMode, row.draft_mode) if row else draft_mode,
        is_default=row is None,
        updated_by=editor.name if editor else None,
        updated_at=row.updated_at if row else None,
        n_clips=n_clips,
        n_scored=n_scored,
    )


def update_task_strategy(
    *,
    session: Session,
    editor: User,
    strategy_in: TaskStrategyUpdate,
    draft_mode: DraftMode,
    active: int | None,
) -> TaskStrategyPublic:
    """Save the admin's choice (it applies from the next ``/tasks/next``); a draft mode left out
    keeps the one in force (``draft_mode`` when none was saved)."""
    row = _row(session)
    if row is None:
        row = TaskSettings(strategy=strategy_in.strategy, coverage_floor=0, draft_mode=draft_mode)
        session.add(row)
    row.strategy = strategy_in.strategy
    row.coverage_floor = strategy_in.coverage_floor
    if strategy_in.draft_mode is not None:
        row.draft_mode = strategy_in.draft_mode
    row.updated_by = editor.id
    session.commit()
    with _cache_lock:
        _cache.pop(_database(session), None)  # this process sees it at once
    return get_task_strategy(
        session=session,
        strategy=row.strategy,
        coverage_floor=row.coverage_floor,
        draft_mode=draft_mode,
        active=active,
    )
