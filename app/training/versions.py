"""Model versions: the files a run leaves, which one is active, and loading it once per process."""

from __future__ import annotations

import hashlib
import logging
import threading
from collections import OrderedDict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from sqlalchemy import select, text, update
from sqlalchemy.orm import Session

from app.errors import AppError, Conflict, NotFound
from app.jobs import queue as job_queue
from app.training.models import ModelVersion
from app.training.trained_model import TrainedModel, load_trained_model

log = logging.getLogger(__name__)


def file_sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def serialise_training(session: Session) -> None:
    """Hold the training lock until this transaction ends.

    PostgreSQL: a transaction-scoped advisory lock. SQLite: take the single writer lock now with
    a write that changes nothing (pysqlite opens the transaction at the first write, so the
    reads that follow see everything committed before).
    """
    if session.get_bind().dialect.name == "postgresql":
        session.execute(text("SELECT pg_advisory_xact_lock(7301)"))
    else:
        session.execute(text("UPDATE training_runs SET id = id WHERE id < 0"))


def list_versions(*, session: Session, offset: int = 0, limit: int = 100) -> list[ModelVersion]:
    """Newest first."""
    query = select(ModelVersion).order_by(ModelVersion.id.desc()).offset(offset).limit(limit)
    return list(session.scalars(query))


def active_version_id(session: Session) -> int | None:
    """The id of the active model version, or None."""
    return session.scalar(select(ModelVersion.id).where(ModelVersion.is_active.is_(True)))


def queue_uncertainty_refresh(
    *, session: Session, version_id: int, clip_ids: Sequence[int] | None = None
) -> None:
    """Queue the worker's ``uncertainty`` job for model version ``version_id``: every rendered
    clip it has not scored, or only ``clip_ids`` (``app.training.uncertainty``). Part of the
    caller's transaction."""
    payload: dict[str, Any] = {"model_version": version_id}
    if clip_ids is not None:
        payload["clip_ids"] = [int(i) for i in clip_ids]
    job_queue.enqueue(session=session, kind="uncertainty", payload=payload)


def activate(*, session: Session, version_id: int, models_dir: Path | None = None) -> ModelVersion:
    """Make ``version_id`` the one active version (the old one is deactivated in the same commit).

    With ``models_dir``, refuses (Conflict) a version whose model file is gone.
    """
    serialise_training(session)
    version = session.get(ModelVersion, version_id)
    if version is None:
        session.rollback()
        raise NotFound(f"model version {version_id} not found")
    if models_dir is not None and not (models_dir / version.path).is_file():
        session.rollback()
        raise Conflict(f"model version {version_id} cannot be activated: its file is missing")
    if not version.is_active:
        session.execute(
            update(ModelVersion).where(ModelVersion.is_active.is_(True)).values(is_active=False)
        )
        version.is_active = True
        queue_uncertainty_refresh(session=session, version_id=version.id)
    session.commit()
    session.refresh(version)
    return version


class _ModelCache:
    """Loaded models by (file, version id, checksum): describe loads a version once per process."""

    def __init__(self, size: int = 2) -> None:
        self._size = size
        self._models: OrderedDict[tuple[str, int, str], TrainedModel] = OrderedDict()
        self._lock = threading.Lock()

    def get(self, path: Path, version: ModelVersion) -> TrainedModel:
        key = (str(path.resolve()), version.id, version.sha256)
        with self._lock:  # one load at a time; others wait for it rather than load it again
            model = self._models.get(key)
            if model is None:
                model = self._load(path, version)
                self._models[key] = model
                while len(self._models) > self._size:
                    self._models.popitem(last=False)
            self._models.move_to_end(key)
            return model

    @staticmethod
    def _load(path: Path, version: ModelVersion) -> TrainedModel:
        if not path.is_file() or file_sha256(path) != version.sha256:
            raise Conflict(
                f"the active model version {version.id} cannot be used: its file {path.name} is "
                "missing or changed; activate another version or train again"
            )
        return load_trained_model(path)

    def clear(self) -> None:
        with self._lock:
            self._models.clear()


MODEL_CACHE = _ModelCache()


def load_active_model(
    *, session: Session, models_dir: Path
) -> tuple[ModelVersion, TrainedModel] | None:
    """The active version and its loaded model (cached in this process), or None."""
    version = session.scalar(select(ModelVersion).where(ModelVersion.is_active.is_(True)))
    if version is None:
        return None
    return version, MODEL_CACHE.get(models_dir / version.path, version)


def active_model_or_none(
    *, session: Session, models_dir: Path
) -> tuple[ModelVersion, TrainedModel] | None:
    """The active model to reuse HMMs from; a broken one only costs the reuse."""
    try:
        return load_active_model(session=session, models_dir=models_dir)
    except AppError as e:
        log.warning("not reusing the active model's HMMs: %s", e)
        return None
