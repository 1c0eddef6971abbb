"""The FastAPI app and its lifespan (the planner is loaded, verified and warmed up once), and ``serve``.

    from canonnav.server.app import create_app, serve
    app = create_app(Settings(max_concurrency=2))      # ASGI app; the lifespan loads the model
    serve(Settings(port=8000))                          # uvicorn; returns the exit status

A model directory that is missing or corrupted makes the lifespan fail, and ``serve`` exit with one
``canonnav: error: ...`` line and status 2 instead of a half-alive server.
"""

from __future__ import annotations

import logging
import signal
import sys
import threading
import warnings
from collections.abc import AsyncIterator, Iterator
from contextlib import asynccontextmanager, contextmanager
from typing import TYPE_CHECKING

from fastapi import FastAPI

from canonnav.runtime import ModelError, Planner, UntrainedModelWarning, __version__

from . import navdp, routes
from .apidocs import install_api_docs
from .concurrency import PlanLimiter
from .errors import install_error_handlers
from .metrics import Metrics, MetricsMiddleware
from .middleware import AuthMiddleware, BodyLimitMiddleware
from .service import Service
from .settings import Settings

if TYPE_CHECKING:
    import uvicorn

__all__ = ["create_app", "serve"]

log = logging.getLogger(__name__)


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
    metrics.bind(limiter, planner.manifest.name, planner.manifest.sha256, planner.trained)
    app.state.navdp = navdp.NavdpState()
    service = Service(settings=settings, planner=planner, limiter=limiter, metrics=metrics, ready=True)
    app.state.service = service
    log.info("model %s (%s) ready on %s; %d plan slot(s), queue %d", planner.manifest.name,
             planner.manifest.sha256[:12], ",".join(planner.providers), limiter.max_running, limiter.max_queued)
    try:
        yield
    finally:
        service.ready = False


def create_app(settings: Settings | None = None, planner: Planner | None = None) -> FastAPI:
    """The ASGI app. ``settings`` default to the environment; ``planner``: skip loading (tests, embedding)."""
    settings = settings or Settings()
    app = FastAPI(title="CanonNav Edge planning service", version=__version__, lifespan=lifespan,
                  docs_url=None, redoc_url=None,  # install_api_docs serves both without a CDN
                  description="Monocular-RGB diffusion navigation planner over HTTP: the native API "
                              "(/v1/plan) and a NavDP-compatible adapter. Errors are {error, detail, field}.")
    app.state.settings, app.state.preloaded_planner = settings, planner
    app.state.startup_error, app.state.service, app.state.navdp = None, None, None
    app.state.metrics = Metrics()
    install_error_handlers(app)
    app.include_router(routes.router)
    app.include_router(navdp.router)
    install_api_docs(app)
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


def _uvicorn_server(config: uvicorn.Config) -> uvicorn.Server:
    """uvicorn's Server, except that SIGINT / SIGTERM end in the graceful shutdown and nothing more: uvicorn
    re-raises the signal afterwards, which exits 143 on SIGTERM and logs a KeyboardInterrupt traceback on Ctrl-C."""
    import uvicorn

    class StopOnSignal(uvicorn.Server):
        @contextmanager
        def capture_signals(self) -> Iterator[None]:
            if threading.current_thread() is not threading.main_thread():
                yield
                return
            previous = {sig: signal.signal(sig, self.handle_exit) for sig in (signal.SIGINT, signal.SIGTERM)}
            try:
                yield
            finally:
                for sig, handler in previous.items():
                    signal.signal(sig, handler)

    return StopOnSignal(config)


def serve(settings: Settings) -> int:
    """Run uvicorn until interrupted (SIGINT, SIGTERM: graceful shutdown, status 0); returns the exit status
    (2: the model could not be loaded)."""
    import uvicorn

    logging.getLogger("canonnav").setLevel(settings.log_level.upper())
    app = create_app(settings)
    config = uvicorn.Config(app, host=settings.host, port=settings.port, log_level=settings.log_level,
                            access_log=settings.access_log, lifespan="on", timeout_graceful_shutdown=10)
    logging.getLogger("uvicorn.error").addFilter(_QuietStartupFailure(app))
    server = _uvicorn_server(config)
    try:
        server.run()
    except KeyboardInterrupt:  # a Ctrl-C before uvicorn took the signals over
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
