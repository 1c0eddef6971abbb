"""Planners the benchmark drives, behind one interface: observation in, path in the robot frame out.

``canonnav``: the runtime :class:`~canonnav.runtime.Planner` on the rendered RGB image (any model
directory: the default, a trained one, its no-canonicalization twin). ``straight``: the straight line to
the goal, with a model's N waypoints at its spacing (the embedded default's unless a model directory is
given). ``oracle``: the expert on the true occupancy (the upper bound; it needs no image).
``canonnav-true-q``: a diagnostic, the model's own candidates scored with the true traversability instead
of its traversability head (everything else, selection included, as deployed): where it succeeds and
``canonnav`` fails, the head's perception is at fault; where both fail, the candidates are.

Each planner has ``num_waypoints``: the length of the paths it returns, or None when that varies (oracle);
the benchmark hands a planner its previous path only when it has that length.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from canonnav.runtime import Camera, ViewWarning

from .expert import Expert
from .robot import to_robot_frame, to_world_frame

__all__ = ["Observation", "Decision", "StraightPlanner", "OraclePlanner", "CanonNavPlanner",
           "TrueTraversabilityPlanner", "true_traversability", "make_planner", "PLANNERS"]

PLANNERS = ("canonnav", "canonnav-true-q", "straight", "oracle")


@dataclass
class Observation:
    pose: tuple[float, float, float]  # world (x, y, yaw): only the oracle may look
    goal_world: tuple[float, float]  # only the oracle may look
    goal_xy: np.ndarray  # (2,) robot frame
    camera: Camera
    image: np.ndarray | None  # (H, W, 3) uint8 RGB when the planner needs one
    previous_path: np.ndarray | None  # (N, 2) last selected path in the current robot frame
    seed: int


@dataclass
class Decision:
    path: np.ndarray  # (M, 2) robot frame
    candidates: np.ndarray | None = None  # (B, N, 2)
    traversability: np.ndarray | None = None  # (B, N)


def straight_path(goal_xy: np.ndarray, n: int, spacing: float) -> np.ndarray:
    """n waypoints every ``spacing`` m toward the goal, stopping at it: (n, 2)."""
    goal = np.asarray(goal_xy, np.float64)
    r = math.hypot(*goal)
    s = np.minimum(spacing * np.arange(1, n + 1), r)
    return goal[None] * (s / max(r, 1e-9))[:, None]


def model_horizon(model_dir: str | Path | None = None) -> tuple[int, float]:
    """(N, waypoint spacing m) from a model directory's manifest (None: the embedded default)."""
    from canonnav.models import default_model_dir
    from canonnav.runtime.manifest import load_manifest

    manifest = load_manifest(model_dir if model_dir is not None else default_model_dir())
    return manifest.num_waypoints, manifest.waypoint_spacing_m


class StraightPlanner:
    name, kind, needs_image = "straight", "straight", False

    def __init__(self, num_waypoints: int, spacing_m: float) -> None:
        self.num_waypoints, self.spacing_m = int(num_waypoints), float(spacing_m)

    def bind(self, world, expert: Expert) -> None:
        pass

    def plan(self, obs: Observation) -> Decision:
        return Decision(path=straight_path(obs.goal_xy, self.num_waypoints, self.spacing_m))


class OraclePlanner:
    name, kind, needs_image = "oracle", "oracle", False
    num_waypoints = None  # the expert's paths run to the goal: their length varies

    def __init__(self, fallback: StraightPlanner) -> None:
        self.fallback = fallback

    def bind(self, world, expert: Expert) -> None:
        self.expert = expert

    def plan(self, obs: Observation) -> Decision:
        path = self.expert.plan(np.array(obs.pose[:2]), np.array(obs.goal_world))
        if path is None:  # goal walled off: head for it anyway
            return self.fallback.plan(obs)
        return Decision(path=to_robot_frame(path, obs.pose))


