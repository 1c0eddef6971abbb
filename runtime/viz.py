"""Draw a :class:`~canonnav.runtime.planner.Plan` over its canonical image, with a bird's-eye inset.

Everything is drawn on the canonical image upscaled ``SCALE`` times: candidates coloured per waypoint by
traversability q (red 0 -> yellow -> green 1), waypoints with the model's "unknown" q (out of the canonical
view, manifest ``traversability.out_of_view_value``) grey and dashed instead, the selected path bold with
a white outline, the Scope-of-Reach 1-sigma ellipse (magenta), the goal (red), the unseen region hatched
(canonical pixels the source camera did not see; in the bird's-eye inset, the ground outside the
canonical view) and a legend. Ground geometry is clipped exactly: segments and polygons are cut in the
ground plane at a near distance whose image row lies far below the view (projection keeps lines
straight), then projected with Eq. 5 of the paper (Sec. 3.2, with the sign of v corrected, see
``geometry``) and cut again at the image border. Images are RGB uint8 throughout; :func:`write_image`
converts to BGR for ``cv2.imwrite``. The picture ``canonnav plan --viz`` writes sets the user's own frame, with
the plan projected back into it, beside this view (``viz_source.draw_plan_views``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from .canonicalize import CanonicalCamera
from .checks import finite_float
from .errors import InputError
from .geometry import normalize_by_height, project_canonical, to_camera_ground
from .planner import Plan

__all__ = ["HATCH", "REACH", "SCALE", "SOR", "UNKNOWN", "WHITE", "Inset", "check_unknown_q", "draw_inset", "draw_path",
           "draw_plan", "draw_segments", "format_header", "goal_ring", "ground_footprint", "project_to_view",
           "q_colours", "sor_boundary", "unknown_mask", "upscale", "write_image"]

SCALE = 2
"""The canonical image is upscaled this many times before drawing."""
INSET_PX = 230
SHIFT = 3  # sub-pixel bits for cv2 drawing
WHITE, RED, SOR = (255, 255, 255), (235, 40, 40), (225, 90, 235)  # SoR magenta: apart from the q colours
REACH = (60, 200, 255)
"""Light blue of the selected path's expected reach point p-bar (where the source-frame panel marks it)."""
UNKNOWN = (160, 160, 160)
"""Grey of waypoints whose q is the model's "unknown" value, drawn dashed: never a colour of the q scale."""
HATCH = (96, 96, 96)
"""Diagonal hatch over the unseen region (main view: pixels the camera did not see; inset: out of view)."""
DASH_PX, GAP_PX, HATCH_PX = 8.0, 5.0, 8  # dash and gap lengths of unknown segments; hatch line period
KEY_WIDTH_PX = 400  # the legend key's width at font 0.45
FAR_M = 100.0  # how far the inset's view footprint is drawn
Planes = list[tuple[float, float, float]]  # half-planes nx * x + ny * y <= c
DrawSegments = Callable[..., None]  # (canvas, a (M, 2), b (M, 2), rgb (M, 3) or (3,), px, dashed=False)


def q_colours(q: np.ndarray) -> np.ndarray:
    """Traversability (...) in [0, 1] -> RGB (..., 3) uint8: red at 0, yellow at 0.5, green at 1."""
    q = np.clip(np.nan_to_num(np.asarray(q, np.float64), nan=0.5), 0.0, 1.0)
    rgb = np.stack([np.minimum(1.0, 2.0 * (1.0 - q)), np.minimum(1.0, 2.0 * q), np.zeros_like(q)], axis=-1)
    return np.round(rgb * np.array([235.0, 215.0, 0.0]) + np.array([20.0, 20.0, 30.0])).astype(np.uint8)


def unknown_mask(q: np.ndarray, unknown_q: float) -> np.ndarray:
    """(...) bool: q equals the model's "unknown" value, compared in float32 (the graph's output type).

    The traversability graph writes the constant itself for out-of-view waypoints, so equality is exact;
    an in-view sigmoid would have to land on the same float32 to be mistaken for it.
    """
    return np.asarray(q, np.float32) == np.float32(unknown_q)


