"""Rolled and yawed cameras: OpenCV's projection of ground points through the real mounted camera against the
runtime's canonical view (Eq. 3 warp maps and Eq. 5), REP-103 signs, validation, and the entry points."""

from __future__ import annotations

import dataclasses
import json
import math

import cv2
import numpy as np
import pytest

from canonnav.runtime import Camera, InputError
from canonnav.runtime.camera import MAX_ABS_ROLL_DEG, MAX_ABS_YAW_DEG
from canonnav.runtime.canonicalize import CanonicalCamera, canonical_maps
from canonnav.runtime.geometry import normalize_by_height, project_canonical

CANON = CanonicalCamera(fx=168.0, fy=168.0, cx=168.0, cy=128.0, width=336, height=256)


def _rot(axis: str, deg: float) -> np.ndarray:
    c, s = math.cos(math.radians(deg)), math.sin(math.radians(deg))
    return {"x": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]), "y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def mounted_pose(camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """R, t with X_cam = R X_robot + t: the camera's axes in the robot frame (x forward, y left, z up) turned by
    REP-103 yaw-pitch-roll, Rz(yaw) Ry(pitch) Rx(roll) (pitch about +y is nose down), at height h."""
    body = _rot("z", camera.yaw_deg) @ _rot("y", camera.pitch_deg) @ _rot("x", camera.roll_deg)
    right, down, forward = body @ [0.0, -1.0, 0.0], body @ [0.0, 0.0, -1.0], body @ [1.0, 0.0, 0.0]
    rot = np.stack([right, down, forward])
    return rot, -rot @ np.array([0.0, 0.0, camera.height_m])


def project(points_xy: np.ndarray, camera: Camera) -> np.ndarray:
    rot, t = mounted_pose(camera)
    obj = np.c_[points_xy, np.zeros(len(points_xy))]
    pix, _ = cv2.projectPoints(obj, cv2.Rodrigues(rot)[0], t, camera.K(), camera.dist_array())
    return pix.reshape(-1, 2)


def _bilinear(table: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """table (H, W) at float pixel positions uv (N, 2), bilinear in float64."""
    x0, y0 = np.floor(uv[:, 0]).astype(int), np.floor(uv[:, 1]).astype(int)
    fx, fy = uv[:, 0] - x0, uv[:, 1] - y0
    t = table.astype(np.float64)
    top = (1 - fx) * t[y0, x0] + fx * t[y0, x0 + 1]
    return (1 - fy) * top + fy * ((1 - fx) * t[y0 + 1, x0] + fx * t[y0 + 1, x0 + 1])


CAMERAS = [
    Camera(320.0, 320.0, 319.5, 239.5, 12.0, 0.6, image_size=(640, 480), roll_deg=8.0),
    Camera(320.0, 320.0, 319.5, 239.5, 12.0, 0.6, image_size=(640, 480), roll_deg=-15.0),
    Camera(300.0, 300.0, 330.0, 230.0, 20.0, 0.45, image_size=(640, 480), yaw_deg=25.0),
    Camera(300.0, 300.0, 330.0, 230.0, 5.0, 0.9, image_size=(640, 480), roll_deg=10.0, yaw_deg=-20.0,
           dist=(-0.08, 0.02, 0.001, -0.0005, 0.0)),
]


@pytest.mark.parametrize("camera", CAMERAS, ids=lambda c: f"r{c.roll_deg:g}_y{c.yaw_deg:g}_p{c.pitch_deg:g}")
def test_canonical_view_of_a_mounted_camera_matches_opencv(camera) -> None:
    """Ground points: where Eq. 5 puts them in the canonical view, the warp maps sample the source pixel at
    which OpenCV's projectPoints images them through the rolled / yawed / pitched camera (sub-pixel)."""
    xs, ys = np.meshgrid(np.linspace(1.5, 9.0, 12), np.linspace(-4.0, 4.0, 13))
    ground = np.c_[xs.ravel(), ys.ravel()]
    canon, _ = project_canonical(normalize_by_height(ground, camera.height_m), CANON)  # (N, 2) canonical px
    inside = (canon[:, 0] > 1) & (canon[:, 0] < CANON.width - 2) & (canon[:, 1] > 1) & (canon[:, 1] < CANON.height - 2)
    map_x, map_y, valid = canonical_maps(camera, CANON)
    src = project(ground, camera)
    seen = inside & (src[:, 0] > 0) & (src[:, 0] < 639) & (src[:, 1] > 0) & (src[:, 1] < 479)
    assert seen.sum() >= 40
    got = np.c_[_bilinear(map_x, canon[seen]), _bilinear(map_y, canon[seen])]
    np.testing.assert_allclose(got, src[seen], atol=0.05)
    rows, cols = np.round(canon[seen][:, 1]).astype(int), np.round(canon[seen][:, 0]).astype(int)
    assert valid[rows, cols].all()


