"""The lens half of ``planner.onnx``'s canonical warp, in torch ops that trace to plain ONNX: OpenCV's full
polynomial distortion model (the forward projection ``cv2.projectPoints`` computes) and the standard model's fold
angle (``runtime.radial.fold_angle`` step for step: the lens view of ``canonicalize.within_lens_view``).
``fused_glue.Preprocess`` composes them; ``fisheye_glue`` holds the fisheye model's twin.
"""

from __future__ import annotations

import math

import torch

from canonnav.runtime.fisheye import FOLD_BISECTIONS, FOLD_GRID

__all__ = ["DIST_COEFFS", "distort", "radial_distorted_radius", "standard_fold_angle"]

DIST_COEFFS = 14
"""Length of the fused graph's distortion input: OpenCV's full model (zeros = none)."""
_STEP = math.pi / 2 / FOLD_GRID


def _tilt(tau_x: torch.Tensor, tau_y: torch.Tensor) -> torch.Tensor:
    """OpenCV's ``computeTiltProjectionMatrix(tauX, tauY)`` (as OpenCV writes it): (3, 3)."""
    cx, sx, cy, sy = torch.cos(tau_x), torch.sin(tau_x), torch.cos(tau_y), torch.sin(tau_y)
    one, zero = torch.ones_like(cx), torch.zeros_like(cx)
    rot_x = torch.stack([one, zero, zero, zero, cx, sx, zero, -sx, cx]).reshape(3, 3)
    rot_y = torch.stack([cy, zero, -sy, zero, one, zero, sy, zero, cy]).reshape(3, 3)
    rot = rot_y @ rot_x
    proj = torch.stack([rot[2, 2], zero, -rot[0, 2], zero, rot[2, 2], -rot[1, 2], zero, zero, one]).reshape(3, 3)
    return proj @ rot


def _apply_projective(m: torch.Tensor, x: torch.Tensor, y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(x, y) -> m (x, y, 1) dehomogenized; a zero third coordinate divides by 1, as OpenCV does."""
    w = m[2, 0] * x + m[2, 1] * y + m[2, 2]
    inv = torch.where(w != 0, 1.0 / torch.where(w != 0, w, 1.0), 1.0)
    return (m[0, 0] * x + m[0, 1] * y + m[0, 2]) * inv, (m[1, 0] * x + m[1, 1] * y + m[1, 2]) * inv


def distort(x: torch.Tensor, y: torch.Tensor, k: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Undistorted normalized (x, y) (...) -> distorted normalized, OpenCV's model, k (14,)."""
    r2 = x * x + y * y
    kr = (1 + ((k[4] * r2 + k[1]) * r2 + k[0]) * r2) / (1 + ((k[7] * r2 + k[6]) * r2 + k[5]) * r2)
    xy2 = 2 * x * y
    xd = x * kr + k[2] * xy2 + k[3] * (r2 + 2 * x * x) + k[8] * r2 + k[9] * r2 * r2
    yd = y * kr + k[2] * (r2 + 2 * y * y) + k[3] * xy2 + k[10] * r2 + k[11] * r2 * r2
    return _apply_projective(_tilt(k[12], k[13]), xd, yd)


def _radial(k: torch.Tensor) -> tuple[torch.Tensor, ...]:
    """k1..k6 of the 14-vector k (k1 k2 p1 p2 k3 k4 k5 k6 ...)."""
    return k[0], k[1], k[4], k[5], k[6], k[7]


def _bad(theta: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
    """``radial._bad``: the denominator or the distorted radius's slope is not positive at theta (...)."""
    k1, k2, k3, k4, k5, k6 = _radial(k)
    cos, sin = torch.cos(theta), torch.sin(theta)
    c, q = cos * cos, sin * sin
    c2, q2 = c * c, q * q
    n = c2 * c + k1 * q * c2 + k2 * q2 * c + k3 * q2 * q
    d = c2 * c + k4 * q * c2 + k5 * q2 * c + k6 * q2 * q
    n2 = c2 * c + 3.0 * k1 * q * c2 + 5.0 * k2 * q2 * c + 7.0 * k3 * q2 * q
    e = 2.0 * k4 * q * c2 + 4.0 * k5 * q2 * c + 6.0 * k6 * q2 * q
    return (d <= 0) | (n2 * d - n * e <= 0)


def standard_fold_angle(k: torch.Tensor) -> torch.Tensor:
    """``runtime.radial.fold_angle`` in float32: the standard model's usable half field of view () radians, at
    most pi/2, k (14,): the grid of ``FOLD_GRID - 1`` angles in (0, 90 deg), the first non-positive slope,
    ``FOLD_BISECTIONS`` bisections (unrolled; no Loop)."""
    grid = torch.arange(1, FOLD_GRID, dtype=torch.float32) * _STEP
    bad = _bad(grid, k)  # (FOLD_GRID - 1,)
    first = torch.argmax(bad.to(torch.int32))  # the first True (argmax keeps the first of equal values)
    hi = torch.index_select(grid, 0, first.reshape(1))[0]
    lo = hi - _STEP
    for _ in range(FOLD_BISECTIONS):
        mid = 0.5 * (lo + hi)
        down = _bad(mid, k)
        lo, hi = torch.where(down, lo, mid), torch.where(down, mid, hi)
    return torch.where(torch.any(bad), lo, torch.full_like(lo, math.pi / 2))


def radial_distorted_radius(theta: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
    """``runtime.radial.distorted_radius``: r N / D of a ray theta () radians off the axis (theta < pi/2), k (14,)."""
    k1, k2, k3, k4, k5, k6 = _radial(k)
    cos, sin = torch.cos(theta), torch.sin(theta)
    s = (sin * sin) / (cos * cos)  # tan^2 (no Tan or Pow op)
    return torch.sqrt(s) * (1 + s * (k1 + s * (k2 + s * k3))) / (1 + s * (k4 + s * (k5 + s * k6)))
