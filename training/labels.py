"""Pseudo-labels (Supplementary S3): BEV collision map, its signed distance field, the Scope-of-Reach target.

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

import functools
import json
import logging
import os
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import cv2
import numpy as np
from scipy import ndimage

from canonnav.runtime.camera import Camera
from canonnav.runtime.canonicalize import (
    BEHIND_EPS,
    _inside_polygon,
    _undistorted_border,
    rotation_level_from_camera,
)
from canonnav.runtime.manifest import sha256_file

from .dataset_format import DatasetIndex, Footprint, Sample, Shard

__all__ = ["LABELS_VERSION", "SOR_END", "SOR_COLLISION", "SOR_OUT_OF_VIEW", "Extent", "LabelConfig", "Labels",
           "SoR", "camera_from_sample", "bev_collision_map", "signed_distance", "crop", "resample_path",
           "footprint_fraction", "in_blind_region", "sor_target", "label_sample", "label_shard", "load_labels",
           "labels_are_current"]

logger = logging.getLogger(__name__)

LABELS_VERSION = 1
SOR_END, SOR_COLLISION, SOR_OUT_OF_VIEW = 0, 1, 2
UNKNOWN, FREE, OCCUPIED = -1, 0, 1


@dataclass(frozen=True)
class Extent:
    """An axis-aligned BEV grid: x in [x_min, x_max), y in [y_min, y_max), square cells of resolution_m."""

    x_min: float
    x_max: float
    y_min: float
    y_max: float
    resolution_m: float

    def __post_init__(self) -> None:
        if not self.resolution_m > 0:
            raise ValueError(f"resolution_m must be > 0, got {self.resolution_m!r}")
        for lo, hi in (("x_min", "x_max"), ("y_min", "y_max")):
            n = (getattr(self, hi) - getattr(self, lo)) / self.resolution_m
            if not n >= 1 or abs(n - round(n)) > 1e-6:
                raise ValueError(f"{lo}..{hi} must span a whole number (>= 1) of cells, got {n!r}")

    @property
    def shape(self) -> tuple[int, int]:
        """(Hx, Wy) in cells."""
        r = self.resolution_m
        return round((self.x_max - self.x_min) / r), round((self.y_max - self.y_min) / r)

    def cell_centres(self) -> np.ndarray:
        """Cell centres (Hx, Wy, 2) metres."""
        hx, wy = self.shape
        x = self.x_min + (np.arange(hx) + 0.5) * self.resolution_m
        y = self.y_min + (np.arange(wy) + 0.5) * self.resolution_m
        return np.stack(np.meshgrid(x, y, indexing="ij"), axis=-1)

    def cell_of(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Cell (row, col) int64 of points (..., 2) and whether they lie on the grid (...) bool."""
        i = np.floor((xy[..., 0] - self.x_min) / self.resolution_m).astype(np.int64)
        j = np.floor((xy[..., 1] - self.y_min) / self.resolution_m).astype(np.int64)
        hx, wy = self.shape
        return i, j, (i >= 0) & (i < hx) & (j >= 0) & (j < wy)

    def union(self, other: Extent) -> Extent:
        return Extent(min(self.x_min, other.x_min), max(self.x_max, other.x_max),
                      min(self.y_min, other.y_min), max(self.y_max, other.y_max), self.resolution_m)

    def to_json(self) -> dict[str, float]:
        return {"x_min": self.x_min, "x_max": self.x_max, "y_min": self.y_min, "y_max": self.y_max}


@dataclass(frozen=True)
class LabelConfig:
    """How labels are computed (S3); every field is recorded in the labels file's meta."""

    # Full collision map per S3 (32 m forward, 32 m to either side, 0.1 m cells) and the stored crop.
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


def camera_from_sample(sample: Sample) -> Camera:
    """The sample's Camera (K skew is ignored; image_size from the image)."""
    k = np.asarray(sample.K, np.float64)
    dist = tuple(np.asarray(sample.dist, np.float64).ravel()) if len(sample.dist) else None
    return Camera(fx=k[0, 0], fy=k[1, 1], cx=k[0, 2], cy=k[1, 2], pitch_deg=sample.pitch_deg,
                  height_m=sample.height_m, dist=dist, image_size=(sample.image.shape[1], sample.image.shape[0]))


def _ground_in_camera(xy: np.ndarray, camera: Camera) -> np.ndarray:
    """Ground points (N, 2) robot frame -> source-camera coordinates (N, 3), X right, Y down, Z forward."""
    level = np.stack([-xy[:, 1], np.full(len(xy), camera.height_m), xy[:, 0]], axis=-1)  # level camera frame
    return level @ rotation_level_from_camera(camera.pitch_deg)  # R^T p per row: level -> source


