"""The review page (researchers, admins): a queue of sentences with the video at each one's
time, approve and reject from the keyboard, filters, bulk verdicts, agreement flags as a way in.

The page is a shell; static/js/review.js works through the JSON API (``/api/v1/annotations``,
``/api/v1/annotations/{id}/review``, ``/api/v1/annotations/bulk-review``,
``/api/v1/review/summary``), which checks the role again.
"""

from __future__ import annotations

from fastapi import APIRouter, Request
from fastapi.responses import Response

from app.annotation.review import AGREEMENT_FLAGS
from app.auth import ResearcherPage
from app.routing import GuardedRoute
from app.web.context import render

router = APIRouter(include_in_schema=False, route_class=GuardedRoute)

# Reasons a reviewer picks with one click (free text otherwise).
QUICK_REASONS = (
    "does not describe the motion in the clip",
    "describes another moment of the clip",
    "too vague: say what the body does",
    "not an English sentence",
)


@router.get("/review")
def review_page(
    request: Request,
    user: ResearcherPage,
    status: str = "pending",
    annotator: str = "",
    flag: str = "",
) -> Response:
    return render(
        request,
        "review.html",
        user,
        config={
            "status": status if status in {"pending", "approved", "rejected", "all"} else "pending",
            "annotator": annotator,
            "flag": flag if flag in AGREEMENT_FLAGS else "",
            "flags": sorted(AGREEMENT_FLAGS),
            "quick_reasons": list(QUICK_REASONS),
        },
        quick_reasons=QUICK_REASONS,
        flags=sorted(AGREEMENT_FLAGS),
    )
