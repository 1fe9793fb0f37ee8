"""Dataset statistics (admin)."""

from __future__ import annotations

from fastapi import APIRouter

from app.api.deps import AdminUser, SessionDep
from app.stats import service as stats_service
from app.stats.schemas import StatsPublic

router = APIRouter()


@router.get("/stats", response_model=StatsPublic)
def read_stats(session: SessionDep, _admin: AdminUser) -> StatsPublic:
    """Counts, vocabulary, sentence lengths, agreement between annotators, and outliers."""
    stats = stats_service.dataset_stats(session=session)
    return StatsPublic.model_validate(stats)
