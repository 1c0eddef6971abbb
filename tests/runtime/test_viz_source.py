"""The plan picture's left panel: the plan projected back into the user's frame, checked against an independent
``cv2.projectPoints`` of the camera pose built from its REP-103 description (``runtime.camera``'s docstring)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from canonnav.runtime import Camera
from canonnav.runtime.camera_file import load_camera_file
from canonnav.runtime.imagefile import read_frame
from canonnav.runtime.viz import SCALE, draw_plan
from canonnav.runtime.viz_source import CAPTION_PX, draw_plan_views, project_ground

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
OPTICAL_TO_BODY = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])  # x_b = z_o, y_b = -x_o, z_b = -y_o


def pose(camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """rvec, tvec of base frame -> optical frame: the body turned Rz(yaw) Ry(pitch) Rx(roll) (pitch > 0 down),
    at (x_m, y_m, height_m)."""
    p, r, y = (math.radians(v) for v in (camera.pitch_deg, camera.roll_deg, camera.yaw_deg))
    rz = np.array([[math.cos(y), -math.sin(y), 0.0], [math.sin(y), math.cos(y), 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[math.cos(p), 0.0, math.sin(p)], [0.0, 1.0, 0.0], [-math.sin(p), 0.0, math.cos(p)]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(r), -math.sin(r)], [0.0, math.sin(r), math.cos(r)]])
    world_to_optical = OPTICAL_TO_BODY.T @ (rz @ ry @ rx).T
    centre = np.array([camera.x_m, camera.y_m, camera.height_m])
    return cv2.Rodrigues(world_to_optical)[0], -world_to_optical @ centre


def independent(ground: np.ndarray, camera: Camera) -> np.ndarray:
    """(M, 2) ground points (z = 0) -> (M, 2) pixels, OpenCV alone."""
    rvec, tvec = pose(camera)
    obj = np.c_[ground, np.zeros(len(ground))].reshape(-1, 1, 3)
    if camera.fisheye:
        return cv2.fisheye.projectPoints(obj, rvec, tvec, camera.K(), camera.dist_array())[0].reshape(-1, 2)
    return cv2.projectPoints(obj, rvec, tvec, camera.K(), camera.dist_array())[0].reshape(-1, 2)


CAMERAS = [
    Camera(381.4, 380.0, 322.0, 236.0, 12.0, 0.6, dist=(-0.05, 0.01, 0.001, -0.002, 0.0), image_size=(640, 480),
           roll_deg=6.0, yaw_deg=-15.0, x_m=0.35, y_m=-0.12),
    load_camera_file(EXAMPLES / "rolled_fisheye.json").camera,
    dataclasses.replace(load_camera_file(EXAMPLES / "rolled_fisheye.json").camera, yaw_deg=20.0, x_m=-0.2, y_m=0.3),
]


@pytest.mark.parametrize("camera", CAMERAS, ids=["pinhole", "fisheye", "fisheye-mounted"])
def test_ground_points_project_as_opencv_does(camera: Camera) -> None:
    ground = np.random.default_rng(0).uniform([1.0, -3.0], [12.0, 3.0], (200, 2))
    got = project_ground(ground, camera)
    seen = np.isfinite(got).all(axis=1)
    assert seen.mean() > 0.5  # a distorted pinhole drops what lies outside its image border
    np.testing.assert_allclose(got[seen], independent(ground[seen], camera), atol=1e-6)
    behind = project_ground(np.array([[-3.0, 0.0], [-1.0, 2.0]]) + [camera.x_m, camera.y_m], camera)
    assert np.isnan(behind).all()


def test_the_selected_path_lands_where_opencv_projects_it(default_planner) -> None:
    image = read_frame(EXAMPLES / "rolled_fisheye.png")
    camera, goal = load_camera_file(EXAMPLES / "rolled_fisheye.json")
    camera = dataclasses.replace(camera, yaw_deg=6.0, x_m=0.2, y_m=0.05)
    plan = default_planner.plan(image, camera, goal, seed=0, warn=False)
    unknown = default_planner.manifest.traversability["out_of_view_value"]
    picture = draw_plan_views(plan, image, camera, default_planner.canonical, unknown_q=unknown)
    c = default_planner.canonical
    height = SCALE * c.height
    width = round(image.shape[1] * height / image.shape[0])
    assert picture.shape == (height + CAPTION_PX, width + SCALE * c.width, 3) and picture.dtype == np.uint8

    uv = independent(plan.path, camera)
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < image.shape[1]) & (uv[:, 1] >= 0) & (uv[:, 1] < image.shape[0])
    first = int(np.flatnonzero(inside)[0])  # the selected path's first in-view waypoint
    np.testing.assert_allclose(project_ground(plan.path[first], camera), uv[first], atol=1e-6)
    s = height / image.shape[0]
    u, v = np.round(s * (uv[first] + 0.5) - 0.5).astype(int)
    plain = cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)
    assert np.abs(picture[v, u].astype(int) - plain[v, u].astype(int)).max() > 40, "the path is drawn there"
    assert np.abs(picture[5, 5].astype(int) - plain[5, 5].astype(int)).max() <= 1  # a corner off the lens: untouched
    canonical = draw_plan(plan, camera.height_m, c, unknown_q=unknown, camera_xy=(camera.x_m, camera.y_m))
    np.testing.assert_array_equal(picture[:height, width:], canonical)  # the canonical view on the right
