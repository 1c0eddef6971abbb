"""The lens half of ``planner.onnx``'s canonical warp, in torch ops that trace to plain ONNX: OpenCV's full
polynomial distortion model and its fixed-point undistortion, and the lens-view test of
``canonicalize.within_lens_view`` (the image border traced in undistorted coordinates; a ray is inside when it
lies on the origin's side of the border edge that holds its bearing, looked up through ``LENS_BINS`` bearing
bins). ``fused_glue.Preprocess`` composes them; ``fisheye_glue`` holds the fisheye model's twin.
"""

from __future__ import annotations

import functools
import math

import torch

from canonnav.runtime.canonicalize import BORDER_SAMPLES_PER_SIDE

__all__ = ["DIST_COEFFS", "EDGE_SPAN", "LENS_BINS", "UNDISTORT_ITERATIONS", "border_pixels", "distort", "edge_table",
           "inside_lens", "take", "undistort"]

DIST_COEFFS = 14
"""Length of the fused graph's distortion input: OpenCV's full model (zeros = none)."""
UNDISTORT_ITERATIONS = 30
"""Fixed-point iterations of the border's undistortion (OpenCV stops at 1e-10 px or 100; the ordinary lenses
converge in under 20)."""
LENS_BINS = 1024
"""Bearing bins of the lens-view test's lookup of the border edge that holds a ray's bearing."""
EDGE_SPAN = 1
"""Edges either side of a bin's own that the lens-view test checks: enough while every border edge spans more
than half a bin's bearing (0.18 deg at 1024 bins; the 256 edges of ordinary lenses span >= 0.8 deg)."""


