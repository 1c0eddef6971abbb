"""Trace one closed-loop route of the benchmark: per replan, what the head said and what was true.

    MUJOCO_GL=egl python experiments/benchmark/trav_context/trace_subgoal.py MODEL_DIR INTERVAL_M HFOV PITCH HEIGHT \
        [ROUTES ROUTE [BACKUP_M]]

Runs route ROUTE (default 0) of ROUTES (default 1: the README protocol) outdoor routes of 30 m (world seed
1000) at one interval and camera, with the bumper recovery backing up BACKUP_M (default 0: off),
and prints, per subgoal, (index, success, contacts, metres driven), then one JSON line per replan: the pose,
the robot's clearance (m beyond its radius), the goal in the robot frame, the selected candidate, the index of
its first truly blocked waypoint (-1: none) with the head's q on the first four blocked ones, and how many of
the 30 candidates truly clear their first 4 / 8 / 16 waypoints (``sim.planners.true_traversability``).
"""

from __future__ import annotations

import json
import sys

import numpy as np

from canonnav.sim.bench import setup
from canonnav.sim.camera import CameraConfig
from canonnav.sim.planners import CanonNavPlanner, true_traversability
from canonnav.sim.protocol import preset_config
from canonnav.sim.route_run import run_route


def main(argv: list[str]) -> None:
    model, interval = argv[0], float(argv[1])
    hfov, pitch, height = (float(x) for x in argv[2:5])
    routes, route = (int(x) for x in argv[5:7]) if len(argv) >= 7 else (1, 0)
    backup = float(argv[7]) if len(argv) >= 8 else 0.0
    cfg = preset_config("outdoor", "paper", routes=routes, route_length_m=30.0, recovery_backup_m=backup)
    ctx, paths = setup(cfg, need_images=True)
    planner = CanonNavPlanner(model, threads=1)
    radius = ctx.expert.config.robot_radius_m
    deployed, log = planner.plan, []

    def traced(obs):
        dec = deployed(obs)
        q_true = true_traversability(ctx.world, dec.candidates, obs.pose, radius)
        sel = int(np.argmin(np.abs(dec.candidates - dec.path).sum(axis=(1, 2))))
        blocked = np.flatnonzero(q_true[sel] == 0)
        clearance = float(ctx.world.distance(np.array([obs.pose[:2]]), cap_m=5.0)[0]) - radius
        log.append({"pose": [round(v, 2) for v in obs.pose], "clearance_m": round(clearance, 2),
                    "goal": [round(float(v), 1) for v in obs.goal_xy], "selected": sel,
                    "first_blocked": int(blocked[0]) if len(blocked) else -1,
                    "head_q_at_blocked": [round(float(v), 2) for v in dec.traversability[sel][blocked[:4]]],
                    "true_clear_4_8_16": [int((q_true[:, :k] == 1).all(1).sum()) for k in (4, 8, 16)]})
        return dec

    planner.plan = traced
    results = run_route(ctx, planner, paths[route], route, interval, CameraConfig(hfov, pitch, height), seed=0)
    print([(r.index, r.success, r.collisions, round(r.distance_m, 1)) for r in results])
    for entry in log:
        print(json.dumps(entry))


if __name__ == "__main__":
    main(sys.argv[1:])
