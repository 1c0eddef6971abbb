"""Camera, canonicalization (Eq. 3) and canonical ground geometry (Eq. 4-5).

Parity tests: OpenCV's own projection of a real pitched camera (pose built here from the
robot-frame axes, independent of ``rotation_level_from_camera``) against the runtime's Eq. 3
warp and Eq. 5 projection, plus hand-worked cases.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from canonnav.runtime.camera import MAX_ABS_PITCH_DEG, Camera
from canonnav.runtime.canonicalize import (
    CanonicalCamera,
    canonical_maps,
    canonicalize,
    rotation_level_from_camera,
)
from canonnav.runtime.geometry import (
    denormalize_by_height,
    goal_to_canonical,
    in_view,
    normalize_by_height,
    path_to_current_frame,
    project_canonical,
    to_yawed_view,
)

# The paper's canonical camera (Sec. 3.4): 336 x 256, f~x = f~y = c~x = 168, c~y = 128.
CANON = CanonicalCamera(fx=168.0, fy=168.0, cx=168.0, cy=128.0, width=336, height=256)
SMALL_DIST = (-0.08, 0.02, 0.001, -0.0005, 0.0)
RUNTIME_DIR = Path(__file__).resolve().parents[2] / "runtime"


# ---------------------------------------------------------------- independent reference pose


def camera_from_world(pitch_deg: float, height_m: float) -> tuple[np.ndarray, np.ndarray]:
    """R (3, 3) and t (3,) with X_cam = R X_robot + t, built from the camera axes in the robot frame.

    The camera sits at (0, 0, h); pitching down by p rotates its forward axis about robot +y.
    """
    p = math.radians(pitch_deg)
    forward = np.array([math.cos(p), 0.0, -math.sin(p)])  # camera Z
    right = np.array([0.0, -1.0, 0.0])  # camera X
    down = np.cross(forward, right)  # camera Y, so that X x Y = Z
    rot = np.stack([right, down, forward])
    return rot, -rot @ np.array([0.0, 0.0, height_m])


def project_ground(points_xy: np.ndarray, camera: Camera) -> np.ndarray:
    """cv2.projectPoints of ground points (N, 2) through the real pitched camera -> (N, 2) px."""
    rot, t = camera_from_world(camera.pitch_deg, camera.height_m)
    rvec, _ = cv2.Rodrigues(rot)
    obj = np.concatenate([points_xy, np.zeros((len(points_xy), 1))], axis=1)
    pix, _ = cv2.projectPoints(obj, rvec, t, camera.K(), camera.dist_array())
    return pix.reshape(-1, 2)


def eq3(pix: np.ndarray, camera: Camera, yaw_deg: float = 0.0) -> np.ndarray:
    """Eq. 3 written out: (u~, v~, 1) ~ K~ R K^{-1} (u, v, 1) for undistorted pixels (N, 2)."""
    homog = np.concatenate([pix, np.ones((len(pix), 1))], axis=1)
    mapped = (
        CANON.K()
        @ rotation_level_from_camera(camera.pitch_deg, yaw_deg)
        @ np.linalg.inv(camera.K())
        @ homog.T
    ).T
    return mapped[:, :2] / mapped[:, 2:]


def ground_grid() -> np.ndarray:
    xs, ys = np.meshgrid(np.linspace(1.0, 10.0, 7), np.linspace(-3.0, 3.0, 7))
    return np.stack([xs.ravel(), ys.ravel()], axis=-1)  # (49, 2)


def source_rays_z(camera: Camera, yaw_deg: float = 0.0) -> np.ndarray:
    """Source-camera z of every canonical pixel's unit ray, via the independent pose, (H~, W~)."""
    u, v = np.meshgrid(np.arange(CANON.width), np.arange(CANON.height))
    rays = np.stack([(u - CANON.cx) / CANON.fx, (v - CANON.cy) / CANON.fy, np.ones(u.shape)], axis=-1)
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    level, _ = camera_from_world(0.0, camera.height_m)
    pitched, _ = camera_from_world(camera.pitch_deg, camera.height_m)
    psi = math.radians(yaw_deg)
    yaw = np.array([[math.cos(psi), 0, math.sin(psi)], [0, 1, 0], [-math.sin(psi), 0, math.cos(psi)]])
    return (rays @ (pitched @ level.T @ yaw.T).T)[..., 2]


