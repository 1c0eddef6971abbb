"""Pseudo-labels (Supplementary S1.2): BEV collision map, its signed distance field, the Scope-of-Reach target.

Robot frame x forward, y left, metres; the camera sits at the origin at height h, pitch positive down.
A map's rows index x and its columns y; cell (i, j) has its centre at
x = x_min + (i + 0.5) res, y = y_min + (j + 0.5) res. Collision maps are int8: 1 occupied, 0 free,
-1 unknown (behind the camera, outside the image, in the near-field blind region below it, or outside
the calibrated distortion extent, the cases ``runtime.canonicalize`` masks for the image warp).

Labels file ``DATASET/labels/<shard name>.npz`` (``np.savez_compressed``, no pickles), S samples:

    meta        () str            JSON: version 1, resolution_m, x_min, x_max, y_min, y_max (the stored
                                  crop), full_extent {x_min, x_max, y_min, y_max}, sdf_no_obstacle_m,
                                  collision_fraction, resample_m, shard, shard_sha256, shard_size, footprint
    coll        (S, Hx, Wy) int8  collision map, cropped
    sdf         (S, Hx, Wy) f16   signed distance (m) to the nearest occupied cell centre, cropped
    sor_target  (S, 2) float32    SoR target, metres, robot frame
    sor_index   (S,) int32        its index among the resampled poses; -1 = the robot origin
    sor_reason  (S,) int8         why the walk stopped: 0 reached the end, 1 collision, 2 left the view

float16 SDF: |sdf| < 2 m keeps an absolute error < 0.5 mm (spacing 2^-10 m in [1, 2)); the relative
error is < 2^-11 everywhere (8 mm at 16-32 m, far from anything the losses threshold).
"""

from __future__ import annotations

import json
import logging
import os
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from canonnav.dataset import DatasetIndex, Footprint, Sample, Shard, camera_from_sample
from canonnav.runtime.manifest import sha256_file

from .bev_labels import UNKNOWN, Extent, bev_collision_map, crop, signed_distance
from .sor_labels import blind_poses, resample_path, sor_target

__all__ = ["LABELS_VERSION", "LabelConfig", "Labels", "label_sample", "label_shard", "load_labels",
           "labels_are_current"]

logger = logging.getLogger(__name__)

LABELS_VERSION = 1


@dataclass(frozen=True)
class LabelConfig:
    """How labels are computed (S1.2); every field is recorded in the labels file's meta."""

    # Full collision map per S1.2 (32 m forward, 32 m to either side, 0.1 m cells) and the stored crop.
    resolution_m: float = 0.1
    full_x: tuple[float, float] = (0.0, 32.0)
    full_y: tuple[float, float] = (-32.0, 32.0)
    crop_x: tuple[float, float] = (-2.0, 14.0)
    crop_y: tuple[float, float] = (-8.0, 8.0)
    # Scope of Reach: resampling step (m) and the occupied share of footprint cells that is a collision.
    resample_m: float = 0.33
    collision_fraction: float = 0.3
    # SDF value (m) of every cell of a map without any occupied cell (minus it when all are occupied).
    sdf_no_obstacle_m: float = 100.0

    def __post_init__(self) -> None:
        full, crop_ = self.full_extent, self.crop_extent  # validates both
        for name, off in (("crop_x", crop_.x_min - full.x_min), ("crop_y", crop_.y_min - full.y_min)):
            if abs(off / self.resolution_m - round(off / self.resolution_m)) > 1e-6:
                raise ValueError(f"{name} {getattr(self, name)!r} is not aligned with the full map's cells")
        if not self.resample_m > 0:
            raise ValueError(f"resample_m must be > 0, got {self.resample_m!r}")
        if not 0 < self.collision_fraction <= 1:
            raise ValueError(f"collision_fraction must be in (0, 1], got {self.collision_fraction!r}")
        if not self.sdf_no_obstacle_m > 0:
            raise ValueError(f"sdf_no_obstacle_m must be > 0, got {self.sdf_no_obstacle_m!r}")

    @property
    def full_extent(self) -> Extent:
        return Extent(*self.full_x, *self.full_y, self.resolution_m)

    @property
    def crop_extent(self) -> Extent:
        return Extent(*self.crop_x, *self.crop_y, self.resolution_m)

    def meta(self) -> dict[str, Any]:
        """The config part of a labels file's meta (what ``labels_are_current`` compares)."""
        return {"version": LABELS_VERSION, "resolution_m": self.resolution_m, **self.crop_extent.to_json(),
                "full_extent": self.full_extent.to_json(), "sdf_no_obstacle_m": self.sdf_no_obstacle_m,
                "collision_fraction": self.collision_fraction, "resample_m": self.resample_m}




