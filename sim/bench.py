"""The closed-loop benchmark (paper Sec. 4.1-4.3): subgoals along reference paths, replanning, pure pursuit.

Per family, reference paths are split into subgoals at fixed intervals (outdoor 6 / 12 / 20 m, indoor
6 / 9 / 12 m). The robot replans at ``replan_hz``, follows the selected path with pure pursuit at
``control_hz`` and succeeds on a subgoal when it comes within ``success_radius_m`` before the timeout;
after a failure it is respawned at that subgoal and goes on to the next. Metrics per interval: subgoal
success rate (SR, %) and collisions per 100 m travelled, over every camera configuration and seed.

Modules, top down: ``bench`` (setup, the cases, the serial run), ``route_run`` (one case: a route's subgoals in
turn), ``drive`` (one subgoal), with ``protocol`` (intervals, camera grids, ``BenchConfig``) below them and
``results`` (merging, summaries) beside.
"""

from __future__ import annotations

import itertools
import logging
import time
from dataclasses import dataclass
from typing import Any

import numpy as np
from tqdm import tqdm

from .drive import BenchContext
from .expert import Expert
from .protocol import BenchConfig
from .results import SubgoalResult
from .route_run import run_route
from .routes import reference_paths, split_subgoals
from .worlds import World, make_world

__all__ = ["BenchCase", "bench_cases", "setup", "run_benchmark"]

log = logging.getLogger(__name__)


def setup(cfg: BenchConfig, need_images: bool, world: World | None = None,
          paths: list[np.ndarray] | None = None) -> tuple[BenchContext, list[np.ndarray]]:
    """World (``make_world(cfg.family, cfg.world_seed)`` unless given), expert, reference paths (laid by
    ``reference_paths`` unless given) and, if needed, a renderer."""
    world = world or make_world(cfg.family, cfg.world_seed)
    expert = Expert(world, cfg.expert)
    if paths is None:
        paths = reference_paths(expert, cfg.routes, cfg.route_length_m, seed=cfg.world_seed,
                                intervals_m=cfg.intervals_m)
    renderer = None
    if need_images:
        from .render import WorldRenderer

        renderer = WorldRenderer(world, *cfg.resolution)
    return BenchContext(world, expert, cfg, renderer), paths


@dataclass(frozen=True)
class BenchCase:
    """One route run of the benchmark: the unit a worker runs alone (``run_route``)."""

    planner: str  # the planner's row name
    interval_m: float
    route: int  # index into the reference paths
    camera: int  # index into cfg.cameras
    seed: int  # the repeat

    def key(self) -> str:
        return f"{self.planner}|{self.interval_m:g}|{self.route}|{self.camera}|{self.seed}"


def bench_cases(cfg: BenchConfig, planners: list[str], paths: list[np.ndarray]) -> list[BenchCase]:
    """Every case in the serial run's order: planner x interval x path x camera x seed (cameras vary fastest
    after seeds, so consecutive runs share subgoals and the oracle's fields stay cached)."""
    return [BenchCase(p, d, r, c, s) for p, d, r, c, s in itertools.product(
        planners, cfg.run_intervals_m, range(len(paths)), range(len(cfg.cameras)), range(cfg.seeds))]


def run_benchmark(cfg: BenchConfig, planners: list, progress: bool = True, record_episode: bool = True,
                  context: tuple[BenchContext, list[np.ndarray]] | None = None) -> dict[str, Any]:
    """Every planner x interval x reference path x camera x seed. Returns results, one recorded episode
    (the first image planner, else the oracle, else the first; camera 0, path 0, the longest interval), the
    world, its paths and the wall time."""
    ctx, paths = context or setup(cfg, need_images=record_episode or any(p.needs_image for p in planners))
    if ctx.renderer is None and any(p.needs_image for p in planners):
        raise ValueError("a planner needs images but the benchmark context has no renderer")
    for p in planners:
        p.bind(ctx.world, ctx.expert)
    fallback = next((p for p in planners if p.name == "oracle"), planners[0])
    rec_planner = next((p for p in planners if p.needs_image), fallback) if record_episode else None
    n_sub = {d: sum(len(split_subgoals(p, d)) for p in paths) for d in cfg.run_intervals_m}
    total = len(planners) * len(cfg.cameras) * cfg.seeds * sum(n_sub.values())
    results: list[SubgoalResult] = []
    episode: dict[str, Any] = {"frames": [], "trace": [], "path": paths[0].tolist(), "planner": None}
    t0 = time.perf_counter()
    by_name = {p.name: p for p in planners}
    with tqdm(total=total, desc=f"{cfg.family} eval", unit="subgoal", disable=not progress) as bar:
        for case in bench_cases(cfg, [p.name for p in planners], paths):
            planner, d, ri, ci, seed = by_name[case.planner], case.interval_m, case.route, case.camera, case.seed
            path, cam = paths[ri], cfg.cameras[ci]
            chosen = planner is rec_planner and ci == 0 and ri == 0 and seed == 0 and d == max(cfg.run_intervals_m)
            rec = episode["frames"].append if chosen else None
            trace = episode["trace"] if chosen else None
            out = run_route(ctx, planner, path, ri, d, cam, seed, record=rec, trace=trace)
            if chosen:
                episode.update(planner=planner.name, camera=cam.to_json(), interval_m=d,
                               subgoals=[sg.goal for sg in split_subgoals(path, d)])
            results += out
            bar.update(len(out))
            bar.set_postfix(planner=planner.name[:20], sr=f"{100 * np.mean([r.success for r in results]):.0f}%")
    wall = time.perf_counter() - t0
    if ctx.renderer is not None and context is None:
        ctx.renderer.close()
    return {"config": cfg, "results": results, "episode": episode, "wall_s": wall, "world": ctx.world,
            "paths": paths}