@functools.lru_cache(maxsize=8)
def _pixel_lookup(camera: Camera, extent: Extent) -> np.ndarray:
    """Flat index v * W + u (Hx * Wy,) int64 of each cell centre's nearest pixel; -1 where unknown."""
    width, height = camera.image_size  # type: ignore[misc]
    pts = _ground_in_camera(extent.cell_centres().reshape(-1, 2), camera)  # (N, 3)
    out = np.full(len(pts), -1, np.int64)
    front = np.flatnonzero(pts[:, 2] / np.linalg.norm(pts, axis=1) > BEHIND_EPS)  # same test as the warp
    normalized = pts[front, :2] / pts[front, 2:]  # (F, 2)
    if camera.dist is None:
        uv = normalized * [camera.fx, camera.fy] + [camera.cx, camera.cy]
    else:
        uv, _ = cv2.projectPoints(pts[front].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.K(),
                                  camera.dist_array())
        uv = uv.reshape(-1, 2)
    uv = np.where(np.isfinite(uv), uv, -1.0)
    u, v = np.floor(uv[:, 0] + 0.5).astype(np.int64), np.floor(uv[:, 1] + 0.5).astype(np.int64)
    inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
    if camera.dist is not None:  # the polynomial folds far-off rays back into the image: drop them
        inside[inside] &= _inside_polygon(normalized[inside], _undistorted_border(camera))
    out[front[inside]] = v[inside] * width + u[inside]
    out.flags.writeable = False  # shared through the cache
    return out


def bev_collision_map(mask: np.ndarray, camera: Camera, extent: Extent) -> np.ndarray:
    """M_coll: each cell centre (x, y, 0) projected with the real camera, nearest pixel of the mask.

    mask (H, W) bool, True = traversable -> (Hx, Wy) int8: 1 occupied, 0 free, -1 unknown.
    """
    mask = np.asarray(mask, bool)
    camera = camera.with_image_size(mask.shape[1], mask.shape[0])
    idx = _pixel_lookup(camera, extent)
    blocked = ~mask.ravel()[np.maximum(idx, 0)]
    coll = np.where(idx >= 0, blocked.astype(np.int8), np.int8(UNKNOWN))
    return coll.reshape(extent.shape).astype(np.int8)


def signed_distance(coll: np.ndarray, resolution_m: float, no_obstacle_m: float = 100.0) -> np.ndarray:
    """M_sdf (Hx, Wy) float32 metres from coll (Hx, Wy): distance from each cell centre to the nearest
    occupied centre, or minus the distance to the nearest non-occupied centre inside obstacles; unknown
    counts as free. No occupied cell: +no_obstacle_m everywhere; all occupied: -no_obstacle_m."""
    occupied = np.asarray(coll) == OCCUPIED
    if not occupied.any() or occupied.all():
        return np.full(occupied.shape, -no_obstacle_m if occupied.any() else no_obstacle_m, np.float32)
    sdf = ndimage.distance_transform_edt(~occupied, sampling=resolution_m).astype(np.float32)
    # Inside distances only on the obstacles' bounding box plus a one-cell ring: that ring is free and
    # clamping any farther free cell onto it brings it closer, so the result is the same as on the full map.
    (r0, c0), (r1, c1) = np.argwhere(occupied).min(0), np.argwhere(occupied).max(0)
    box = np.s_[max(r0 - 1, 0): r1 + 2, max(c0 - 1, 0): c1 + 2]
    inside = ndimage.distance_transform_edt(occupied[box], sampling=resolution_m)
    sdf[box] = np.where(occupied[box], -inside, sdf[box])
    return sdf


def crop(grid: np.ndarray, src: Extent, dst: Extent, fill: float) -> np.ndarray:
    """The part of ``grid`` (src.shape) on ``dst`` (dst.shape, same dtype); cells off src get ``fill``.
    Both extents must share the resolution and cell alignment."""
    i0 = round((dst.x_min - src.x_min) / src.resolution_m)
    j0 = round((dst.y_min - src.y_min) / src.resolution_m)
    (hs, ws), (hd, wd) = src.shape, dst.shape
    out = np.full((hd, wd), fill, grid.dtype)
    ri, rj = slice(max(i0, 0), min(i0 + hd, hs)), slice(max(j0, 0), min(j0 + wd, ws))
    if ri.start < ri.stop and rj.start < rj.stop:
        out[ri.start - i0: ri.stop - i0, rj.start - j0: rj.stop - j0] = grid[ri, rj]
    return out


