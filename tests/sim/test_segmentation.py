"""The traversability mask from the segmentation render matches the geometry."""

from __future__ import annotations

import cv2
import numpy as np

from canonnav.runtime import Camera
from canonnav.sim.camera import project_points
from canonnav.sim.render import WorldRenderer
from canonnav.sim.worlds import Obstacle, Patch, World

W, H = 320, 240


def test_box_not_traversable_ground_and_patch_traversable() -> None:
    box = Obstacle("box", 4.0, 0.8, 0.3, 0.4, 0.4, 1.2, "m")
    world = World("outdoor", 0, (-10, 10, -10, 10), (box,), patches=(Patch(3.0, -1.2, 0.0, 1.0, 0.4, "p"),))
    camera = Camera.from_hfov(W, H, 80.0, 10.0, 0.6)
    with WorldRenderer(world, W, H) as r:
        frame = r.render((0.0, 0.0, 0.0), camera)
        box_id, patch_id, ground_id = r.geom_id("obs0"), r.geom_id("patch0"), r.geom_id("ground")
    assert frame.mask.dtype == bool and frame.mask.shape == (H, W)
    # Points on the box (its vertical axis, mid height and near the top) see the box: not traversable.
    for z in (0.3, 0.6, 1.0):
        u, v = np.round(project_points(np.array([[box.x, box.y, z]]), (0, 0, 0), camera)[0]).astype(int)
        assert frame.geom[v, u] == box_id and not frame.mask[v, u]
    # Open ground and the patch are traversable; the patch pixel sees the patch.
    for xy, gid in (((2.0, 0.0), ground_id), ((3.0, -1.2), patch_id), ((6.0, -2.5), ground_id)):
        u, v = np.round(project_points(np.array([[*xy, 0.0]]), (0, 0, 0), camera)[0]).astype(int)
        assert frame.mask[v, u] and frame.geom[v, u] == gid, xy
    # The sky: top rows are not traversable and see no geom.
    assert not frame.mask[:5].any() and (frame.geom[:5] == -1).all()
    # Every box pixel is non-traversable, every traversable pixel is ground or patch.
    assert not frame.mask[frame.geom == box_id].any()
    assert set(np.unique(frame.geom[frame.mask]).tolist()) <= {ground_id, patch_id}


def test_mask_fraction_matches_box_silhouette() -> None:
    # The non-traversable pixels below the horizon are exactly the projected box silhouette (within edges).
    box = Obstacle("box", 3.0, 0.0, 0.0, 0.5, 0.5, 0.8, "m")
    world = World("outdoor", 0, (-10, 10, -10, 10), (box,))
    camera = Camera.from_hfov(W, H, 90.0, 20.0, 0.75)
    with WorldRenderer(world, W, H) as r:
        frame = r.render((0.0, 0.0, 0.0), camera)
    corners = np.array([[box.x + sx * box.sx, box.y + sy * box.sy, z] for sx in (-1, 1) for sy in (-1, 1)
                        for z in (0.0, box.height)])
    pix = project_points(corners, (0, 0, 0), camera).astype(np.float32)
    hull = hull_mask(pix)
    below = np.zeros((H, W), bool)
    below[int(H * 0.6):] = True  # well below the horizon: only ground or box there
    blocked = ~frame.mask & below
    assert abs(int(blocked.sum()) - int((hull & below).sum())) <= 0.05 * (hull & below).sum() + 30


def hull_mask(pix: np.ndarray) -> np.ndarray:
    """Pixels inside the convex hull of the projected box corners, (H, W) bool."""
    out = np.zeros((H, W), np.uint8)
    hull = cv2.convexHull(pix)
    cv2.fillConvexPoly(out, np.round(hull * 16).astype(np.int32), 1, cv2.LINE_8, shift=4)
    return out.astype(bool)
