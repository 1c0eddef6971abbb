"""The field of view of a fisheye lens in OpenCV's ``cv2.fisheye`` (Kannala-Brandt) model.

A ray at angle theta from the optical axis is imaged at distorted radius
theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 + k4 theta^8) (normalized units). The model means
something only while theta_d grows with theta: past the first angle where it stops growing the polynomial
folds back and images far-off rays onto pixels that belong to nearer ones. OpenCV's fisheye functions also take
x / z, so they cover the front hemisphere only (theta < 90 deg). The lens's usable half field of view is the
smaller of the two: :func:`fold_angle`. The canonical warp and the training labels count a ray as seen only
below it, and the fused graph computes the same number the same way (``export.fused_glue.fold_angle``).

The fold is found on a fixed grid of ``FOLD_GRID`` angles in (0, 90 deg] (the first where the derivative
1 + 3 k1 t^2 + 5 k2 t^4 + 7 k3 t^6 + 9 k4 t^8 is not positive), then refined by ``FOLD_BISECTIONS`` bisections
between it and the grid angle before it: one fixed procedure, so both implementations agree.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["FOLD_BISECTIONS", "FOLD_GRID", "INVERT_BISECTIONS", "fold_angle", "lens_limit", "theta_distorted",
           "theta_from_distorted"]

FOLD_GRID = 1024
"""Angles in (0, pi/2] on which the derivative's sign is checked (0.088 deg apart)."""
FOLD_BISECTIONS = 40
"""Bisections of the grid interval that holds the first non-positive derivative (float64 exact after ~40)."""
INVERT_BISECTIONS = 60
"""Bisections of theta_d(theta) = r in :func:`theta_from_distorted` (float64 exact)."""


def _slope(theta: np.ndarray, k: np.ndarray) -> np.ndarray:
    t2 = theta * theta
    return 1.0 + t2 * (3.0 * k[0] + t2 * (5.0 * k[1] + t2 * (7.0 * k[2] + t2 * 9.0 * k[3])))


def theta_distorted(theta: np.ndarray, k: np.ndarray) -> np.ndarray:
    """theta (...) radians -> theta_d (...), the Kannala-Brandt radius of OpenCV's fisheye model, k (4,)."""
    t2 = theta * theta
    return theta * (1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))))


def fold_angle(k: object) -> float:
    """The lens's usable half field of view in radians, at most pi/2: the first angle at which theta_d stops
    growing (k (4,) = k1..k4), or pi/2 when it grows over the whole front hemisphere."""
    coeffs = np.asarray(k, dtype=np.float64).ravel()
    if coeffs.shape != (4,):
        raise ValueError(f"fisheye coefficients must be (k1, k2, k3, k4), got {coeffs.tolist()!r}")
    grid = np.arange(1, FOLD_GRID + 1, dtype=np.float64) * (math.pi / 2 / FOLD_GRID)
    bad = np.flatnonzero(_slope(grid, coeffs) <= 0.0)
    if bad.size == 0:
        return math.pi / 2
    hi = float(grid[bad[0]])
    lo = hi - math.pi / 2 / FOLD_GRID  # the slope is 1 at 0, so positive here
    for _ in range(FOLD_BISECTIONS):
        mid = 0.5 * (lo + hi)
        if _slope(np.array(mid), coeffs) > 0.0:
            lo = mid
        else:
            hi = mid
    return lo


def lens_limit(k: object) -> float:
    """The largest angle off the axis (rad) the lens k (4,) images one to one: the fold angle, kept just under
    90 deg (OpenCV's fisheye model takes x / z, the front hemisphere only)."""
    return min(fold_angle(k), math.pi / 2 - 1e-6)


def theta_from_distorted(radius: np.ndarray, k: object) -> np.ndarray:
    """The angle theta (...) off the axis, in [0, lens limit], whose distorted radius theta_d(theta) is ``radius``
    (...) (normalized units; values past the limit give the limit), k (4,) = k1..k4. The limit is the fold angle,
    at most just under 90 deg, where theta_d grows.

    Bisection, not ``cv2.fisheye.undistortPoints``: OpenCV caps the distorted radius at pi / 2, which gives
    wrong rays for lenses whose theta_d passes pi / 2 before 90 degrees (k1 > 0)."""
    coeffs = np.asarray(k, dtype=np.float64).ravel()
    r = np.asarray(radius, np.float64)
    lo, hi = np.zeros_like(r), np.full_like(r, lens_limit(coeffs))
    for _ in range(INVERT_BISECTIONS):
        mid = 0.5 * (lo + hi)
        below = theta_distorted(mid, coeffs) < r
        lo, hi = np.where(below, mid, lo), np.where(below, hi, mid)
    return 0.5 * (lo + hi)