def check_unknown_q(unknown_q: object) -> float:
    """The model's "unknown" q as a float in [0, 1] (InputError ``unknown_q`` otherwise)."""
    value = finite_float("unknown_q", unknown_q)
    if not 0.0 <= value <= 1.0:
        raise InputError("unknown_q", f"unknown_q must be within [0, 1], got {unknown_q!r}")
    return value


def upscale(canonical_image: np.ndarray) -> np.ndarray:
    """(H~, W~, 3) uint8 -> (SCALE H~, SCALE W~, 3) uint8, bilinear."""
    h, w = canonical_image.shape[:2]
    return cv2.resize(canonical_image, (w * SCALE, h * SCALE), interpolation=cv2.INTER_LINEAR)


def _near_plane(canonical: CanonicalCamera) -> float:
    """Height-normalized forward distance x~ whose ground row lies 4 image heights below the view."""
    return canonical.fy / (4.0 * canonical.height)


def project_to_view(points_m: np.ndarray, camera_height_m: float, canonical: CanonicalCamera) -> np.ndarray:
    """Metric ground points (..., 2) -> pixels (..., 2) of the upscaled view; NaN behind the camera.

    Height normalization (x~, y~) = (x / h, y / h) (paper Sec. 3.2, from Eq. 4 to Eq. 5), then Eq. 5, and
    the resize's pixel-centre mapping u_big = SCALE u + (SCALE - 1) / 2.
    """
    uv, _ = project_canonical(normalize_by_height(points_m, camera_height_m), canonical)
    return uv * SCALE + (SCALE - 1) / 2.0


def _rect(width: float, height: float, margin: float = 0.0) -> Planes:
    """Half-planes of the pixel rectangle [margin, width - 1 - margin] x [margin, height - 1 - margin]."""
    m = margin
    return [(-1.0, 0.0, -m), (1.0, 0.0, width - 1.0 - m), (0.0, -1.0, -m), (0.0, 1.0, height - 1.0 - m)]


