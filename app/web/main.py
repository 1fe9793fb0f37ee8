"""All HTML routers, assembled in one place."""

from __future__ import annotations

from fastapi import APIRouter

from app.web import pages

web_router = APIRouter(include_in_schema=False)
web_router.include_router(pages.router)
