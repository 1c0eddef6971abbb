"""One route run, the benchmark's case: its generator's seed and its subgoals driven in turn by one robot, which
is respawned at a subgoal it failed."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from .camera import CameraConfig
from .drive import BenchContext, EpisodeFrame, run_subgoal
from .results import SubgoalResult
from .robot import Robot
from .routes import split_subgoals

__all__ = ["case_entropy", "run_route"]


def case_entropy(seed: int, route: int, interval_m: float, camera: CameraConfig) -> list[int]:
    """The seed words of one case's generator (start jitter, planner noise): seed, route, interval in cm, hFoV in
    0.1 deg, pitch in 0.1 deg, height in cm. numpy's SeedSequence takes only non-negative words, so a negative one
    (a camera pitched up, e.g. ``--configs wide``'s -5 deg) enters as its 32-bit two's complement: every
    non-negative word, hence every case of a camera pitched level or down, keeps the seed it always had."""
    words = [seed, route, round(interval_m * 100), round(camera.hfov_deg * 10), round(camera.pitch_deg * 10),
             round(camera.height_m * 100)]
    if any(not -(1 << 31) <= w < (1 << 31) for w in words[2:]):
        raise ValueError(f"camera or interval out of range for a case seed: {words[2:]}")
    return [w if w >= 0 else (1 << 32) + w for w in words]


def run_route(ctx: BenchContext, planner, path: np.ndarray, route: int, interval_m: float, camera: CameraConfig,
              seed: int, record: Callable[[EpisodeFrame], None] | None = None,
              trace: list | None = None) -> list[SubgoalResult]:
    """All subgoals of one reference path at one interval, with respawns after failures."""
    cfg = ctx.cfg
    cam = camera.camera(*cfg.resolution)
    rng = np.random.default_rng(case_entropy(seed, route, interval_m, camera))
    subgoals = split_subgoals(path, interval_m)
    x, y, yaw = subgoals[0].start
    robot = Robot(ctx.world, (x, y, yaw + math.radians(rng.normal(0.0, cfg.start_jitter_deg))), cfg.robot)
    out = []
    for sg in subgoals:
        outcome = run_subgoal(ctx, planner, robot, sg, cam, rng, record, trace)
        out.append(SubgoalResult(planner=planner.name, family=cfg.family, camera=camera.label,
                                 hfov_deg=camera.hfov_deg, pitch_deg=camera.pitch_deg, height_m=camera.height_m,
                                 interval_m=interval_m, route=route, index=sg.index, seed=seed,
                                 **dataclasses.asdict(outcome)))
        if not outcome.success:
            robot.reset(sg.respawn)
            if trace is not None:
                trace.append(None)  # a respawn: the drawn trajectory breaks here
    return out
