"""What ``/healthz`` reports: the database, the embedded worker, and how long jobs wait.

Not 200 unless the database answers and the worker is running (or is someone else's: with
``serve --no-worker`` or a separate ``motionscribe worker``, the state is ``external``).
"""

from __future__ import annotations

import json
import logging
import time
from pathlib import Path
from typing import Any, Literal

from pydantic import BaseModel, Field
from sqlalchemy import text
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session, sessionmaker

from app import __version__
from app.jobs import queue as job_queue

log = logging.getLogger(__name__)

# The embedded worker's supervisor (worker/supervisor.py) rewrites its status file every second.
WORKER_STATES = frozenset({"ok", "restarting", "down"})
STALE_AFTER_S = 10.0


def read_worker_status(path: Path, *, now: float | None = None) -> dict[str, Any]:
    """The supervisor's last word on its worker, with ``state`` forced to ``down`` if the file
    is missing, unreadable or stale."""
    now = time.time() if now is None else now
    try:
        status = json.loads(path.read_text())
    except (OSError, ValueError):
        return {"state": "down", "reason": "no word from the worker's supervisor"}
    if not isinstance(status, dict) or status.get("state") not in WORKER_STATES:
        return {"state": "down", "reason": "unreadable supervisor status"}
    age = now - float(status.get("updated_at", 0))
    if age > STALE_AFTER_S:
        return {**status, "state": "down", "reason": f"supervisor silent for {age:.0f} s"}
    return status


class Health(BaseModel):
    status: Literal["ok", "down"]
    version: str
    database: Literal["ok", "down"]
    worker: Literal["ok", "restarting", "down", "external"] = Field(
        description="the embedded worker's state; external: none is embedded (--no-worker)"
    )
    worker_restarts: int | None = Field(
        default=None, description="restarts of the embedded worker since serve started"
    )
    oldest_queued_s: float | None = Field(
        description="how long the oldest job due to run has waited (s); null: none waits"
    )


def worker_state(worker_status_file: str | Path | None) -> tuple[str, int | None]:
    """(state, restarts) of the embedded worker, from its supervisor's status file (none given:
    no worker is embedded, ``external``)."""
    if not worker_status_file:
        return "external", None
    status = read_worker_status(Path(worker_status_file))
    restarts = status.get("restarts")
    return str(status["state"]), int(restarts) if isinstance(restarts, int) else None


def check_health(
    session_factory: sessionmaker[Session], worker_status_file: str | Path | None
) -> Health:
    """The database's answer, the embedded worker's state (``worker_status_file``: its
    supervisor's status file, the ``worker_status_file`` setting) and the job queue's wait."""
    database, oldest = "ok", None
    try:
        with session_factory() as session:
            session.execute(text("SELECT 1"))
            oldest = job_queue.queue_of(session).oldest_wait_s(session=session)
    except SQLAlchemyError as e:
        log.error("health check: the database does not answer: %s", e)
        database = "down"
    worker, restarts = worker_state(worker_status_file)
    healthy = database == "ok" and worker in {"ok", "external"}
    return Health(
        status="ok" if healthy else "down",
        version=__version__,
        database=database,  # type: ignore[arg-type]
        worker=worker,  # type: ignore[arg-type]
        worker_restarts=restarts,
        oldest_queued_s=None if oldest is None else round(oldest, 3),
    )
