"""Dataset statistics (admin)."""

from __future__ import annotations

from fastapi import APIRouter
from fastapi.responses import JSONResponse

from app.auth import AdminUser
from app.deps import SessionDep
from app.routing import GuardedRoute
from app.stats import service as stats_service
from app.stats.schemas import StatsPublic

router = APIRouter(route_class=GuardedRoute)


@router.get("/stats", response_model=StatsPublic)
def read_stats(session: SessionDep, _admin: AdminUser) -> JSONResponse:
    """Counts, vocabulary, sentence lengths, agreement between annotators, and outliers
    (large datasets: counts now, the rest as of the worker's latest snapshot)."""
    # Already JSON-ready and checked when made (see stats_service.read_stats).
    return JSONResponse(stats_service.read_stats(session=session))
