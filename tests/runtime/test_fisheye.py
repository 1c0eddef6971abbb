"""Fisheye cameras (OpenCV's cv2.fisheye, Kannala-Brandt): ground points imaged by cv2.fisheye.projectPoints through
a pitched, rolled fisheye land where the canonical warp samples them; the lens's field of view bounds the
validity mask; the camera model and its coefficient vector are validated together."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from canonnav.runtime import Camera, InputError
from canonnav.runtime.canonicalize import CanonicalCamera, canonical_maps, canonicalize, within_lens_view
from canonnav.runtime.fisheye import fold_angle, theta_distorted
from canonnav.runtime.geometry import normalize_by_height, project_canonical

from .test_camera_roll_yaw import _bilinear, mounted_pose

CANON = CanonicalCamera(fx=168.0, fy=168.0, cx=168.0, cy=128.0, width=336, height=256)
SIZE = (1280, 960)


def fisheye(pitch: float = 15.0, roll: float = 0.0, yaw: float = 0.0, dist=(0.02, -0.01, 0.003, -0.001),
            f: float = 380.0) -> Camera:
    return Camera(f, f, 641.0, 478.0, pitch, 0.5, dist=dist, image_size=SIZE, camera_model="fisheye",
                  roll_deg=roll, yaw_deg=yaw)


def project_fisheye(points_xy: np.ndarray, camera: Camera) -> np.ndarray:
    rot, t = mounted_pose(camera)
    obj = np.c_[points_xy, np.zeros(len(points_xy))].reshape(-1, 1, 3)
    pix, _ = cv2.fisheye.projectPoints(obj, cv2.Rodrigues(rot)[0], t, camera.K(), camera.dist_array())
    return pix.reshape(-1, 2)


@pytest.mark.parametrize("camera", [fisheye(), fisheye(roll=10.0), fisheye(pitch=30.0, roll=-12.0, yaw=15.0),
                                    fisheye(dist=(0.0, 0.0, 0.0, 0.0), f=300.0)],
                         ids=["level", "roll10", "p30_r-12_y15", "equidistant"])
def test_canonical_view_of_a_fisheye_matches_opencv_fisheye_projection(camera) -> None:
    xs, ys = np.meshgrid(np.linspace(0.6, 9.0, 14), np.linspace(-5.0, 5.0, 15))
    ground = np.c_[xs.ravel(), ys.ravel()]
    canon, _ = project_canonical(normalize_by_height(ground, camera.height_m), CANON)
    inside = (canon[:, 0] > 1) & (canon[:, 0] < CANON.width - 2) & (canon[:, 1] > 1) & (canon[:, 1] < CANON.height - 2)
    map_x, map_y, valid = canonical_maps(camera, CANON)
    src = project_fisheye(ground, camera)
    seen = inside & (src[:, 0] > 0) & (src[:, 0] < SIZE[0] - 1) & (src[:, 1] > 0) & (src[:, 1] < SIZE[1] - 1)
    assert seen.sum() >= 60
    got = np.c_[_bilinear(map_x, canon[seen]), _bilinear(map_y, canon[seen])]
    np.testing.assert_allclose(got, src[seen], atol=0.05)
    rows, cols = np.round(canon[seen][:, 1]).astype(int), np.round(canon[seen][:, 0]).astype(int)
    assert valid[rows, cols].all()


def test_a_wide_fisheye_sees_more_of_the_canonical_view_than_a_pinhole_of_the_same_focal_length() -> None:
    pin = Camera(380.0, 380.0, 641.0, 478.0, 15.0, 0.5, image_size=SIZE)
    assert canonical_maps(fisheye(), CANON)[2].mean() > canonical_maps(pin, CANON)[2].mean()


def test_fold_angle_of_a_hand_worked_lens() -> None:
    """k1 = -0.3, others 0: theta_d' = 1 - 0.9 theta^2 is zero at theta = 1 / sqrt(0.9)."""
    assert fold_angle((-0.3, 0.0, 0.0, 0.0)) == pytest.approx(1.0 / math.sqrt(0.9), abs=1e-12)
    assert fold_angle((0.0, 0.0, 0.0, 0.0)) == math.pi / 2  # equidistant: grows over the hemisphere
    theta = np.linspace(0.0, fold_angle((-0.3, 0.0, 0.0, 0.0)), 200)
    assert np.all(np.diff(theta_distorted(theta, np.array([-0.3, 0.0, 0.0, 0.0]))) > 0)


