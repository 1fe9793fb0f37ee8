"""All JSON routers, assembled in one place."""

from fastapi import APIRouter

from app.api.routes import (
    annotations,
    auth,
    boundaries,
    clips,
    describe,
    export,
    gold,
    guidance,
    imports,
    models,
    pairing,
    progress,
    segments,
    stats,
    task_strategy,
    tasks,
    training,
    users,
)
from app.routing import GuardedRoute

api_router = APIRouter(route_class=GuardedRoute)
# Routes are matched in order, one by one: the annotators' (the crowd, most of the traffic) come
# first. No two routers share a path, so the order changes nothing else.
api_router.include_router(annotations.router, tags=["annotations"])
api_router.include_router(tasks.router, tags=["tasks"])
api_router.include_router(auth.router, tags=["auth"])
api_router.include_router(users.router, tags=["users"])
api_router.include_router(clips.router, tags=["clips"])
api_router.include_router(segments.router, tags=["segments"])
api_router.include_router(training.router, tags=["training"])
api_router.include_router(models.router, tags=["models"])
api_router.include_router(describe.router, tags=["describe"])
api_router.include_router(export.router, tags=["export"])
api_router.include_router(stats.router, tags=["stats"])
api_router.include_router(progress.router, tags=["progress"])
api_router.include_router(boundaries.router, tags=["segments"])
api_router.include_router(pairing.router, tags=["segments"])
api_router.include_router(guidance.router, tags=["annotations"])
api_router.include_router(task_strategy.router, tags=["tasks"])
api_router.include_router(gold.router, tags=["gold"])
api_router.include_router(imports.router, tags=["import"])
