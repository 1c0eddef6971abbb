"""The whole ``canonnav refit-traversability`` run: collect (or read the cache), fit, check, write."""

from __future__ import annotations

import time
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

from canonnav.export.config import ModelConfig
from canonnav.runtime import Planner
from canonnav.runtime.planner import UntrainedModelWarning

from .head_data import HeadData, cache_key
from .head_eval import check_heads
from .head_fit import fit_head
from .probes import collect
from .refit_config import RefitConfig
from .refit_model_dir import head_fields, write_model

__all__ = ["refit"]


def _head_config(planner: Planner, ring: tuple[float, ...] | None, ring_points: int | None, hidden: int | None,
                 context: int | None) -> ModelConfig:
    """The model's network configuration with the head's shape overridden where given (validated)."""
    cfg = ModelConfig.from_dict(planner.manifest.network)
    head_cfg = {"trav_ring": tuple(ring) if ring is not None else cfg.trav_ring,
                "trav_ring_points": ring_points if ring_points is not None else cfg.trav_ring_points,
                "trav_hidden": hidden if hidden is not None else cfg.trav_hidden,
                "trav_context": context if context is not None else cfg.trav_context}
    return replace(cfg, **head_cfg)  # ModelConfig validates the head's shape


def _collect_or_load(planner: Planner, data: Path, rc: RefitConfig, d_robot: float, cache: Path | None,
                     progress: bool) -> tuple[HeadData, str]:
    """The head's training set, read from ``cache`` when it exists (and matches), else collected (and cached)."""
    key = cache_key(planner, data, rc, d_robot)
    if cache is not None and Path(cache).exists():
        return HeadData.load(Path(cache), key), "cache"
    hd = collect(planner, data, rc, d_robot, progress=progress)
    if cache is not None:
        hd.save(Path(cache), key)
    return hd, "planner"


def refit(model: Path, data: Path, out: Path, rc: RefitConfig, d_robot: float = 0.25,
          max_minutes: float | None = None, threads: int | None = None, progress: bool = True,
          name: str | None = None, ring: tuple[float, ...] | None = None, ring_points: int | None = None,
          hidden: int | None = None, context: int | None = None, cache: Path | None = None) -> dict[str, Any]:
    """The whole command: collect (or read ``cache``), fit, check against the model's own head on the held-out
    shards, write. ``cache``: an .npz of the collected paths, written after collecting and read instead of
    collecting when it exists and was collected from the same model graphs, data and settings."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UntrainedModelWarning)
        planner = Planner.load(model, threads=threads)
    if out.exists():
        raise FileExistsError(f"{out} exists; choose a new --out")
    cfg = _head_config(planner, ring, ring_points, hidden, context)
    t0 = time.perf_counter()
    hd, collected = _collect_or_load(planner, data, rc, d_robot, cache, progress)
    collect_min = (time.perf_counter() - t0) / 60
    head, fit = fit_head(cfg, hd, rc, max_minutes=max_minutes, progress=progress)
    record = {
        "data": str(data), "samples": int(len(hd.f_image)), "paths": int(len(hd.paths)),
        "held_out_samples": int(hd.holdout.sum()), "d_robot": d_robot,
        "config": {k: getattr(rc, k) for k in rc.__dataclass_fields__}, "collected_by": collected,
        "collect_minutes": collect_min, **fit, "head": head_fields(cfg),
        "check": check_heads(planner, head, hd, rc, d_robot),
    }
    write_model(Path(model), out, head, record, name=name)
    return record
