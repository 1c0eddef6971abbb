"""The lens view: the standard model's fold angle against hand-worked cases and cv2.projectPoints, the canonical
warp's validity against a forward projection of every canonical ray, and the fold-inside-the-image warning."""

from __future__ import annotations

import math
import warnings

import cv2
import numpy as np
import pytest

from canonnav.runtime import Camera
from canonnav.runtime.canonicalize import (
    BEHIND_EPS,
    CanonicalCamera,
    _canonical_rays,
    canonical_maps,
    rotation_level_from_camera,
)
from canonnav.runtime.lens import fold_in_image, image_corner_radius, undistort_pixels, view_angle
from canonnav.runtime.radial import distorted_radius, fold_angle, radial_coefficients
from canonnav.runtime.view import ViewWarning

FOLDING = (-0.28, 0.09, 0.0012, -0.0009, -0.015)
"""The plumb_bob lens of issue 33: its radial polynomial peaks before the corners of a 480x360 image at fx 260."""


def _folding_camera(**kw) -> Camera:
    args = {"fx": 260.0, "fy": 260.0, "cx": 240.0, "cy": 180.0, "pitch_deg": 10.0, "height_m": 0.6,
            "dist": FOLDING, "image_size": (480, 360)} | kw
    return Camera(**args)


def test_radial_coefficients_take_opencvs_order() -> None:
    np.testing.assert_array_equal(radial_coefficients([1, 2, 3, 4]), [1, 2, 0, 0, 0, 0])
    np.testing.assert_array_equal(radial_coefficients([1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14]),
                                  [1, 2, 5, 6, 7, 8])


@pytest.mark.parametrize(("dist", "want_deg"), [
    ((-0.3, 0.0, 0.0, 0.0), math.degrees(math.atan(1 / math.sqrt(0.9)))),  # 1 + 3 k1 r^2 = 0
    ((0.0, -0.1, 0.0, 0.0), math.degrees(math.atan((1 / 0.5) ** 0.25))),  # 1 + 5 k2 r^4 = 0
    ((0.0, 0.0, 0.0, 0.0, 0.0, -0.5, 0.0, 0.0), math.degrees(math.atan(math.sqrt(2.0)))),  # D = 1 - r^2 / 2 = 0
    ((0.1, 0.01, 0.0, 0.0), 90.0),  # pincushion: grows everywhere
    ((-0.12, 0.02, 0.0, 0.0, 0.0), 90.0),  # 1 - 0.36 s + 0.1 s^2 has no real root
])
def test_fold_angle_hand_worked(dist, want_deg) -> None:
    assert math.degrees(fold_angle(dist)) == pytest.approx(want_deg, abs=1e-9)


@pytest.mark.parametrize("dist", [(-0.3, 0.0, 0.0, 0.0, 0.0), (-0.28, 0.09, 0.0, 0.0, -0.015),
                                  (-0.4, 0.02, 0.0, 0.0, 0.001, 0.05, 0.01, 0.0)])
def test_fold_angle_is_where_cv2_projectpoints_turns_back(dist) -> None:
    """Along a ray's bearing the projected radius grows up to tan(fold) and shrinks after it (radial lenses)."""
    r_fold = math.tan(fold_angle(dist))
    r = r_fold * np.array([0.98, 0.999, 1.001, 1.02])
    pts = np.c_[r / math.sqrt(2), r / math.sqrt(2), np.ones(4)]
    uv, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), np.eye(3), np.array(dist, float))
    radius = np.hypot(*uv.reshape(-1, 2).T)
    assert radius[1] > radius[0] and radius[2] < radius[1] and radius[3] < radius[2]
    assert distorted_radius(fold_angle(dist), dist) == pytest.approx(radius[1:3].max(), rel=1e-5)


