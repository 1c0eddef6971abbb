"""Training-time geometry: yaw and flip augmentation, trajectory resampling, height normalization.

Augmentation (Supplementary S2.2): a yaw psi in [-15, 15] deg replaces R_pitch^{-1} by R_yaw R_pitch^{-1} in
Eq. 3 (``canonicalize(..., yaw_deg=psi)``), and an optional horizontal flip mirrors the canonical image
about the principal column c~x. Every robot-frame quantity (trajectory, goal, SoR target) goes through the
same map, p_aug = F(R(-psi) p) with F(x, y) = (x, -y), so a ground point's pixel and its trajectory point
stay matched. Label maps are not rotated: losses map waypoints back with ``bev.inverse_augment``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from canonnav.runtime.canonicalize import CanonicalCamera
from canonnav.runtime.geometry import to_yawed_view

__all__ = ["Augmentation", "augment_points", "flip_canonical", "resample_waypoints"]


@dataclass(frozen=True)
class Augmentation:
    """One draw: yaw in degrees (positive = view turned left) and a horizontal flip."""

    yaw_deg: float = 0.0
    flip: bool = False

    @classmethod
    def draw(cls, rng: np.random.Generator, max_yaw_deg: float, flip_probability: float) -> Augmentation:
        return cls(float(rng.uniform(-max_yaw_deg, max_yaw_deg)), bool(rng.random() < flip_probability))


def augment_points(points: np.ndarray, aug: Augmentation) -> np.ndarray:
    """(..., 2) robot-frame points -> the same points in the augmented view's frame."""
    out = to_yawed_view(points, aug.yaw_deg)
    if aug.flip:
        out = out * np.array([1.0, -1.0])
    return out


def flip_canonical(image: np.ndarray, canonical: CanonicalCamera) -> np.ndarray:
    """Mirror a canonical image (H, W, ...) about the column u = c~x: u -> 2 c~x - u.

    For integer 2 c~x this is an exact column permutation; columns whose mirror falls outside the image
    become 0 (black / invalid). y -> -y in Eq. 5 gives u~' = 2 c~x - u~, which is what this implements.
    """
    two_cx = 2.0 * canonical.cx
    if not float(two_cx).is_integer():
        raise ValueError(f"flip needs an integer 2 * cx, got cx = {canonical.cx!r}")
    w = image.shape[1]
    src = int(two_cx) - np.arange(w)  # destination column u takes source column 2cx - u
    out = np.zeros_like(image)
    ok = (src >= 0) & (src < w)
    out[:, ok] = image[:, src[ok]]
    return out


def resample_waypoints(trajectory: np.ndarray, num: int, spacing: float) -> np.ndarray:
    """Expert path (M, 2) metres -> (num, 2) waypoints every ``spacing`` m of arc length from the origin.

    The path is taken to start at the robot (the origin is prepended when the first point is not it);
    beyond the path's end the last point repeats (the expert stopped there).
    """
    pts = np.asarray(trajectory, np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or not np.all(np.isfinite(pts)):
        raise ValueError(f"trajectory must be finite (M, 2), got shape {pts.shape}")
    if len(pts) == 0 or np.hypot(*pts[0]) > 1e-9:
        pts = np.vstack([np.zeros((1, 2)), pts])
    seg = np.hypot(*np.diff(pts, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    keep = np.concatenate([[True], seg > 1e-12])  # drop repeated points so arc is strictly increasing
    arc, pts = arc[keep], pts[keep]
    targets = np.minimum(spacing * np.arange(1, num + 1), arc[-1])
    return np.stack([np.interp(targets, arc, pts[:, 0]), np.interp(targets, arc, pts[:, 1])], -1)