def test_roll_sign_is_rep103() -> None:
    """Positive roll (right-hand about the forward axis) lowers the camera's right side: the level horizon
    runs from lower left to upper right in the image."""
    cam = Camera(320.0, 320.0, 319.5, 239.5, 0.0, 0.6, image_size=(640, 480), roll_deg=10.0)
    rot, _ = mounted_pose(cam)
    far = np.array([[100.0, 30.0, 0.6], [100.0, -30.0, 0.6]])  # at camera height: on the level horizon
    pix, _ = cv2.projectPoints(far, cv2.Rodrigues(rot)[0], -rot @ [0, 0, 0.6], cam.K(), None)
    (ul, vl), (ur, vr) = pix.reshape(-1, 2)
    assert ul < ur and vl > vr


def test_yaw_sign_is_rep103() -> None:
    """A camera turned left (positive yaw) sees the robot's forward axis right of its image centre, and the
    canonical view (robot forward) puts what the camera looks at left of centre."""
    cam = Camera(320.0, 320.0, 319.5, 239.5, 10.0, 0.6, image_size=(640, 480), yaw_deg=20.0)
    u, _ = project(np.array([[6.0, 0.0]]), cam)[0]
    assert u > cam.cx
    map_x, _, _ = canonical_maps(cam, CANON)
    assert map_x[128, 168] > cam.cx  # the canonical centre column samples right of the source centre


@pytest.mark.parametrize(("field", "value"), [("roll_deg", MAX_ABS_ROLL_DEG), ("roll_deg", float("nan")),
                                              ("yaw_deg", -MAX_ABS_YAW_DEG - 1), ("yaw_deg", "left")])
def test_bad_roll_or_yaw_is_refused_naming_the_field(field, value) -> None:
    with pytest.raises(InputError) as info:
        Camera(320.0, 320.0, 319.5, 239.5, 10.0, 0.6, **{field: value})
    assert info.value.field == field and field in str(info.value)


def test_level_camera_is_unchanged_by_zero_roll_and_yaw() -> None:
    a = Camera(320.0, 320.0, 319.5, 239.5, 10.0, 0.6, image_size=(640, 480))
    b = Camera(320.0, 320.0, 319.5, 239.5, 10.0, 0.6, image_size=(640, 480), roll_deg=0.0, yaw_deg=0.0)
    assert a == b
    for m, n in zip(canonical_maps(a, CANON), canonical_maps(b, CANON), strict=True):
        np.testing.assert_array_equal(m, n)


def test_cli_camera_file_takes_roll_and_yaw(tmp_path) -> None:
    import argparse

    from canonnav.runtime.cli import camera_from_args, plan

    path = tmp_path / "cam.json"
    path.write_text(json.dumps({"fx": 320, "fy": 320, "cx": 319.5, "cy": 239.5, "pitch_deg": 10, "height_m": 0.6,
                                "roll_deg": 4.5, "yaw_deg": -3, "x_m": 0.25}))
    args = plan.build_parser(argparse.ArgumentParser()).parse_args(["--image", "x.png", "--camera", str(path),
                                                                    "--roll-deg", "5"])
    cam, _ = camera_from_args(args)
    assert (cam.roll_deg, cam.yaw_deg, cam.x_m, cam.y_m) == (5.0, -3.0, 0.25, 0.0)  # the flag overrides the file


