"""The field of view of a lens in OpenCV's standard model (plumb_bob, rational_polynomial: ``cv2.projectPoints``).

A ray (x, y) = (X / Z, Y / Z) at radius r = |(x, y)| is imaged at the distorted radius
r_d = r N(r^2) / D(r^2), N(s) = 1 + k1 s + k2 s^2 + k3 s^3, D(s) = 1 + k4 s + k5 s^2 + k6 s^3 (the tangential,
thin-prism and tilt terms then move the point by the small amounts a calibration gives them). The model means
something only while r_d grows with r: a fitted polynomial with k1 < 0 peaks somewhere, and past its peak it
folds back and images far-off rays onto pixels that belong to nearer ones (``cv2.initUndistortRectifyMap`` maps
them there without a word). A lens calibrated on the centre of its image may peak *inside* the image; the pixels
past the peak then show rays the model puts elsewhere. The usable half field of view is the angle theta = atan r
of the peak: :func:`fold_angle`, the standard model's twin of ``fisheye.fold_angle``.

The sign of dr_d/dr is that of N'' D - N E (N'' = N + r N' = 1 + 3 k1 s + 5 k2 s^2 + 7 k3 s^3,
E = r D' = 2 k4 s + 4 k5 s^2 + 6 k6 s^3) while D > 0. Both are written in c = cos^2 theta and q = sin^2 theta
(s = q / c, every polynomial times c^3), which stays finite up to 90 deg in float32 as in float64. The fold is
the first angle of the grid (``fisheye.FOLD_GRID`` steps in (0, 90 deg)) where D or the slope is not positive,
refined by ``fisheye.FOLD_BISECTIONS`` bisections: one fixed procedure, which the fused graph repeats step for
step (``export.fused_lens.standard_fold_angle``). The tangential and thin-prism terms are left out of the fold:
in calibrations they are a few 1e-3 and move the peak by far less than a pixel.
"""

from __future__ import annotations

import math

import numpy as np

from .fisheye import FOLD_BISECTIONS, FOLD_GRID

__all__ = ["distorted_radius", "fold_angle", "radial_coefficients"]


def radial_coefficients(dist: object) -> np.ndarray:
    """OpenCV's distortion vector (4, 5, 8, 12 or 14 entries: k1 k2 p1 p2 [k3 [k4 k5 k6 ...]]) -> the radial
    k1..k6 (6,), missing entries 0 as OpenCV takes them."""
    d = np.asarray(dist, dtype=np.float64).ravel()
    full = np.zeros(8)
    full[: min(d.size, 8)] = d[:8]
    return full[[0, 1, 4, 5, 6, 7]]


def _terms(theta: np.ndarray, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(D c^3, (N'' D - N E) c^6) at theta (...): the signs that decide the fold, k (6,) = k1..k6."""
    c, q = np.cos(theta) ** 2, np.sin(theta) ** 2
    c2, q2 = c * c, q * q
    n = c2 * c + k[0] * q * c2 + k[1] * q2 * c + k[2] * q2 * q
    d = c2 * c + k[3] * q * c2 + k[4] * q2 * c + k[5] * q2 * q
    n2 = c2 * c + 3.0 * k[0] * q * c2 + 5.0 * k[1] * q2 * c + 7.0 * k[2] * q2 * q
    e = 2.0 * k[3] * q * c2 + 4.0 * k[4] * q2 * c + 6.0 * k[5] * q2 * q
    return d, n2 * d - n * e


def _bad(theta: np.ndarray, k: np.ndarray) -> np.ndarray:
    d, slope = _terms(theta, k)
    return (d <= 0.0) | (slope <= 0.0)


def fold_angle(dist: object) -> float:
    """The lens's usable half field of view in radians, at most pi/2: the first angle off the optical axis at which
    the distorted radius stops growing (or the rational model's denominator reaches 0), or pi/2 when it grows
    over the whole front hemisphere. dist: OpenCV's distortion vector (see :func:`radial_coefficients`)."""
    k = radial_coefficients(dist)
    step = math.pi / 2 / FOLD_GRID
    grid = np.arange(1, FOLD_GRID, dtype=np.float64) * step  # (0, 90 deg): 90 deg itself is the axis' normal
    bad = np.flatnonzero(_bad(grid, k))
    if bad.size == 0:
        return math.pi / 2
    hi = float(grid[bad[0]])
    lo = hi - step  # the slope is 1 at 0 and positive on the grid before
    for _ in range(FOLD_BISECTIONS):
        mid = 0.5 * (lo + hi)
        if _bad(np.array(mid), k):
            hi = mid
        else:
            lo = mid
    return lo


def distorted_radius(theta: float, dist: object) -> float:
    """The radial model's distorted radius r N / D (normalized units) of a ray theta radians off the axis
    (theta < pi/2), dist: OpenCV's distortion vector."""
    k = radial_coefficients(dist)
    s = math.tan(theta) ** 2
    n = 1.0 + s * (k[0] + s * (k[1] + s * k[2]))
    d = 1.0 + s * (k[3] + s * (k[4] + s * k[5]))
    return math.sqrt(s) * n / d
