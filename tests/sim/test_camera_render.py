"""A rendered ground marker lands on the pixel the runtime camera model predicts.

The reference projection is built here from the robot-frame axes, as in tests/runtime/test_camera_geometry.py
(independent of sim/camera.py), then moved to the robot's world pose and handed to cv2.projectPoints.
"""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from canonnav.runtime import Camera
from canonnav.sim.render import WorldRenderer
from canonnav.sim.worlds import World

W, H = 320, 240
MARKERS = ((2.5, 0.0, 0.12), (3.5, 0.9, 0.15), (4.5, -1.2, 0.2), (6.0, 0.5, 0.25))


def _rot(axis: str, deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]), "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def reference_extrinsics(pose, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """X_cam = R X_world + t for the camera (pitched down by p, REP-103 roll and yaw, at height h) on a robot at
    pose (x, y, yaw): its axes are the robot's turned by Rz(yaw) Ry(pitch) Rx(roll)."""
    body = _rot("z", camera.yaw_deg) @ _rot("y", camera.pitch_deg) @ _rot("x", camera.roll_deg)
    right, down, forward = body @ [0.0, -1.0, 0.0], body @ [0.0, 0.0, -1.0], body @ [1.0, 0.0, 0.0]  # robot frame
    rot_cam_robot = np.stack([right, down, forward])
    height_m = camera.height_m
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    rot_world_robot = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    rot = rot_cam_robot @ rot_world_robot.T
    return rot, -rot @ np.array([x, y, height_m])


def projected_disc(marker, pose, camera: Camera) -> tuple[np.ndarray, float]:
    """Area centroid (2,) and area (px^2) of the marker disc's projected outline."""
    mx, my, r = marker
    a = np.linspace(0.0, 2 * math.pi, 720, endpoint=False)
    ring = np.stack([mx + r * np.cos(a), my + r * np.sin(a), np.full_like(a, 0.001)], -1)
    rot, t = reference_extrinsics(pose, camera)
    pix, _ = cv2.projectPoints(ring, cv2.Rodrigues(rot)[0], t, camera.K(), None)
    m = cv2.moments(pix.reshape(-1, 2).astype(np.float32))
    return np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]]), m["m00"]


CAMERAS = [
    Camera.from_hfov(W, H, 70.0, 0.0, 0.55),
    Camera.from_hfov(W, H, 90.0, 20.0, 0.75),
    Camera.from_hfov(W, H, 80.0, 10.0, 0.45),
    Camera(fx=230.0, fy=215.0, cx=171.3, cy=108.6, pitch_deg=12.0, height_m=0.65, image_size=(W, H)),
    Camera(fx=160.0, fy=160.0, cx=159.5, cy=119.5, pitch_deg=15.0, height_m=0.6, image_size=(W, H), roll_deg=12.0),
    Camera(fx=160.0, fy=160.0, cx=159.5, cy=119.5, pitch_deg=8.0, height_m=0.6, image_size=(W, H), roll_deg=-9.0,
           yaw_deg=14.0),
]


@pytest.fixture(scope="module")
def renderer():
    world = World("outdoor", 0, (-10, 10, -10, 10), (), markers=MARKERS)
    with WorldRenderer(world, W, H) as r:
        yield r


@pytest.mark.parametrize("camera", CAMERAS, ids=lambda c: f"f{c.fx:.0f}_p{c.pitch_deg:g}_h{c.height_m:g}"
                                                          f"_r{c.roll_deg:g}_y{c.yaw_deg:g}")
@pytest.mark.parametrize("pose", [(0.0, 0.0, 0.0), (0.7, -0.4, 0.25)])
def test_marker_lands_on_predicted_pixel(renderer, camera: Camera, pose) -> None:
    frame = renderer.render(pose, camera)
    checked = 0
    for i, marker in enumerate(MARKERS):
        centroid, area = projected_disc(marker, pose, camera)
        if not (8 <= centroid[0] <= W - 8 and 8 <= centroid[1] <= H - 8) or area < 12:
            continue  # clipped by the border or too small to measure
        ys, xs = np.nonzero(frame.geom == renderer.geom_id(f"marker{i}"))
        assert len(xs) > 0.6 * area
        np.testing.assert_allclose([xs.mean(), ys.mean()], centroid, atol=1.0)
        red = frame.rgb[ys, xs].astype(int)
        assert np.mean((red[:, 0] > 150) & (red[:, 1] < 90)) > 0.8  # RGB and segmentation agree
        checked += 1
    assert checked >= 2