def test_an_offset_camera_plans_the_origin_plan_moved_by_its_position(default_planner, example_image) -> None:
    """Extrinsics: a camera at (x_m, y_m) in the base frame sees and plans, under the same noise, what the same
    camera at the origin plans for the goal moved into its ground frame, moved back (candidates, q, SoR); the S1
    selection is then made in the base frame, from the robot: the first segment starts at the base frame's
    origin, not under the camera."""
    from canonnav.runtime.selection import select_path

    origin = Camera(381.36, 381.36, 319.5, 239.5, 12.0, 0.6, roll_deg=3.0)
    ahead = dataclasses.replace(origin, x_m=0.35, y_m=-0.12)
    at = np.array([0.35, -0.12])
    noise = default_planner.sampler.draw_noise(np.random.default_rng(5), default_planner.num_candidates,
                                               default_planner.num_waypoints)
    goal = np.array([6.0, 1.0])
    a = default_planner.plan(example_image, ahead, goal, noise=noise, warn=False)
    b = default_planner.plan(example_image, origin, goal - at, noise=noise, warn=False)
    np.testing.assert_allclose(a.candidates, b.candidates + at, atol=1e-9)
    np.testing.assert_allclose(a.traversability, b.traversability, atol=0)
    np.testing.assert_allclose(a.sor_mean, b.sor_mean + at, atol=1e-9)
    np.testing.assert_array_equal(a.goal, goal)  # the goal it was given, in the base frame
    sel = select_path(a.candidates, a.traversability, goal, default_planner.selection)
    assert a.selected == sel.index
    np.testing.assert_allclose(a.path, a.candidates[sel.index], atol=0)
    np.testing.assert_allclose(a.scores, sel.scores, atol=1e-12)
    np.testing.assert_allclose(a.reach_points, sel.reach_points, atol=1e-12)
    # s_disp measures p-bar from the robot: with the camera 0.37 m away it differs from the origin camera's
    disp = np.minimum(np.linalg.norm(a.reach_points, axis=1) / default_planner.selection.rho_disp_m, 1.0)
    np.testing.assert_allclose(a.s_disp, disp, atol=1e-12)
    assert not np.allclose(a.s_disp, b.s_disp)
    c = default_planner.plan(example_image, ahead, goal, previous_path=a.path, noise=noise, warn=False)
    ref = select_path(a.candidates, a.traversability, goal, default_planner.selection, previous_path=a.path)
    np.testing.assert_allclose(c.s_temp, ref.s_temp, atol=1e-12)  # the previous path stays in the base frame
    assert c.selected == ref.index


def test_camera_position_is_validated_naming_the_field() -> None:
    for field, value in (("x_m", 11.0), ("y_m", float("inf")), ("x_m", "ahead")):
        with pytest.raises(InputError) as info:
            Camera(320.0, 320.0, 319.5, 239.5, 10.0, 0.6, **{field: value})
        assert info.value.field == field


def test_the_picture_of_an_offset_camera_is_drawn_from_the_camera(default_planner, example_image) -> None:
    from canonnav.runtime.viz import draw_plan

    origin = Camera(381.36, 381.36, 319.5, 239.5, 12.0, 0.6)
    ahead = dataclasses.replace(origin, x_m=0.5, y_m=0.2)
    noise = default_planner.sampler.draw_noise(np.random.default_rng(2), default_planner.num_candidates,
                                               default_planner.num_waypoints)
    a = default_planner.plan(example_image, ahead, (6.5, 1.2), noise=noise, warn=False)
    b = default_planner.plan(example_image, origin, (6.0, 1.0), noise=noise, warn=False)
    at = np.array([0.5, 0.2])
    unknown = default_planner.manifest.traversability["out_of_view_value"]
    # the same picture of the same candidates (the selection, made from the robot, may pick another: draw a's)
    b = dataclasses.replace(b, selected=a.selected, path=b.candidates[a.selected], reach_points=a.reach_points - at,
                            scores=a.scores, s_goal=a.s_goal, s_disp=a.s_disp, s_temp=a.s_temp,
                            reach_length=a.reach_length, num_tied=a.num_tied)
    pa = draw_plan(a, 0.6, default_planner.canonical, unknown_q=unknown, camera_xy=(0.5, 0.2))
    pb = draw_plan(b, 0.6, default_planner.canonical, unknown_q=unknown)
    assert np.abs(pa.astype(int) - pb.astype(int)).max() <= 1  # the same picture (1-level rounding at most)
