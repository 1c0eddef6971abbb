"""The traversability head's training set collected from a model (``training.probes.collect``), and its cache.

The cache is one .npz keyed by :func:`cache_key`: what the collected paths depend on, so a cache collected
from another model, dataset or collection setting is refused instead of silently reused.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from canonnav.runtime import Planner
from canonnav.runtime.manifest import sha256_file

from .refit_config import RefitConfig

__all__ = ["HeadData", "cache_key"]


@dataclass
class HeadData:
    """The head's training set: per sample its f_I, and per path the waypoints, targets and image index."""

    f_image: np.ndarray  # (S, C, Hf, Wf) float16
    paths: np.ndarray  # (P, N, 2) float32, height-normalized camera-ground frame (the head's input)
    targets: np.ndarray  # (P, N) float32 q* (0, 1 or the out-of-view value)
    image: np.ndarray  # (P,) int64 sample of each path
    kind: np.ndarray  # (P,) int8: 0 candidate, 1 expert, 2 probe
    holdout: np.ndarray  # (S,) bool: sample in a held-out shard
    sdf: np.ndarray  # (P, N) float32 the label SDF at each waypoint, m (the margin the targets threshold)

    def select(self, held_out: bool) -> np.ndarray:
        """Indices (P',) of the paths whose sample is (not) held out."""
        return np.flatnonzero(self.holdout[self.image] == held_out)

    def per_image(self, idx: np.ndarray, q_of: Callable[[np.ndarray, np.ndarray], Any], out: Any) -> Any:
        """Fill ``out`` (len(idx), N) with ``q_of(paths (P', N, 2), f_image (1, C, Hf, Wf))`` per sample of the
        paths ``idx`` (float32 numpy inputs; the head takes one image's f_I per call, as at inference)."""
        imgs = self.image[idx]
        for s in np.unique(imgs):
            rows = np.flatnonzero(imgs == s)
            out[rows] = q_of(self.paths[idx[rows]], self.f_image[s: s + 1].astype(np.float32))
        return out

    def save(self, path: Path, key: dict[str, Any]) -> None:
        """Write every array and ``key`` (what the data was collected from, :func:`cache_key`) to one .npz."""
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".part.npz")
        np.savez(tmp, key=np.array(json.dumps(key, sort_keys=True)),
                 **{f: getattr(self, f) for f in self.__dataclass_fields__})
        tmp.replace(path)

    @classmethod
    def load(cls, path: Path, key: dict[str, Any]) -> HeadData:
        """Read a :meth:`save`d file; ValueError naming the fields where its key differs from ``key``."""
        with np.load(path) as z:
            stored = json.loads(str(z["key"]))
            diff = sorted(k for k in set(stored) | set(key) if stored.get(k) != key.get(k))
            if diff:
                raise ValueError(f"--cache {path}: collected from another model, data or collection setting "
                                 f"({', '.join(f'{k}: {stored.get(k)!r} != {key.get(k)!r}' for k in diff)}); "
                                 "delete it or choose another --cache")
            return cls(**{f: z[f] for f in cls.__dataclass_fields__})


def cache_key(planner: Planner, data: Path, rc: RefitConfig, d_robot: float) -> dict[str, Any]:
    """What ``collect``'s output depends on: the graphs that make the candidates and f_I, the dataset
    index, and the collection settings (the fit settings and the head's shape are free to change)."""
    m = planner.manifest.to_dict()
    index = sha256_file(Path(data) / "dataset.json")
    # everything the candidates depend on: the three graphs, the sampler's schedule and normalization, the network
    planning = {k: v for k, v in m.items() if k not in ("name", "graphs", "provenance", "traversability", "export")}
    planning["network"] = {k: v for k, v in m["network"].items() if not k.startswith("trav_")}
    return {"graphs": {g: m["graphs"][g]["sha256"] for g in ("encoder", "sor_head", "denoiser")},
            "planning_sha256": hashlib.sha256(json.dumps(planning, sort_keys=True, default=str).encode()).hexdigest(),
            "data": str(Path(data).resolve()), "dataset_index_sha256": index, "d_robot": d_robot,
            **{k: getattr(rc, k) for k in ("probes", "holdout", "max_fan_deg", "max_turn_deg", "seed")}}