# ---------------------------------------------------------------- (a) projection parity

CAMERAS = [
    Camera(fx=500.0, fy=500.0, cx=319.5, cy=239.5, pitch_deg=0.0, height_m=0.5),
    Camera(fx=420.0, fy=410.0, cx=330.0, cy=228.0, pitch_deg=10.0, height_m=0.8),
    Camera(fx=600.0, fy=610.0, cx=640.0, cy=360.0, pitch_deg=20.0, height_m=1.2),
    Camera(fx=300.0, fy=300.0, cx=160.0, cy=120.0, pitch_deg=-5.0, height_m=0.35),
]


@pytest.mark.parametrize("camera", CAMERAS, ids=lambda c: f"pitch{c.pitch_deg:g}_h{c.height_m:g}")
def test_eq3_of_real_pitched_camera_matches_eq5(camera: Camera) -> None:
    points = ground_grid()
    expected, in_front = project_canonical(normalize_by_height(points, camera.height_m), CANON)
    assert in_front.all()
    np.testing.assert_allclose(eq3(project_ground(points, camera), camera), expected, atol=1e-6, rtol=0)


@pytest.mark.parametrize("yaw_deg", [-25.0, 12.0, 30.0])
def test_eq3_with_yaw_matches_yawed_ground_points(yaw_deg: float) -> None:
    camera = CAMERAS[1]
    points = ground_grid()
    seen = to_yawed_view(normalize_by_height(points, camera.height_m), yaw_deg)
    expected, in_front = project_canonical(seen, CANON)
    assert in_front.sum() > 30  # points behind the yawed view have no Eq. 5 pixel (NaN)
    got = eq3(project_ground(points, camera), camera, yaw_deg)
    np.testing.assert_allclose(got[in_front], expected[in_front], atol=1e-6)


def test_yaw_left_centres_a_point_on_the_left() -> None:
    # A +30 deg (left) yawed view looks along bearing +30 deg: that point lands on u~ = c~x.
    point = 3.0 * np.array([math.cos(math.radians(30)), math.sin(math.radians(30))])
    uv, _ = project_canonical(to_yawed_view(normalize_by_height(point, 0.5), 30.0), CANON)
    assert uv[0] == pytest.approx(CANON.cx, abs=1e-9)


def test_eq3_with_distortion_via_undistort_points() -> None:
    camera = Camera(500.0, 500.0, 319.5, 239.5, pitch_deg=15.0, height_m=0.6, dist=SMALL_DIST)
    points = np.array([[2.0, 0.3], [3.0, -0.5], [1.5, 0.0], [6.0, 1.0]])
    pix = project_ground(points, camera).reshape(-1, 1, 2)
    criteria = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-12)
    got = cv2.undistortPoints(
        pix,
        camera.K(),
        camera.dist_array(),
        R=rotation_level_from_camera(15.0),
        P=CANON.K(),
        criteria=criteria,
    )
    expected, _ = project_canonical(normalize_by_height(points, 0.6), CANON)
    np.testing.assert_allclose(got.reshape(-1, 2), expected, atol=1e-4)


def test_hand_worked_level_camera() -> None:
    # pitch 0, h = 0.5, point (2, 0): x~ = 4, v~ = 128 + 168 / 4 = 170 (below the horizon), u~ = 168.
    uv, in_front = project_canonical(normalize_by_height(np.array([[2.0, 0.0], [2.0, 0.5]]), 0.5), CANON)
    np.testing.assert_allclose(uv[0], [168.0, 170.0], atol=1e-12)
    assert uv[1, 0] == pytest.approx(168.0 - 168.0 * 0.25) and uv[1, 0] < CANON.cx  # left -> u~ < c~x
    assert in_front.all()
    # The same through OpenCV with K = K~: the sign of v in Eq. 5 is the physical one.
    level = Camera(168.0, 168.0, 168.0, 128.0, pitch_deg=0.0, height_m=0.5)
    np.testing.assert_allclose(project_ground(np.array([[2.0, 0.0]]), level)[0], [168.0, 170.0], atol=1e-9)


