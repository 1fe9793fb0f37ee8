"""Snapshots of the dataset statistics, for datasets too large to compute them per request."""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON
from sqlalchemy.orm import Mapped, mapped_column

from app.db import Base, utcnow


class StatsSnapshot(Base):
    """``GET /stats`` as the worker last computed it (``payload``: the StatsPublic JSON)."""

    __tablename__ = "stats_snapshots"

    id: Mapped[int] = mapped_column(primary_key=True)
    computed_at: Mapped[datetime] = mapped_column(default=utcnow)
    seconds: Mapped[float]  # how long the computation took
    n_annotations: Mapped[int]
    payload: Mapped[dict[str, Any]] = mapped_column(JSON)
