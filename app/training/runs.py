"""Training runs: queue a run, execute it in the worker, and clean up after one that failed.

What starts a run is in `triggers`, the data it learns from in `run_dataset`, its progress in
`progress`, whether its model may serve in `judging`; model versions and the active model live
in `versions`, describing with it in `serving`.

A run goes ``queued`` -> ``running`` -> ``succeeded`` | ``failed``. The worker's train job calls
`execute_run`, which trains on every segment with linked sentences, evaluates on clips held out,
trains the final model on everything, writes the model file and makes its version the single
active one in one transaction. Until then the previous active version keeps serving; a failed run
leaves no version and no file behind.

HMMs are reused from the active model when a symbol's fit inputs are bit-identical (see
`HMMBank.fit`'s ``reuse``), which makes the reuse equivalent to a refit. The fit inputs are the
*normalised* frames, and the normaliser is fitted on all segments, so in practice symbols are
reused when the segments stay the same and only their sentences change; adding or changing a
segment refits every symbol.
"""

from __future__ import annotations

import logging
import secrets
import time
from pathlib import Path
from typing import Any

from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from app.annotation.models import Annotation, is_usable, segment_annotations
from app.db import get_or_404, utcnow
from app.errors import AppError, Conflict, InvalidInput
from app.jobs import queue as job_queue
from app.learning.describer_config import PRESETS, DescriberConfig
from app.training import trained_model
from app.training.fit_cache import FitCache
from app.training.judging import held_out_metrics, judge
from app.training.models import ModelVersion, TrainingRun
from app.training.progress import RunProgress
from app.training.run_dataset import gather_dataset
from app.training.run_place import RunPlace
from app.training.versions import (
    active_model_or_none,
    file_sha256,
    queue_uncertainty_refresh,
    serialise_training,
)

log = logging.getLogger(__name__)

TRIGGERS = frozenset({"manual", "auto"})
SEED = 0  # the held-out model's and the final model's
FIT_CACHE_DIR = "fits"  # under the models directory: fitted HMMs by fit key


# ------------------------------------------------------------------ runs


def count_pairs(*, session: Session) -> int:
    """(segment, sentence) pairs training would use: links to sentences not rejected."""
    query = (
        select(func.count())
        .select_from(segment_annotations)
        .join(Annotation, Annotation.id == segment_annotations.c.annotation_id)
        .where(is_usable())
    )
    return int(session.scalar(query) or 0)


def create_run(
    *,
    session: Session,
    requested_by: int | None,
    config: str = "default",
    trigger: str = "manual",
) -> TrainingRun:
    """Queue a run and its worker job in one commit; Conflict if there is nothing to learn."""
    if config not in PRESETS:
        raise InvalidInput(f"unknown config {config!r}: choose one of {', '.join(sorted(PRESETS))}")
    if trigger not in TRIGGERS:
        raise InvalidInput(f"unknown trigger {trigger!r}: one of {', '.join(sorted(TRIGGERS))}")
    n_pairs = count_pairs(session=session)
    if n_pairs == 0:
        raise Conflict(
            "nothing to train on: no segment has linked sentences yet "
            "(create segments with annotation_ids first)"
        )
    run = TrainingRun(
        status="queued",
        stage="queued",
        config=config,
        trigger=trigger,
        requested_by=requested_by,
        n_pairs=n_pairs,
    )
    session.add(run)
    session.flush()
    job_queue.enqueue(session=session, kind="train", payload={"run_id": run.id})
    session.commit()
    log.info("training run %d queued (%s, %s, %d pairs)", run.id, config, trigger, n_pairs)
    return run


def get_run(*, session: Session, run_id: int) -> TrainingRun:
    return get_or_404(session, TrainingRun, run_id, "training run")


def list_runs(*, session: Session, offset: int = 0, limit: int = 100) -> list[TrainingRun]:
    """Newest first."""
    query = select(TrainingRun).order_by(TrainingRun.id.desc()).offset(offset).limit(limit)
    return list(session.scalars(query))


# ------------------------------------------------------------------ executing a run


def run_config(name: str, overrides: dict[str, Any]) -> DescriberConfig:
    """The preset ``name`` with ``overrides`` (the ``train_overrides`` setting) applied."""
    try:
        return trained_model.config_by_name(name, **overrides)
    except TypeError as e:
        raise InvalidInput(f"train_overrides: {e}") from None


