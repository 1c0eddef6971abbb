"""``sensor_msgs/CameraInfo`` -> the lens of a ``canonnav.runtime.Camera`` (intrinsics, distortion, image size).

Works on any object with CameraInfo's fields: a ``rosbags`` message, a ``rospy`` or ``rclpy`` one, or a
``types.SimpleNamespace``; ROS 1 spells the matrices ``K``, ``D``, ``R``, ``P`` and ROS 2 ``k``, ``d``, ``r``, ``p``,
both are read.

Distortion models (``distortion_model``): ``plumb_bob`` (5: k1, k2, t1, t2, k3, OpenCV's order) and
``rational_polynomial`` (8: k1, k2, t1, t2, k3, k4, k5, k6) are OpenCV's standard model (``camera_model``
``pinhole``); ``equidistant`` (4: k1..k4) is ``cv2.fisheye`` (``camera_model`` ``fisheye``). An empty ``D``
(or an empty model name with an empty ``D``), or a plumb_bob / rational_polynomial ``D`` of zeros, is an ideal
pinhole (``dist`` None); an equidistant ``D`` of zeros stays the ideal equidistant fisheye. Anything else is
refused, naming the field.

Binning and region of interest: ``width``, ``height`` and ``K`` are the calibration's (the full sensor); the
published image is ``roi`` (full-resolution pixels; all zeros = the whole image) divided by ``binning_x``,
``binning_y`` (0 and 1 = none). The intrinsics of the published image follow from where pixel centres go:
the published pixel u' spans full-resolution pixels [x0 + b u' - 0.5, x0 + b u' + b - 0.5], so its centre is
full-resolution u = x0 + b u' + (b - 1) / 2 and c' = (c - x0 - (b - 1) / 2) / b, f' = f / b. (image_geometry
uses c' = (c - x0) / b, which puts the principal point (b - 1) / (2 b) px off for an integer-centred K: a
quarter pixel at b = 2; ``tests/ros/test_camera_info.py`` checks ours against cv2.resize's INTER_AREA binning.)
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from canonnav.runtime import Camera, InputError

__all__ = ["DISTORTION_MODELS", "Lens", "camera_from_camera_info", "lens_from_camera_info"]

DISTORTION_MODELS = {"plumb_bob": ("pinhole", (5,)), "rational_polynomial": ("pinhole", (8,)),
                     "equidistant": ("fisheye", (4,))}
"""ROS ``distortion_model`` -> (``Camera.camera_model``, the lengths of ``D`` it takes)."""


def field(msg: Any, name: str) -> Any:
    """``msg.name`` in either ROS spelling (``k`` in ROS 2, ``K`` in ROS 1)."""
    for candidate in (name, name.upper(), name.lower()):
        if hasattr(msg, candidate):
            return getattr(msg, candidate)
    raise InputError(f"camera_info.{name}", f"camera_info has no field {name!r}: is it a sensor_msgs/CameraInfo?")


class Lens(dict):
    """The ``Camera`` keyword arguments a CameraInfo fixes: fx, fy, cx, cy, dist, camera_model, image_size."""


def _uint(msg: Any, name: str) -> int:
    value = field(msg, name)
    if isinstance(value, bool) or not float(value).is_integer() or value < 0:
        raise InputError(f"camera_info.{name}", f"camera_info.{name} must be a non-negative integer, got {value!r}")
    return int(value)


def _matrix(msg: Any, name: str, rows: int, cols: int) -> np.ndarray:
    values = np.asarray(field(msg, name), dtype=np.float64).ravel()
    if values.size != rows * cols or not np.all(np.isfinite(values)):
        raise InputError(f"camera_info.{name}", f"camera_info.{name} must be {rows * cols} finite numbers "
                                                f"(row-major {rows}x{cols}), got {values.tolist()!r}")
    return values.reshape(rows, cols)


def _distortion(msg: Any) -> tuple[str, tuple[float, ...] | None]:
    model = str(field(msg, "distortion_model"))
    d = tuple(float(v) for v in np.asarray(field(msg, "d"), dtype=np.float64).ravel())
    if not d and model in ("", "plumb_bob", "rational_polynomial"):
        return "pinhole", None
    if model not in DISTORTION_MODELS:
        raise InputError("camera_info.distortion_model",
                         f"camera_info.distortion_model {model!r} is not supported (supported: "
                         f"{', '.join(DISTORTION_MODELS)}; an empty D for an ideal pinhole)")
    camera_model, lengths = DISTORTION_MODELS[model]
    if len(d) not in lengths:
        raise InputError("camera_info.d", f"camera_info.d must have {lengths[0]} coefficients for {model}, "
                                          f"got {len(d)}: {list(d)!r}")
    if not all(math.isfinite(v) for v in d):
        raise InputError("camera_info.d", f"camera_info.d must be finite, got {list(d)!r}")
    if camera_model == "pinhole" and not any(d):  # all zeros is the ideal pinhole exactly (drivers of rectified or
        return "pinhole", None  # undistorted cameras publish it); None skips the lens-border tests per pixel
    return camera_model, d


def lens_from_camera_info(msg: Any, rectified: bool = False) -> Lens:
    """The lens of the images a camera publishes beside ``msg`` (see the module docstring for binning and ROI).

    Args:
        msg: a ``sensor_msgs/CameraInfo``.
        rectified: the images are the rectified ones (``image_rect``): the intrinsics are P's left 3x3 and there
            is no distortion (a stereo rectification rotation R is the caller's to apply to the mount:
            ``rectification_rotation``).
    Returns:
        Lens with fx, fy, cx, cy (pixels of the published image), dist, camera_model and image_size.
    """
    width, height = _uint(msg, "width"), _uint(msg, "height")
    if width == 0 or height == 0:
        raise InputError("camera_info.width", f"camera_info width x height must be positive, got {width} x {height}: "
                                              f"is the camera calibrated?")
    k = _matrix(msg, "p", 3, 4)[:, :3] if rectified else _matrix(msg, "k", 3, 3)
    name = "p" if rectified else "k"
    if not np.any(k):
        raise InputError(f"camera_info.{name}", f"camera_info.{name} is all zeros: the camera is not calibrated "
                                                f"(calibrate it, or pass the camera by hand)")
    if k[0, 1] != 0.0 or k[1, 0] != 0.0 or not np.array_equal(k[2], [0.0, 0.0, 1.0]):
        raise InputError(f"camera_info.{name}", f"camera_info.{name} must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] "
                                                f"(no skew), got {k.tolist()!r}")
    camera_model, dist = ("pinhole", None) if rectified else _distortion(msg)
    bx, by = max(_uint(msg, "binning_x"), 1), max(_uint(msg, "binning_y"), 1)
    roi = field(msg, "roi")
    x0, y0, rw, rh = (int(getattr(roi, a)) for a in ("x_offset", "y_offset", "width", "height"))
    if rw == 0 and rh == 0:
        x0, y0, rw, rh = 0, 0, width, height
    if rw <= 0 or rh <= 0 or x0 < 0 or y0 < 0 or x0 + rw > width or y0 + rh > height:
        raise InputError("camera_info.roi", f"camera_info.roi (x {x0}, y {y0}, {rw} x {rh}) must lie inside the "
                                            f"calibrated image {width} x {height}")
    if rw % bx or rh % by:
        raise InputError("camera_info.binning_x", f"camera_info roi {rw} x {rh} is not a whole number of "
                                                  f"{bx} x {by} bins")
    fx, fy = k[0, 0] / bx, k[1, 1] / by
    cx, cy = (k[0, 2] - x0 - (bx - 1) / 2.0) / bx, (k[1, 2] - y0 - (by - 1) / 2.0) / by
    return Lens(fx=float(fx), fy=float(fy), cx=float(cx), cy=float(cy), dist=dist, camera_model=camera_model,
                image_size=(rw // bx, rh // by))


def rectification_rotation(msg: Any) -> np.ndarray:
    """CameraInfo's R (3, 3): x_rectified = R x_optical (identity for a monocular camera)."""
    r = _matrix(msg, "r", 3, 3)
    return np.eye(3) if not np.any(r) else r


def camera_from_camera_info(msg: Any, mount: dict[str, float], rectified: bool = False) -> Camera:
    """A ``Camera`` from a CameraInfo and a mount (``Mount.camera_fields()``: pitch, roll, yaw, height, x, y).

    Raises InputError naming the ``camera_info.*`` field at fault, or the ``Camera`` field whose bound the
    combination breaks (e.g. ``fx`` for a K that does not fit the image size).
    """
    return Camera(**lens_from_camera_info(msg, rectified), **mount)
