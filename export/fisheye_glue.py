"""Torch twins of ``runtime.fisheye`` and OpenCV's fisheye projection, traced into ``planner.onnx``.

``fisheye_distort`` is what ``cv2.fisheye.initUndistortRectifyMap`` computes for each ray (x, y) = (X / Z, Y / Z):
r = |(x, y)|, theta = atan r, theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8), and the
distorted point (x, y) theta_d / r (the ray itself at r = 0). ``fold_angle`` is ``runtime.fisheye.fold_angle``
step for step in float32: the grid of ``FOLD_GRID`` angles, the first non-positive slope, ``FOLD_BISECTIONS``
bisections (unrolled; no Loop).
"""

from __future__ import annotations

import math

import torch

from canonnav.runtime.fisheye import FOLD_BISECTIONS, FOLD_GRID

__all__ = ["fisheye_distort", "fold_angle", "theta_distorted"]

_STEP = math.pi / 2 / FOLD_GRID


def _slope(theta: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
    t2 = theta * theta
    return 1.0 + t2 * (3.0 * k[0] + t2 * (5.0 * k[1] + t2 * (7.0 * k[2] + t2 * 9.0 * k[3])))


def theta_distorted(theta: torch.Tensor, k: torch.Tensor) -> torch.Tensor:
    """``runtime.fisheye.theta_distorted``: theta (...) radians -> the Kannala-Brandt radius theta_d, k (4,)."""
    t2 = theta * theta
    return theta * (1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))))


def fisheye_distort(x: torch.Tensor, y: torch.Tensor, k: torch.Tensor
                    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Undistorted normalized (x, y) (...) -> distorted normalized (x, y) and theta (...) radians, k (4,)."""
    r = torch.sqrt(x * x + y * y)
    theta = torch.atan(r)
    theta_d = theta_distorted(theta, k)
    scale = torch.where(r > 0, theta_d / torch.where(r > 0, r, 1.0), 1.0)
    return x * scale, y * scale, theta


def fold_angle(k: torch.Tensor) -> torch.Tensor:
    """The lens's usable half field of view () radians, at most pi/2, k (4,) = k1..k4."""
    grid = torch.arange(1, FOLD_GRID + 1, dtype=torch.float32) * _STEP
    bad = _slope(grid, k) <= 0  # (FOLD_GRID,)
    first = torch.argmax(bad.to(torch.int32))  # the first True (argmax keeps the first of equal values)
    hi = torch.index_select(grid, 0, first.reshape(1))[0]
    lo = hi - _STEP
    for _ in range(FOLD_BISECTIONS):
        mid = 0.5 * (lo + hi)
        up = _slope(mid, k) > 0
        lo, hi = torch.where(up, mid, lo), torch.where(up, hi, mid)
    return torch.where(torch.any(bad), lo, torch.full_like(lo, math.pi / 2))