def _tilt(tau_x: torch.Tensor, tau_y: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """OpenCV's ``computeTiltProjectionMatrix(tauX, tauY)`` and its inverse (as OpenCV writes it): (3, 3) each."""
    cx, sx, cy, sy = torch.cos(tau_x), torch.sin(tau_x), torch.cos(tau_y), torch.sin(tau_y)
    one, zero = torch.ones_like(cx), torch.zeros_like(cx)
    rot_x = torch.stack([one, zero, zero, zero, cx, sx, zero, -sx, cx]).reshape(3, 3)
    rot_y = torch.stack([cy, zero, -sy, zero, one, zero, sy, zero, cy]).reshape(3, 3)
    rot = rot_y @ rot_x
    proj = torch.stack([rot[2, 2], zero, -rot[0, 2], zero, rot[2, 2], -rot[1, 2], zero, zero, one]).reshape(3, 3)
    inv_z = 1.0 / rot[2, 2]
    inv_proj = torch.stack([inv_z, zero, inv_z * rot[0, 2], zero, inv_z, inv_z * rot[1, 2], zero, zero,
                            one]).reshape(3, 3)
    return proj @ rot, rot.transpose(0, 1) @ inv_proj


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
    return _apply_projective(_tilt(k[12], k[13])[0], xd, yd)


def undistort(x: torch.Tensor, y: torch.Tensor, k: torch.Tensor, iterations: int = UNDISTORT_ITERATIONS
              ) -> tuple[torch.Tensor, torch.Tensor]:
    """Distorted normalized (x, y) (M,) -> undistorted, OpenCV's ``undistortPoints`` iteration unrolled
    (including its fallback: where the radial factor turns negative the point keeps its distorted value)."""
    x0, y0 = _apply_projective(_tilt(k[12], k[13])[1], x, y)
    xu, yu, bad = x0, y0, torch.zeros_like(x0, dtype=torch.bool)
    for _ in range(iterations):
        r2 = xu * xu + yu * yu
        icdist = (1 + ((k[7] * r2 + k[6]) * r2 + k[5]) * r2) / (1 + ((k[4] * r2 + k[1]) * r2 + k[0]) * r2)
        bad = bad | (icdist < 0)
        dx = 2 * k[2] * xu * yu + k[3] * (r2 + 2 * xu * xu) + k[8] * r2 + k[9] * r2 * r2
        dy = k[2] * (r2 + 2 * yu * yu) + 2 * k[3] * xu * yu + k[10] * r2 + k[11] * r2 * r2
        xu, yu = (x0 - dx) * icdist, (y0 - dy) * icdist
    return torch.where(bad, x, xu), torch.where(bad, y, yu)


def border_pixels(width: torch.Tensor, height: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """The image border as ``canonicalize._undistorted_border`` traces it, without the repeated corner that
    ends each side (its zero-length edges would take the lens-view test's slots): (4 (n - 1),) u and v, a
    closed loop of the same polygon."""
    t = torch.arange(BORDER_SAMPLES_PER_SIDE - 1, dtype=torch.float32) / (BORDER_SAMPLES_PER_SIDE - 1)
    xs, ys = t * (width - 1), t * (height - 1)
    zeros = torch.zeros_like(t)
    xs_back, ys_back = (width - 1) - xs, (height - 1) - ys  # right -> left, bottom -> top
    u = torch.cat([xs, zeros + (width - 1), xs_back, zeros])
    v = torch.cat([zeros, ys, zeros + (height - 1), ys_back])
    return u, v


def edge_table(bx: torch.Tensor, by: torch.Tensor) -> torch.Tensor:
    """Index (LENS_BINS,) int64 of the edge of the closed polygon (bx, by) (M,) hit along each bin's central
    bearing -pi + 2 pi (i + 0.5) / bins: where the exact test of :func:`inside_lens` starts looking."""
    phi = -math.pi + 2 * math.pi * (torch.arange(LENS_BINS, dtype=torch.float32) + 0.5) / LENS_BINS
    dx, dy = torch.cos(phi)[:, None], torch.sin(phi)[:, None]  # (K, 1)
    ax, ay = bx[None, :], by[None, :]  # (1, M)
    ex, ey = torch.roll(bx, -1)[None, :] - ax, torch.roll(by, -1)[None, :] - ay  # edge vectors
    den = dx * ey - dy * ex  # cross(d, e)
    safe = torch.where(den != 0, den, 1.0)
    s = (ax * ey - ay * ex) / safe  # distance along the bearing to the edge's line
    t = (ax * dy - ay * dx) / safe  # where on the edge it crosses
    hit = (den != 0) & (s > 0) & (t >= 0) & (t <= 1)
    return torch.argmin(torch.where(hit, s, float("inf")), dim=1)


def inside_lens(xn: torch.Tensor, yn: torch.Tensor, bx: torch.Tensor, by: torch.Tensor,
                 edges: torch.Tensor) -> torch.Tensor:
    """Rays (normalized, (P,) each) inside the closed border polygon (bx, by) (M,), star-shaped about the
    origin and traced with increasing bearing: the ray lies on the origin's side of the edge that holds its
    bearing, found among the ``EDGE_SPAN`` edges either side of its bin's (``edges``, from :func:`edge_table`)."""
    pos = (torch.atan2(yn, xn) + math.pi) * (LENS_BINS / (2 * math.pi))  # in [0, LENS_BINS]
    bins = torch.clamp(torch.floor(pos), 0, LENS_BINS - 1).to(torch.int64)  # (P,)
    px = torch.cat([bx[-EDGE_SPAN:], bx, bx[: EDGE_SPAN + 1]])  # edge e + d runs from px[k] to px[k + 1],
    py = torch.cat([by[-EDGE_SPAN:], by, by[: EDGE_SPAN + 1]])  # k = e + d + EDGE_SPAN
    n = 2 * EDGE_SPAN + 2  # the vertices of a bin's candidate edges: k = e .. e + n - 1
    vx = torch.stack([take(px, edges + j) for j in range(n)], 1)  # (bins, n)
    vy = torch.stack([take(py, edges + j) for j in range(n)], 1)
    ex, ey = vx[:, 1:] - vx[:, :-1], vy[:, 1:] - vy[:, :-1]  # (bins, n - 1) edge vectors A -> B
    offset = ex * vy[:, :-1] - ey * vx[:, :-1]  # cross(B - A, A): the line through A and B
    # one Gather of the bin's row per ray, then one Transpose: every later op is on leading-axis slices (P last)
    table = torch.cat([vx, vy, ex, ey, offset], 1)  # (bins, 5 n - 3)
    t = torch.index_select(table, 0, bins).transpose(0, 1)  # (5 n - 3, P)
    m = n - 1
    vx, vy, ex, ey, offset = t[:n], t[n: 2 * n], t[2 * n: 2 * n + m], t[2 * n + m: 2 * n + 2 * m], t[2 * n + 2 * m:]
    turn = vx * yn - vy * xn  # (n, P) cross(V, ray) >= 0: the ray's bearing is at or after vertex V's
    holds = (turn[:-1] >= 0) & (turn[1:] <= 0)  # (m, P) the bearing between A and B (a vertex's for both edges,
    # which agree there)
    side = ex * yn - ey * xn > offset  # (m, P) cross(B - A, ray - A) > 0: the origin's side of A -> B
    inside = holds & side
    return functools.reduce(torch.logical_or, inside.unbind(0))  # (P,): Or, not a cast to int64 and ReduceMax


def take(values: torch.Tensor, index: torch.Tensor) -> torch.Tensor:
    """values (M,) at index (any shape): one ONNX Gather (advanced indexing traces to a slower GatherND)."""
    return torch.index_select(values, 0, index.reshape(-1)).reshape(index.shape)
