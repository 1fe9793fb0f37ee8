"""All HTML routers, assembled in one place."""

from __future__ import annotations

from fastapi import APIRouter

from app.routing import GuardedRoute
from app.web import admin, annotate, clips, describe, models, pages, review, segment

web_router = APIRouter(include_in_schema=False, route_class=GuardedRoute)
web_router.include_router(pages.router)
web_router.include_router(annotate.router)
web_router.include_router(clips.router)
web_router.include_router(segment.router)
web_router.include_router(models.router)
web_router.include_router(describe.router)
web_router.include_router(admin.router)
web_router.include_router(review.router)
