"""The plan picture of ``canonnav plan --viz``: the user's own frame beside the canonical view, and a caption.

Left, the image as the camera took it, with the candidates, the selected path, the Scope-of-Reach ellipse, the
expected reach point and the goal projected back through that camera: its intrinsics and lens (OpenCV's
``cv2.projectPoints``, or ``cv2.fisheye.projectPoints`` for a fisheye), its pitch, roll and yaw (the rotation
the canonical warp undoes, ``canonicalize.rotation_level_from_camera``), its height and its x / y mount. The
plan's points are ground points (z = 0) in the robot's base frame; points behind the camera or outside what its
lens images (``canonicalize.within_lens_view``) are dropped, and each segment is drawn as ``SUBDIVIDE`` pieces
so a distorted lens bends it. Right, :func:`viz.draw_plan`: the canonical view with its legend and bird's-eye
inset. Below both, a caption says what the marks mean. RGB uint8 throughout.
"""

from __future__ import annotations

import cv2
import numpy as np

from .camera import Camera
from .canonicalize import BEHIND_EPS, CanonicalCamera, rotation_level_from_camera, within_lens_view
from .checks import check_image
from .geometry import to_camera_ground
from .planner import Plan
from .viz import (
    REACH,
    SOR,
    WHITE,
    check_unknown_q,
    draw_path,
    draw_plan,
    draw_segments,
    goal_ring,
    sor_boundary,
)

__all__ = ["CAPTION", "CAPTION_PX", "SUBDIVIDE", "SourceView", "draw_plan_views", "draw_source_view",
           "project_ground"]

SUBDIVIDE = 8
"""Pieces each ground segment is cut into before projection (a distorted lens images a line as a curve)."""
CAPTION = (
    "left: your camera's frame, the plan projected back through its calibration   "
    "right: the canonical view the model plans in, bird's-eye inset (BEV)",
    "SoR (magenta): Scope-of-Reach, the predicted reachable distance (1-sigma ellipse)   "
    "reach point (blue dot): the expected reach point of the selected path",
    "q: traversability probability of each segment, red 0 -> yellow -> green 1; grey dashed = unknown (out of "
    "view)   bold, white-edged: the selected path   red ring: the goal",
)
"""The caption's lines, under both panels."""
CAPTION_PX = 22 * len(CAPTION) + 10
FONT, FONT_SCALE = cv2.FONT_HERSHEY_SIMPLEX, 0.45


def project_ground(points_m: np.ndarray, camera: Camera) -> np.ndarray:
    """Ground points (..., 2) in the base frame (z = 0, metres) -> source pixels (..., 2) of ``camera``; NaN
    where the point is behind the camera or outside what its lens images.

    The camera's optical frame sees the point p at R^T (-(y - y_m), h, x - x_m): the level view's coordinates
    (X right, Y down, Z forward, from the camera at (x_m, y_m, h)) taken back through R, the source -> level
    rotation of the canonical warp."""
    pts = np.asarray(points_m, np.float64)
    shape = pts.shape[:-1]
    g = to_camera_ground(pts.reshape(-1, 2), (camera.x_m, camera.y_m))  # (M, 2)
    level = np.stack([-g[:, 1], np.full(len(g), camera.height_m), g[:, 0]], axis=-1)  # (M, 3)
    r = rotation_level_from_camera(camera.pitch_deg, 0.0, camera.roll_deg, camera.yaw_deg)  # source -> level
    src = level @ r  # (M, 3) rows of R^T level: the source camera frame
    with np.errstate(invalid="ignore", divide="ignore"):
        ok = np.isfinite(src).all(axis=-1) & (src[:, 2] > BEHIND_EPS * np.linalg.norm(src, axis=-1))
        normalized = src[:, :2] / np.where(ok, src[:, 2], 1.0)[:, None]
    if camera.dist is not None:
        ok &= within_lens_view(normalized, camera)
    out = np.full((len(g), 2), np.nan)
    if ok.any():
        obj, zero = src[ok].reshape(-1, 1, 3), np.zeros(3)
        if camera.fisheye:
            uv, _ = cv2.fisheye.projectPoints(obj, zero, zero, camera.K(), camera.dist_array())
        else:
            uv, _ = cv2.projectPoints(obj, zero, zero, camera.K(), camera.dist_array())
        out[ok] = uv.reshape(-1, 2)
    return out.reshape(*shape, 2)


