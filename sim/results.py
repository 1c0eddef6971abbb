"""Subgoal results: the record of one subgoal drive, runs merged, and the per-planner summaries (SR, collisions
per 100 m) the report tables are made of."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

__all__ = ["SubgoalResult", "merge_results", "summarize", "sr_by"]


@dataclass
class SubgoalResult:
    planner: str
    family: str
    camera: str
    hfov_deg: float
    pitch_deg: float
    height_m: float
    interval_m: float
    route: int
    index: int
    seed: int
    success: bool
    collisions: int
    distance_m: float
    time_s: float
    recoveries: int = 0  # bumper back-ups (BenchConfig.recovery_backup_m); 0 in runs made before it existed

def merge_results(groups: Iterable[list[SubgoalResult]]) -> list[SubgoalResult]:
    """Subgoal results of cases run apart (Ray tasks, resumed runs, runs made separately) as one list, in the
    groups' order; a subgoal that is in two groups (same planner, camera, interval, route, index, seed) is a
    ValueError naming it."""
    out: list[SubgoalResult] = []
    seen: set[tuple] = set()
    for group in groups:
        for r in group:
            key = (r.planner, r.camera, r.interval_m, r.route, r.index, r.seed)
            if key in seen:
                raise ValueError(f"the same case is in more than one file or task (planner {r.planner!r}, "
                                 f"camera {r.camera}, interval {r.interval_m:g} m, route {r.route}, "
                                 f"subgoal {r.index}, seed {r.seed})")
            seen.add(key)
            out.append(r)
    return out


def summarize(results: list[SubgoalResult]) -> dict[str, dict[str, dict[str, float]]]:
    """planner -> interval ('6m') -> {sr, sr_std (over cameras), coll_per_100m, collisions, cases, distance_m,
    recoveries (bumper back-ups, 0 without the recovery)}."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for (planner, d), rows in _group(results, lambda r: (r.planner, r.interval_m)).items():
        per_cam = [100.0 * np.mean([r.success for r in g]) for g in _group(rows, lambda r: r.camera).values()]
        dist = sum(r.distance_m for r in rows)
        coll = sum(r.collisions for r in rows)
        out.setdefault(planner, {})[f"{d:g}m"] = {
            "sr": 100.0 * float(np.mean([r.success for r in rows])), "sr_std": float(np.std(per_cam)),
            "coll_per_100m": 100.0 * coll / dist if dist > 0 else 0.0, "collisions": coll,
            "cases": len(rows), "distance_m": dist, "recoveries": sum(r.recoveries for r in rows)}
    return out


def sr_by(results: list[SubgoalResult], key: str) -> dict[str, dict[str, dict[float, float]]]:
    """planner -> interval -> value of ``key`` (hfov_deg, pitch_deg, height_m) -> SR %."""
    out: dict[str, dict[str, dict[float, float]]] = {}
    for (planner, d, v), rows in _group(results, lambda r: (r.planner, r.interval_m, getattr(r, key))).items():
        sr = 100.0 * float(np.mean([r.success for r in rows]))
        out.setdefault(planner, {}).setdefault(f"{d:g}m", {})[float(v)] = sr
    return out


def _group(rows, key) -> dict:
    """Rows grouped by ``key(row)``, groups in first-seen order (the benchmark's loop order)."""
    groups: dict = {}
    for r in rows:
        groups.setdefault(key(r), []).append(r)
    return groups