def test_rotation_maps_pitched_axis_below_horizon() -> None:
    p = math.radians(20.0)
    np.testing.assert_allclose(rotation_level_from_camera(20.0) @ [0, 0, 1], [0, math.sin(p), math.cos(p)])
    rot, _ = camera_from_world(20.0, 1.0)
    level, _ = camera_from_world(0.0, 1.0)
    np.testing.assert_allclose(rotation_level_from_camera(20.0), level @ rot.T, atol=1e-12)


def test_project_canonical_behind_camera_and_in_view() -> None:
    uv, in_front = project_canonical(np.array([[0.0, 1.0], [-2.0, 0.0], [4.0, 0.0], [4.0, 40.0]]), CANON)
    assert in_front.tolist() == [False, False, True, True]
    assert np.isnan(uv[:2]).all()
    assert in_view(uv, CANON).tolist() == [False, False, True, False]
    edges = np.array([[0.0, 0.0], [335.9, 255.9], [336.0, 10.0], [10.0, 256.0], [-0.1, 10.0]])
    assert in_view(edges, CANON).tolist() == [True, True, False, False, False]


# ---------------------------------------------------------------- (b) image parity


def disc_image(center: np.ndarray, radius: float = 6.0) -> np.ndarray:
    """640 x 480 black image with a white disc at a sub-pixel centre, (480, 640, 3) uint8."""
    yy, xx = np.mgrid[0:480, 0:640]
    disc = (xx - center[0]) ** 2 + (yy - center[1]) ** 2 <= radius**2
    image = np.zeros((480, 640, 3), dtype=np.uint8)
    image[disc] = 255
    return image


@pytest.mark.parametrize("dist", [None, SMALL_DIST], ids=["pinhole", "distorted"])
@pytest.mark.parametrize("yaw_deg", [0.0, 10.0])
@pytest.mark.parametrize("point", [(2.0, 0.3), (3.0, -0.5), (1.5, 0.0)])
def test_disc_lands_where_eq5_says(dist, yaw_deg: float, point) -> None:
    camera = Camera(500.0, 500.0, 319.5, 239.5, pitch_deg=15.0, height_m=0.6, dist=dist)
    point = np.array(point)
    out, valid = canonicalize(disc_image(project_ground(point[None], camera)[0]), camera, CANON, yaw_deg)
    assert out.shape == (256, 336, 3) and out.dtype == np.uint8 and valid.shape == (256, 336)
    weight = out[..., 0].astype(np.float64)
    assert weight.sum() > 0
    yy, xx = np.mgrid[0:256, 0:336]
    centroid = np.array([(weight * xx).sum(), (weight * yy).sum()]) / weight.sum()
    expected, _ = project_canonical(to_yawed_view(normalize_by_height(point, 0.6), yaw_deg), CANON)
    np.testing.assert_allclose(centroid, expected, atol=1.0)


# ---------------------------------------------------------------- (c) valid mask


def test_narrow_camera_leaves_black_invalid_sides() -> None:
    camera = Camera.from_hfov(640, 480, hfov_deg=60.0, pitch_deg=0.0, height_m=0.5)
    out, valid = canonicalize(np.full((480, 640, 3), 255, np.uint8), camera, CANON)
    assert not valid[:, 0].any() and not valid[:, -1].any() and valid[128, 168]
    assert (out[~valid] == 0).all() and (out[valid] == 255).all()
    first = int(np.argmax(valid[128]))  # left edge of the source (pixel 0) on the horizon row
    assert first == pytest.approx(CANON.cx - CANON.fx * camera.cx / camera.fx, abs=1.0)