def test_the_canonical_warp_is_the_forward_projection_of_every_canonical_ray() -> None:
    """On the folding lens: a canonical pixel is valid exactly when its ray is in front, below the fold and
    cv2.projectPoints puts it inside the image, and then the warp's map is that projection."""
    cam = _folding_camera()
    canonical = CanonicalCamera(fx=168.0, fy=168.0, cx=167.5, cy=127.5, width=336, height=256)
    map_x, map_y, valid = canonical_maps(cam, canonical)
    rays = _canonical_rays(canonical) @ rotation_level_from_camera(cam.pitch_deg)  # (H~, W~, 3) source camera
    front = rays[..., 2] > BEHIND_EPS
    uv, _ = cv2.projectPoints(rays[front].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K(), cam.dist_array())
    u, v = uv.reshape(-1, 2).T
    angle = np.arctan(np.hypot(rays[front][:, 0], rays[front][:, 1]) / rays[front][:, 2])
    want = np.zeros_like(valid)
    want[front] = (angle < view_angle(cam)) & (u >= 0) & (u <= 479) & (v >= 0) & (v <= 359)
    np.testing.assert_array_equal(valid, want)
    assert 0.5 < valid.mean() < 1.0
    seen = want[front]
    np.testing.assert_allclose(map_x[front][seen], u[seen], atol=2e-3)  # float32 maps
    np.testing.assert_allclose(map_y[front][seen], v[seen], atol=2e-3)
    # past the fold OpenCV's projection comes back into the image (a ray 65 deg off the axis lands 0.34 fx from
    # the principal point): without the fold test those rays would take real pixels
    far = np.array([[math.tan(math.radians(65.0)), 0.0, 1.0]])
    back, _ = cv2.projectPoints(far.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K(), cam.dist_array())
    assert 0.0 <= back[0, 0, 0] <= 479.0


def test_fold_in_image() -> None:
    cam = _folding_camera()
    assert image_corner_radius(cam) == pytest.approx(math.hypot(240, 180) / 260)
    assert fold_in_image(cam) == pytest.approx(math.degrees(fold_angle(FOLDING)))
    assert 58.0 < fold_in_image(cam) < 58.6
    # the same lens on a smaller sensor crop: every corner inside the largest radius the model images
    assert fold_in_image(_folding_camera(cx=160.0, cy=120.0, image_size=(320, 240))) is None
    assert fold_in_image(_folding_camera(dist=(-0.1, 0.01, 0.0, 0.0, 0.0))) is None
    assert fold_in_image(_folding_camera(dist=None)) is None
    fisheye = dict(fx=150.0, fy=150.0, camera_model="fisheye")
    assert fold_in_image(_folding_camera(**fisheye, dist=(-0.3, 0.0, 0.0, 0.0))) is not None  # folds at 46 deg
    assert fold_in_image(_folding_camera(**fisheye, dist=(0.0, 0.0, 0.0, 0.0))) is None


def test_undistort_pixels_refuses_pixels_past_the_fold() -> None:
    cam = _folding_camera()
    pixels = np.array([[240.0, 180.0], [300.0, 250.0], [0.0, 0.0], [479.0, 359.0]])
    rays, ok = undistort_pixels(pixels, cam)
    assert ok.tolist() == [True, True, False, False]  # the corners lie past the largest imaged radius
    back, _ = cv2.projectPoints(np.c_[rays[:2], np.ones(2)].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), cam.K(),
                                cam.dist_array())
    np.testing.assert_allclose(back.reshape(-1, 2), pixels[:2], atol=1e-6)


def test_a_plan_through_a_folding_lens_says_so(default_planner) -> None:
    planner = default_planner
    image = np.full((360, 480, 3), 120, np.uint8)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        plan = planner.plan(image, _folding_camera(), (3.0, 0.0), seed=0)
    assert plan.view_warning is not None and "folds back 58.3 deg" in plan.view_warning
    assert any(issubclass(w.category, ViewWarning) and "folds back" in str(w.message) for w in caught)
    plain = planner.plan(image, _folding_camera(dist=(-0.1, 0.01, 0.0, 0.0, 0.0)), (3.0, 0.0), seed=0, warn=False)
    assert plain.view_warning is None
