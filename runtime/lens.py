"""What a calibrated lens images: the rays it images one to one, and whether its model folds inside the image.

Either lens model is a polynomial fitted to the calibration's points, and past its peak it folds back
(``fisheye`` for OpenCV's fisheye model, ``radial`` for the standard one). The canonical warp is a forward
projection (``cv2.initUndistortRectifyMap`` is ``cv2.projectPoints`` of each canonical ray), so a canonical
pixel is seen when its ray lies in front of the camera, less than the lens's :func:`view_angle` off the optical
axis, and projects inside the image. The runtime, the training labels and the fused graph use this one rule.

A lens folds *inside the image* when the image reaches past the largest radius its model images (the distorted
radius at the fold): those pixels show rays the model puts elsewhere, so they stay out of the canonical view,
and the plan says so (:func:`fold_in_image`, ``view.view_warning``). The remedy is a calibration whose model
covers the whole image (more coefficients, the rational model, or the fisheye model for a wide lens).
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

from . import fisheye, radial
from .camera import Camera

__all__ = ["ROUND_TRIP_PX", "fold_in_image", "image_corner_radius", "undistort_pixels", "view_angle"]


@functools.lru_cache(maxsize=64)
def view_angle(camera: Camera) -> float:
    """The largest angle off the optical axis (rad, at most pi/2) that ``camera``'s lens images one to one:
    pi/2 for an undistorted pinhole, the model's fold angle otherwise."""
    if camera.dist is None:
        return math.pi / 2
    return fisheye.fold_angle(camera.dist) if camera.fisheye else radial.fold_angle(camera.dist)


def image_corner_radius(camera: Camera) -> float:
    """The largest normalized radius |((u - cx) / fx, (v - cy) / fy)| of the image's corner pixel centres
    (0 and W - 1, 0 and H - 1): how far out the image reaches in the lens model's distorted coordinates."""
    if camera.image_size is None:
        raise ValueError("image_corner_radius needs the camera's image_size")
    width, height = camera.image_size
    dx = max(abs(0.0 - camera.cx), abs(width - 1.0 - camera.cx)) / camera.fx
    dy = max(abs(0.0 - camera.cy), abs(height - 1.0 - camera.cy)) / camera.fy
    return math.hypot(dx, dy)


@functools.lru_cache(maxsize=64)
def fold_in_image(camera: Camera) -> float | None:
    """The fold angle in degrees when ``camera``'s image reaches past the largest radius its lens model images
    (a corner beyond the distorted radius at the fold), else None. Needs ``camera.image_size``."""
    angle = view_angle(camera)
    if angle >= math.pi / 2:
        return None
    if camera.fisheye:
        limit = float(fisheye.theta_distorted(np.array(angle), np.asarray(camera.dist, np.float64)))
    else:
        limit = radial.distorted_radius(min(angle, math.pi / 2 - 1e-3), camera.dist)  # as the fused graph
    return math.degrees(angle) if image_corner_radius(camera) > limit else None


_UNDISTORT_CRITERIA = (3, 100, 1e-12)  # cv2.TERM_CRITERIA_COUNT | EPS: 100 iterations or 1e-12
ROUND_TRIP_PX = 1e-3
"""How close (px) a pixel's undistorted ray must project back onto it to count as the lens's (``undistort_pixels``)."""


def undistort_pixels(pixels: np.ndarray, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """The rays of a standard-model camera's pixels: (M, 2) pixels -> undistorted normalized (M, 2) and ok (M,).

    ``cv2.undistortPoints`` inverts the model by a fixed-point iteration and returns a point for every pixel,
    also for pixels past a fold, which no ray below the fold reaches: ok is True where the ray lies below the
    lens's :func:`view_angle` and ``cv2.projectPoints`` takes it back onto the pixel within ``ROUND_TRIP_PX``.
    (Near a fold the iteration may also miss a ray that exists; the pixel then counts as not seen.)"""
    pix = np.asarray(pixels, np.float64).reshape(-1, 1, 2)
    if camera.dist is None:
        return (pix.reshape(-1, 2) - [camera.cx, camera.cy]) / [camera.fx, camera.fy], np.ones(len(pix), bool)
    rays = cv2.undistortPoints(pix, camera.K(), camera.dist_array(), criteria=_UNDISTORT_CRITERIA).reshape(-1, 2)
    back, _ = cv2.projectPoints(np.c_[rays, np.ones(len(rays))].reshape(-1, 1, 3), np.zeros(3), np.zeros(3),
                                camera.K(), camera.dist_array())
    ok = np.arctan(np.hypot(rays[:, 0], rays[:, 1])) < view_angle(camera)
    ok &= np.hypot(*(back.reshape(-1, 2) - pix.reshape(-1, 2)).T) <= ROUND_TRIP_PX
    return rays, ok
