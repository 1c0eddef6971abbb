"""The FastAPI app and its lifespan (the planner is loaded, verified and warmed up once), and ``serve``.

    from canonnav.server.app import create_app, serve
    app = create_app(Settings(max_concurrency=2))      # ASGI app; the lifespan loads the model
    serve(Settings(port=8000))                          # uvicorn; returns the exit status

``serve`` binds the socket, then loads and verifies the model, and only then starts uvicorn: an address that
cannot be bound (in use, not ours, unknown host), a model directory that is missing or corrupted, or an
unavailable execution provider is one ``canonnav: error: ...`` line and status 2, never a half-alive server.
"""

from __future__ import annotations

import ipaddress
import logging
import signal
import socket
import sys
import threading
import warnings
from collections.abc import AsyncIterator, Iterator
from contextlib import asynccontextmanager, contextmanager
from typing import TYPE_CHECKING

from fastapi import FastAPI

from canonnav.runtime import ModelError, Planner, ProviderFallbackWarning, UntrainedModelWarning, __version__

from . import navdp, routes
from .apidocs import install_api_docs
from .concurrency import PlanLimiter
from .errors import ErrorResponse, install_error_handlers
from .metrics import Metrics, MetricsMiddleware
from .middleware import (
    OPEN_PATHS,
    AuthMiddleware,
    BodyLimitMiddleware,
    HeadMiddleware,
    NoSniffMiddleware,
    ShutdownMiddleware,
    TrustedHostMiddleware,
)
from .page import PAGE_PATHS, install_page
from .protocol import header_deadline_protocol
from .service import Service
from .settings import Settings

if TYPE_CHECKING:
    import uvicorn

__all__ = ["create_app", "serve"]

log = logging.getLogger(__name__)


def load_planner(settings: Settings) -> Planner:
    """Planner.load (verifies every sha256, warms up); an untrained model's or a provider fallback's warning
    becomes one log line."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", UntrainedModelWarning)
        warnings.simplefilter("always", ProviderFallbackWarning)
        planner = Planner.load(settings.model_dir, providers=settings.providers, threads=settings.threads,
                               provider_options=settings.provider_options, sampler=settings.sampler,
                               strict_providers=settings.strict_providers,
                               min_view_fraction=settings.min_view_fraction, scheduler=settings.scheduler,
                               steps=settings.steps, eta=settings.eta)
    for w in caught:
        log.warning("%s", w.message)
    pinned = settings.expected_manifest_sha256
    if pinned is not None and planner.manifest.sha256 != pinned:
        raise ModelError(f"model {planner.manifest.name!r}: manifest sha256 {planner.manifest.sha256} is not the "
                         f"pinned {pinned} (CANONNAV_EXPECTED_MANIFEST_SHA256)")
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
        log.error("cannot load the model: %s", exc)
        raise
    limiter = PlanLimiter(settings.max_concurrency, settings.max_queue, settings.retry_after_s)
    metrics: Metrics = app.state.metrics
    metrics.bind(limiter, planner.manifest.name, planner.manifest.sha256, planner.trained)
    app.state.navdp = navdp.NavdpState()
    service = Service(settings=settings, planner=planner, limiter=limiter, metrics=metrics, ready=True)
    app.state.service = service
    log.info("model %s (%s) ready on %s; %d plan slot(s), queue %d%s", planner.manifest.name,
             planner.manifest.sha256[:12], ",".join(planner.providers), limiter.max_running, limiter.max_queued,
             f"; serving {app.state.url}" if app.state.url else "")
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
                              "(/v1/plan) and a NavDP-compatible adapter. Errors are {error, detail, field, "
                              "fields}.")
    app.state.settings, app.state.preloaded_planner = settings, planner
    app.state.url, app.state.service, app.state.navdp = None, None, None  # url: set by serve
    app.state.metrics = Metrics()
    install_error_handlers(app)
    app.include_router(routes.router)
    app.include_router(navdp.router)
    install_api_docs(app)
    install_page(app)  # the camera-setup page at /ui/
    # Added innermost first: metrics sees every response (400, 401, 408 and 413 included); the host check and
    # auth run before the body is read; HEAD is a GET without the body on every path, errors included.
    app.add_middleware(BodyLimitMiddleware, max_bytes=settings.max_upload_bytes, timeout_s=settings.body_timeout_s)
    if settings.api_token is not None:
        app.add_middleware(AuthMiddleware, token=settings.api_token.get_secret_value(),
                           open_paths=OPEN_PATHS | PAGE_PATHS)  # the page needs none; its API calls do
    document_deployment(app, settings)
    app.add_middleware(TrustedHostMiddleware, allowed=trusted_hosts(settings))
    app.add_middleware(HeadMiddleware)
    app.add_middleware(NoSniffMiddleware)
    app.add_middleware(MetricsMiddleware, metrics=app.state.metrics)
    app.add_middleware(ShutdownMiddleware, state=app.state)  # outermost: the graceful shutdown's cut-off
    return app


def document_deployment(app: FastAPI, settings: Settings) -> None:
    """The OpenAPI schema of this deployment, not only of the code: the NavDP ``batch_size`` bound these settings
    allow, and with a token an HTTP bearer security scheme on every operation but the open ones (``/healthz``),
    each of which then documents its 401."""
    plain = app.openapi

    def openapi() -> dict:
        if app.openapi_schema is not None:
            return app.openapi_schema
        schema = plain()
        batch = schema.get("components", {}).get("schemas", {}).get("NavdpReset", {}).get("properties", {})
        if "batch_size" in batch:
            batch["batch_size"]["maximum"] = settings.navdp_max_batch
        if settings.api_token is None:
            app.openapi_schema = schema
            return schema
        schema.setdefault("components", {}).setdefault("securitySchemes", {})["bearer"] = {
            "type": "http", "scheme": "bearer", "description": "CANONNAV_API_TOKEN"}
        unauthorized = {"description": "missing or wrong bearer token",
                        "content": {"application/json": {"schema": {"$ref": "#/components/schemas/ErrorResponse"}}}}
        for path, operations in schema.get("paths", {}).items():
            if path in OPEN_PATHS:
                continue
            for operation in operations.values():
                operation["security"] = [{"bearer": []}]
                operation.setdefault("responses", {}).setdefault("401", unauthorized)
        schema["components"].setdefault("schemas", {}).setdefault(
            "ErrorResponse", ErrorResponse.model_json_schema(ref_template="#/components/schemas/{model}"))
        app.openapi_schema = schema
        return schema

    app.openapi = openapi  # type: ignore[method-assign]


def trusted_hosts(settings: Settings) -> list[str]:
    """The allow-list of the trusted-host check: the setting plus the bind address when it names one host."""
    hosts = list(settings.trusted_hosts)
    if settings.host not in ("0.0.0.0", "::", "") and settings.host.lower() not in hosts:
        hosts.append(settings.host.lower())
    return hosts


def is_loopback(host: str) -> bool:
    """Whether a bind address only accepts connections from this machine."""
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host.lower() == "localhost"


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


def bind_socket(host: str, port: int) -> socket.socket:
    """The listening address, bound before uvicorn starts (as uvicorn's own ``Config.bind_socket``: IPv6 when
    the host has a colon, SO_REUSEADDR); raises OSError (in use, not ours, unknown host)."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM, socket.IPPROTO_TCP)
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
    except BaseException:
        sock.close()
        raise
    return sock


