"""The Scope-of-Reach target (Supplementary S1.2): walk the resampled expert path with the robot footprint
until a pose collides (>= 30 % of its cells occupied) or leaves the camera's view."""

from __future__ import annotations

from typing import NamedTuple

import cv2
import numpy as np

from canonnav.dataset import Footprint
from canonnav.runtime.camera import Camera
from canonnav.runtime.canonicalize import BEHIND_EPS, rotation_level_from_camera, within_lens_view
from canonnav.runtime.fisheye import lens_limit, theta_distorted, theta_from_distorted
from canonnav.runtime.lens import undistort_pixels

from .bev_labels import OCCUPIED, UNKNOWN, Extent, ground_in_camera

__all__ = ["SOR_END", "SOR_COLLISION", "SOR_OUT_OF_VIEW", "SoR", "resample_path", "footprint_fraction",
           "in_blind_region", "near_field_radius", "blind_poses", "sor_target"]

SOR_END, SOR_COLLISION, SOR_OUT_OF_VIEW = 0, 1, 2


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


def near_field_radius(camera: Camera) -> float:
    """Ground distance (m) from the point under the camera to where the ray of the image's bottom-centre pixel
    (cx, H - 0.5) meets the ground; 0 when that ray does not reach the ground or the lens does not see it."""
    width, height = camera.image_size  # type: ignore[misc]
    pixel = np.array([[[camera.cx, height - 0.5]]])
    if camera.fisheye:
        k = camera.dist_array()
        radius = (height - 0.5 - camera.cy) / camera.fy  # theta_d of the pixel, straight below the centre
        if not radius < float(theta_distorted(np.array(lens_limit(k)), k)):
            return 0.0
        ray = np.array([0.0, np.tan(theta_from_distorted(radius, k))])  # straight below the centre
    elif camera.dist is None:
        ray = (pixel.reshape(2) - [camera.cx, camera.cy]) / [camera.fx, camera.fy]
    else:
        rays, ok = undistort_pixels(pixel.reshape(1, 2), camera)  # a pixel past a lens's fold has no ray
        if not ok[0]:
            return 0.0
        ray = rays[0]
    level = rotation_level_from_camera(camera.pitch_deg, 0.0, camera.roll_deg, camera.yaw_deg) @ [*ray, 1.0]
    if not level[1] > 1e-9:  # at or above the horizon
        return 0.0
    t = camera.height_m / level[1]
    return float(t * np.hypot(level[0], level[2]))


def in_blind_region(points: np.ndarray, camera: Camera) -> np.ndarray:
    """True (N,) where ground points (N, 2) lie in the near-field blind region the robot drives through before
    the ground becomes visible: in front of the camera but below the image's bottom edge (v > H - 0.5, between
    its left and right ends), or within ``near_field_radius`` of the point under the camera (beside or behind
    it: a camera ahead of the base frame's origin has the robot's first stretch of path there)."""
    width, height = camera.image_size  # type: ignore[misc]
    flat = np.asarray(points, np.float64).reshape(-1, 2)
    near = np.hypot(flat[:, 0], flat[:, 1]) < near_field_radius(camera)
    pts = ground_in_camera(flat, camera)  # (N, 3)
    front = pts[:, 2] / np.linalg.norm(pts, axis=1) > BEHIND_EPS
    xn, yn = (pts[:, :2] / np.where(front, pts[:, 2], 1.0)[:, None]).T
    if camera.fisheye:  # forward: the lens sees the ray (below its fold) and images it below the bottom edge
        seen = front & within_lens_view(np.stack([xn, yn], -1), camera)
        uv, _ = cv2.fisheye.projectPoints(np.where(seen[:, None], pts, [0.0, 0.0, 1.0]).reshape(-1, 1, 3),
                                          np.zeros(3), np.zeros(3), camera.K(), camera.dist_array())
        u, v = uv.reshape(-1, 2).T
        return near | (seen & (v > height - 0.5) & (u >= -0.5) & (u <= width - 0.5))
    bottom = np.stack([np.linspace(-0.5, width - 0.5, 64), np.full(64, height - 0.5)], axis=-1)  # (64, 2) pixels
    edge, ok = undistort_pixels(bottom, camera)  # the bottom edge's rays; past a lens's fold none
    if not ok.any():
        return near
    edge = edge[ok]
    edge = edge[np.argsort(edge[:, 0])]
    within = (xn >= edge[0, 0]) & (xn <= edge[-1, 0])
    return near | (front & within & (yn > np.interp(xn, edge[:, 0], edge[:, 1])))


def blind_poses(poses: np.ndarray, camera: Camera, extent: Extent) -> np.ndarray:
    """``in_blind_region`` (K,) of poses (K, 2), tested where ``sor_target``'s view test looks: at the centre
    of each pose's BEV cell (the collision map sees a cell through the nearest pixel of its centre).

    Testing the exact point instead left a pose just inside the image's bottom edge whose cell centre falls
    just below it neither blind nor seen: labelled out of view, its SoR target collapsed onto the robot."""
    return in_blind_region(extent.centre_of(np.asarray(poses, np.float64).reshape(-1, 2)), camera)


class SoR(NamedTuple):
    target: np.ndarray  # (2,) metres
    index: int  # index among the resampled poses, -1 = robot origin
    reason: int  # SOR_END, SOR_COLLISION or SOR_OUT_OF_VIEW


def sor_target(poses: np.ndarray, headings: np.ndarray, coll: np.ndarray, extent: Extent, footprint: Footprint,
               collision_fraction: float = 0.3, blind: np.ndarray | None = None,
               origin: np.ndarray | None = None) -> SoR:
    """Scope-of-Reach target (S1.2) of resampled poses (K, 2) with headings (K,) on coll (Hx, Wy).

    Walk the poses until one collides (>= collision_fraction of its footprint cells occupied; checked
    first) or leaves the view (its own cell unknown or off the map). The target is the last pose before
    it, the robot (index -1; ``origin`` (2,), default 0, where the maps' frame has it) when the first pose
    fails, the final pose when none fails. Leading
    poses flagged in ``blind`` (K,) bool, the near-field blind region the robot drives through before the
    ground becomes visible, are excluded from the view test (S1.2), not treated as leaving the view. Compute
    ``blind`` with ``blind_poses`` so both tests judge the same point (the pose's cell centre)."""
    robot = np.zeros(2) if origin is None else np.asarray(origin, np.float64).reshape(2)
    if not len(poses):
        return SoR(robot.copy(), -1, SOR_END)
    collides = footprint_fraction(poses, headings, coll, extent, footprint) >= collision_fraction - 1e-9
    i, j, on = extent.cell_of(poses)
    unseen = ~on | (coll[np.where(on, i, 0), np.where(on, j, 0)] == UNKNOWN)
    if blind is not None:
        unseen &= ~np.logical_and.accumulate(blind & unseen)  # only the leading run is excused
    fails = collides | unseen
    if not fails.any():
        return SoR(poses[-1].copy(), len(poses) - 1, SOR_END)
    k = int(np.argmax(fails))
    target = poses[k - 1].copy() if k > 0 else robot.copy()
    return SoR(target, k - 1, SOR_COLLISION if collides[k] else SOR_OUT_OF_VIEW)


