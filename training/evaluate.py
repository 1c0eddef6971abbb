"""``canonnav evaluate --model DIR --data DATASET``: open-loop accuracy of an exported model on demonstrations.

Runs the deployed pipeline (``canonnav.runtime.Planner``, onnxruntime, no torch) on samples of a
``canonnav-dataset`` and compares its trajectories with the expert's, resampled at the model's waypoint
spacing exactly as training does. Figures, all in metres over the N waypoints:

- ``min_ade_m``: the best of the B candidates' mean waypoint error (does the sampler cover the expert?)
- ``selected_ade_m`` / ``selected_fde_m``: mean / final waypoint error of the selected path
- ``length_ratio``: the median candidate's arc length over the expert's (a model that cannot tell the step
  length, e.g. one camera height from another, shows up as a ratio that drifts with the camera)
- ``roughness_m``: mean norm of the second difference of a path's waypoints (origin prepended); the
  expert's own value is reported beside it. Jagged, under-trained denoisers show up here first.

Use a held-out dataset (another generator seed) to measure generalization; every sample plans with its
index as the sampler seed, so a run is reproducible.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from canonnav.dataset import Shard, camera_from_sample, open_dataset
from canonnav.runtime import Planner
from canonnav.runtime.planner import UntrainedModelWarning

from .augment import resample_waypoints

__all__ = ["build_parser", "run", "roughness", "evaluate", "main"]


def roughness(paths: np.ndarray) -> np.ndarray:
    """Mean norm of the second difference of each path, origin prepended: (..., N, 2) -> (...,) metres."""
    p = np.asarray(paths, np.float64)
    origin = np.zeros((*p.shape[:-2], 1, 2))
    d2 = np.diff(np.concatenate([origin, p], axis=-2), n=2, axis=-2)
    return np.linalg.norm(d2, axis=-1).mean(axis=-1)


def path_length(paths: np.ndarray) -> np.ndarray:
    """Arc length of each path from the origin: (..., N, 2) -> (...,) metres."""
    p = np.asarray(paths, np.float64)
    origin = np.zeros((*p.shape[:-2], 1, 2))
    return np.linalg.norm(np.diff(np.concatenate([origin, p], axis=-2), axis=-2), axis=-1).sum(axis=-1)


def _picks(lengths: list[int], samples: int) -> list[tuple[int, int]]:
    """``samples`` (shard, index) pairs evenly spread over all samples (all of them if fewer)."""
    total = sum(lengths)
    flat = np.unique(np.linspace(0, total - 1, min(samples, total)).round().astype(int))
    starts = np.cumsum([0, *lengths])
    shard = np.searchsorted(starts, flat, side="right") - 1
    return [(int(s), int(f - starts[s])) for s, f in zip(shard, flat)]


def evaluate(planner: Planner, data: Path, samples: int = 256, progress: bool = True) -> dict[str, Any]:
    """Plan on ``samples`` dataset samples; return the summary figures and per-sample rows."""
    index = open_dataset(data)
    shards = [Shard(p) for p in index.shards]
    if not shards:
        raise ValueError(f"{data}: the dataset has no shards")
    m = planner.manifest
    n = m.num_waypoints
    rows = []
    picks = _picks([len(s) for s in shards], samples)
    for seed, (si, i) in enumerate(tqdm(picks, desc="evaluate", unit="sample", disable=not progress)):
        smp = shards[si].sample(i)
        expert = resample_waypoints(smp.trajectory, n, m.waypoint_spacing(smp.height_m))  # (N, 2)
        plan = planner.plan(smp.image, camera_from_sample(smp), smp.goal, seed=seed)
        err = np.linalg.norm(plan.candidates - expert[None], axis=-1)  # (B, N)
        sel = err[plan.selected]
        rows.append({
            "shard": index.shards[si].stem, "index": i, "height_m": smp.height_m, "pitch_deg": smp.pitch_deg,
            "min_ade_m": float(err.mean(-1).min()), "selected_ade_m": float(sel.mean()),
            "selected_fde_m": float(sel[-1]), "roughness_m": float(np.median(roughness(plan.candidates))),
            "selected_roughness_m": float(roughness(plan.path)), "expert_roughness_m": float(roughness(expert)),
            "length_ratio": float(np.median(path_length(plan.candidates)) / max(float(path_length(expert)), 1e-9)),
        })
    keys = [k for k in rows[0] if (k.endswith("_m") and k != "height_m") or k == "length_ratio"]
    summary = {k: {"mean": float(np.mean([r[k] for r in rows])), "median": float(np.median([r[k] for r in rows]))}
               for k in keys}
    return {"model": m.name, "trained": m.trained, "data": str(data), "samples": len(rows),
            "summary": summary, "rows": rows}


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    p = parser or argparse.ArgumentParser(prog="canonnav evaluate", description=__doc__, allow_abbrev=False)
    p.add_argument("--model", type=Path, default=None, help="model directory (default: the embedded model)")
    p.add_argument("--data", type=Path, required=True, help="canonnav-dataset root")
    p.add_argument("--samples", type=int, default=256, help="samples evenly spread over the dataset (default 256)")
    p.add_argument("--threads", type=int, default=None, help="onnxruntime intra-op threads")
    p.add_argument("--json", type=Path, default=None, help="write the summary and every row here")
    p.add_argument("--no-progress", action="store_true")
    return p


def run(args: argparse.Namespace) -> int:
    try:
        if args.samples < 1:
            raise ValueError(f"--samples must be at least 1, got {args.samples}")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UntrainedModelWarning)
            planner = Planner.load(args.model, threads=args.threads)
        result = evaluate(planner, args.data, args.samples, progress=not args.no_progress)
    except (FileNotFoundError, ValueError) as exc:
        print(f"canonnav evaluate: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps({k: v for k, v in result.items() if k != "rows"}, indent=2))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2))
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
