"""sensor_msgs/CameraInfo -> the lens: the three distortion models, binning and ROI against a real resampling, and
the refusals, each naming its field."""

from __future__ import annotations

from types import SimpleNamespace

import cv2
import numpy as np
import pytest

from canonnav.ros.camera_info import camera_from_camera_info, lens_from_camera_info
from canonnav.runtime import InputError

MOUNT = {"pitch_deg": 12.0, "height_m": 0.6, "roll_deg": 0.0, "yaw_deg": 0.0, "x_m": 0.0, "y_m": 0.0}
K640 = [381.4, 0.0, 319.5, 0.0, 381.2, 239.5, 0.0, 0.0, 1.0]


def info(ros1: bool = False, **over):
    """A CameraInfo as a duck-typed message (ROS 2 lowercase fields, or ROS 1's K, D, R, P)."""
    fields = {"width": 640, "height": 480, "distortion_model": "plumb_bob", "d": [0.1, -0.05, 0.001, 0.002, 0.01],
              "k": K640, "r": [1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0],
              "p": [381.4, 0, 319.5, 0, 0, 381.2, 239.5, 0, 0, 0, 1, 0],
              "binning_x": 0, "binning_y": 0,
              "roi": SimpleNamespace(x_offset=0, y_offset=0, width=0, height=0, do_rectify=False)}
    fields.update(over)
    if ros1:
        fields = {(k.upper() if k in "dkrp" else k): v for k, v in fields.items()}
    return SimpleNamespace(**fields)


@pytest.mark.parametrize("ros1", [False, True])
def test_plumb_bob_is_opencvs_five_coefficients(ros1):
    cam = camera_from_camera_info(info(ros1), MOUNT)
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (381.4, 381.2, 319.5, 239.5)
    assert cam.dist == (0.1, -0.05, 0.001, 0.002, 0.01) and cam.camera_model == "pinhole"
    assert cam.image_size == (640, 480) and cam.pitch_deg == 12.0


def test_rational_polynomial_and_equidistant():
    d8 = [0.1, -0.05, 0.001, 0.002, 0.01, 0.02, -0.01, 0.003]
    assert camera_from_camera_info(info(distortion_model="rational_polynomial", d=d8), MOUNT).dist == tuple(d8)
    fish = camera_from_camera_info(info(distortion_model="equidistant", d=[0.02, -0.01, 0.003, -0.001],
                                        k=[200.0, 0, 319.5, 0, 200.0, 239.5, 0, 0, 1]), MOUNT)
    assert fish.camera_model == "fisheye" and fish.dist == (0.02, -0.01, 0.003, -0.001)


def test_an_empty_or_zero_d_is_an_ideal_pinhole_and_a_zero_fisheye_stays_one():
    assert camera_from_camera_info(info(d=[], distortion_model=""), MOUNT).dist is None
    assert camera_from_camera_info(info(d=[0.0] * 5), MOUNT).dist is None
    fish = camera_from_camera_info(info(distortion_model="equidistant", d=[0.0] * 4,
                                        k=[200.0, 0, 319.5, 0, 200.0, 239.5, 0, 0, 1]), MOUNT)
    assert (fish.camera_model, fish.dist) == ("fisheye", (0.0, 0.0, 0.0, 0.0))


@pytest.mark.parametrize("over, field", [
    ({"distortion_model": "kannala_brandt"}, "camera_info.distortion_model"),
    ({"d": [0.1, 0.2, 0.3]}, "camera_info.d"),
    ({"distortion_model": "equidistant"}, "camera_info.d"),  # five coefficients for a fisheye
    ({"k": [0.0] * 9}, "camera_info.k"),
    ({"k": [381.4, 2.0, 319.5, 0, 381.2, 239.5, 0, 0, 1]}, "camera_info.k"),  # skew
    ({"k": [381.4, 0, 319.5, 0, 381.2]}, "camera_info.k"),
    ({"width": 0}, "camera_info.width"),
    ({"roi": SimpleNamespace(x_offset=400, y_offset=0, width=320, height=240, do_rectify=False)}, "camera_info.roi"),
    ({"binning_x": 3}, "camera_info.binning_x"),  # 640 is not a whole number of 3-pixel bins
    ({"k": [381.4, 0, 639.0, 0, 381.2, 239.5, 0, 0, 1]}, "cx"),  # a principal point at the edge: another resolution
    ({"k": [1.5, 0, 319.5, 0, 381.2, 239.5, 0, 0, 1]}, "fx"),  # 178.6 deg across 640 px
])
def test_refusals_name_the_field(over, field):
    with pytest.raises(InputError) as exc:
        camera_from_camera_info(info(**over), MOUNT)
    assert exc.value.field == field, str(exc.value)


def test_a_calibration_of_another_resolution_is_refused_by_the_adapters_size_check():
    """K for 640x480 published beside 320x240 frames: the lens says 640x480, which the image does not match."""
    lens = lens_from_camera_info(info())
    assert lens["image_size"] == (640, 480)


def _blob_centroid(image: np.ndarray) -> np.ndarray:
    v, u = np.mgrid[: image.shape[0], : image.shape[1]]
    w = image / image.sum()
    return np.array([(u * w).sum(), (v * w).sum()])


@pytest.mark.parametrize("binning, roi", [(2, None), (4, None), (1, (96, 40, 320, 240)), (2, (96, 40, 320, 240))])
def test_binning_and_roi_follow_the_pixels(binning, roi):
    """A real resampling: a blob drawn where the full-resolution K projects a point, cropped to the ROI and binned
    with cv2.resize's INTER_AREA (a b x b box: what sensor binning does), has its centroid where the published
    image's K projects the same point."""
    k = np.array(K640, np.float64).reshape(3, 3)
    point = np.array([-0.3, -0.25, 2.0])  # well inside the ROI: the blob is not cut
    u, v = (k @ point / point[2])[:2]
    vv, uu = np.mgrid[:480, :640]
    full = np.exp(-((uu - u) ** 2 + (vv - v) ** 2) / (2 * 6.0 ** 2))
    x0, y0, rw, rh = roi or (0, 0, 640, 480)
    crop = full[y0: y0 + rh, x0: x0 + rw]
    binned = cv2.resize(crop, (rw // binning, rh // binning), interpolation=cv2.INTER_AREA) if binning > 1 else crop
    lens = lens_from_camera_info(info(d=[], k=K640, binning_x=binning, binning_y=binning,
                                      roi=SimpleNamespace(x_offset=x0, y_offset=y0, width=rw if roi else 0,
                                                          height=rh if roi else 0, do_rectify=False)))
    assert lens["image_size"] == (rw // binning, rh // binning)
    expected = np.array([lens["fx"] * point[0] / point[2] + lens["cx"], lens["fy"] * point[1] / point[2] + lens["cy"]])
    np.testing.assert_allclose(_blob_centroid(binned), expected, atol=2e-3)
    if binning > 1:  # image_geometry's (c - x0) / b is off by (b - 1) / (2 b) px, which this resolves
        naive = np.array([(k[0, 2] - x0) / binning, (k[1, 2] - y0) / binning])
        assert np.all(np.abs(naive - np.array([lens["cx"], lens["cy"]])) > 0.2)


def test_rectified_images_use_p_and_no_distortion():
    lens = lens_from_camera_info(info(p=[370.0, 0, 320.0, 0, 0, 370.0, 240.0, 0, 0, 0, 1, 0]), rectified=True)
    assert (lens["fx"], lens["cx"], lens["dist"]) == (370.0, 320.0, None)
