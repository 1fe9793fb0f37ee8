"""create_app(): the FastAPI application, its routers, error handlers and static files."""

from __future__ import annotations

import logging
import os
import secrets
import threading
import weakref
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI, Request, Response
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse

from app import __version__, metrics
from app.api.docs import install_docs
from app.api.main import api_router
from app.api.openapi import install_openapi
from app.config import Settings, get_settings
from app.db import make_engine, make_session_factory
from app.errors import AppError
from app.gauges import DatabaseGauges
from app.health import Health, check_health
from app.jobs import queue as job_queue
from app.middleware import HttpEdge
from app.migrate import head_revisions, upgrade
from app.ratelimit import DescribeBudget, make_limiter
from app.readiness import check_readiness
from app.resources import resource_path
from app.routing import GuardedRoute

log = logging.getLogger(__name__)
STATIC_DIR = resource_path("static")


def _warm(app: FastAPI) -> None:
    from app.training.versions import load_active_model

    try:
        with app.state.session_factory() as session:
            load_active_model(session=session, models_dir=app.state.settings.models_dir)
    except Exception as e:  # noqa: BLE001 - a broken model is reported when it is used
        log.warning("could not preload the active model: %s", e)


def close_app(app: FastAPI) -> None:
    """Close every database connection pool the app opened (safe to call twice)."""
    for engine in app.state.engines:
        engine.dispose()