def test_pitched_down_camera_shifts_valid_region_down() -> None:
    level = Camera.from_hfov(640, 480, hfov_deg=70.0, pitch_deg=0.0, height_m=0.5)
    down = Camera.from_hfov(640, 480, hfov_deg=70.0, pitch_deg=20.0, height_m=0.5)
    _, _, valid_level = canonical_maps(level, CANON)
    _, _, valid_down = canonical_maps(down, CANON)
    rows = np.arange(CANON.height)[:, None]
    assert (rows * valid_down).sum() / valid_down.sum() > (rows * valid_level).sum() / valid_level.sum() + 10
    assert not valid_level[0].any() and not valid_level[-1].any()
    assert not valid_down[0].any() and valid_down[-1, 168]
    # Top of the source (v = 0) sits atan(cy / fy) above its axis, i.e. that minus 20 deg above level.
    top = int(np.argmax(valid_down[:, 168]))
    elevation = math.atan(down.cy / down.fy) - math.radians(20.0)
    assert top == pytest.approx(CANON.cy - CANON.fy * math.tan(elevation), abs=1.0)


@pytest.mark.parametrize("yaw_deg", [0.0, 20.0])
def test_large_pitch_never_validates_rays_behind_camera(yaw_deg: float) -> None:
    camera = Camera(80.0, 80.0, 319.5, 239.5, pitch_deg=75.0, height_m=1.0, image_size=(640, 480))
    map_x, map_y, valid = canonical_maps(camera, CANON, yaw_deg)
    behind = source_rays_z(camera, yaw_deg) <= 0.0
    assert behind.any() and valid.any()
    assert not (valid & behind).any()
    assert (map_x[behind] == -1).all() and (map_y[behind] == -1).all()
    # OpenCV alone divides by a negative z and lands such rays on real pixels: the mask matters.
    raw_x, raw_y = cv2.initUndistortRectifyMap(
        camera.K(), None, rotation_level_from_camera(75.0, yaw_deg), CANON.K(), (336, 256), cv2.CV_32FC1
    )
    raw_inside = (raw_x >= 0) & (raw_x <= 639) & (raw_y >= 0) & (raw_y <= 479)
    assert (raw_inside & behind).any()


def test_distortion_fold_back_is_masked() -> None:
    # k1 = -0.5 peaks at r = 0.816; canonical corners (r ~ 1.26) fold back into the image centre.
    camera = Camera(800.0, 800.0, 319.5, 239.5, pitch_deg=0.0, height_m=0.5, dist=(-0.5, 0.0, 0.0, 0.0, 0.0))
    image = np.full((480, 640, 3), 255, np.uint8)
    out, valid = canonicalize(image, camera, CANON)
    raw_x, raw_y = cv2.initUndistortRectifyMap(
        camera.K(), camera.dist_array(), np.eye(3), CANON.K(), (336, 256), cv2.CV_32FC1
    )
    assert 0 <= raw_x[0, 0] <= 639 and 0 <= raw_y[0, 0] <= 479  # the fold OpenCV would sample
    assert not valid[0, 0] and (out[0, 0] == 0).all()
    assert valid[128, 168] and (out[~valid] == 0).all()
    # Valid pixels stay inside the undistorted extent: |x| <= x of the border's middle point.
    u_edge = cv2.undistortPoints(np.array([[[639.0, 239.5]]]), camera.K(), camera.dist_array())[0, 0, 0]
    cols = np.nonzero(valid[128])[0]
    assert (cols - CANON.cx).max() / CANON.fx <= u_edge + 1.0 / CANON.fx


# ---------------------------------------------------------------- (d) round trips


def test_normalize_round_trip() -> None:
    points = np.random.default_rng(0).normal(size=(4, 5, 2))
    np.testing.assert_allclose(normalize_by_height(points, 0.5), points * 2.0)
    np.testing.assert_allclose(denormalize_by_height(normalize_by_height(points, 0.37), 0.37), points)


def test_goal_to_canonical_hand_values() -> None:
    np.testing.assert_allclose(goal_to_canonical(np.array([3.0, 4.0]), 0.5), [10.0, math.atan2(4, 3)])
    np.testing.assert_allclose(goal_to_canonical(np.array([0.0, 2.0]), 1.0), [2.0, math.pi / 2])
    np.testing.assert_allclose(goal_to_canonical(np.array([-1.0, 0.0]), 2.0), [0.5, math.pi])


