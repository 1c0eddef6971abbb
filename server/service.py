"""The state one app shares across requests: settings, the planner (loaded once), limiter, metrics; and the
one place a request's plan runs (``plan_or_422``), its runtime errors become 422s and its warnings log lines."""

from __future__ import annotations

import logging
from collections.abc import Awaitable, Callable, Mapping
from dataclasses import dataclass
from typing import Any

import anyio
import cv2
import numpy as np
from fastapi import Request

from canonnav.runtime import Camera, InputError, Plan, Planner

from .concurrency import PlanLimiter
from .errors import ApiError
from .metrics import Metrics
from .settings import Settings

__all__ = ["Service", "client_gone", "get_service", "input_error", "plan_or_422"]

log = logging.getLogger(__name__)


@dataclass
class Service:
    """Everything the routes need; built in the app lifespan."""

    settings: Settings
    planner: Planner
    limiter: PlanLimiter
    metrics: Metrics
    ready: bool = False

    def model_block(self) -> dict[str, Any]:
        """``{name, schema_version, manifest_sha256, trained}`` of the loaded model."""
        m = self.planner.manifest
        return {"name": m.name, "schema_version": m.schema_version, "manifest_sha256": m.sha256,
                "trained": self.planner.trained}

    def warning(self, camera: Camera | None = None, plan: Plan | None = None) -> str | None:
        """Untrained model, a camera below the model's height range (``Planner.range_warning``) and/or a plan made
        from too little of the view or toward a goal out of it (``plan.view_warning``)."""
        parts = []
        if not self.planner.trained:
            parts.append(f"model {self.planner.manifest.name!r} is untrained (manifest trained: false): "
                         "its plans are not meaningful")
        if camera is not None and (why := self.planner.range_warning(camera)) is not None:
            parts.append(why)
        if plan is not None and plan.view_warning is not None:
            parts.append(plan.view_warning)
        return "; ".join(parts) or None

    def request_warning(self, route: str, camera: Camera | None = None, plan: Plan | None = None) -> str | None:
        """``warning(camera, plan)`` for one request, logged once at WARNING when set (the response carries it
        too)."""
        text = self.warning(camera, plan)
        if text is not None:
            log.warning("%s: %s", route, text)
        return text


def client_gone(request: Request) -> Callable[[], Awaitable[bool]]:
    """The ``abandoned`` check of ``PlanLimiter.run`` for this request: has its client disconnected?

    uvicorn pauses reading a connection whose request body is complete, so a client's FIN is only seen once
    reading resumes: the first ``is_disconnected`` resumes it, a short yield lets the loop read the EOF, and
    the second sees it."""

    async def gone() -> bool:
        if await request.is_disconnected():
            return True
        await anyio.sleep(0.01)
        return await request.is_disconnected()

    return gone


def get_service(request: Request) -> Service:
    """FastAPI dependency: the app's Service (503 while the lifespan has not finished loading)."""
    service = getattr(request.app.state, "service", None)
    if service is None or not service.ready:
        raise ApiError(503, "not_ready", "the planner is not loaded yet", headers={"Retry-After": "1"})
    return service


def input_error(exc: ValueError, fields: Mapping[str, str]) -> ApiError:
    """A runtime ValueError as a 422. An :class:`InputError` whose ``field`` (the runtime argument) maps to a
    request field in ``fields`` is ``invalid_field`` naming it; a plain ValueError, or an argument the request
    does not carry, is ``unplannable``. The detail is the runtime's message, prefixed with the request field
    where the two names differ."""
    field = fields.get(exc.field) if isinstance(exc, InputError) else None
    if field is None:
        return ApiError(422, "unplannable", str(exc))
    detail = str(exc) if field == exc.field else f"{field}: {exc}"
    return ApiError(422, "invalid_field", detail, field)


def plan_or_422(planner: Planner, fields: Mapping[str, str], *args: Any, **kwargs: Any) -> Plan:
    """``planner.plan(*args, **kwargs)``; a ValueError or OpenCV error about the input becomes 422 (``fields``
    maps the runtime's argument names to the request's, see ``input_error``), and so does a plan whose
    numbers are not finite (an input far outside what the network was built for)."""
    try:
        plan = planner.plan(*args, warn=False, **kwargs)  # the request reports its warning itself
    except ValueError as exc:
        raise input_error(exc, fields) from None
    except cv2.error as exc:
        raise ApiError(422, "unplannable", f"OpenCV rejected the camera or image: {exc.msg}") from None
    arrays = (plan.path, plan.candidates, plan.traversability, plan.scores, plan.reach_points,
              plan.sor_mean, plan.sor_std, plan.s_goal, plan.s_disp, plan.s_temp)
    if not all(np.isfinite(a).all() for a in arrays):
        raise ApiError(422, "unplannable", "the planner produced non-finite values for this input")
    return plan