def _error(message: str) -> int:
    print(f"canonnav: error: {message}", file=sys.stderr)
    return 2


def serve(settings: Settings) -> int:
    """Bind, load the model, run uvicorn until interrupted (SIGINT, SIGTERM: graceful shutdown, status 0);
    returns the exit status. 2, after one ``canonnav: error: ...`` line: the address cannot be bound or the
    model cannot be loaded (the cheap check first, so a port in use does not wait for the warm-up)."""
    logging.getLogger("canonnav").setLevel(settings.log_level.upper())
    if settings.api_token is None and not is_loopback(settings.host):  # TorchServe's rule: a token unless opted out
        if not settings.allow_no_token:
            return _error(f"serving {settings.host} (not loopback) needs a token: set CANONNAV_API_TOKEN, or "
                          f"CANONNAV_ALLOW_NO_TOKEN=true (--no-token) to serve it unauthenticated")
        log.warning("serving %s without a token (CANONNAV_ALLOW_NO_TOKEN): anyone who can reach this address "
                    "can plan and change NavDP state", settings.host)
    try:
        sock = bind_socket(settings.host, settings.port)
    except OSError as exc:
        return _error(f"cannot serve on {settings.host}:{settings.port}: {exc.strerror or exc}")
    with sock:
        try:
            planner = load_planner(settings)
        except (ModelError, ValueError, OSError) as exc:
            return _error(str(exc))
        return _run_uvicorn(create_app(settings, planner=planner), sock)


class _ShutdownCancelNotAnError(logging.Filter):
    """uvicorn logs cancelling the requests left at the end of a graceful shutdown at ERROR; the service answers
    them 503 (``ShutdownMiddleware``): an expected end, logged as a WARNING."""

    def filter(self, record: logging.LogRecord) -> bool:
        if record.levelno == logging.ERROR and str(record.msg).startswith("Cancel %s running task"):
            record.levelno, record.levelname = logging.WARNING, "WARNING"
        return True


def _run_uvicorn(app: FastAPI, sock: socket.socket) -> int:
    """uvicorn on the bound socket (the app's planner already loaded); the exit status."""
    import uvicorn

    settings: Settings = app.state.settings
    host, port = sock.getsockname()[:2]  # port 0: the one the system chose
    app.state.url = f"http://[{host}]:{port}" if ":" in host else f"http://{host}:{port}"
    config = uvicorn.Config(app, host=settings.host, port=port, log_level=settings.log_level,
                            access_log=settings.access_log, lifespan="on",
                            timeout_graceful_shutdown=settings.shutdown_timeout_s,
                            http=header_deadline_protocol(settings.header_timeout_s, settings.max_open_connections),
                            limit_concurrency=settings.max_connections, timeout_keep_alive=settings.keep_alive_s)
    server = _uvicorn_server(config)
    uvicorn_log = logging.getLogger("uvicorn.error")
    if not any(isinstance(f, _ShutdownCancelNotAnError) for f in uvicorn_log.filters):
        uvicorn_log.addFilter(_ShutdownCancelNotAnError())
    app.state.uvicorn_server = server  # set should_exit to stop it from another thread (tests, embedding)
    try:
        server.run(sockets=[sock])
    except KeyboardInterrupt:  # a Ctrl-C before uvicorn took the signals over
        return 0
    except (SystemExit, OSError):  # uvicorn's startup failed after all (it logged why)
        return _error(f"cannot serve on {app.state.url} (see the log above)")
    return 0