def test_far_ground_edge_row_matches_pitch(renderer) -> None:
    # The ground plane ends 30 m ahead (bounds + 20 m margin): its edge sits just below the horizon
    # v = cy - fy tan(pitch), where the reference projection puts it.
    camera = Camera.from_hfov(W, H, 80.0, 15.0, 0.6)
    frame = renderer.render((0.0, 0.0, 0.0), camera)
    first_ground = int(np.argmax(frame.mask[:, W // 2]))
    rot, t = reference_extrinsics((0.0, 0.0, 0.0), camera)
    edge, _ = cv2.projectPoints(np.array([[30.0, 0.0, 0.0]]), cv2.Rodrigues(rot)[0], t, camera.K(), None)
    assert abs(first_ground - edge[0, 0, 1]) <= 1.0
    assert edge[0, 0, 1] > camera.cy - camera.fy * math.tan(math.radians(15.0))


def test_rolled_camera_canonicalizes_to_the_level_view(renderer) -> None:
    """The same scene seen by a level camera and by a rolled, yawed one: after canonicalization (which rotates
    the mount away) the two canonical images agree wherever both are valid."""
    from canonnav.runtime.canonicalize import CanonicalCamera, canonicalize

    canonical = CanonicalCamera(fx=168.0, fy=168.0, cx=168.0, cy=128.0, width=336, height=256)
    level = Camera.from_hfov(W, H, 100.0, 12.0, 0.6)
    mounted = Camera(level.fx, level.fy, level.cx, level.cy, 12.0, 0.6, image_size=(W, H), roll_deg=10.0,
                     yaw_deg=-8.0)
    views = []
    for cam in (level, mounted):
        image, valid = canonicalize(renderer.render((0.3, -0.2, 0.1), cam, mask=False).rgb, cam, canonical)
        views.append((image.astype(int), valid))
    both = views[0][1] & views[1][1]
    assert both.mean() > 0.3
    diff = np.abs(views[0][0] - views[1][0]).max(-1)[both]
    assert np.median(diff) <= 2 and np.mean(diff > 40) < 0.02, (np.median(diff), np.mean(diff > 40))


FISHEYES = [
    Camera(fx=120.0, fy=120.0, cx=159.5, cy=119.5, pitch_deg=15.0, height_m=0.6, image_size=(W, H),
           camera_model="fisheye", dist=(0.0, 0.0, 0.0, 0.0)),
    Camera(fx=130.0, fy=130.0, cx=161.0, cy=118.0, pitch_deg=10.0, height_m=0.55, image_size=(W, H),
           camera_model="fisheye", dist=(0.03, -0.01, 0.002, -0.0005), roll_deg=8.0, yaw_deg=-6.0),
]


@pytest.mark.parametrize("camera", FISHEYES, ids=["equidistant", "kb_rolled"])
def test_fisheye_marker_lands_where_opencv_fisheye_projects_it(renderer, camera: Camera) -> None:
    """The cube-face fisheye render: each marker's pixels are centred where cv2.fisheye.projectPoints puts the
    marker's outline (the outline's centroid; the fisheye bends a small disc only slightly)."""
    frame = renderer.render((0.0, 0.0, 0.0), camera)
    checked = 0
    for i, (mx, my, r) in enumerate(MARKERS):
        a = np.linspace(0.0, 2 * math.pi, 720, endpoint=False)
        ring = np.stack([mx + r * np.cos(a), my + r * np.sin(a), np.full_like(a, 0.001)], -1).reshape(-1, 1, 3)
        rot, t = reference_extrinsics((0.0, 0.0, 0.0), camera)
        pix, _ = cv2.fisheye.projectPoints(ring, cv2.Rodrigues(rot)[0], t, camera.K(), camera.dist_array())
        m = cv2.moments(pix.reshape(-1, 2).astype(np.float32))
        if m["m00"] < 10:  # too small for a centroid to the pixel
            continue
        centroid = np.array([m["m10"] / m["m00"], m["m01"] / m["m00"]])
        ys, xs = np.nonzero(frame.geom == renderer.geom_id(f"marker{i}"))
        assert len(xs) > 0.6 * m["m00"]
        np.testing.assert_allclose([xs.mean(), ys.mean()], centroid, atol=1.0)
        checked += 1
    assert checked >= 2
    assert frame.rgb.shape == (H, W, 3) and frame.mask.shape == (H, W)


def test_rolled_fisheye_canonicalizes_to_the_level_pinhole_view(renderer) -> None:
    """A level pinhole and a rolled, yawed fisheye of the same scene agree after canonicalization (the
    simulator's cube-face fisheye and the runtime's cv2.fisheye warp are two independent paths)."""
    from canonnav.runtime.canonicalize import CanonicalCamera, canonicalize

    canonical = CanonicalCamera(fx=168.0, fy=168.0, cx=168.0, cy=128.0, width=336, height=256)
    level = Camera.from_hfov(W, H, 100.0, 12.0, 0.6)
    fish = Camera(fx=100.0, fy=100.0, cx=161.0, cy=118.0, pitch_deg=12.0, height_m=0.6, image_size=(W, H),
                  camera_model="fisheye", dist=(0.03, -0.01, 0.002, -0.0005), roll_deg=10.0, yaw_deg=-8.0)
    views = []
    for cam in (level, fish):
        image, valid = canonicalize(renderer.render((0.3, -0.2, 0.1), cam, mask=False).rgb, cam, canonical)
        views.append((image.astype(int), valid))
    both = views[0][1] & views[1][1]
    assert both.mean() > 0.3
    diff = np.abs(views[0][0] - views[1][0]).max(-1)[both]
    assert np.median(diff) <= 3 and np.mean(diff > 40) < 0.03, (np.median(diff), np.mean(diff > 40))