class SourceView:
    """Base-frame ground -> pixels of the source image resized ``scale`` times (the left panel)."""

    def __init__(self, camera: Camera, scale: float) -> None:
        self.camera, self.scale = camera, scale

    def __call__(self, points_m: np.ndarray) -> np.ndarray:
        """(..., 2) metres -> (..., 2) panel pixels (pixel centres kept: u' = s (u + 0.5) - 0.5), NaN if unseen."""
        return self.scale * (project_ground(points_m, self.camera) + 0.5) - 0.5

    def segments(self, canvas: np.ndarray, a: np.ndarray, b: np.ndarray, colours: np.ndarray, t: int,
                 dashed: bool = False) -> None:
        """Ground segments a -> b (M, 2) each, cut into SUBDIVIDE pieces, projected and drawn."""
        a, b = np.asarray(a, np.float64).reshape(-1, 2), np.asarray(b, np.float64).reshape(-1, 2)
        s = np.linspace(0.0, 1.0, SUBDIVIDE + 1)[None, :, None]
        px = self(a[:, None] + s * (b - a)[:, None])  # (M, SUBDIVIDE + 1, 2)
        col = np.repeat(np.broadcast_to(np.asarray(colours), (len(a), 3)), SUBDIVIDE, axis=0)
        draw_segments(canvas, px[:, :-1].reshape(-1, 2), px[:, 1:].reshape(-1, 2), col, t, dashed)


def draw_source_view(plan: Plan, image: np.ndarray, camera: Camera, height_px: int, *, unknown_q: float
                     ) -> np.ndarray:
    """The user's frame (H, W, 3) uint8, resized to ``height_px`` rows, with the plan projected back through
    ``camera``: (height_px, round(W height_px / H), 3) uint8 RGB. Marks as in :func:`viz.draw_plan`, plus the
    selected path's expected reach point (``REACH``)."""
    unknown_q = check_unknown_q(unknown_q)
    image = check_image(image)
    camera = camera.with_image_size(image.shape[1], image.shape[0])
    scale = height_px / image.shape[0]
    canvas = cv2.resize(image, (round(image.shape[1] * scale), height_px), interpolation=cv2.INTER_AREA)
    view = SourceView(camera, scale)
    ring = sor_boundary(plan.sor_mean, plan.sor_std)
    view.segments(canvas, ring, np.roll(ring, -1, axis=0), np.asarray(SOR), 2)
    for i in np.argsort(plan.scores):  # best last, on top
        if i != plan.selected:
            draw_path(view.segments, canvas, plan.candidates[i], plan.traversability[i], False, unknown_q)
    draw_path(view.segments, canvas, plan.path, plan.traversability[plan.selected], True, unknown_q)
    reach, goal = view(plan.reach_points[plan.selected]), view(plan.goal)
    if _on(canvas, reach):
        centre = (int(round(reach[0])), int(round(reach[1])))
        cv2.circle(canvas, centre, 6, WHITE, -1, cv2.LINE_AA)
        cv2.circle(canvas, centre, 4, REACH, -1, cv2.LINE_AA)
    if _on(canvas, goal):
        goal_ring(canvas, goal)
    return canvas


def _on(canvas: np.ndarray, p: np.ndarray) -> bool:
    """Pixel p (2,) is finite and on the canvas."""
    return bool(np.isfinite(p).all() and 0 <= p[0] < canvas.shape[1] and 0 <= p[1] < canvas.shape[0])


def _caption(width: int) -> np.ndarray:
    """(CAPTION_PX, width, 3) uint8: the caption's lines, white on dark grey."""
    strip = np.full((CAPTION_PX, width, 3), 24, np.uint8)
    for i, line in enumerate(CAPTION):
        cv2.putText(strip, line, (8, 22 + 22 * i), FONT, FONT_SCALE, WHITE, 1, cv2.LINE_AA)
    return strip


def draw_plan_views(plan: Plan, image: np.ndarray, camera: Camera, canonical: CanonicalCamera, trained: bool = True,
                    *, unknown_q: float) -> np.ndarray:
    """The picture of ``canonnav plan --viz``: the user's frame ``image`` (H, W, 3) uint8 RGB seen by ``camera``
    (the plan's camera), then the canonical view (:func:`viz.draw_plan`), then the caption.

    Returns (SCALE H~ + CAPTION_PX, round(W SCALE H~ / H) + SCALE W~, 3) uint8 RGB; ``canonical`` and
    ``unknown_q`` as in :func:`viz.draw_plan` (keyword-only, required)."""
    right = draw_plan(plan, camera.height_m, canonical, trained, unknown_q=unknown_q,
                      camera_xy=(camera.x_m, camera.y_m))
    left = draw_source_view(plan, image, camera, right.shape[0], unknown_q=unknown_q)
    left[:, -2:] = 0  # a dark seam between the panels
    panels = np.concatenate([left, right], axis=1)
    return np.concatenate([panels, _caption(panels.shape[1])], axis=0)