def test_rays_beyond_the_lens_fold_are_invalid_though_they_land_inside_the_image() -> None:
    """A lens whose polynomial folds at 45 deg: canonical rays further off its axis map to real pixels of the
    source image (the fold images them back inward) but are outside the lens's field of view."""
    k1 = -1.0 / (3.0 * (math.pi / 4) ** 2)  # theta_d' = 1 + 3 k1 theta^2 = 0 at 45 deg
    camera = fisheye(pitch=0.0, dist=(k1, 0.0, 0.0, 0.0), f=500.0)
    assert math.degrees(fold_angle(camera.dist)) == pytest.approx(45.0, abs=1e-9)
    map_x, map_y, valid = canonical_maps(camera, CANON)
    rays = np.stack(np.meshgrid((np.arange(CANON.width) - CANON.cx) / CANON.fx,
                                (np.arange(CANON.height) - CANON.cy) / CANON.fy), axis=-1)
    off_axis = np.degrees(np.arctan(np.hypot(rays[..., 0], rays[..., 1])))
    assert not valid[off_axis > 45.01].any()
    assert valid[off_axis < 44.99].all()
    folded_inside = (off_axis > 45.01) & (map_x >= 0)  # would be real pixels without the fold test
    assert not folded_inside.any()
    raw_x, _ = cv2.fisheye.initUndistortRectifyMap(camera.K(), camera.dist_array(), np.eye(3), CANON.K(),
                                                   (CANON.width, CANON.height), cv2.CV_32FC1)
    assert ((off_axis > 45.01) & (raw_x >= 0) & (raw_x <= SIZE[0] - 1)).sum() > 1000
    assert within_lens_view(rays, camera).sum() == (off_axis < 45.0).sum()


def test_canonicalize_warps_a_fisheye_image() -> None:
    image = np.random.default_rng(0).integers(0, 255, (SIZE[1], SIZE[0], 3), dtype=np.uint8)
    out, valid = canonicalize(image, fisheye(roll=5.0), CANON)
    assert out.shape == (CANON.height, CANON.width, 3) and valid.mean() > 0.9
    assert (out[~valid] == 0).all()


@pytest.mark.parametrize(("kwargs", "field", "text"), [
    ({"camera_model": "fisheye", "dist": None}, "dist", "needs dist"),
    ({"camera_model": "fisheye", "dist": (0.1, 0.0, 0.0, 0.0, 0.0)}, "dist", "exactly 4"),
    ({"camera_model": "fisheye", "dist": (0.1, 0.0, 0.0)}, "dist", "exactly 4"),
    ({"camera_model": "kannala", "dist": (0.1, 0.0, 0.0, 0.0)}, "camera_model", "'kannala'"),
    ({"camera_model": None}, "camera_model", "None"),
])
def test_a_coefficient_vector_that_does_not_fit_the_model_is_refused(kwargs, field, text) -> None:
    with pytest.raises(InputError, match=text) as info:
        Camera(380.0, 380.0, 641.0, 478.0, 15.0, 0.5, image_size=SIZE, **kwargs)
    assert info.value.field == field


def test_fisheye_field_of_view_check_uses_the_equidistant_model() -> None:
    """f = 250 px across 1280 px is 293 deg equidistant (a circular fisheye image): accepted as a fisheye,
    refused as a pinhole only beyond 179 deg; a focal length of 2 px is refused as either."""
    Camera(250.0, 250.0, 641.0, 478.0, 15.0, 0.5, dist=(0, 0, 0, 0), image_size=SIZE, camera_model="fisheye")
    with pytest.raises(InputError, match="fisheye camera has"):
        Camera(2.0, 250.0, 641.0, 478.0, 15.0, 0.5, dist=(0, 0, 0, 0), image_size=SIZE, camera_model="fisheye")


def test_a_pinhole_camera_is_unchanged_by_the_model_field() -> None:
    pin = Camera(380.0, 380.0, 641.0, 478.0, 15.0, 0.5, dist=(0.02, -0.01, 0.003, -0.001), image_size=SIZE)
    assert pin.camera_model == "pinhole" and not pin.fisheye
    explicit = Camera(380.0, 380.0, 641.0, 478.0, 15.0, 0.5, dist=(0.02, -0.01, 0.003, -0.001), image_size=SIZE,
                      camera_model="pinhole")
    assert pin == explicit
    same = fisheye()
    assert not np.array_equal(canonical_maps(pin, CANON)[0], canonical_maps(same, CANON)[0])