def create_app(settings: Settings | None = None, *, migrate: bool = True) -> FastAPI:
    settings = settings or get_settings()
    settings.data_dir.mkdir(parents=True, exist_ok=True)
    settings.media_dir.mkdir(parents=True, exist_ok=True)
    settings.models_dir.mkdir(parents=True, exist_ok=True)
    url = settings.resolved_database_url
    if migrate:
        upgrade(url)
    engine = make_engine(url)

    @asynccontextmanager
    async def lifespan(application: FastAPI) -> AsyncIterator[None]:
        # Load the active model (and compile the scoring kernels) in the background, so the
        # first describe does not pay for it; failures only cost the warm-up.
        threading.Thread(target=_warm, args=(application,), daemon=True, name="warm").start()
        yield
        close_app(application)

    app = FastAPI(
        lifespan=lifespan,
        title="MotionScribe",
        version=__version__,
        description="Crowd-sourced sentences for human motion, and a learner that describes it.",
        docs_url=None,  # served from local files by install_docs (no CDN)
        redoc_url=None,
    )
    # Every route, these of the app's own too, caps its body (app/routing.py).
    app.router.route_class = GuardedRoute
    install_docs(app)
    install_openapi(app)
    app.state.settings = settings
    app.state.engine = engine
    app.state.session_factory = job_queue.bind(
        make_session_factory(engine), job_queue.get_queue(settings.job_queue, url)
    )
    # The limiter's own pool: a request holds its session's connection while it is counted, so
    # on one shared pool a crowd of submissions would leave none free for the count.
    limiter_engine = make_engine(url)
    redis_url = settings.redis_url or None
    app.state.rate_limiter = make_limiter(engine=limiter_engine, redis_url=redis_url)
    # Every pool the app opened, for close_app: a process that makes many apps (the tests, a
    # reloader) would otherwise keep their connections until the server refuses new clients.
    app.state.engines = [engine, limiter_engine]
    app.state.describe_budget = DescribeBudget(
        slots=settings.describe_concurrency, max_bytes=settings.describe_budget_bytes
    )
    app.state.database_threads = weakref.WeakKeyDictionary()  # per event loop (app/routing.py)

    @app.exception_handler(AppError)
    async def _app_error(_request: Request, exc: AppError) -> JSONResponse:
        # One error body shape for every domain error: {"detail": "..."}.
        # Some carry headers (RateLimited: Retry-After).
        headers = getattr(exc, "headers", None)
        content: dict[str, object] = {"detail": str(exc)}
        if getattr(exc, "problems", None):  # each problem on its own, for forms to list
            content["problems"] = exc.problems  # type: ignore[attr-defined]
        return JSONResponse(status_code=exc.status_code, content=content, headers=headers)

    @app.exception_handler(RequestValidationError)
    async def _request_invalid(_request: Request, exc: RequestValidationError) -> JSONResponse:
        # The same {"detail": "..."} shape for malformed requests, naming each bad field.
        problems = []
        for error in exc.errors():
            where = ".".join(str(part) for part in error.get("loc", ()) if part != "body")
            problems.append(f"{where}: {error.get('msg', 'invalid')}" if where else error["msg"])
        return JSONResponse(status_code=422, content={"detail": "; ".join(problems)})

    @app.get(
        "/healthz",
        tags=["health"],
        responses={503: {"model": Health, "description": "The database or the worker is down"}},
    )
    def healthz(response: Response) -> Health:
        """Alive: the database answers and the worker runs (or is external); 503 otherwise."""
        health = check_health(app.state.session_factory, settings.worker_status_file)
        if health.status != "ok":
            response.status_code = 503
        return health

    heads = head_revisions()

    @app.get("/readyz", tags=["health"])
    def readyz() -> JSONResponse:
        """Ready to serve: database, schema at head, templates, embedded worker, active model."""
        from app.web.templating import TEMPLATES_DIR

        checks = check_readiness(
            engine=engine,
            session_factory=app.state.session_factory,
            models_dir=settings.models_dir,
            templates_dir=TEMPLATES_DIR,
            static_dir=STATIC_DIR,
            heads=heads,
        )
        ready = all(c.ok for c in checks)
        return JSONResponse(
            status_code=200 if ready else 503,
            content={
                "status": "ready" if ready else "not ready",
                "version": __version__,
                "checks": {c.name: {"ok": c.ok, "detail": c.detail} for c in checks},
            },
        )

    @app.get("/metrics", include_in_schema=False)
    def read_metrics(request: Request) -> Response:
        """Prometheus text; only with the metrics token, and 404 when none is configured."""
        token = settings.metrics_token
        if not token:
            return JSONResponse(status_code=404, content={"detail": "Not Found"})
        scheme, _, sent = request.headers.get("authorization", "").partition(" ")
        if scheme.lower() != "bearer" or not secrets.compare_digest(sent.strip(), token):
            return JSONResponse(
                status_code=401,
                content={"detail": "send Authorization: Bearer <MOTIONSCRIBE_METRICS_TOKEN>"},
                headers={"WWW-Authenticate": "Bearer"},
            )
        gauges = DatabaseGauges(app.state.session_factory)
        return Response(metrics.render(gauges), media_type=metrics.CONTENT_TYPE)

    app.include_router(api_router, prefix="/api/v1")
    from app.web.context import install_page_errors
    from app.web.main import web_router

    app.include_router(web_router)
    install_page_errors(app)
    from fastapi.staticfiles import StaticFiles

    # check_dir: a package installed without its static files fails here, not with 404s later.
    app.mount("/static", StaticFiles(directory=STATIC_DIR), name="static")
    # The only middleware of ours: the access line and the request metrics see every
    # response, errors and refused bodies too, and every response gets the security headers.
    # (Bodies are capped, and read only after the sender is checked, by GuardedRoute.)
    app.add_middleware(HttpEdge, allowed_hosts=settings.allowed_host_names)
    return app


def create_web_process_app() -> FastAPI:
    """The app of one of ``serve --workers N``'s web processes.

    They are spawned, not forked: only the environment comes from ``serve``, which has already
    run the migrations, named the metrics directory and started the one worker. So each process
    sets up its logging and metrics files from the environment, and ``/readyz`` reads the
    worker's state from its supervisor's status file, as ``/healthz`` does.
    """
    from app import readiness
    from app.health import read_worker_status
    from app.logs import LOG_FORMAT_ENV, LOG_LEVEL_ENV, configure_logging

    level = os.environ.get(LOG_LEVEL_ENV, "INFO").upper()
    configure_logging(
        logging.getLevelNamesMapping().get(level, logging.INFO),
        os.environ.get(LOG_FORMAT_ENV, "text"),
    )
    directory = metrics.multiprocess_dir()
    if directory is not None:
        metrics.use_multiprocess_dir(directory)
    settings = get_settings()
    if settings.worker_status_file:
        status_file = Path(settings.worker_status_file)

        def worker_problem() -> str | None:
            state = read_worker_status(status_file)["state"]
            return None if state == "ok" else f"the worker is {state}"

        readiness.watch_embedded_worker(worker_problem)
    return create_app(settings, migrate=False)