class CanonNavPlanner:
    kind, needs_image = "canonnav", True

    def __init__(self, model_dir: str | Path | None = None, threads: int | None = None,
                 sampling: dict[str, Any] | None = None) -> None:
        from canonnav.runtime import Planner, UntrainedModelWarning

        self.sampling = dict(sampling or {})  # Planner.load's scheduler, steps, eta (a fast mode under test)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UntrainedModelWarning)
            self.planner = Planner.load(model_dir, threads=threads, **self.sampling)
        self.model_dir = str(model_dir) if model_dir is not None else "default"
        self.name = f"canonnav:{Path(self.model_dir).name}"  # the table row; the manifest name is in .planner
        if self.sampling.get("scheduler", "ddpm") != "ddpm":
            d = self.planner.sampler.describe()
            self.name += f"@{d['scheduler']}{d['steps']}" + (f"-eta{d['eta']:g}" if d["eta"] else "")
        self.num_waypoints = self.planner.num_waypoints

    def bind(self, world, expert: Expert) -> None:
        pass

    def plan(self, obs: Observation) -> Decision:
        with warnings.catch_warnings():  # a subgoal behind a bend is routine here: the view figures are per plan
            warnings.simplefilter("ignore", ViewWarning)
            p = self.planner.plan(obs.image, obs.camera, obs.goal_xy, previous_path=obs.previous_path, seed=obs.seed)
        return Decision(path=p.path, candidates=p.candidates, traversability=p.traversability)


def true_traversability(world, paths: np.ndarray, pose: tuple[float, float, float], radius_m: float,
                        checks: int = 4) -> np.ndarray:
    """q of each segment p_{i-1} -> p_i (p_0 the robot) from the world's obstacles: 1 where the robot's disc
    of ``radius_m`` clears every obstacle at ``checks`` points along the segment (its end included), else 0.

    paths (B, N, 2) robot frame, metres -> q (B, N) float64, the head's (B, N) layout.
    """
    pts = np.asarray(paths, np.float64)
    starts = np.concatenate([np.zeros_like(pts[:, :1]), pts[:, :-1]], axis=1)
    frac = np.arange(1, checks + 1) / checks  # (K,)
    along = starts[..., None, :] + (pts - starts)[..., None, :] * frac[:, None]  # (B, N, K, 2)
    world_pts = to_world_frame(along.reshape(-1, 2), pose).reshape(along.shape)
    clear = world.distance(world_pts, cap_m=radius_m + 1.0) >= radius_m  # (B, N, K)
    return clear.all(axis=-1).astype(np.float64)


class TrueTraversabilityPlanner(CanonNavPlanner):
    """The model's candidates, scored with :func:`true_traversability` (a diagnostic, not a deployable planner)."""

    kind = "canonnav-true-q"

    def __init__(self, model_dir: str | Path | None = None, threads: int | None = None,
                 sampling: dict[str, Any] | None = None) -> None:
        super().__init__(model_dir, threads=threads, sampling=sampling)
        self.name = self.name.replace("canonnav:", "canonnav-true-q:", 1)

    def bind(self, world, expert: Expert) -> None:
        self.world, self.radius_m = world, expert.config.robot_radius_m

    def plan(self, obs: Observation) -> Decision:
        from canonnav.runtime.selection import select_path

        p = self.planner.plan(obs.image, obs.camera, obs.goal_xy, previous_path=obs.previous_path, seed=obs.seed)
        q = true_traversability(self.world, p.candidates, obs.pose, self.radius_m)
        sel = select_path(p.candidates, q, p.goal, self.planner.selection, previous_path=obs.previous_path)
        return Decision(path=p.candidates[sel.index], candidates=p.candidates, traversability=q)


def make_planner(name: str, model_dir: str | Path | None = None, threads: int | None = None,
                 sampling: dict[str, Any] | None = None):
    """``canonnav`` or ``canonnav-true-q`` (the model in ``model_dir``, sampled as ``sampling`` says: Planner.load's
    scheduler, steps and eta), ``straight`` or ``oracle`` (their straight lines take N and the spacing from
    ``model_dir``'s manifest, the embedded default's when None)."""
    if name == "canonnav":
        return CanonNavPlanner(model_dir, threads=threads, sampling=sampling)
    if name == "canonnav-true-q":
        return TrueTraversabilityPlanner(model_dir, threads=threads, sampling=sampling)
    if name in ("straight", "oracle"):
        straight = StraightPlanner(*model_horizon(model_dir))
        return straight if name == "straight" else OraclePlanner(straight)
    raise ValueError(f"planner must be one of {PLANNERS}, got {name!r}")
