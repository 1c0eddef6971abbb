"""Pure pursuit on the selected path (robot frame): the command that steers the robot onto it."""

from __future__ import annotations

import math

import numpy as np

__all__ = ["pure_pursuit", "lookahead_point", "TURN_IN_PLACE_RAD", "CHORD_TOLERANCE_M", "MIN_LOOKAHEAD_M"]

TURN_IN_PLACE_RAD = math.radians(40.0)
"""A target bearing beyond this turns the robot in place instead of arcing."""
CHORD_TOLERANCE_M = 0.05
"""The lookahead point is pulled in until the straight line to it stays this close to the path: on a
bend the robot does not cut the corner (where an obstacle usually is)."""
MIN_LOOKAHEAD_M = 0.3
"""...but not nearer than this (unless the path ends nearer): a target at the robot's feet stalls it."""


def _deviation(pts: np.ndarray, target: np.ndarray) -> float:
    """Largest distance of ``pts`` (K, 2) from the segment origin -> ``target``."""
    if len(pts) == 0:
        return 0.0
    length2 = float(target @ target)
    t = np.clip(pts @ target / max(length2, 1e-12), 0.0, 1.0)
    return float(np.max(np.hypot(*(pts - t[:, None] * target).T)))


def lookahead_point(path: np.ndarray, lookahead_m: float) -> np.ndarray:
    """The target on ``path`` (M, 2): the first point ``lookahead_m`` away after the closest one, pulled
    back along the path (not nearer than ``MIN_LOOKAHEAD_M``) while the chord to it strays more than
    ``CHORD_TOLERANCE_M`` from the path."""
    d = np.hypot(path[:, 0], path[:, 1])
    ahead = path[int(np.argmin(d)):]
    r = np.hypot(ahead[:, 0], ahead[:, 1])
    far, near = np.flatnonzero(r >= lookahead_m), np.flatnonzero(r >= MIN_LOOKAHEAD_M)
    j = int(far[0]) if len(far) else len(ahead) - 1
    j_min = int(near[0]) if len(near) else j
    while j > j_min and _deviation(ahead[:j], ahead[j]) > CHORD_TOLERANCE_M:
        j -= 1
    return ahead[j]


def pure_pursuit(path: np.ndarray, lookahead_m: float, max_speed: float, max_turn: float) -> tuple[float, float]:
    """(v, omega) toward the lookahead point of ``path`` (M, 2), in the current robot frame (x fwd, y left).

    Curvature 2 sin(alpha) / L toward the target at bearing alpha and distance L. The speed drops in
    sharp turns (cos^2 alpha, at least a quarter) and as the target gets nearer than the lookahead (bends,
    the path's end); beyond 40 deg off the heading the robot turns in place.
    """
    pts = np.asarray(path, np.float64).reshape(-1, 2)
    if len(pts) == 0:
        return 0.0, 0.0
    tx, ty = lookahead_point(pts, lookahead_m)
    dist = math.hypot(tx, ty)
    if dist < 0.05:
        return 0.0, 0.0
    alpha = math.atan2(ty, tx)
    if abs(alpha) > TURN_IN_PLACE_RAD:
        return 0.0, math.copysign(max_turn, alpha)
    v = max_speed * min(1.0, dist / lookahead_m) * max(0.25, math.cos(alpha) ** 2)
    omega = 2.0 * v * math.sin(alpha) / dist
    if abs(omega) > max_turn:
        v *= max_turn / abs(omega)
        omega = math.copysign(max_turn, omega)
    return v, omega
