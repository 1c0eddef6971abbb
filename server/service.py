"""The state one app shares across requests: settings, the planner (loaded once), limiter, metrics."""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
from fastapi import Request

from canonnav.runtime import Camera, Plan, Planner

from .concurrency import PlanLimiter
from .errors import ApiError
from .metrics import Metrics
from .settings import Settings

if TYPE_CHECKING:
    from .navdp import NavdpSession

__all__ = ["RUNTIME_FIELDS", "Service", "get_service", "plan_or_422", "runtime_field"]

RUNTIME_FIELDS = {"goal_xy": "goal_x", "image_size": "image", "image": "image", "previous_path": "previous_path",
                  "dist": "dist", **{k: k for k in ("fx", "fy", "cx", "cy", "pitch_deg", "height_m")}}
"""Runtime ValueError messages start with the argument name: the request field each one maps to."""


@dataclass
class Service:
    """Everything the routes need; built in the app lifespan."""

    settings: Settings
    planner: Planner
    limiter: PlanLimiter
    metrics: Metrics
    ready: bool = False
    navdp: NavdpSession | None = None  # set by /navigator_reset

    def model_block(self) -> dict[str, Any]:
        """``{name, schema_version, manifest_sha256, trained}`` of the loaded model."""
        m = self.planner.manifest
        return {"name": m["name"], "schema_version": m["schema_version"], "manifest_sha256": m.sha256,
                "trained": self.planner.trained}

    def warning(self, camera: Camera | None = None) -> str | None:
        """Untrained model and/or a camera below the model's height range (``Planner.range_warning``)."""
        parts = []
        if not self.planner.trained:
            parts.append(f"model {self.planner.manifest['name']!r} is untrained (manifest trained: false): "
                         "its plans are not meaningful")
        if camera is not None and (why := self.planner.range_warning(camera)) is not None:
            parts.append(why)
        return "; ".join(parts) or None


def get_service(request: Request) -> Service:
    """FastAPI dependency: the app's Service (503 while the lifespan has not finished loading)."""
    service = getattr(request.app.state, "service", None)
    if service is None or not service.ready:
        raise ApiError(503, "not_ready", "the planner is not loaded yet", headers={"Retry-After": "1"})
    return service


def runtime_field(exc: ValueError) -> str | None:
    """The request field a runtime ValueError names (its first word), or None when it names none."""
    return RUNTIME_FIELDS.get(str(exc).split(" ", 1)[0])


def plan_or_422(planner: Planner, *args: Any, **kwargs: Any) -> Plan:
    """``planner.plan``; a ValueError or OpenCV error about the input becomes 422, and so does a plan
    whose numbers are not finite (an input far outside what the network was built for)."""
    try:
        plan = planner.plan(*args, **kwargs)
    except ValueError as exc:  # the input checks name a field; anything deeper means an unplannable input
        field = runtime_field(exc)
        raise ApiError(422, "invalid_field" if field else "unplannable", str(exc), field) from None
    except cv2.error as exc:
        raise ApiError(422, "unplannable", f"OpenCV rejected the camera or image: {exc.msg}") from None
    arrays = (plan.path, plan.candidates, plan.traversability, plan.scores, plan.reach_points,
              plan.sor_mean, plan.sor_std, plan.s_goal, plan.s_disp, plan.s_temp)
    if not all(np.isfinite(a).all() for a in arrays):
        raise ApiError(422, "unplannable", "the planner produced non-finite values for this input")
    return plan
