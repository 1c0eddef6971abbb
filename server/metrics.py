"""Prometheus metrics (prometheus-client), one registry per app: requests, latencies, plan stages, load.

    canonnav_http_requests_total{method, route, status}      counter
    canonnav_http_request_duration_seconds{route}             histogram, whole request
    canonnav_http_requests_in_flight                          gauge
    canonnav_plan_stage_seconds{stage}                        histogram, from Plan.timings_ms (denoise_0..9
                                                              summed as "denoise") plus queue_wait, decode
    canonnav_plans_running / canonnav_plans_queued            gauges, read from the limiter
    canonnav_model_info{name, manifest_sha256, trained}       gauge = 1
"""

from __future__ import annotations

import re
import time
from collections.abc import Mapping

from prometheus_client import CONTENT_TYPE_LATEST, CollectorRegistry, Counter, Gauge, Histogram, generate_latest
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from .concurrency import PlanLimiter

__all__ = ["Metrics", "MetricsMiddleware"]

REQUEST_BUCKETS = (0.005, 0.01, 0.025, 0.05, 0.075, 0.1, 0.15, 0.2, 0.3, 0.5, 0.75, 1.0, 2.5, 5.0, 10.0)
STAGE_BUCKETS = (0.0005, 0.001, 0.0025, 0.005, 0.01, 0.025, 0.05, 0.1, 0.25, 0.5, 1.0, 2.5)
DENOISE_STEP = re.compile(r"denoise_\d+$")
METHODS = frozenset({"GET", "HEAD", "POST", "PUT", "PATCH", "DELETE", "OPTIONS"})


class Metrics:
    """The service's metric families, registered in a private registry (several apps per process are fine)."""

    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        r = self.registry
        self.requests = Counter("canonnav_http_requests", "HTTP requests by method, route and status",
                                ["method", "route", "status"], registry=r)
        self.duration = Histogram("canonnav_http_request_duration_seconds", "HTTP request latency, seconds",
                                  ["route"], buckets=REQUEST_BUCKETS, registry=r)
        self.in_flight = Gauge("canonnav_http_requests_in_flight", "HTTP requests being handled", registry=r)
        self.stages = Histogram("canonnav_plan_stage_seconds", "plan latency per stage, seconds",
                                ["stage"], buckets=STAGE_BUCKETS, registry=r)
        self.plans_running = Gauge("canonnav_plans_running", "plans executing now", registry=r)
        self.plans_queued = Gauge("canonnav_plans_queued", "plan requests waiting for a slot", registry=r)
        self.plans_abandoned = Gauge("canonnav_plans_abandoned", "queued requests dropped because their client "
                                     "went away (total since start)", registry=r)
        self.plans_rejected = Gauge("canonnav_plans_rejected", "requests refused with 503: no room in K + queue "
                                    "(total since start)", registry=r)
        self.model = Gauge("canonnav_model_info", "the loaded model", ["name", "manifest_sha256", "trained"],
                           registry=r)

    def bind(self, limiter: PlanLimiter, name: str, manifest_sha256: str, trained: bool) -> None:
        """Read the load gauges from ``limiter`` and publish the model's identity."""
        self.plans_running.set_function(lambda: limiter.running)
        self.plans_queued.set_function(lambda: limiter.queued)
        self.plans_abandoned.set_function(lambda: limiter.abandoned)
        self.plans_rejected.set_function(lambda: limiter.rejected)
        self.model.labels(name, manifest_sha256, str(trained).lower()).set(1)

    def observe_plan(self, timings_ms: Mapping[str, float], queue_wait_s: float, decode_s: float) -> None:
        """One plan's per-stage latencies (``Plan.timings_ms``) plus its queue wait and image decode."""
        denoise = 0.0
        for stage, ms in timings_ms.items():
            if DENOISE_STEP.match(stage):
                denoise += ms
            elif stage != "denoise_all":
                self.stages.labels(stage).observe(ms / 1e3)
        self.stages.labels("denoise").observe(denoise / 1e3)
        self.stages.labels("queue_wait").observe(queue_wait_s)
        self.stages.labels("decode").observe(decode_s)

    def render(self) -> tuple[bytes, str]:
        """Prometheus text exposition and its content type."""
        return generate_latest(self.registry), CONTENT_TYPE_LATEST


def _route_label(scope: Scope) -> str:
    """The matched route's path template; unknown paths share one label (bounded cardinality)."""
    route = scope.get("route")
    path = getattr(route, "path", None)
    if isinstance(path, str):
        return path
    app = scope.get("app")
    known = {getattr(r, "path", None) for r in getattr(app, "routes", ())}
    return scope.get("path", "") if scope.get("path") in known else "other"


class MetricsMiddleware:
    """Outermost ASGI middleware: counts every response by status, times it, tracks requests in flight."""

    def __init__(self, app: ASGIApp, metrics: Metrics) -> None:
        self.app, self.metrics = app, metrics

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        status = {"code": 500}

        async def send_status(message: Message) -> None:
            if message["type"] == "http.response.start":
                status["code"] = message["status"]
            await send(message)

        start = time.perf_counter()
        self.metrics.in_flight.inc()
        try:
            await self.app(scope, receive, send_status)
        finally:
            self.metrics.in_flight.dec()
            route = _route_label(scope)
            method = scope.get("method", "") if scope.get("method") in METHODS else "other"
            self.metrics.requests.labels(method, route, str(status["code"])).inc()
            self.metrics.duration.labels(route).observe(time.perf_counter() - start)
