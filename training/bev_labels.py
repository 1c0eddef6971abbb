"""Pseudo-label geometry (Supplementary S1.2): the BEV grid, the flat-ground collision map and its SDF.

Robot frame x forward, y left, metres; the camera sits at the origin at height h, pitch positive down.
A map's rows index x and its columns y; cell (i, j) has its centre at
x = x_min + (i + 0.5) res, y = y_min + (j + 0.5) res. Collision maps are int8: 1 occupied, 0 free,
-1 unknown (behind the camera, outside the image, in the near-field blind region below it, or outside
the calibrated distortion extent, the cases ``runtime.canonicalize`` masks for the image warp).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np
from scipy import ndimage

from canonnav.runtime.camera import Camera
from canonnav.runtime.canonicalize import BEHIND_EPS, rotation_level_from_camera, within_lens_view

__all__ = ["UNKNOWN", "FREE", "OCCUPIED", "Extent", "ground_in_camera", "bev_collision_map", "signed_distance",
           "crop"]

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

    def centre_of(self, xy: np.ndarray) -> np.ndarray:
        """Centre (..., 2) metres of the cell holding each point (..., 2), on or off the grid."""
        r = self.resolution_m
        i = np.floor((xy[..., 0] - self.x_min) / r)
        j = np.floor((xy[..., 1] - self.y_min) / r)
        return np.stack([self.x_min + (i + 0.5) * r, self.y_min + (j + 0.5) * r], axis=-1)

    def union(self, other: Extent) -> Extent:
        return Extent(min(self.x_min, other.x_min), max(self.x_max, other.x_max),
                      min(self.y_min, other.y_min), max(self.y_max, other.y_max), self.resolution_m)

    def to_json(self) -> dict[str, float]:
        return {"x_min": self.x_min, "x_max": self.x_max, "y_min": self.y_min, "y_max": self.y_max}


def ground_in_camera(xy: np.ndarray, camera: Camera) -> np.ndarray:
    """Ground points (N, 2) robot frame -> source-camera coordinates (N, 3), X right, Y down, Z forward."""
    level = np.stack([-xy[:, 1], np.full(len(xy), camera.height_m), xy[:, 0]], axis=-1)  # level camera frame
    return level @ rotation_level_from_camera(camera.pitch_deg, 0.0, camera.roll_deg, camera.yaw_deg)  # R^T p


@functools.lru_cache(maxsize=8)
def _pixel_lookup(camera: Camera, extent: Extent) -> np.ndarray:
    """Flat index v * W + u (Hx * Wy,) int64 of each cell centre's nearest pixel; -1 where unknown."""
    width, height = camera.image_size  # type: ignore[misc]
    pts = ground_in_camera(extent.cell_centres().reshape(-1, 2), camera)  # (N, 3)
    out = np.full(len(pts), -1, np.int64)
    front = np.flatnonzero(pts[:, 2] / np.linalg.norm(pts, axis=1) > BEHIND_EPS)  # same test as the warp
    normalized = pts[front, :2] / pts[front, 2:]  # (F, 2)
    if camera.fisheye:  # OpenCV's fisheye model (the warp's cv2.fisheye maps)
        uv, _ = cv2.fisheye.projectPoints(pts[front].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.K(),
                                          camera.dist_array())
        uv = uv.reshape(-1, 2)
    elif camera.dist is None:
        uv = normalized * [camera.fx, camera.fy] + [camera.cx, camera.cy]
    else:
        uv, _ = cv2.projectPoints(pts[front].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.K(),
                                  camera.dist_array())
        uv = uv.reshape(-1, 2)
    uv = np.where(np.isfinite(uv), uv, -1.0)
    u, v = np.floor(uv[:, 0] + 0.5).astype(np.int64), np.floor(uv[:, 1] + 0.5).astype(np.int64)
    inside = (u >= 0) & (u < width) & (v >= 0) & (v < height)
    if camera.dist is not None:  # the polynomial (a fisheye's beyond its fold) images far-off rays: drop them
        inside[inside] &= within_lens_view(normalized[inside], camera)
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


