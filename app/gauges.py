"""Gauges read from the database at scrape time: the job queue and the active model.

At the edge (``app.main`` hands it to ``metrics.render``) because it reads two domains; the
metrics module itself stays below every domain, which count their events through it.
"""

from __future__ import annotations

from collections.abc import Iterator
from datetime import UTC

from prometheus_client.core import GaugeMetricFamily, Metric
from prometheus_client.registry import Collector
from sqlalchemy import select
from sqlalchemy.orm import Session, sessionmaker

from app.metrics import PREFIX


class DatabaseGauges(Collector):
    """Gauges read from the database at scrape time: the job queue and the active model."""

    def __init__(self, session_factory: sessionmaker[Session]) -> None:
        self.session_factory = session_factory

    def collect(self) -> Iterator[Metric]:
        from app.db import utcnow
        from app.jobs import queue as job_queue
        from app.training.models import ModelVersion

        depth = GaugeMetricFamily(
            f"{PREFIX}_jobs_queued", "Jobs waiting for a worker, by kind", labels=["kind"]
        )
        oldest = GaugeMetricFamily(
            f"{PREFIX}_job_queue_oldest_age_seconds",
            "Age of the oldest job waiting for a worker (0 when none waits)",
        )
        active = GaugeMetricFamily(
            f"{PREFIX}_active_model_version", "Id of the active model version (0: none yet)"
        )
        with self.session_factory() as session:
            queue = job_queue.queue_of(session).summary(session=session)
            active_id = session.scalar(
                select(ModelVersion.id).where(ModelVersion.is_active.is_(True))
            )
        for kind, n in sorted(queue.queued_by_kind.items()):
            depth.add_metric([kind], n)
        age = 0.0
        if queue.oldest_created_at is not None:
            first = queue.oldest_created_at
            if first.tzinfo is None:  # SQLite hands back naive UTC
                first = first.replace(tzinfo=UTC)
            age = max(0.0, (utcnow() - first).total_seconds())
        oldest.add_metric([], age)
        active.add_metric([], float(active_id or 0))
        yield depth
        yield oldest
        yield active
