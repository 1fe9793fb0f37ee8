"""Training runs: queue a run, execute it in the worker, and judge whether its model may serve.

Model versions and the active model live in `versions`, describing with it in `serving`.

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
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import Any

import numpy as np
from sqlalchemy import func, select, update
from sqlalchemy.orm import Session

from app.annotation import pairs as pairs_service
from app.annotation.models import Annotation, is_usable, segment_annotations
from app.db import get_or_404, utcnow
from app.errors import AppError, Conflict, InvalidInput
from app.jobs import queue as job_queue
from app.learning.describer import WarmStart
from app.learning.describer_config import PRESETS, DescriberConfig
from app.learning.evaluation import accuracy_at_k, first_correct_rank
from app.learning.text import normalise_sentence, tokenize
from app.motion.features import FeatureConfig
from app.training import pipeline
from app.training.dataset import (
    PairsSegment,
    check_draft_policy,
    clip_features,
    segment_features,
)
from app.training.fit_cache import FitCache
from app.training.models import ModelVersion, TrainingRun
from app.training.pipeline import TrainedModel
from app.training.place import RunPlace
from app.training.versions import (
    active_model_or_none,
    file_sha256,
    queue_uncertainty_refresh,
    serialise_training,
)

log = logging.getLogger(__name__)

TRIGGERS = frozenset({"manual", "auto"})
# Share of the progress bar each stage fills, in the order they run.
STAGE_SPANS: dict[str, tuple[float, float]] = {
    "features": (0.0, 0.1),
    "evaluate": (0.1, 0.45),
    "fit HMMs": (0.45, 0.85),
    "language": (0.85, 0.95),
    "save": (0.95, 1.0),
}
# Held-out segments a new model needs before it may replace the active one: with fewer, one
# segment moves accuracy by more than 5 points and "not worse" means nothing.
MIN_JUDGE_SEGMENTS = 20
# Below this there is no meaningful held-out part: train on all, report metrics as unavailable.
MIN_EVAL_SEGMENTS = 6
MIN_EVAL_CLIPS = 3
TEST_FRACTION = 0.2
EVAL_K = 5
SEED = 0
# How a run is judged when there are enough new clips: on those the active model never saw.
FRESH_CLIPS = "clips the active model has not seen"
FIT_CACHE_DIR = "fits"  # under the models directory: fitted HMMs by fit key
PROGRESS_COMMIT_S = 0.5  # at most two progress commits a second while HMMs are fitted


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


def request_run(
    *, session: Session, requested_by: int | None, config: str = "default"
) -> tuple[TrainingRun, bool]:
    """(the run, whether it is new): a researcher's request, answered with the run already
    queued with the same config when there is one (a double click, a retried request), else a
    new one (``create_run``)."""
    serialise_training(session)  # two identical requests at once: one run
    queued = session.scalar(
        select(TrainingRun)
        .where(TrainingRun.status == "queued", TrainingRun.config == config)
        .order_by(TrainingRun.id)
        .limit(1)
    )
    if queued is not None:
        session.commit()  # ends the transaction, and with it the lock
        log.info("training run %d already queued with %s: not queued again", queued.id, config)
        return queued, False
    return create_run(session=session, requested_by=requested_by, config=config), True


def _pairs_since_last_run(session: Session) -> tuple[int, datetime | None] | None:
    """(new pairs since the newest run, when that run was queued), under the training lock;
    None while a run is queued or running (the transaction is then rolled back)."""
    serialise_training(session)  # two annotators linking at once queue one run, not two
    active = session.scalar(
        select(func.count())
        .select_from(TrainingRun)
        .where(TrainingRun.status.in_(("queued", "running")))
    )
    if active:
        session.rollback()
        return None
    newest = session.execute(
        select(TrainingRun.n_pairs, TrainingRun.created_at)
        .where(TrainingRun.n_pairs.is_not(None))
        .order_by(TrainingRun.id.desc())
        .limit(1)
    ).first()
    baseline, queued_at = (newest[0], newest[1]) if newest is not None else (0, None)
    return count_pairs(session=session) - (baseline or 0), queued_at


def maybe_schedule_auto_run(*, session: Session, threshold: int) -> TrainingRun | None:
    """Queue an ``auto`` run once ``threshold`` new pairs arrived since the last run; else None.

    "Since the last run" counts from the pairs of the newest run (0 before any), failed ones
    included, so a run that keeps failing is not requeued on every new pair. Nothing is queued
    while a run is queued or running, or if ``threshold`` < 1 (auto-training off). Call it after
    committing the change that added pairs.
    """
    if threshold < 1:
        return None
    since = _pairs_since_last_run(session)
    if since is None or since[0] < threshold:
        session.rollback()
        return None
    return create_run(session=session, requested_by=None, trigger="auto")


def maybe_schedule_timed_run(
    *, session: Session, minutes: float, now: datetime | None = None
) -> TrainingRun | None:
    """Queue an ``auto`` run when the newest run was queued ``minutes`` ago or more (or there
    is none) and a pair has arrived since; else None. The worker calls it when idle, so a crowd
    that adds fewer than ``auto_train_threshold`` pairs still gets a fresh model in time.
    ``minutes`` <= 0: off."""
    if minutes <= 0:
        return None
    since = _pairs_since_last_run(session)
    if since is None:
        return None
    n_new, queued_at = since
    now = now or utcnow()
    if queued_at is not None and queued_at.tzinfo is None:
        queued_at = queued_at.replace(tzinfo=UTC)  # SQLite hands back naive UTC
    due = queued_at is None or now - queued_at >= timedelta(minutes=minutes)
    if n_new < 1 or not due:
        session.rollback()
        return None
    return create_run(session=session, requested_by=None, trigger="auto")


def auto_run_trigger(threshold: int) -> Callable[[Session], None]:
    """What annotation calls after new links are committed: queue an automatic run once
    ``threshold`` new pairs have arrived.

    A failure is logged, not raised: the segment is saved, and a 500 would make the client
    retry and create it twice; the next link change (or a manual run) tries again.
    """

    def links_changed(session: Session) -> None:
        try:
            maybe_schedule_auto_run(session=session, threshold=threshold)
        except Exception:
            session.rollback()
            log.exception("could not schedule an automatic training run")

    return links_changed


def get_run(*, session: Session, run_id: int) -> TrainingRun:
    return get_or_404(session, TrainingRun, run_id, "training run")


def list_runs(*, session: Session, offset: int = 0, limit: int = 100) -> list[TrainingRun]:
    """Newest first."""
    query = select(TrainingRun).order_by(TrainingRun.id.desc()).offset(offset).limit(limit)
    return list(session.scalars(query))


# ------------------------------------------------------------------ the data of a run


@dataclass
class RunDataset:
    """The segments a run learns from, in segment id order, with their features."""

    segments: list[PairsSegment]  # clip = the BVH path relative to the media directory
    features: list[np.ndarray]  # per segment, shape (n_frames_i, n_dims)
    segment_ids: list[int]
    n_pairs: int
    skipped: list[int] = field(default_factory=list)  # segments too short to learn from


def gather_dataset(
    *,
    session: Session,
    media_dir: Path,
    feature_config: FeatureConfig = pipeline.DEFAULT_FEATURES,
    drafts: str = "exclude",
) -> RunDataset:
    """Every segment with linked sentences, and its features (each clip file parsed once).
    Accepted model drafts count as ``drafts`` says (``DRAFT_POLICIES``; a segment with nothing
    else is left out when they do not count).

    Segment bounds are the frames as seconds of the clip's own rate, exactly as the admin export
    writes them, so the worker learns what ``motionscribe train`` learns from the export.
    Segments shorter than two feature frames are skipped (listed in ``skipped``); a clip file
    that is missing or unreadable fails the run (InvalidInput).
    """
    check_draft_policy(drafts)
    rows = pairs_service.list_pairs(session=session)
    by_segment: dict[int, PairsSegment] = {}
    for row in rows:  # ordered by segment id, then annotation id
        if row.segment_id is None:  # only linked pairs are listed here
            continue
        segment = by_segment.get(row.segment_id)
        if segment is None:
            segment = by_segment[row.segment_id] = PairsSegment(
                row.clip_path, row.start_s, row.end_s
            )
        draft_model = "" if row.draft_model is None else str(row.draft_model)
        segment.add_row(row.sentence, row.annotator, row.provenance, draft_model, drafts)
    by_segment = {i: segment for i, segment in by_segment.items() if segment.sentences}
    cache: dict[str, np.ndarray] = {}
    data = RunDataset([], [], [], len(rows))
    for segment_id, segment in by_segment.items():
        if segment.clip not in cache:
            cache[segment.clip] = clip_features(media_dir / segment.clip, feature_config)
        piece = segment_features(
            cache[segment.clip], feature_config.fps, segment.start_s, segment.end_s
        )
        if piece is None or len(piece) < 2:
            log.warning("segment %d is too short to learn from; skipped", segment_id)
            data.skipped.append(segment_id)
            continue
        data.segments.append(segment)
        data.features.append(piece)
        data.segment_ids.append(segment_id)
    if not data.segments:
        raise InvalidInput(
            f"none of the {len(by_segment)} segments with sentences is long enough to learn from"
        )
    return data


# ------------------------------------------------------------------ executing a run


class _Progress:
    """Stage, progress and per-stage timings of a run, committed as they change (throttled)."""

    def __init__(self, session: Session, run: TrainingRun) -> None:
        self.session = session
        self.run = run
        self.timings: dict[str, float] = {}
        self._stage: str | None = None
        self._stage_started = 0.0
        self._committed = 0.0

    def enter(self, stage: str) -> None:
        self.close()
        self._stage, self._stage_started = stage, time.perf_counter()
        self.run.stage = stage
        self.run.progress = STAGE_SPANS[stage][0]
        self._commit()

    def close(self) -> None:
        if self._stage is not None:
            self.timings[self._stage] = round(time.perf_counter() - self._stage_started, 3)
            self._stage = None

    def within(self, fraction: float) -> None:
        if self._stage is None:
            return
        low, high = STAGE_SPANS[self._stage]
        self.run.progress = low + min(max(fraction, 0.0), 1.0) * (high - low)
        if time.perf_counter() - self._committed >= PROGRESS_COMMIT_S:
            self._commit()

    def training(self, stage: str, fraction: float) -> None:
        """`train_model`'s on_progress for the final model: its stages are ours."""
        if stage != self._stage:
            self.enter(stage)
        self.within(fraction)

    def evaluating(self, stage: str, fraction: float) -> None:
        """`train_model`'s on_progress inside the evaluation: most of the "evaluate" stage."""
        self.within(0.8 * fraction if stage == "fit HMMs" else 0.8 + 0.1 * fraction)

    def _commit(self) -> None:
        self.run.timings = dict(self.timings)
        self.session.commit()
        self._committed = time.perf_counter()