def resample_path(traj: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """Poses every ``step`` m of arc length along traj (M, 2), measured from its first point (at or near
    the robot, which is not itself a pose): s = step, 2 step, ... <= length. Non-finite rows are dropped.
    Returns positions (K, 2) and headings (K,) radians, the direction of the polyline segment at each."""
    pts = np.asarray(traj, np.float64)
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    if len(pts) < 2:
        return np.zeros((0, 2)), np.zeros(0)
    seg = np.diff(pts, axis=0)  # (M-1, 2)
    length = np.hypot(seg[:, 0], seg[:, 1])
    keep = length > 1e-9
    seg, length, starts = seg[keep], length[keep], pts[:-1][keep]
    if not len(seg):
        return np.zeros((0, 2)), np.zeros(0)
    s0 = np.concatenate([[0.0], np.cumsum(length)])  # arc length at each segment start, (M'+1,)
    q = step * np.arange(1, int(np.floor(s0[-1] / step + 1e-9)) + 1)  # (K,)
    k = np.clip(np.searchsorted(s0, q, side="right") - 1, 0, len(seg) - 1)
    poses = starts[k] + ((q - s0[k]) / length[k])[:, None] * seg[k]
    return poses, np.arctan2(seg[k, 1], seg[k, 0])


def footprint_fraction(poses: np.ndarray, headings: np.ndarray, coll: np.ndarray, extent: Extent,
                       footprint: Footprint) -> np.ndarray:
    """Occupied share (K,) of the footprint's cells at each pose (K, 2) with heading (K,).

    The denominator is ALL footprint cells: cells off the map or unknown count as not occupied."""
    offsets, _ = footprint.cell_mask(extent.resolution_m)  # (F, 2) metres
    c, s = np.cos(headings)[:, None], np.sin(headings)[:, None]  # (K, 1)
    x = poses[:, :1] + c * offsets[:, 0] - s * offsets[:, 1]  # (K, F)
    y = poses[:, 1:] + s * offsets[:, 0] + c * offsets[:, 1]
    i, j, on = extent.cell_of(np.stack([x, y], axis=-1))
    occupied = on & (coll[np.where(on, i, 0), np.where(on, j, 0)] == OCCUPIED)
    return occupied.sum(axis=1) / max(len(offsets), 1)


def in_blind_region(points: np.ndarray, camera: Camera) -> np.ndarray:
    """True (N,) where ground points (N, 2) are in front of the camera but below the image's bottom edge
    (v > H - 0.5, between its left and right ends): the near-field blind region."""
    width, height = camera.image_size  # type: ignore[misc]
    pts = _ground_in_camera(np.asarray(points, np.float64).reshape(-1, 2), camera)  # (N, 3)
    front = pts[:, 2] / np.linalg.norm(pts, axis=1) > BEHIND_EPS
    xn, yn = (pts[:, :2] / np.where(front, pts[:, 2], 1.0)[:, None]).T
    bottom = np.stack([np.linspace(-0.5, width - 0.5, 64), np.full(64, height - 0.5)], axis=-1)  # (64, 2) pixels
    if camera.dist is None:
        edge = (bottom - [camera.cx, camera.cy]) / [camera.fx, camera.fy]
    else:
        edge = cv2.undistortPoints(bottom.reshape(-1, 1, 2), camera.K(), camera.dist_array()).reshape(-1, 2)
    edge = edge[np.argsort(edge[:, 0])]
    within = (xn >= edge[0, 0]) & (xn <= edge[-1, 0])
    return front & within & (yn > np.interp(xn, edge[:, 0], edge[:, 1]))


class SoR(NamedTuple):
    target: np.ndarray  # (2,) metres
    index: int  # index among the resampled poses, -1 = robot origin
    reason: int  # SOR_END, SOR_COLLISION or SOR_OUT_OF_VIEW


def sor_target(poses: np.ndarray, headings: np.ndarray, coll: np.ndarray, extent: Extent, footprint: Footprint,
               collision_fraction: float = 0.3, blind: np.ndarray | None = None) -> SoR:
    """Scope-of-Reach target (S3) of resampled poses (K, 2) with headings (K,) on coll (Hx, Wy).

    Walk the poses until one collides (>= collision_fraction of its footprint cells occupied; checked
    first) or leaves the view (its own cell unknown or off the map). The target is the last pose before
    it, the robot origin (index -1) when the first pose fails, the final pose when none fails. Leading
    poses flagged in ``blind`` (K,) bool, the near-field blind region the robot drives through before the
    ground becomes visible, are excluded from the view test (S3), not treated as leaving the view."""
    if not len(poses):
        return SoR(np.zeros(2), -1, SOR_END)
    collides = footprint_fraction(poses, headings, coll, extent, footprint) >= collision_fraction - 1e-9
    i, j, on = extent.cell_of(poses)
    unseen = ~on | (coll[np.where(on, i, 0), np.where(on, j, 0)] == UNKNOWN)
    if blind is not None:
        unseen &= ~np.logical_and.accumulate(blind & unseen)  # only the leading run is excused
    fails = collides | unseen
    if not fails.any():
        return SoR(poses[-1].copy(), len(poses) - 1, SOR_END)
    k = int(np.argmax(fails))
    target = poses[k - 1].copy() if k > 0 else np.zeros(2)
    return SoR(target, k - 1, SOR_COLLISION if collides[k] else SOR_OUT_OF_VIEW)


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
    poses, headings = resample_path(sample.trajectory, config.resample_m)
    sor = sor_target(poses, headings, coll_full, full, footprint, config.collision_fraction,
                     in_blind_region(poses, camera))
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
