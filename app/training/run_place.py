"""Where a training run works and with what: plain values the worker takes from the settings.

Its own light module: the worker builds one at start-up without importing the learner, which it
loads only when a run executes (``app.training.runs``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class RunPlace:
    """Where and with what a run trains: the folders, the configuration overrides
    (``train_overrides``), the parallelism (``train_jobs``, ``dask_scheduler``) and what accepted
    drafts count for (``train_drafts``). The worker builds it from the settings
    (``worker.jobs.run_place``)."""

    models_dir: Path
    media_dir: Path
    overrides: dict[str, Any] = field(default_factory=dict)
    n_jobs: int = 1
    scheduler_address: str | None = None
    # What accepted model drafts count for (``app.training.dataset.DRAFT_POLICIES``).
    drafts: str = "exclude"
