"""The paths the traversability head must judge, labelled as L_trav labels them (Sec. 3.3).

For every dataset sample the deployed planner (onnxruntime) runs once; this keeps the head's inputs, f_I and
the sampler's B candidates, plus the expert's waypoints and ``RefitConfig.probes`` random arcs fanned over the
view (length drawn around the candidates', heading and curvature uniform), all labelled with
``objective.traversability_labels`` (the pseudo-label SDF > d_robot, 0.5 where unknown or out of view).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from canonnav.export.config import ModelConfig
from canonnav.runtime import Planner

from .bev import BevGrid, sample_map
from .data import DataConfig, TrainingDataset
from .evaluate import path_length
from .head_data import HeadData
from .objective import traversability_labels
from .refit_config import RefitConfig
from .trainer import label_grid

__all__ = ["probe_arcs", "collect"]


def probe_arcs(rng: np.random.Generator, n: int, count: int, length: float, max_fan_deg: float,
               max_turn_deg: float) -> np.ndarray:
    """``count`` constant-curvature arcs of n waypoints from the origin: (count, n, 2).

    Each starts along a heading uniform in +-max_fan_deg (0 = straight ahead, +x), turns by a total uniform
    in +-max_turn_deg, and has arc length ``length`` times a factor uniform in [0.5, 1.25]; the waypoints
    sit at equal arc-length steps, p_n at the end.
    """
    heading = np.radians(rng.uniform(-max_fan_deg, max_fan_deg, count))[:, None]  # (count, 1)
    turn = np.radians(rng.uniform(-max_turn_deg, max_turn_deg, count))[:, None]
    arc = length * rng.uniform(0.5, 1.25, count)[:, None]
    s = np.arange(1, n + 1)[None] / n  # (1, n) arc fraction
    # heading along the arc: heading + turn * s; integrate the unit tangent with the midpoint rule at fine steps
    fine = np.linspace(0.0, 1.0, 8 * n + 1)[None]  # (1, 8n+1)
    theta = heading + turn * (fine[:, :-1] + fine[:, 1:]) / 2  # (count, 8n)
    step = arc / (8 * n)
    xy = np.cumsum(np.stack([np.cos(theta), np.sin(theta)], -1) * step[..., None], axis=1)  # (count, 8n, 2)
    idx = (s[0] * 8 * n).round().astype(int) - 1
    return xy[:, idx].astype(np.float32)


def _labels_for(paths: torch.Tensor, item: dict[str, torch.Tensor], grid: BevGrid, cfg: ModelConfig,
                d_robot: float) -> tuple[torch.Tensor, torch.Tensor]:
    """q* (P, N) of height-normalized paths (P, N, 2) of one un-augmented dataset item, as L_trav labels them,
    and the label SDF at the waypoints (P, N), m."""
    p = paths.double()
    metric = p * item["scale"].double()  # no augmentation: the label maps' frame
    maps = {k: item[k][None].expand(len(p), -1, -1) for k in ("sdf", "coll", "valid")}
    sdf_wp = sample_map(grid, maps["sdf"], metric)
    q = traversability_labels(p, metric, sdf_wp, maps["coll"], maps["valid"], grid, cfg, d_robot)
    return q.float(), sdf_wp.float()


def _held_out_shards(rng: np.random.Generator, count: int, holdout: float) -> set[int]:
    """Indices of the ``holdout`` share of ``count`` shards (at least one when there are two or more)."""
    held = set(rng.permutation(count)[: int(round(holdout * count))].tolist())
    if holdout > 0 and not held and count > 1:
        held = {0}
    return held


def _sample_paths(feed: dict[str, np.ndarray], item: dict[str, torch.Tensor], s: int, rng: np.random.Generator,
                  grid: BevGrid, cfg: ModelConfig, rc: RefitConfig, d_robot: float) -> dict[str, np.ndarray]:
    """One sample's f_I and its labelled paths: the candidates ``feed`` gave the head, the expert, the probes."""
    cand = feed["waypoints"].astype(np.float32)  # (B, N, 2) the sampler's candidates, the head's frame
    length = float(np.median(path_length(cand)))
    probes = probe_arcs(rng, cfg.num_waypoints, rc.probes, max(length, 1e-3), rc.max_fan_deg, rc.max_turn_deg)
    ps = np.concatenate([cand, item["waypoints"].numpy()[None], probes]).astype(np.float32)  # (P, N, 2)
    q, sdf = (t.numpy() for t in _labels_for(torch.from_numpy(ps), item, grid, cfg, d_robot))
    return {"f_image": feed["f_image"][0].astype(np.float16), "paths": ps, "targets": q,
            "image": np.full(len(ps), s), "sdf": sdf,
            "kind": np.r_[np.zeros(len(cand)), 1, np.full(len(probes), 2)].astype(np.int8)}


def collect(planner: Planner, data: Path, rc: RefitConfig, d_robot: float, progress: bool = True) -> HeadData:
    """Run the planner once per sample of ``data`` and label the head's training paths (module docstring)."""
    cfg = ModelConfig.from_dict(planner.manifest.network)
    ds = TrainingDataset(data, cfg, DataConfig(augment=False))
    grid = label_grid(ds)
    shards = list(ds.index.shards)
    rng = np.random.default_rng(rc.seed)
    held = _held_out_shards(rng, len(shards), rc.holdout)
    from canonnav.dataset import Shard, camera_from_sample

    rows: list[dict[str, Any]] = []
    shard_cache: dict[Path, Shard] = {}
    for s, (shard_path, i) in enumerate(tqdm(ds.items, desc="collect", unit="sample", disable=not progress)):
        smp = shard_cache.setdefault(shard_path, Shard(shard_path)).sample(i)
        (feed,) = planner.record_inputs(smp.image, camera_from_sample(smp), smp.goal, seed=s)["traversability"]
        rows.append({**_sample_paths(feed, ds[s], s, rng, grid, cfg, rc, d_robot),
                     "holdout": shards.index(shard_path) in held})

    def cat(k: str) -> np.ndarray:
        return np.concatenate([r[k] for r in rows])

    return HeadData(np.stack([r["f_image"] for r in rows]), cat("paths"), cat("targets"), cat("image"), cat("kind"),
                    np.array([r["holdout"] for r in rows]), cat("sdf"))