def test_path_to_current_frame() -> None:
    np.testing.assert_allclose(path_to_current_frame(np.array([[3.0, 0.0]]), 1.0, 0.0, 0.0), [[2.0, 0.0]])
    turned = path_to_current_frame(np.array([[0.0, 1.0]]), 0.0, 0.0, math.pi / 2)
    np.testing.assert_allclose(turned, [[1.0, 0.0]], atol=1e-12)
    path = np.random.default_rng(1).normal(size=(8, 2))
    dx, dy, dyaw = 0.7, -0.3, 0.4
    cur = path_to_current_frame(path, dx, dy, dyaw)
    # Inverse delta: the previous pose expressed in the current frame.
    c, s = math.cos(dyaw), math.sin(dyaw)
    inv = -np.array([[c, s], [-s, c]]) @ [dx, dy]
    np.testing.assert_allclose(path_to_current_frame(cur, inv[0], inv[1], -dyaw), path, atol=1e-12)


# ---------------------------------------------------------------- (e) errors


def _camera_kwargs(**overrides) -> dict:
    kwargs = dict(fx=500.0, fy=500.0, cx=320.0, cy=240.0, pitch_deg=10.0, height_m=0.5)
    kwargs.update(overrides)
    return kwargs


@pytest.mark.parametrize(
    ("field", "bad"),
    [
        ("fx", 0.0),
        ("fx", -3.0),
        ("fx", float("nan")),
        ("fx", float("inf")),
        ("fy", 0.0),
        ("fy", float("nan")),
        ("cx", float("nan")),
        ("cy", float("inf")),
        ("height_m", 0.0),
        ("height_m", -0.4),
        ("height_m", float("inf")),
        ("pitch_deg", float("nan")),
        ("pitch_deg", MAX_ABS_PITCH_DEG),
        ("pitch_deg", -80.0),
        ("pitch_deg", 95.0),
        ("dist", (0.1, 0.2, 0.3)),
        ("dist", (0.1, 0.0, 0.0, 0.0, 0.0, 0.0)),
        ("dist", (0.1, float("nan"), 0, 0)),
        ("image_size", (640,)),
        ("image_size", (0, 480)),
        ("image_size", (640.5, 480)),
        ("image_size", (640, -1)),
    ],
)
def test_camera_rejects_bad_field(field: str, bad) -> None:
    with pytest.raises(ValueError) as info:
        Camera(**_camera_kwargs(**{field: bad}))
    assert field in str(info.value) and repr(bad) in str(info.value)


@pytest.mark.parametrize(("field", "bad"), [("cx", 700.0), ("cx", -1.0), ("cy", 481.0), ("cy", -0.5)])
def test_camera_rejects_principal_point_outside_image(field: str, bad: float) -> None:
    with pytest.raises(ValueError) as info:
        Camera(**_camera_kwargs(image_size=(640, 480), **{field: bad}))
    assert field in str(info.value) and repr(bad) in str(info.value)


def test_camera_converts_and_sizes() -> None:
    camera = Camera(fx=500, fy=np.float32(500), cx=320, cy=240, pitch_deg=0, height_m=1, dist=[0, 0, 0, 0])
    assert isinstance(camera.fx, float) and camera.dist == (0.0, 0.0, 0.0, 0.0)
    sized = camera.with_image_size(640, 480)
    assert sized.image_size == (640, 480) and sized.with_image_size(640, 480) is sized
    with pytest.raises(ValueError, match=r"image_size.*\(640, 480\).*\(320, 240\)"):
        sized.with_image_size(320, 240)
    with pytest.raises(ValueError, match=r"cx.*320\.0"):
        camera.with_image_size(300, 480)
    hfov = Camera.from_hfov(640, 480, 90.0, 5.0, 0.4)
    assert hfov.fx == pytest.approx(320.0) and (hfov.cx, hfov.cy) == (319.5, 239.5)
    np.testing.assert_allclose(hfov.K(), [[320, 0, 319.5], [0, 320, 239.5], [0, 0, 1]])
    assert hfov.dist_array() is None and camera.dist_array().dtype == np.float64


