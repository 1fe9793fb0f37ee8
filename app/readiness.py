"""Readiness (``GET /readyz``): can this process serve its users right now?

``/healthz`` is liveness (the process answers); readiness checks what a request needs: the
database answers, its schema is at the migrations' head, the templates and static files are
installed, the embedded worker (when ``serve`` started one) is running, and the active model,
if any, loads. A load balancer sends traffic only to a ready process; an orchestrator restarts
one that is not live.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import text
from sqlalchemy.engine import Engine
from sqlalchemy.orm import Session, sessionmaker

from app.migrate import current_revisions, head_revisions

log = logging.getLogger(__name__)

# Templates every page extends or that sign-in needs; their absence means a broken install.
REQUIRED_TEMPLATES = ("base.html", "login.html")
REQUIRED_STATIC = ("css/app.css", "js/api.js")

# What ``serve`` registers to report on the worker it started: None while it runs, else why
# not (e.g. "exited with status 1"). Unset (no embedded worker, e.g. --no-worker): not checked.
WorkerProbe = Callable[[], str | None]
_embedded_worker: WorkerProbe | None = None


def watch_embedded_worker(probe: WorkerProbe | None) -> None:
    """Make ``/readyz`` check the embedded worker with ``probe`` (None: stop checking)."""
    global _embedded_worker
    _embedded_worker = probe


@dataclass(frozen=True)
class Check:
    name: str
    ok: bool
    detail: str


def _database(engine: Engine, heads: frozenset[str]) -> list[Check]:
    try:
        with engine.connect() as connection:
            connection.execute(text("SELECT 1"))
            current = current_revisions(connection)
    except Exception as e:  # noqa: BLE001 - any failure to reach the database is the answer
        log.warning("readiness: database unreachable: %s", e)
        return [
            Check("database", False, f"{type(e).__name__}: {e}".splitlines()[0][:300]),
            Check("migrations", False, "database unreachable"),
        ]
    at = ", ".join(sorted(current)) or "none"
    head = ", ".join(sorted(heads))
    return [
        Check("database", True, engine.dialect.name),
        Check(
            "migrations",
            current == heads,
            f"at {at}" if current == heads else f"at {at}, head is {head}: run the migrations",
        ),
    ]


def _files(templates_dir: Path, static_dir: Path) -> Check:
    missing = [name for name in REQUIRED_TEMPLATES if not (templates_dir / name).is_file()]
    missing += [f"static/{n}" for n in REQUIRED_STATIC if not (static_dir / n).is_file()]
    if missing:
        log.warning("readiness: missing from %s: %s", templates_dir.parent, missing)
        return Check("templates", False, f"missing: {missing}")
    # No paths in an answer anyone may read; the log has them.
    return Check("templates", True, "all present")


def _worker() -> Check | None:
    probe = _embedded_worker
    if probe is None:
        return None
    problem = probe()
    return Check("worker", problem is None, problem or "running")


def _model(session_factory: sessionmaker[Session], models_dir: Path) -> Check:
    from app.errors import AppError
    from app.training.versions import load_active_model

    try:
        with session_factory() as session:
            loaded = load_active_model(session=session, models_dir=models_dir)
    except AppError as e:
        log.warning("readiness: the active model: %s", e)
        # The model file by its name in the models directory, not its path on this machine.
        return Check("model", False, str(e).replace(f"{models_dir}/", ""))
    except Exception as e:  # noqa: BLE001 - the database check reports database failures
        return Check("model", False, f"{type(e).__name__}: {e}".splitlines()[0][:300])
    if loaded is None:
        return Check("model", True, "no active model yet")
    version, _model = loaded
    return Check("model", True, f"version {version.id} loaded")


def check_readiness(
    *,
    engine: Engine,
    session_factory: sessionmaker[Session],
    models_dir: Path,
    templates_dir: Path,
    static_dir: Path,
    heads: frozenset[str] | None = None,
) -> list[Check]:
    """Every readiness check, in a fixed order; the process is ready when all are ok."""
    checks = _database(engine, head_revisions() if heads is None else heads)
    checks.append(_files(templates_dir, static_dir))
    worker = _worker()
    if worker is not None:
        checks.append(worker)
    if checks[0].ok:
        checks.append(_model(session_factory, models_dir))
    return checks
