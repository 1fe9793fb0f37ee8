"""A training run's progress: the stage it is in, how far along (0..1) and each stage's time,
committed as they change so ``GET /training-runs/{id}`` shows them while the worker trains."""

from __future__ import annotations

import time

from sqlalchemy.orm import Session

from app.training.models import TrainingRun

# Share of the progress bar each stage fills, in the order they run.
STAGE_SPANS: dict[str, tuple[float, float]] = {
    "features": (0.0, 0.1),
    "evaluate": (0.1, 0.45),
    "fit HMMs": (0.45, 0.85),
    "language": (0.85, 0.95),
    "save": (0.95, 1.0),
}
PROGRESS_COMMIT_S = 0.5  # at most two progress commits a second while HMMs are fitted


class RunProgress:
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
