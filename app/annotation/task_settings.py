"""Which task strategy ``/tasks/next`` follows: the Admin page's choice, else the server's."""

from __future__ import annotations

import threading
import time

from sqlalchemy import func, select
from sqlalchemy.orm import Session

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
_cache: dict[str, tuple[float, tuple[str, int] | None]] = {}
_cache_lock = threading.Lock()


def clear_cache() -> None:
    """Forget the choices read (a database emptied under a running process, as tests do)."""
    with _cache_lock:
        _cache.clear()


def _database(session: Session) -> str:
    return str(session.get_bind().engine.url)


def task_policy(*, session: Session, strategy: str, coverage_floor: int) -> TaskPolicy:
    """The policy of ``/tasks/next``: the admin's choice if one was saved, else the given
    server settings (read at most every ``CACHE_S`` seconds per process)."""
    key, now = _database(session), time.monotonic()
    with _cache_lock:
        cached = _cache.get(key)
    if cached is None or now - cached[0] > CACHE_S:
        row = _row(session)
        cached = (now, (row.strategy, row.coverage_floor) if row is not None else None)
        with _cache_lock:
            _cache[key] = cached
    if cached[1] is not None:
        strategy, coverage_floor = cached[1]
    return TaskPolicy(strategy=strategy, coverage_floor=coverage_floor)


def get_task_strategy(
    *, session: Session, strategy: str, coverage_floor: int, active: int | None
) -> TaskStrategyPublic:
    """The strategy in force (the server's ``strategy`` and ``coverage_floor`` unless an admin
    saved one) and how many rendered clips the active model version ``active`` has scored."""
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
        is_default=row is None,
        updated_by=editor.name if editor else None,
        updated_at=row.updated_at if row else None,
        n_clips=n_clips,
        n_scored=n_scored,
    )


def update_task_strategy(
    *, session: Session, editor: User, strategy_in: TaskStrategyUpdate, active: int | None
) -> TaskStrategyPublic:
    """Save the admin's choice (it applies from the next ``/tasks/next``)."""
    row = _row(session)
    if row is None:
        row = TaskSettings(strategy=strategy_in.strategy, coverage_floor=0)
        session.add(row)
    row.strategy = strategy_in.strategy
    row.coverage_floor = strategy_in.coverage_floor
    row.updated_by = editor.id
    session.commit()
    with _cache_lock:
        _cache.pop(_database(session), None)  # this process sees it at once
    return get_task_strategy(
        session=session, strategy=row.strategy, coverage_floor=row.coverage_floor, active=active
    )