@pytest.mark.parametrize(
    ("image", "needle"),
    [
        ([[0, 0, 0]], "list"),
        (np.zeros((0, 4, 3), np.uint8), "(0, 4, 3)"),
        (np.zeros((48, 64, 3), np.float32), "float32"),
        (np.zeros((48, 64), np.uint8), "(48, 64)"),
        (np.zeros((48, 64, 4), np.uint8), "(48, 64, 4)"),
    ],
)
def test_canonicalize_rejects_bad_image(image, needle: str) -> None:
    camera = Camera(**_camera_kwargs(cx=32.0, cy=24.0, fx=50.0, fy=50.0))
    with pytest.raises(ValueError) as info:
        canonicalize(image, camera, CANON)
    assert "image" in str(info.value) and needle in str(info.value)


def test_canonicalize_rejects_image_of_another_size() -> None:
    camera = Camera(**_camera_kwargs(image_size=(640, 480)))
    with pytest.raises(ValueError, match="image_size"):
        canonicalize(np.zeros((240, 320, 3), np.uint8), camera, CANON)


def test_maps_need_image_size_and_canonical_is_validated() -> None:
    with pytest.raises(ValueError, match="image_size.*None"):
        canonical_maps(Camera(**_camera_kwargs()), CANON)
    manifest = dict(fx=168, fy=168, cx=168, cy=128, width=336, height=256)
    assert CanonicalCamera.from_manifest(manifest) == CANON
    with pytest.raises(ValueError, match="height"):
        CanonicalCamera.from_manifest({k: v for k, v in manifest.items() if k != "height"})
    with pytest.raises(ValueError, match="width.*0"):
        CanonicalCamera.from_manifest({**manifest, "width": 0})
    with pytest.raises(ValueError, match="fx.*-1"):
        CanonicalCamera.from_manifest({**manifest, "fx": -1})


@pytest.mark.parametrize(
    ("call", "name"),
    [
        (lambda: normalize_by_height(np.zeros((4, 3)), 1.0), "points"),
        (lambda: normalize_by_height(np.zeros((4, 2)), 0.0), "height_m"),
        (lambda: denormalize_by_height(np.zeros(3), 1.0), "points_tilde"),
        (lambda: goal_to_canonical(np.zeros(3), 1.0), "goal_xy"),
        (lambda: goal_to_canonical(np.array([np.nan, 1.0]), 1.0), "goal_xy"),
        (lambda: project_canonical(np.zeros((2, 1)), CANON), "points_tilde"),
        (lambda: in_view(np.zeros(5), CANON), "uv"),
        (lambda: path_to_current_frame(np.zeros((4, 2, 1)), 0.0, 0.0, 0.0), "path"),
        (lambda: path_to_current_frame(np.zeros((4, 2)), float("nan"), 0.0, 0.0), "dx"),
        (lambda: path_to_current_frame(np.zeros((4, 2)), 0.0, 0.0, float("inf")), "dyaw"),
    ],
)
def test_geometry_rejects_bad_arguments(call, name: str) -> None:
    with pytest.raises(ValueError, match=name):
        call()


# ---------------------------------------------------------------- (f) cache and hygiene


def test_maps_cache_returns_same_objects_for_equal_camera() -> None:
    first = canonical_maps(Camera(500.0, 500.0, 319.5, 239.5, 12.0, 0.5, image_size=(640, 480)), CANON)
    second = canonical_maps(Camera(500, 500, 319.5, 239.5, 12, 0.5, image_size=(640, 480)), CANON)
    assert all(a is b for a, b in zip(first, second, strict=True))
    other = canonical_maps(Camera(500.0, 500.0, 319.5, 239.5, 12.0, 0.5, image_size=(640, 480)), CANON, 5.0)
    assert other[0] is not first[0]
    assert not first[0].flags.writeable and not first[2].flags.writeable
    assert first[0].dtype == np.float32 and first[2].dtype == bool


def test_runtime_modules_do_not_import_torch() -> None:
    code = (
        "import sys, canonnav.runtime.camera, canonnav.runtime.canonicalize, canonnav.runtime.geometry; "
        "sys.exit('torch' in sys.modules)"
    )
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def test_no_hard_coded_canonical_numbers_in_runtime_code() -> None:
    for name in ("camera.py", "canonicalize.py", "geometry.py"):
        assert not re.search(r"\b(168|128|336|256)\b", (RUNTIME_DIR / name).read_text()), name
