"""Counterfactual: the same camera with its image's top rows cut off (a smaller sensor: K's cy moves with the
crop), so only how far above the horizon the view reaches changes, not the lens, pitch or bottom edge.

    python experiments/benchmark/default/open_loop_cameras/crop_top.py MODEL DATA TOP_DEG [--samples 128] [--json OUT]

Crops each image so its top edge lies TOP_DEG above the horizon (for the centre column; the dataset's cameras
are level-rolled pinholes) and prints ``canonnav evaluate``'s median figures on the cropped images.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math

import numpy as np

from canonnav.dataset import Shard, camera_from_sample, open_dataset
from canonnav.runtime import Planner
from canonnav.training.augment import resample_waypoints
from canonnav.training.evaluate import _picks, path_length, roughness


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("model")
    ap.add_argument("data")
    ap.add_argument("top_deg", type=float)
    ap.add_argument("--samples", type=int, default=128)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    planner = Planner.load(args.model, threads=1)
    index = open_dataset(args.data)
    shards = [Shard(p) for p in index.shards]
    m, rows = planner.manifest, []
    for seed, (si, i) in enumerate(_picks([len(s) for s in shards], args.samples)):
        smp = shards[si].sample(i)
        fy, cy = float(smp.K[1, 1]), float(smp.K[1, 2])
        crop = int(round(cy - fy * math.tan(math.radians(args.top_deg + smp.pitch_deg))))
        if crop < 0:
            raise SystemExit(f"the camera's top edge is already below {args.top_deg} deg above the horizon")
        K = smp.K.copy()
        K[1, 2] = cy - crop
        cut = dataclasses.replace(smp, image=np.ascontiguousarray(smp.image[crop:]), K=K)
        expert = resample_waypoints(smp.trajectory, m.num_waypoints, m.waypoint_spacing(smp.height_m))
        plan = planner.plan(cut.image, camera_from_sample(cut), smp.goal, seed=seed)
        err = np.linalg.norm(plan.candidates - expert[None], axis=-1)
        rows.append({"crop_rows": crop, "min_ade_m": float(err.mean(-1).min()),
                     "selected_ade_m": float(err[plan.selected].mean()),
                     "roughness_m": float(np.median(roughness(plan.candidates))),
                     "length_ratio": float(np.median(path_length(plan.candidates)) / max(float(path_length(expert)),
                                                                                          1e-9))})
    summary = {k: float(np.median([r[k] for r in rows])) for k in rows[0]}
    print(json.dumps({"model": m.name, "data": args.data, "top_deg": args.top_deg, "samples": len(rows),
                      "median": summary}))
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"top_deg": args.top_deg, "samples": len(rows), "median": summary, "rows": rows}, f)


if __name__ == "__main__":
    main()
