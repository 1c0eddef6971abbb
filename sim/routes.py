"""Reference paths through a world and their split into subgoals at a fixed interval (paper Sec. 4.1).

A reference path is the expert's path through a chain of random via-points (so it crosses clutter and
passages rather than one open stretch). Splitting at interval d puts subgoals at arc lengths d, 2d, ...;
each subgoal's respawn heading is the path's tangent there.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .expert import Expert, polyline_length, resample_polyline

__all__ = ["Subgoal", "reference_path", "reference_paths", "blocked_fraction", "split_subgoals", "heading_at"]


@dataclass(frozen=True)
class Subgoal:
    """The i-th subgoal of a path split at ``interval_m``: goal (x, y) and the pose to respawn it with."""

    index: int
    interval_m: float
    goal: tuple[float, float]
    start: tuple[float, float, float]  # the previous subgoal (or the path start) with the path's heading
    respawn: tuple[float, float, float]  # the goal with the path's heading there


def heading_at(path: np.ndarray, arc_m: float, ahead_m: float = 0.6) -> float:
    """Direction of travel (rad) along ``path`` (M, 2) at arc length ``arc_m``, over the next ``ahead_m``."""
    pts = np.asarray(path, np.float64)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    lo, hi = min(arc_m, arc[-1] - 1e-6), min(arc_m + ahead_m, arc[-1])
    if hi - lo < 1e-6:
        lo = max(0.0, arc[-1] - ahead_m)
    a = np.array([np.interp(lo, arc, pts[:, 0]), np.interp(lo, arc, pts[:, 1])])
    b = np.array([np.interp(hi, arc, pts[:, 0]), np.interp(hi, arc, pts[:, 1])])
    return math.atan2(b[1] - a[1], b[0] - a[0])


def reference_path(expert: Expert, rng: np.random.Generator, length_m: float, leg_m: tuple[float, float] = (6.0, 14.0),
                   near_m: tuple[float, float] = (0.2, 1.5), tries: int = 200) -> np.ndarray | None:
    """An expert path of exactly ``length_m`` (M, 2) through a chain of random via-points ``leg_m`` apart;
    None if the world is too cramped.

    Via-points lie near obstacles (``near_m`` beyond the expert's hard clearance) and, where one can be
    found, behind an obstacle (the straight line to it is blocked), so the path runs through clutter and
    going straight to a subgoal often fails; each leg keeps within 75 deg of the previous one's
    direction, so the path goes somewhere rather than doubling back.
    """
    start = expert.free_points(rng, 1, 0.3)[0]
    pieces, total, heading = [start[None]], 0.0, None
    for _ in range(tries):
        if total >= length_m:
            break
        end = pieces[-1][-1]
        cand = expert.free_points(rng, 32, near_m[0], near_m[1])
        d = cand - end
        dist = np.hypot(*d.T)
        ok = (dist >= leg_m[0]) & (dist <= leg_m[1])
        if heading is not None:
            ok &= np.cos(np.arctan2(d[:, 1], d[:, 0]) - heading) >= math.cos(math.radians(75))
        if not ok.any():
            continue
        blocked = ok & np.array([_chord_blocked(expert, end, c) for c in cand])
        target = cand[np.flatnonzero(blocked if blocked.any() else ok)[0]]
        leg = expert.plan(end, target)
        if leg is None or polyline_length(leg) < leg_m[0] * 0.8 or polyline_length(leg) > 2.0 * leg_m[1]:
            continue
        pieces.append(leg[1:])
        total += polyline_length(leg)
        heading = math.atan2(target[1] - end[1], target[0] - end[0])
    if total < length_m:
        return None
    path = resample_polyline(np.vstack(pieces), expert.config.spacing_m)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    end = np.array([np.interp(length_m, arc, path[:, 0]), np.interp(length_m, arc, path[:, 1])])
    return np.vstack([path[arc < length_m - 1e-6], end])  # exactly length_m long


def _chord_blocked(expert: Expert, a: np.ndarray, b: np.ndarray) -> bool:
    """Does the robot's disc, moved straight from a to b, overlap an obstacle?"""
    n = max(2, int(np.hypot(*(b - a)) / 0.1))
    t = np.linspace(0.0, 1.0, n)[:, None]
    return bool(np.any(expert.world.distance(a + t * (b - a), cap_m=1.0) < expert.config.robot_radius_m))


def blocked_fraction(expert: Expert, path: np.ndarray, intervals_m: tuple[float, ...]) -> float:
    """Share of the subgoals (over ``intervals_m``) whose straight line from the previous one is blocked."""
    hits = [_chord_blocked(expert, np.array(sg.start[:2]), np.array(sg.goal))
            for d in intervals_m for sg in split_subgoals(path, d)]
    return float(np.mean(hits)) if hits else 0.0


def reference_paths(expert: Expert, n: int, length_m: float, seed: int,
                    intervals_m: tuple[float, ...] | None = None, pool: int = 3) -> list[np.ndarray]:
    """``n`` reference paths (seeded) of ``length_m`` each.

    With ``intervals_m``, ``pool`` x ``n`` candidates are laid and the ``n`` whose subgoals are most often
    hidden behind an obstacle are kept (the paper's paths were designed through cluttered regions).
    """
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 7]))
    want = n * (pool if intervals_m else 1)
    out: list[np.ndarray] = []
    for _ in range(20 * want):
        if len(out) == want:
            break
        path = reference_path(expert, rng, length_m)
        if path is not None:
            out.append(path)
    if len(out) < n:
        raise ValueError(f"could only lay {len(out)} of {n} reference paths of {length_m} m in this world")
    if intervals_m:
        score = [blocked_fraction(expert, p, intervals_m) for p in out]
        out = [out[k] for k in sorted(np.argsort(score, kind="stable")[::-1][:n])]
    return out


def split_subgoals(path: np.ndarray, interval_m: float) -> list[Subgoal]:
    """Subgoals at arc lengths interval, 2 interval, ... along ``path`` (M, 2)."""
    pts = np.asarray(path, np.float64)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(pts, axis=0).T))])
    marks = np.arange(1, int(arc[-1] / interval_m + 1e-9) + 1) * interval_m
    out, prev = [], (float(pts[0, 0]), float(pts[0, 1]), heading_at(pts, 0.0))
    for i, s in enumerate(marks):
        goal = (float(np.interp(s, arc, pts[:, 0])), float(np.interp(s, arc, pts[:, 1])))
        respawn = (*goal, heading_at(pts, s))
        out.append(Subgoal(index=i, interval_m=float(interval_m), goal=goal, start=prev, respawn=respawn))
        prev = respawn
    return out
