"""Shared fixtures: where the real motion capture lives, and a fixed, printed random seed."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

REPO_ROOT = Path(__file__).resolve().parent.parent
SHARED_DATA_ENV = "MOTIONSCRIBE_SHARED_DATA"


def shared_data_dir() -> Path | None:
    """The real data folder: $MOTIONSCRIBE_SHARED_DATA, else ../shared/data from the repo root."""
    configured = os.environ.get(SHARED_DATA_ENV)
    path = Path(configured) if configured else REPO_ROOT.parent / "shared" / "data"
    return path if path.is_dir() else None


@pytest.fixture(scope="session")
def shared_data() -> Path:
    """Path to ../shared/data. Skips locally when absent; in CI (CI=true) its absence is an error."""
    path = shared_data_dir()
    if path is None:
        if os.environ.get("CI"):
            pytest.fail(f"real data not found: set {SHARED_DATA_ENV} or place ../shared/data")
        pytest.skip(f"real data not found (set {SHARED_DATA_ENV})")
    return path


@pytest.fixture()
def rng() -> np.random.Generator:
    seed = 20261214
    print(f"random seed: {seed}")
    return np.random.default_rng(seed)
