"""``prepare_input``: the one canonicalize-or-resize branch (and its scale s) the planner and training share."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from canonnav.runtime.camera import Camera
from canonnav.runtime.canonicalize import CanonicalCamera, canonicalize, prepare_input
from canonnav.runtime.errors import InputError

CANON = CanonicalCamera(fx=168.0, fy=168.0, cx=168.0, cy=128.0, width=336, height=256)


@pytest.fixture
def image() -> np.ndarray:
    return np.random.default_rng(3).integers(0, 256, (240, 320, 3), dtype=np.uint8)


@pytest.fixture
def camera() -> Camera:
    return Camera.from_hfov(320, 240, 90.0, 12.0, 0.55)


@pytest.mark.parametrize("yaw_deg", [0.0, 10.0])
def test_canonicalizing_is_the_eq3_warp_with_the_camera_height(image, camera, yaw_deg) -> None:
    out, valid, scale = prepare_input(image, camera, CANON, canonicalizes=True, yaw_deg=yaw_deg)
    want, want_valid = canonicalize(image, camera, CANON, yaw_deg=yaw_deg)
    np.testing.assert_array_equal(out, want)
    np.testing.assert_array_equal(valid, want_valid)
    assert scale == 0.55 and isinstance(scale, float)
    assert not valid.all()  # a pitched 90 deg camera leaves part of the canonical view unseen


def test_ablation_resizes_with_every_pixel_valid_and_metric_scale(image, camera) -> None:
    out, valid, scale = prepare_input(image, camera, CANON, canonicalizes=False)
    np.testing.assert_array_equal(out, cv2.resize(image, (336, 256), interpolation=cv2.INTER_AREA))
    assert valid.shape == (256, 336) and valid.dtype == bool and valid.all()
    assert scale == 1.0


def test_ablation_refuses_a_yaw(image, camera) -> None:
    with pytest.raises(InputError, match="yaw_deg needs the canonical warp") as info:
        prepare_input(image, camera, CANON, canonicalizes=False, yaw_deg=5.0)
    assert info.value.field == "yaw_deg"


@pytest.mark.parametrize("canonicalizes", [True, False])
def test_both_branches_check_the_image_and_its_calibration(image, canonicalizes) -> None:
    wrong_size = Camera.from_hfov(640, 480, 90.0, 12.0, 0.55)
    with pytest.raises(InputError) as info:
        prepare_input(image, wrong_size, CANON, canonicalizes)
    assert info.value.field == "image_size"
    with pytest.raises(InputError) as info:
        prepare_input(image.astype(np.float32), wrong_size, CANON, canonicalizes)
    assert info.value.field == "image"
