"""Two models' traversability heads judged at the same closed-loop poses.

One model (``--drive``) drives the benchmark's indoor ten-route 6 m protocol on the chosen cases exactly as
``canonnav sim eval`` does (same seeds, same chained subgoals); at every replan of the chosen subgoal the other
model (``--other``) plans too, from the same image, goal, previous path and seed. For both plans the true
traversability of every candidate waypoint comes from the world's obstacles (``sim.planners.true_traversability``,
the robot's 0.25 m disc), and per plan we record the head's blocked recall / false-block counts (q < 0.5 against
the truth), whether the selected candidate is blocked within its first four waypoints, and the goal advance of its
true reach point against the best candidate's (regret).

    python experiments/benchmark/default/closed_loop_heads/paired_heads.py --drive models/default \
        --other models/xp-hcanon-ctx --json dd.json
"""
from __future__ import annotations

import argparse
import json

import numpy as np

from canonnav.runtime.selection import select_path
from canonnav.sim.bench import setup
from canonnav.sim.planners import CanonNavPlanner, Decision, Observation, true_traversability
from canonnav.sim.protocol import preset_config
from canonnav.sim.route_run import run_route
from canonnav.sim.routes import split_subgoals

# (route, subgoal, camera): the five subgoals where the default trails the previous default most (two cameras where
# it fails and the previous default succeeds), then three subgoals both always reach.
CASES = [(1, 3, "hfov80_pitch0_h0.45"), (1, 3, "hfov70_pitch10_h0.65"), (4, 2, "hfov80_pitch0_h0.65"),
         (4, 2, "hfov70_pitch0_h0.45"), (3, 0, "hfov80_pitch0_h0.45"), (3, 0, "hfov80_pitch0_h0.65"),
         (6, 0, "hfov80_pitch0_h0.65"), (6, 0, "hfov80_pitch10_h0.65"), (9, 2, "hfov80_pitch0_h0.45"),
         (9, 2, "hfov70_pitch10_h0.45"), (0, 1, "hfov80_pitch10_h0.45"), (2, 2, "hfov80_pitch10_h0.45"),
         (7, 1, "hfov80_pitch10_h0.45")]
CONTROL = {(0, 1), (2, 2), (7, 1)}
FAR = 2  # the first two waypoints (within ~1.1 camera heights) can lie below the view; "far" counts the rest


def judge(plan, pose, world, radius: float, params) -> dict:
    q_true = true_traversability(world, plan.candidates, pose, radius)  # (B, N)
    truth = select_path(plan.candidates, q_true, plan.goal, params)  # reach points under the true q
    g = np.asarray(plan.goal)
    advance = np.linalg.norm(g) - np.linalg.norm(truth.reach_points - g, axis=1)  # (B,) true goal advance
    blocked, pred = q_true < 0.5, plan.traversability < 0.5
    s = plan.selected
    out = {"sel_blocked4": bool(blocked[s, :4].any()), "any_clear4": bool((~blocked[:, :4].any(1)).any()),
           "sel_advance": float(advance[s]), "best_advance": float(advance.max())}
    for name, sl in (("all", slice(None)), ("far", slice(FAR, None))):
        b, p = blocked[:, sl], pred[:, sl]
        out[name] = [int((p & b).sum()), int(b.sum()), int((p & ~b).sum()), int((~b).sum())]
    return out


class Paired(CanonNavPlanner):
    def __init__(self, drive: str, other: str) -> None:
        super().__init__(drive, threads=1)
        self.other = CanonNavPlanner(other, threads=1)
        self.target, self.rows = None, []

    def bind(self, world, expert) -> None:
        self.world, self.radius = world, expert.config.robot_radius_m

    def plan(self, obs: Observation) -> Decision:
        a = self.planner.plan(obs.image, obs.camera, obs.goal_xy, previous_path=obs.previous_path, seed=obs.seed)
        if self.target is not None and tuple(obs.goal_world) == tuple(self.target["goal"]):
            b = self.other.planner.plan(obs.image, obs.camera, obs.goal_xy, previous_path=obs.previous_path,
                                        seed=obs.seed)
            self.rows.append({**self.target["key"], "t": self.target["n"],
                              "drive": judge(a, obs.pose, self.world, self.radius, self.planner.selection),
                              "other": judge(b, obs.pose, self.world, self.radius, self.other.planner.selection)})
            self.target["n"] += 1
        return Decision(path=a.path, candidates=a.candidates, traversability=a.traversability)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--drive", required=True)
    ap.add_argument("--other", required=True)
    ap.add_argument("--json", required=True)
    args = ap.parse_args()
    cfg = preset_config("indoor", "paper", routes=10, route_length_m=24.0, only_intervals_m=(6.0,),
                        recovery_backup_m=0.5)
    ctx, paths = setup(cfg, need_images=True)
    planner = Paired(args.drive, args.other)
    planner.bind(ctx.world, ctx.expert)
    cams = {c.label: c for c in cfg.cameras}
    outcomes = []
    for route, index, label in CASES:
        key = {"route": route, "index": index, "camera": label, "control": (route, index) in CONTROL}
        planner.target = {"goal": split_subgoals(paths[route], 6.0)[index].goal, "key": key, "n": 0}
        res = run_route(ctx, planner, paths[route], route, 6.0, cams[label], 0)
        outcomes.append({**key, "success": res[index].success, "plans": planner.target["n"]})
        print(outcomes[-1], flush=True)
    with open(args.json, "w") as f:
        json.dump({"drive": args.drive, "other": args.other, "outcomes": outcomes, "plans": planner.rows}, f)


if __name__ == "__main__":
    main()
