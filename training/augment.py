"""Training-time geometry: yaw, flip and view-coverage augmentation, trajectory resampling, height normalization.

Augmentation (Supplementary S2.2): a yaw psi in [-15, 15] deg replaces R_pitch^{-1} by R_yaw R_pitch^{-1} in
Eq. 3 (``canonicalize(..., yaw_deg=psi)``), and an optional horizontal flip mirrors the canonical image
about the principal column c~x. Every robot-frame quantity (trajectory, goal, SoR target) goes through the
same map, p_aug = F(R(-psi) p) with F(x, y) = (x, -y), so a ground point's pixel and its trajectory point
stay matched. Label maps are not rotated: losses map waypoints back with ``bev.inverse_augment``.

View coverage (not in the paper; measured in the README's default-model benchmark): the canonical view is
fixed, but how much of it a camera fills is not. A narrow lens pitched down fills nothing above a few degrees
over the horizon, and a model trained on rigs whose views all reach 20-24 deg above it plans worse there.
``crop_top`` cuts a source image's top rows (the same lens on a smaller sensor: cy moves with the crop, so
every remaining pixel keeps its ray and the warp stays exact), drawn per sample by ``Augmentation.top_crop``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from canonnav.dataset import resample_waypoints  # the demonstrations' resampling (re-exported here)
from canonnav.runtime.camera import MAX_PRINCIPAL_OFFSET
from canonnav.runtime.canonicalize import CanonicalCamera
from canonnav.runtime.geometry import to_yawed_view

__all__ = ["Augmentation", "augment_points", "crop_top", "flip_canonical", "resample_waypoints", "top_edge_deg"]


@dataclass(frozen=True)
class Augmentation:
    """One draw: yaw in degrees (positive = view turned left), a horizontal flip, and ``top_crop``: None (keep
    the image) or u in [0, 1], the share of the way from the lowest allowed top edge (u = 0) to the camera's own
    (u = 1) at which the cropped image's top edge lies (``crop_top``)."""

    yaw_deg: float = 0.0
    flip: bool = False
    top_crop: float | None = None

    @classmethod
    def draw(cls, rng: np.random.Generator, max_yaw_deg: float, flip_probability: float,
             crop_probability: float = 0.0) -> Augmentation:
        yaw, flip = float(rng.uniform(-max_yaw_deg, max_yaw_deg)), bool(rng.random() < flip_probability)
        if crop_probability <= 0.0:  # no further draw: runs without the crop keep their yaw / flip sequence
            return cls(yaw, flip)
        crop, u = rng.random() < crop_probability, float(rng.random())
        return cls(yaw, flip, u if crop else None)


def top_edge_deg(K: np.ndarray, pitch_deg: float) -> float:
    """Elevation above the horizon of the image's top edge at the principal column, degrees (pinhole geometry of
    the principal ray's vertical plane; pitch positive down; a mount's roll is not taken into account)."""
    return math.degrees(math.atan2(float(K[1, 2]), float(K[1, 1]))) - float(pitch_deg)


def crop_top(image: np.ndarray, K: np.ndarray, pitch_deg: float, top_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """Cut the top rows of ``image`` (H, W, ...) so that its top edge lies ``top_deg`` above the horizon
    (``top_edge_deg``); returns the cropped image (H - c, W, ...) and its K (3, 3) with cy - c.

    The crop is a smaller sensor behind the same lens: a pixel (u, v) of the result is pixel (u, v + c) of the
    input and sees the same ray (distortion coefficients are relative to the principal point, which moves with
    the crop). Nothing is cut when the top edge is already at or below ``top_deg``; at most as many rows go as
    keep the principal point where the runtime accepts it (``runtime.camera.MAX_PRINCIPAL_OFFSET`` of the height
    from the image centre: about a third of a centred camera's rows), so the top edge may stay above ``top_deg``.
    """
    h = image.shape[0]
    fy, cy = float(K[1, 1]), float(K[1, 2])
    angle = math.radians(top_deg + pitch_deg)  # the kept top row's angle above the optical axis
    if not -math.pi / 2 < angle < math.pi / 2:
        raise ValueError(f"top_deg + pitch_deg must be within (-90, 90) deg, got {top_deg + pitch_deg!r}")
    c = min(max(int(round(cy - fy * math.tan(angle))), 0), h - 1)
    while c > 0 and abs(cy - c - (h - c - 1) / 2.0) > MAX_PRINCIPAL_OFFSET * (h - c):
        c -= 1
    K2 = np.array(K, np.float64, copy=True)
    K2[1, 2] = cy - c
    return np.ascontiguousarray(image[c:]), K2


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
