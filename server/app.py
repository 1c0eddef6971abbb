"""The FastAPI app and its lifespan (the planner is loaded, verified and warmed up once), and ``serve``.

    from canonnav.server.app import create_app, serve
    app = create_app(Settings(max_concurrency=2))      # ASGI app; the lifespan loads the model
    serve(Settings(port=8000))                          # uvicorn; returns the exit status

A model directory that is missing or corrupted makes the lifespan fail, and ``serve`` exit with one
``canonnav: error: ...`` line and status 2 instead of a half-alive server.
"""

from __future__ import annotations

import logging
import sys
import warnings
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from importlib.metadata import PackageNotFoundError, version

from fastapi import FastAPI

from canonnav.runtime import ModelError, Planner, UntrainedModelWarning

from . import navdp, routes
from .concurrency import PlanLimiter
from .errors import install_error_handlers
from .metrics import Metrics, MetricsMiddleware
from .middleware import AuthMiddleware, BodyLimitMiddleware
from .service import Service
from .settings import Settings

__all__ = ["create_app", "serve"]

log = logging.getLogger(__name__)


def _version() -> str:
    try:
        return version("canonnav-edge")
    except PackageNotFoundError:
        return "0+unknown"


def load_planner(settings: Settings) -> Planner:
    """Planner.load (verifies every sha256, warms up); an untrained model's warning becomes one log line."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", UntrainedModelWarning)
        planner = Planner.load(settings.model_dir, providers=settings.providers, threads=settings.threads)
    for w in caught:
        log.warning("%s", w.message)
    return planner


@asynccontextmanager
async def lifespan(app: FastAPI) -> AsyncIterator[None]:
    """Load the planner once (or take the one handed to create_app), then serve; ``ready`` until shutdown."""
    settings: Settings = app.state.settings
    try:
        planner = app.state.preloaded_planner
        if planner is None:
            planner = load_planner(settings)
    except (ModelError, ValueError, OSError) as exc:
        app.state.startup_error = exc
        log.error("cannot load the model: %s", exc)
        raise
    limiter = PlanLimiter(settings.max_concurrency, settings.max_queue, settings.retry_after_s)
    metrics: Metrics = app.state.metrics
    metrics.bind(limiter, planner.manifest["name"], planner.manifest.sha256, planner.trained)
    service = Service(settings=settings, planner=planner, limiter=limiter, metrics=metrics, ready=True)
    app.state.service = service
    log.info("model %s (%s) ready on %s; %d plan slot(s), queue %d", planner.manifest["name"],
             planner.manifest.sha256[:12], ",".join(planner.providers), limiter.max_running, limiter.max_queued)
    try:
        yield
    finally:
        service.ready = False


def create_app(settings: Settings | None = None, planner: Planner | None = None) -> FastAPI:
    """The ASGI app. ``settings`` default to the environment; ``planner``: skip loading (tests, embedding)."""
    settings = settings or Settings()
    app = FastAPI(title="CanonNav Edge planning service", version=_version(), lifespan=lifespan,
                  description="Monocular-RGB diffusion navigation planner over HTTP: the native API "
                              "(/v1/plan) and a NavDP-compatible adapter. Errors are {error, detail, field}.")
    app.state.settings, app.state.preloaded_planner = settings, planner
    app.state.startup_error, app.state.service = None, None
    app.state.metrics = Metrics()
    install_error_handlers(app)
    app.include_router(routes.router)
    app.include_router(navdp.router)
    # Added innermost first: metrics sees every response (401 and 413 included), auth runs before the body.
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_upload_bytes)
    if settings.api_token is not None and settings.api_token.get_secret_value():
        app.add_middleware(AuthMiddleware, token=settings.api_token.get_secret_value())
    app.add_middleware(MetricsMiddleware, metrics=app.state.metrics)
    return app


class _QuietStartupFailure(logging.Filter):
    """Drop the traceback uvicorn logs for a model error we report in one line ourselves."""

    def __init__(self, app: FastAPI) -> None:
        super().__init__()
        self.app = app

    def filter(self, record: logging.LogRecord) -> bool:
        return self.app.state.startup_error is None or not str(record.msg).startswith("Traceback")


def serve(settings: Settings) -> int:
    """Run uvicorn until interrupted; returns the exit status (2: the model could not be loaded)."""
    import uvicorn

    logging.getLogger("canonnav").setLevel(settings.log_level.upper())
    app = create_app(settings)
    config = uvicorn.Config(app, host=settings.host, port=settings.port, log_level=settings.log_level,
                            access_log=settings.access_log, lifespan="on", timeout_graceful_shutdown=10)
    logging.getLogger("uvicorn.error").addFilter(_QuietStartupFailure(app))
    server = uvicorn.Server(config)
    try:
        server.run()
    except KeyboardInterrupt:  # uvicorn re-raises the Ctrl-C it shut down on gracefully
        return 0
    except SystemExit as exc:  # 3: the lifespan failed; 1: cannot bind
        if app.state.startup_error is None:
            print(f"canonnav: error: cannot serve on {settings.host}:{settings.port} (see the log above)",
                  file=sys.stderr)
            return exc.code if isinstance(exc.code, int) and exc.code else 2
    if app.state.startup_error is not None:
        print(f"canonnav: error: {app.state.startup_error}", file=sys.stderr)
        return 2
    return 0 if server.started else 1
