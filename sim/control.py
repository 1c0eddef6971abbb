"""Pure pursuit on the selected path (robot frame): the command that steers the robot onto it."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["pure_pursuit", "TURN_IN_PLACE_RAD"]

TURN_IN_PLACE_RAD = math.radians(60.0)
"""A target bearing beyond this turns the robot in place instead of arcing."""


def pure_pursuit(path: np.ndarray, lookahead_m: float, max_speed: float, max_turn: float) -> tuple[float, float]:
    """(v, omega) toward the lookahead point of ``path`` (M, 2), in the current robot frame (x fwd, y left).

    The target is the first point at least ``lookahead_m`` from the robot after the path's closest point
    (or the last point); curvature 2 sin(alpha) / L. The robot slows as the target gets nearer than the
    lookahead (the path's end) and turns in place when it lies more than 60 deg off its heading.
    """
    pts = np.asarray(path, np.float64).reshape(-1, 2)
    if len(pts) == 0:
        return 0.0, 0.0
    d = np.hypot(pts[:, 0], pts[:, 1])
    k0 = int(np.argmin(d))
    beyond = np.flatnonzero(d[k0:] >= lookahead_m)
    tx, ty = pts[k0 + beyond[0]] if len(beyond) else pts[-1]
    dist = math.hypot(tx, ty)
    if dist < 0.05:
        return 0.0, 0.0
    alpha = math.atan2(ty, tx)
    if abs(alpha) > TURN_IN_PLACE_RAD:
        return 0.0, math.copysign(max_turn, alpha)
    v = max_speed * min(1.0, dist / lookahead_m)
    omega = 2.0 * v * math.sin(alpha) / dist
    if abs(omega) > max_turn:
        v *= max_turn / abs(omega)
        omega = math.copysign(max_turn, omega)
    return v, omega