def run_config(name: str, overrides: dict[str, Any]) -> DescriberConfig:
    """The preset ``name`` with ``overrides`` (the ``train_overrides`` setting) applied."""
    try:
        return pipeline.config_by_name(name, **overrides)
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
    progress = _Progress(session, run)
    written: Path | None = None
    try:
        config = run_config(run.config, place.overrides)
        feature_config = pipeline.DEFAULT_FEATURES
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
            fallback=pipeline.bank_reuse_from(previous[1]) if previous else None,
        )
        # The others start from the active model's symbol that held most of their segments.
        warm = (
            pipeline.warm_start_from(
                previous[1], previous[1].meta.get("segment_ids") or [], data.segment_ids
            )
            if previous
            else None
        )
        progress.enter("evaluate")
        metrics = _evaluate(data, config, place, progress.evaluating, previous, reuse, warm)

        model = pipeline.train_model(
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
        written = pipeline.save_trained_model(models_dir / relative, model)
        progress.close()
        timings = {**progress.timings, "total": round(time.perf_counter() - started, 3)}

        serialise_training(session)
        activate_new, reason = _judge(data, metrics, previous)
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


def _judge(
    data: RunDataset,
    metrics: dict[str, Any],
    previous: tuple[ModelVersion, TrainedModel] | None,
) -> tuple[bool, str]:
    """Whether the new model may become active, and why (no silent downgrades).

    The first model is activated (there is nothing to downgrade). Afterwards a new model
    needs ``MIN_JUDGE_SEGMENTS`` held-out segments that the active model was not trained on
    either (`_held_out_split` prefers such clips), and on those segments a mean accuracy@1..k
    at least the active model's.
    """
    if previous is None:
        return True, "no active model could be compared (none yet, or its file is unreadable)"
    version, active = previous
    test_ids = metrics.get("test_segment_ids") or []
    if len(test_ids) < MIN_JUDGE_SEGMENTS:
        return False, (
            f"kept inactive: {len(test_ids)} held-out segments, {MIN_JUDGE_SEGMENTS} are needed "
            f"to judge it against the active version {version.id}; activate it by hand if you "
            "trust it"
        )
    seen = set(active.meta.get("segment_ids") or [])
    ranks = dict(zip(test_ids, metrics.get("test_first_correct_ranks") or [], strict=False))
    unseen = [i for i in test_ids if i not in seen]
    if len(unseen) < MIN_JUDGE_SEGMENTS:
        return False, (
            f"kept inactive: {len(unseen)} held-out segments are new to the active version "
            f"{version.id}, {MIN_JUDGE_SEGMENTS} are needed to judge the two fairly (segments a "
            "model was trained on flatter it); activate it by hand if you trust it"
        )
    position = {segment_id: i for i, segment_id in enumerate(data.segment_ids)}
    rows = [position[i] for i in unseen if i in position]
    try:
        old = _mean_accuracy(
            active, [data.features[i] for i in rows], [data.segments[i] for i in rows]
        )
    except ValueError as e:  # the active model cannot read today's features
        return True, f"the active version {version.id} cannot describe these segments ({e})"
    new = _mean_accuracy_of_ranks([ranks.get(data.segment_ids[i]) for i in rows])
    metrics["compared_with"] = {
        "version": version.id,
        "n_segments": len(rows),
        "mean_accuracy_active": round(old, 4),
    }
    if new + 1e-9 < old:
        return False, (
            f"kept inactive: mean accuracy@1..{EVAL_K} {new:.3f} on {len(rows)} held-out segments "
            f"is below the active version {version.id}'s {old:.3f} on the same segments"
        )
    return True, (
        f"mean accuracy@1..{EVAL_K} {new:.3f} on {len(rows)} held-out segments, active version "
        f"{version.id} had {old:.3f}"
    )


def _mean_accuracy_of_ranks(ranks: list[int | None]) -> float:
    """Mean over k = 1..EVAL_K of the share of segments with a reference in the top k."""
    if not ranks:
        return 0.0
    return float(np.mean(accuracy_at_k(ranks, EVAL_K)))


def _mean_accuracy(
    model: TrainedModel, features: list[np.ndarray], segments: list[PairsSegment]
) -> float:
    """Mean accuracy@1..EVAL_K of a trained model on these segments."""
    ranks = []
    for f, segment in zip(features, segments, strict=True):
        top = [
            normalise_sentence(t).split() for t, _ in model.describer.describe(f, EVAL_K).sentences
        ]
        ranks.append(first_correct_rank(top, [tokenize(r) for r in segment.sentences]))
    return _mean_accuracy_of_ranks(ranks)


def _held_out_split(
    data: RunDataset, previous: tuple[ModelVersion, TrainedModel] | None
) -> tuple[list[int], list[int], str]:
    """(train, test, how): the clips the active model never saw when they are enough to judge
    the new model against it on fair terms, else a random fifth of the clips."""
    if previous is not None:
        seen = set(previous[1].meta.get("segment_ids") or [])
        seen_clips = {
            s.clip for s, i in zip(data.segments, data.segment_ids, strict=True) if i in seen
        }
        fresh = [k for k, s in enumerate(data.segments) if s.clip not in seen_clips]
        rest = [k for k in range(len(data.segments)) if k not in set(fresh)]
        if len(fresh) >= MIN_JUDGE_SEGMENTS and len(rest) >= MIN_EVAL_SEGMENTS:
            return rest, fresh, FRESH_CLIPS
    train_idx, test_idx = pipeline.split_segments(
        data.segments, test_fraction=TEST_FRACTION, use_split_column=False, seed=SEED
    )
    return train_idx, test_idx, "held-out clips"


def _evaluate(
    data: RunDataset,
    config: DescriberConfig,
    place: RunPlace,
    on_progress: Callable[[str, float], None],
    previous: tuple[ModelVersion, TrainedModel] | None = None,
    bank_reuse: FitCache | None = None,
    warm_start: WarmStart | None = None,
) -> dict[str, Any]:
    """Metrics of a model trained without some clips, on those clips (as `evaluate` does).

    The model is warm-started only when the test clips are ones the active model never saw:
    a start from a model that trained on them would carry them into the judge's model.
    """
    n_clips = len({s.clip for s in data.segments})
    if len(data.segments) < MIN_EVAL_SEGMENTS or n_clips < MIN_EVAL_CLIPS:
        return {
            "evaluation": "unavailable",
            "reason": (
                f"{len(data.segments)} segments from {n_clips} clips; holding out needs at least "
                f"{MIN_EVAL_SEGMENTS} segments from {MIN_EVAL_CLIPS} clips, so the model was "
                "trained on all of them without a test"
            ),
        }
    train_idx, test_idx, how = _held_out_split(data, previous)
    [result] = pipeline.evaluate_split(
        data.segments,
        data.features,
        train_idx,
        test_idx,
        [config],
        pipeline.DEFAULT_FEATURES,
        k=EVAL_K,
        seed=SEED,
        n_jobs=place.n_jobs,
        scheduler_address=place.scheduler_address,
        on_progress=on_progress,
        bank_reuse=bank_reuse,
        warm_start=warm_start if how == FRESH_CLIPS else None,
    )
    scores = {name: _plain(value) for name, value in result.as_dict().items()}
    scores["eval_n_symbols"] = scores.pop("n_symbols")  # of the model trained without the test
    scores.pop("n_segments")  # = n_test_segments
    return {
        "evaluation": how,
        "k": EVAL_K,
        "n_test_segments": len(test_idx),
        **scores,
        "test_segment_ids": [data.segment_ids[i] for i in test_idx],
        "test_first_correct_ranks": result.ranks,
    }


def _plain(value: Any) -> Any:
    """JSON-ready: numpy scalars to Python numbers, NaN to None."""
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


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