def execute_run(*, session: Session, run_id: int, place: RunPlace) -> None:
    """The worker's train job: train, evaluate, save, and activate the new model version.

    Re-running a run that already succeeded does nothing; re-running a failed or interrupted
    one starts it over. On any error the run is marked failed with the message, nothing else is
    left behind (no version, no model file; the previous active version stays active) and the
    exception is re-raised for the job's retry bookkeeping.
    """
    run = get_run(session=session, run_id=run_id)
    if run.status == "succeeded":
        log.info("training run %d already succeeded; nothing to do", run_id)
        return
    models_dir = place.models_dir
    _remove_orphans(session=session, models_dir=models_dir, run_id=run_id)
    run.status, run.stage, run.progress = "running", "starting", 0.0
    run.error, run.started_at, run.finished_at = None, utcnow(), None
    run.timings, run.metrics = {}, {}
    session.commit()
    started = time.perf_counter()
    progress = RunProgress(session, run)
    written: Path | None = None
    try:
        config = run_config(run.config, place.overrides)
        feature_config = trained_model.DEFAULT_FEATURES
        progress.enter("features")
        data = gather_dataset(
            session=session,
            media_dir=place.media_dir,
            feature_config=feature_config,
            drafts=place.drafts,
        )
        run.n_segments, run.n_pairs = len(data.segments), data.n_pairs

        previous = active_model_or_none(session=session, models_dir=models_dir)
        # Every HMM fitted before from the same inputs, by fit key: the held-out evaluation's,
        # the calibration folds' and the bank's are not refit (app/training/fit_cache.py).
        reuse = FitCache(
            models_dir / FIT_CACHE_DIR,
            fallback=trained_model.bank_reuse_from(previous[1]) if previous else None,
        )
        # The others start from the active model's symbol that held most of their segments.
        warm = (
            trained_model.warm_start_from(
                previous[1], previous[1].meta.get("segment_ids") or [], data.segment_ids
            )
            if previous
            else None
        )
        progress.enter("evaluate")
        metrics = held_out_metrics(
            data, config, place, progress.evaluating, previous, reuse, warm, seed=SEED
        )

        model = trained_model.train_model(
            data.segments,
            data.features,
            config,
            feature_config,
            random_state=SEED,
            n_jobs=place.n_jobs,
            scheduler_address=place.scheduler_address,
            bank_reuse=reuse,
            on_progress=progress.training,
            warm_start=warm,
        )
        describer = model.describer
        metrics.update(
            n_segments=len(data.segments),
            n_pairs=data.n_pairs,
            n_symbols=describer.n_symbols,
            n_words=len(describer.vocabulary),
            n_symbols_reused=int(model.meta["n_symbols_reused"]),
            n_symbols_warm_started=int(model.meta["n_symbols_warm_started"]),
            hmm_fits_reused=reuse.hits,
            hmm_fits_made=reuse.stored,
            reused_from_version=previous[0].id if previous else None,
            skipped_segments=data.skipped,
        )

        progress.enter("save")
        model.meta["run_id"] = run.id
        model.meta["segment_ids"] = data.segment_ids
        relative = f"run-{run.id}-{secrets.token_hex(4)}.msm"
        written = trained_model.save_trained_model(models_dir / relative, model)
        progress.close()
        timings = {**progress.timings, "total": round(time.perf_counter() - started, 3)}

        serialise_training(session)
        activate_new, reason = judge(data, metrics, previous)
        metrics["activated"], metrics["activation_reason"] = activate_new, reason
        if activate_new:
            session.execute(
                update(ModelVersion).where(ModelVersion.is_active.is_(True)).values(is_active=False)
            )
        version = ModelVersion(
            run_id=run.id,
            path=relative,
            sha256=file_sha256(written),
            n_symbols=describer.n_symbols,
            symbol_segments={
                str(symbol): [data.segment_ids[i] for i in members]
                for symbol, members in enumerate(describer.symbol_segments)
            },
            metrics=metrics,
            is_active=activate_new,
        )
        session.add(version)
        if activate_new:
            session.flush()  # the version's id, for the job that scores clips with it
            queue_uncertainty_refresh(session=session, version_id=version.id)
        run.status, run.stage, run.progress = "succeeded", "done", 1.0
        run.metrics, run.timings, run.finished_at = metrics, timings, utcnow()
        session.commit()
        reuse.prune()  # after the commit: a failed run keeps what the next attempt can reuse
    except BaseException as e:
        session.rollback()
        if written is not None:
            written.unlink(missing_ok=True)
        _mark_failed(session=session, run_id=run_id, error=e, timings=progress.timings)
        raise
    log.info(
        "training run %d: version %d %s (%s), %d symbols (%d reused) in %.1f s",
        run.id,
        version.id,
        "active" if activate_new else "kept inactive",
        reason,
        version.n_symbols,
        metrics["n_symbols_reused"],
        timings["total"],
    )


def _mark_failed(
    *, session: Session, run_id: int, error: BaseException, timings: dict[str, float]
) -> None:
    message = str(error) if isinstance(error, AppError) else f"{type(error).__name__}: {error}"
    try:
        run = get_run(session=session, run_id=run_id)
        run.status, run.error, run.finished_at = "failed", message[-4000:], utcnow()
        run.timings = dict(timings)
        session.commit()
    except Exception:  # the database itself may be what failed; the job records the error
        session.rollback()
        log.exception("could not mark training run %d failed", run_id)
    log.error("training run %d failed: %s", run_id, message)


def _remove_orphans(*, session: Session, models_dir: Path, run_id: int) -> None:
    """Files of an earlier attempt of this run that no version refers to (a killed worker)."""
    if not models_dir.is_dir():
        return
    kept = set(session.scalars(select(ModelVersion.path).where(ModelVersion.run_id == run_id)))
    for path in [*models_dir.glob(f"run-{run_id}-*.msm"), *models_dir.glob(f".run-{run_id}-*")]:
        if path.name not in kept:
            log.warning("removing %s left by an interrupted attempt of run %d", path, run_id)
            path.unlink(missing_ok=True)


def interrupted(*, session: Session, run_id: int, models_dir: Path, failed: bool) -> None:
    """A run whose worker died mid-way: remove what that attempt wrote; the run waits in the
    queue again, or (``failed``: that was its last attempt) is marked failed."""
    _remove_orphans(session=session, models_dir=models_dir, run_id=run_id)
    run = session.get(TrainingRun, run_id)
    if run is None or run.status == "succeeded":
        return
    if failed:
        run.status, run.error, run.finished_at = (
            "failed",
            "the worker died while training",
            utcnow(),
        )
    else:
        run.status, run.stage, run.progress = "queued", "queued", 0.0
    session.commit()