def label_sample(sample: Sample, footprint: Footprint, config: LabelConfig) -> dict[str, np.ndarray]:
    """Labels of one sample: coll (Hx, Wy) int8 and sdf (Hx, Wy) float16 on the crop, sor_target (2,)
    float32, sor_index () int32, sor_reason () int8. The SDF is computed on the full map padded with
    unknown cells to cover the crop, so obstacles outside the crop still count."""
    full, crop_ext = config.full_extent, config.crop_extent
    work = full.union(crop_ext)
    camera = camera_from_sample(sample)
    coll_full = bev_collision_map(sample.mask, camera, full)
    coll_work = crop(coll_full, full, work, UNKNOWN)
    sdf_work = signed_distance(coll_work, config.resolution_m, config.sdf_no_obstacle_m)
    poses, headings = resample_path(sample.trajectory, config.resample_m)  # base frame, from the robot
    poses = sample.to_camera_ground(poses)  # the maps are in the camera's ground frame (headings unchanged)
    sor = sor_target(poses, headings, coll_full, full, footprint, config.collision_fraction,
                     blind_poses(poses, camera, full), origin=sample.to_camera_ground(np.zeros(2)))
    return {"coll": crop(coll_work, work, crop_ext, UNKNOWN),
            "sdf": crop(sdf_work, work, crop_ext, config.sdf_no_obstacle_m).astype(np.float16),
            "sor_target": sor.target.astype(np.float32), "sor_index": np.int32(sor.index),
            "sor_reason": np.int8(sor.reason)}


def label_shard(shard_path: str | Path, out_path: str | Path, config: LabelConfig | None = None) -> int:
    """Label every sample of a shard and write ``out_path`` atomically (tmp file + rename); returns S."""
    config = config or LabelConfig()
    shard_path, out_path = Path(shard_path), Path(out_path)
    start = time.perf_counter()
    sha, size = sha256_file(shard_path), shard_path.stat().st_size
    shard = Shard(shard_path)
    rows = [label_sample(shard.sample(i), shard.footprint, config) for i in range(len(shard))]
    meta = {**config.meta(), "shard": shard_path.name, "shard_sha256": sha, "shard_size": size,
            "footprint": shard.footprint.to_json()}
    arrays = {key: np.stack([r[key] for r in rows]) for key in rows[0]}
    out_path.parent.mkdir(parents=True, exist_ok=True)
    tmp = out_path.with_name(f".{out_path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            np.savez_compressed(f, meta=np.array(json.dumps(meta)), **arrays)
        os.replace(tmp, out_path)
    finally:
        tmp.unlink(missing_ok=True)
    logger.info("labelled %s: %d samples in %.2f s", shard_path.name, len(rows), time.perf_counter() - start)
    return len(rows)


@dataclass(frozen=True)
class Labels:
    """One labels file: meta (dict) and arrays coll (S, Hx, Wy) int8, sdf (S, Hx, Wy) float16,
    sor_target (S, 2) float32, sor_index (S,) int32, sor_reason (S,) int8."""

    meta: dict[str, Any]
    coll: np.ndarray
    sdf: np.ndarray
    sor_target: np.ndarray
    sor_index: np.ndarray
    sor_reason: np.ndarray

    def __len__(self) -> int:
        return len(self.sor_index)

    @property
    def extent(self) -> Extent:
        m = self.meta
        return Extent(m["x_min"], m["x_max"], m["y_min"], m["y_max"], m["resolution_m"])

    def row(self, i: int) -> dict[str, np.ndarray]:
        return {k: getattr(self, k)[i] for k in ("coll", "sdf", "sor_target", "sor_index", "sor_reason")}


def load_labels(path: str | Path) -> Labels:
    """Read a labels file; ValueError when it is not labels v1."""
    with np.load(path, allow_pickle=False) as z:
        keys = ("meta", "coll", "sdf", "sor_target", "sor_index", "sor_reason")
        missing = [k for k in keys if k not in z.files]
        if missing:
            raise ValueError(f"{path}: not a labels file, missing arrays {missing}")
        meta = json.loads(str(z["meta"]))
        if meta.get("version") != LABELS_VERSION:
            raise ValueError(f"{path}: labels version {meta.get('version')!r}, expected {LABELS_VERSION}")
        return Labels(meta, *(z[k] for k in keys[1:]))


def labels_are_current(dataset_index: DatasetIndex, shard_path: str | Path, config: LabelConfig | None = None) -> bool:
    """True when the shard's labels exist, are v1, were made from this exact shard content (sha256) and,
    when ``config`` is given, with that config. A touched but unchanged shard stays current."""
    shard_path = Path(shard_path)
    path = dataset_index.label_path(shard_path)
    try:
        with np.load(path, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"]))
    except (OSError, EOFError, ValueError, KeyError, zipfile.BadZipFile):  # missing, partial or not labels
        return False
    if meta.get("version") != LABELS_VERSION:
        return False
    if config is not None and any(meta.get(k) != v for k, v in config.meta().items()):
        return False
    if not shard_path.is_file() or meta.get("shard_size") != shard_path.stat().st_size:
        return False
    return meta.get("shard_sha256") == sha256_file(shard_path)