def clip_segments(a: np.ndarray, b: np.ndarray, planes: Planes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cut segments a -> b, (M, 2) each, to the intersection of half-planes; returns a, b, keep (M,)."""
    a, b = np.array(a, np.float64), np.array(b, np.float64)
    keep = np.all(np.isfinite(a), axis=-1) & np.all(np.isfinite(b), axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        for nx, ny, c in planes:
            da, db = a @ (nx, ny) - c, b @ (nx, ny) - c
            keep &= ~((da > 0) & (db > 0))
            cut = a + (da / (da - db))[:, None] * (b - a)
            a = np.where((keep & (da > 0))[:, None], cut, a)
            b = np.where((keep & (db > 0))[:, None], cut, b)
    return a, b, keep


def clip_polygon(poly: np.ndarray, planes: Planes) -> np.ndarray:
    """Sutherland-Hodgman: polygon (M, 2) cut to the half-planes, (K, 2) (K may be 0)."""
    pts = [p for p in np.asarray(poly, np.float64) if np.all(np.isfinite(p))]
    for nx, ny, c in planes:
        out: list[np.ndarray] = []
        for i, cur in enumerate(pts):
            prev = pts[i - 1]
            dc, dp = cur @ (nx, ny) - c, prev @ (nx, ny) - c
            if (dc <= 0) != (dp <= 0):
                out.append(prev + dp / (dp - dc) * (cur - prev))
            if dc <= 0:
                out.append(cur)
        pts = out
    return np.array(pts, np.float64).reshape(-1, 2)


def _fix(p: np.ndarray) -> tuple[int, int]:
    return int(round(p[0] * (1 << SHIFT))), int(round(p[1] * (1 << SHIFT)))


def _dashes(a: np.ndarray, b: np.ndarray, thickness: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cut pixel segments (M, 2), read as one polyline, into dashes: starts, ends (K, 2), source segment (K,).

    The dash phase runs on along the polyline, so segments shorter than a dash still show gaps. Seen with
    their round caps (thickness / 2 at each end), dashes are DASH_PX long and GAP_PX apart.
    """
    on, period = max(DASH_PX - thickness, 1.0), DASH_PX + GAP_PX
    length = np.linalg.norm(b - a, axis=-1)  # (M,)
    start = np.cumsum(length) - length  # (M,) arc length where each segment begins
    first = np.floor(start / period).astype(int)  # (M,) the dash period each segment begins in
    count = np.floor((start + length) / period).astype(int) - first + 1  # periods each segment touches
    src = np.repeat(np.arange(len(a)), count)  # (K,)
    j = first[src] + np.arange(len(src)) - np.repeat(np.cumsum(count) - count, count)  # (K,) period index
    lo = np.maximum(j * period, start[src]) - start[src]  # dash j within segment src, arc from its start
    hi = np.minimum(j * period + on, start[src] + length[src]) - start[src]
    keep = hi > lo
    src, lo, hi = src[keep], lo[keep], hi[keep]
    d = (b - a)[src] / length[src][:, None]  # lengths > 0 wherever hi > lo
    return a[src] + lo[:, None] * d, a[src] + hi[:, None] * d, src


def draw_segments(canvas: np.ndarray, a: np.ndarray, b: np.ndarray, colours: np.ndarray, thickness: int,
                  dashed: bool = False) -> None:
    """Draw pixel segments (M, 2) -> (M, 2) clipped to the canvas; colours (M, 3) or (3,); dashed or solid."""
    a, b, keep = clip_segments(a, b, _rect(canvas.shape[1], canvas.shape[0]))
    colours = np.broadcast_to(np.asarray(colours), (len(a), 3))[keep]
    a, b = a[keep], b[keep]
    if dashed:
        a, b, src = _dashes(a, b, thickness)
        colours = colours[src]
    for pa, pb, col in zip(a, b, colours, strict=True):
        cv2.line(canvas, _fix(pa), _fix(pb), tuple(int(c) for c in col), thickness, cv2.LINE_AA, SHIFT)


def _hatch(canvas: np.ndarray, region: np.ndarray) -> None:
    """Diagonal HATCH lines over the pixels where ``region`` (H, W) bool is True, in place."""
    yy, xx = np.indices(region.shape)
    canvas[region & ((xx + yy) % HATCH_PX < 2)] = HATCH


def _polygon(canvas: np.ndarray, poly: np.ndarray, colour: tuple[int, int, int], alpha: float) -> None:
    """Translucent fill plus outline of a pixel polygon (M, 2), clipped to the canvas, in place."""
    clipped = clip_polygon(poly, _rect(canvas.shape[1], canvas.shape[0]))
    if len(clipped) >= 3:
        layer = canvas.copy()
        cv2.fillPoly(layer, [np.array([_fix(p) for p in clipped], np.int32)], colour, cv2.LINE_AA, SHIFT)
        cv2.addWeighted(layer, alpha, canvas, 1.0 - alpha, 0.0, dst=canvas)
    draw_segments(canvas, poly, np.roll(poly, -1, axis=0), np.asarray(colour), 2)


def _with_origin(paths: np.ndarray) -> np.ndarray:
    """(B, N, 2) waypoints -> (B, N + 1, 2) starting at the robot (0, 0)."""
    return np.concatenate([np.zeros((paths.shape[0], 1, 2)), paths], axis=1)


def sor_boundary(mean: np.ndarray, std: np.ndarray, samples: int = 96) -> np.ndarray:
    """1-sigma boundary of the axis-aligned BEV Gaussian (mean, diag std^2), (samples, 2) metres."""
    t = np.linspace(0.0, 2.0 * math.pi, samples, endpoint=False)
    return np.asarray(mean) + np.abs(np.asarray(std)) * np.stack([np.cos(t), np.sin(t)], axis=-1)


class _View:
    """Metric ground -> upscaled camera view, cutting at the near plane first."""

    def __init__(self, camera_height_m: float, canonical: CanonicalCamera) -> None:
        self.h, self.canonical = camera_height_m, canonical
        self.near: Planes = [(-1.0, 0.0, -_near_plane(canonical) * camera_height_m)]  # x >= x_near

    def segments(self, canvas: np.ndarray, a: np.ndarray, b: np.ndarray, colours: np.ndarray, t: int,
                 dashed: bool = False) -> None:
        a, b, keep = clip_segments(a, b, self.near)
        pa, pb = project_to_view(a, self.h, self.canonical), project_to_view(b, self.h, self.canonical)
        draw_segments(canvas, pa[keep], pb[keep], np.broadcast_to(colours, (len(a), 3))[keep], t, dashed)

    def polygon(self, canvas: np.ndarray, poly_m: np.ndarray, colour: tuple[int, int, int]) -> None:
        cut = clip_polygon(poly_m, self.near)
        if len(cut) >= 3:
            _polygon(canvas, project_to_view(cut, self.h, self.canonical), colour, 0.2)


def ground_footprint(camera_height_m: float, canonical: CanonicalCamera, far_m: float = FAR_M) -> np.ndarray:
    """Ground the canonical view sees, out to ``far_m``: a convex polygon (K, 2) in metres, K = 0 or 4.

    The traversability graph's in-view rule, 0 <= u~ < W~ and 0 <= v~ < H~ of Eq. 5, on the ground:
    x > h f~y / (H~ - c~y) (the bottom row) and -(W~ - c~x) / f~x <= y / x <= c~x / f~x (right, left edge).
    """
    c, h = canonical, camera_height_m
    if c.height <= c.cy:  # the bottom row is at or above the horizon: no ground in view
        return np.zeros((0, 2))
    near = h * c.fy / (c.height - c.cy)
    far = min(far_m, h * c.fy / -c.cy) if c.cy < 0 else far_m  # cy < 0: the top row cuts the ground too
    if far <= near:
        return np.zeros((0, 2))
    left, right = c.cx / c.fx, -(c.width - c.cx) / c.fx  # y / x at the left and right image edges
    return np.array([[near, near * left], [far, far * left], [far, far * right], [near, near * right]])


class Inset:
    """Metric ground (..., 2) -> bird's-eye inset pixels (..., 2): x forward up, y left to the left, the robot
    near the bottom; the scale fits the goal, the selected path and the SoR mean, within 4 to 20 m."""

    def __init__(self, plan: Plan, size: int = INSET_PX) -> None:
        extent = [float(np.linalg.norm(plan.goal)) * 1.15, float(np.abs(plan.path).max(initial=0.0)) * 1.1,
                  float(np.linalg.norm(plan.sor_mean))]
        self.range_m = float(np.clip(max(extent), 4.0, 20.0))
        self.size, self.px_per_m = size, size / (1.15 * self.range_m)
        self.origin = np.array([size / 2.0, size - 0.12 * self.range_m * self.px_per_m])

    def __call__(self, points_m: npt.ArrayLike) -> np.ndarray:
        p = np.asarray(points_m, np.float64)
        return self.origin + self.px_per_m * np.stack([-p[..., 1], -p[..., 0]], axis=-1)


def draw_path(draw: DrawSegments, canvas: np.ndarray, path: np.ndarray, q: np.ndarray, bold: bool,
              unknown_q: float) -> None:
    """One path (N, 2) from the robot; segment p_{i-1} -> p_i coloured by q_i (Supplementary S1.1), or grey
    and dashed where q_i is the model's unknown value."""
    pts = _with_origin(path[None])[0]
    colours = q_colours(q)
    unknown = unknown_mask(q, unknown_q)  # (N,)
    a, b = pts[:-1], pts[1:]
    if bold:
        draw(canvas, a, b, np.asarray(WHITE), 8)
    draw(canvas, a[~unknown], b[~unknown], colours[~unknown], 4 if bold else 1)
    draw(canvas, a[unknown], b[unknown], np.asarray(UNKNOWN), 4 if bold else 1, dashed=True)


def _draw_grid(canvas: np.ndarray, inset: Inset) -> None:
    """Metre grid with x (forward, up) and y (left, leftwards) ticks and axis names, in place."""
    font, grey = cv2.FONT_HERSHEY_SIMPLEX, (170, 170, 170)
    step = 1.0 if inset.range_m <= 6 else 2.0 if inset.range_m <= 12 else 5.0
    for d in np.arange(-20.0, 21.0, step):
        grid_colour = np.asarray((90, 90, 90) if d else (130, 130, 130))
        draw_segments(canvas, inset(np.array([[d, -30.0], [-30.0, d]])), inset(np.array([[d, 30.0], [30.0, d]])),
                  grid_colour, 1)
        if 0 < d <= inset.range_m:
            cv2.putText(canvas, f"{d:g}", (3, int(inset([d, 0.0])[1]) - 3), font, 0.33, grey, 1, cv2.LINE_AA)
        u = int(inset([0.0, d])[0])
        if d and 12 < u < inset.size - 12:
            cv2.putText(canvas, f"{d:g}", (u - 5, inset.size - 4), font, 0.33, grey, 1, cv2.LINE_AA)
    x_axis = inset([0.0, 0.0])
    cv2.putText(canvas, "x fwd [m]", (int(x_axis[0]) + 12, 12), font, 0.35, grey, 1, cv2.LINE_AA)
    cv2.putText(canvas, "y left [m]", (3, int(x_axis[1]) - 4), font, 0.35, grey, 1, cv2.LINE_AA)


def draw_inset(plan: Plan, canonical: CanonicalCamera, camera_height_m: float, unknown_q: float) -> np.ndarray:
    """(INSET_PX, INSET_PX, 3) uint8 RGB bird's-eye view of the plan (pixels of ``Inset(plan)``), the ground
    out of the canonical view hatched; arguments as in :func:`draw_plan`."""
    unknown_q = check_unknown_q(unknown_q)
    inset = Inset(plan)
    canvas = np.full((inset.size, inset.size, 3), 32, np.uint8)
    seen = np.zeros(canvas.shape[:2], np.uint8)
    footprint = inset(ground_footprint(camera_height_m, canonical))
    if len(footprint):
        cv2.fillPoly(seen, [np.array([_fix(p) for p in footprint], np.int32)], 1, cv2.LINE_8, SHIFT)
    _hatch(canvas, seen == 0)
    _draw_grid(canvas, inset)
    draw_segments(canvas, footprint, np.roll(footprint, -1, axis=0), np.asarray((120, 160, 200)), 1)
    _polygon(canvas, inset(sor_boundary(plan.sor_mean, plan.sor_std)), SOR, 0.2)

    def draw(c: np.ndarray, a: np.ndarray, b: np.ndarray, col: np.ndarray, t: int, dashed: bool = False) -> None:
        draw_segments(c, inset(a), inset(b), col, t, dashed)

    for i in np.argsort(plan.scores):  # best last, on top
        if i != plan.selected:
            draw_path(draw, canvas, plan.candidates[i], plan.traversability[i], False, unknown_q)
    draw_path(draw, canvas, plan.path, plan.traversability[plan.selected], True, unknown_q)
    _goal_marker(canvas, inset(np.zeros(2)), inset(plan.goal))
    robot = inset(np.array([[0.35, 0.0], [-0.15, 0.18], [-0.15, -0.18]]))
    cv2.fillPoly(canvas, [np.array([_fix(p) for p in robot], np.int32)], (80, 170, 255), cv2.LINE_AA, SHIFT)
    cv2.rectangle(canvas, (0, 0), (inset.size - 1, inset.size - 1), (200, 200, 200), 1)
    cv2.putText(canvas, "BEV", (inset.size - 34, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (200, 200, 200), 1,
                cv2.LINE_AA)
    return canvas


def goal_ring(canvas: np.ndarray, p: np.ndarray) -> None:
    """The goal marker: a red ring with a white outline at pixel p (2,)."""
    cv2.circle(canvas, _fix(p), 7 << SHIFT, WHITE, 4, cv2.LINE_AA, SHIFT)
    cv2.circle(canvas, _fix(p), 7 << SHIFT, RED, 2, cv2.LINE_AA, SHIFT)


def _goal_marker(canvas: np.ndarray, robot_px: np.ndarray, goal_px: np.ndarray) -> None:
    """Goal ring, or an arrow at the border pointing at it when it lies outside the canvas."""
    _, tip, keep = clip_segments(robot_px[None], goal_px[None], _rect(canvas.shape[1], canvas.shape[0], 6.0))
    if not keep[0] or np.allclose(tip[0], goal_px):
        goal_ring(canvas, goal_px)
        return
    direction = (goal_px - robot_px) / np.linalg.norm(goal_px - robot_px)
    cv2.arrowedLine(canvas, _fix(tip[0] - 22.0 * direction), _fix(tip[0]), RED, 2, cv2.LINE_AA, SHIFT, 0.4)


def format_header(plan: Plan) -> list[str]:
    """The picture's two header lines. "reach" is the selected candidate's expected reach point p-bar,
    the JSON's ``reach_point`` (``Plan.to_dict()``), in metres, robot frame."""
    sel = plan.selected
    reach = plan.reach_points[sel]
    return [f"score {plan.scores[sel]:.3f}  path {sel}/{len(plan.scores)}  reach ({reach[0]:.2f}, {reach[1]:.2f}) m",
            f"goal ({plan.goal[0]:.1f}, {plan.goal[1]:.1f}) m  SoR ({plan.sor_mean[0]:.1f}, {plan.sor_mean[1]:.1f})"
            f" +- ({plan.sor_std[0]:.1f}, {plan.sor_std[1]:.1f}) m"]


def _key(canvas: np.ndarray, y: int) -> None:
    """Two legend rows from baseline y: the q colour bar and the unknown dash; unseen, SoR, goal, selected."""
    font, t = cv2.FONT_HERSHEY_SIMPLEX, cv2.LINE_AA

    def text(s: str, x: int, row: int) -> int:  # draw at x on a row, return the x after it
        cv2.putText(canvas, s, (x, row), font, 0.45, WHITE, 1, t)
        return x + cv2.getTextSize(s, font, 0.45, 1)[0][0] + 6

    x = text("q  0", 8, y)
    canvas[y - 10:y, x:x + 100] = q_colours(np.linspace(0.0, 1.0, 100))[None]
    x = text("1", x + 106, y) + 10
    draw_segments(canvas, np.array([[x, y - 5.0]]), np.array([[x + 40.0, y - 5.0]]), np.asarray(UNKNOWN), 3, True)
    text("unknown q (out of view)", x + 46, y)
    y += 20
    swatch = np.zeros((12, 26, 3), np.uint8)
    _hatch(swatch, np.ones(swatch.shape[:2], bool))
    canvas[y - 11:y + 1, 8:34] = swatch
    x = text("unseen", 40, y) + 8
    cv2.rectangle(canvas, (x, y - 11), (x + 22, y), SOR, 2, t)
    x = text("SoR 1-sigma", x + 28, y) + 8
    goal_ring(canvas, np.array([x + 8.0, y - 5.0]))
    x = text("goal", x + 20, y) + 8
    cv2.line(canvas, (x, y - 5), (x + 26, y - 5), WHITE, 6, t)
    text("selected", x + 32, y)


def _legend(canvas: np.ndarray, plan: Plan, trained: bool) -> None:
    """Top-left panel: the header, the key (q colours, unknown, unseen, SoR, goal, selected) and the untrained
    banner; in place."""
    font = cv2.FONT_HERSHEY_SIMPLEX
    lines = [(text, WHITE) for text in format_header(plan)]
    if not trained:
        lines.append(("UNTRAINED MODEL", (255, 90, 90)))
    width = max([cv2.getTextSize(text, font, 0.45, 1)[0][0] for text, _ in lines] + [KEY_WIDTH_PX]) + 16
    panel = canvas[:20 * (len(lines) + 2) + 8, :width]
    panel[:] = (panel * 0.4).astype(np.uint8)
    for i, (text, colour) in enumerate(lines):
        cv2.putText(canvas, text, (8, 20 + 20 * i), font, 0.45, colour, 1 + (colour != WHITE), cv2.LINE_AA)
    _key(canvas, 20 + 20 * len(lines))


def _in_camera_ground(plan: Plan, camera_xy: tuple[float, float]) -> Plan:
    """The plan's base-frame points moved into the camera's ground frame, where the canonical view sees them."""
    if tuple(camera_xy) == (0.0, 0.0):
        return plan

    def move(p: np.ndarray) -> np.ndarray:
        return to_camera_ground(p, camera_xy)

    return dataclasses.replace(plan, path=move(plan.path), candidates=move(plan.candidates),
                               reach_points=move(plan.reach_points), sor_mean=move(plan.sor_mean),
                               goal=move(plan.goal))


def draw_plan(plan: Plan, camera_height_m: float, canonical: CanonicalCamera, trained: bool = True, *,
              unknown_q: float, camera_xy: tuple[float, float] = (0.0, 0.0)) -> np.ndarray:
    """Plan over its canonical image: (SCALE H~, SCALE W~, 3) uint8 RGB.

    ``camera_height_m`` is the source camera height h the plan was made with (metric -> height-normalized,
    paper Sec. 3.2), ``canonical`` the model's canonical camera (``Planner.canonical``), ``unknown_q`` the
    model's q for waypoints out of the canonical view (manifest ``traversability.out_of_view_value``, the
    L_trav target for out-of-view waypoints, paper Sec. 3.3): segments with that q are drawn grey and
    dashed, not on the red-green risk scale. Keyword-only and required: no value is assumed for a model.
    ``camera_xy``: the camera's position in the base frame (``Camera.x_m``, ``y_m``), the plan's points are
    drawn from where the camera is.
    """
    unknown_q = check_unknown_q(unknown_q)
    plan = _in_camera_ground(plan, camera_xy)
    view = _View(camera_height_m, canonical)
    canvas = upscale(plan.canonical_image)
    unseen = ~np.asarray(plan.canonical_valid, bool)
    _hatch(canvas, cv2.resize(unseen.astype(np.uint8), canvas.shape[1::-1], interpolation=cv2.INTER_NEAREST) > 0)
    view.polygon(canvas, sor_boundary(plan.sor_mean, plan.sor_std), SOR)
    for i in np.argsort(plan.scores):
        if i != plan.selected:
            draw_path(view.segments, canvas, plan.candidates[i], plan.traversability[i], False, unknown_q)
    draw_path(view.segments, canvas, plan.path, plan.traversability[plan.selected], True, unknown_q)
    goal_px = project_to_view(plan.goal, camera_height_m, canonical)
    _, _, goal_in_view = clip_segments(goal_px[None], goal_px[None], _rect(canvas.shape[1], canvas.shape[0]))
    if goal_in_view[0]:
        goal_ring(canvas, goal_px)
    inset = draw_inset(plan, canonical, camera_height_m, unknown_q)
    y0, x0 = 8, canvas.shape[1] - inset.shape[1] - 8
    roi = canvas[y0:y0 + inset.shape[0], x0:x0 + inset.shape[1]]
    cv2.addWeighted(inset, 0.88, roi, 0.12, 0.0, dst=roi)
    _legend(canvas, plan, trained)
    return canvas


def write_image(path: str | Path, image_rgb: np.ndarray) -> None:
    """Write an RGB uint8 image (H, W, 3) with ``cv2.imwrite`` (format from the suffix), else OSError."""
    try:
        ok = cv2.imwrite(str(path), cv2.cvtColor(image_rgb, cv2.COLOR_RGB2BGR))
    except cv2.error as exc:  # e.g. no writer for the suffix
        raise OSError(f"cannot write image {path}: {exc.err or exc}") from None
    if not ok:
        raise OSError(f"cannot write image {path} (missing or unwritable directory?)")
