"""Camera geometry canonicalization of the image (paper Sec. 3.2, Eq. 3).

(u~, v~, 1) ~ K~ R K^{-1} (u, v, 1), with R = R_yaw R_pitch^{-1} = ``rotation_level_from_camera``.

The canonical view is an undistorted pinhole K~ (from the model manifest) looking level and
forward from the source camera's centre. ``cv2.initUndistortRectifyMap(K, dist, R, K~, ...)`` is
exactly this warp: for each canonical pixel it forms the ray K~^{-1} (u~, v~, 1), applies R^{-1}
(taking it from the canonical frame into the source camera frame), distorts and projects with K.
So R must map source-camera coordinates to canonical coordinates, as here.

A fisheye camera (``Camera.camera_model == "fisheye"``) takes ``cv2.fisheye.initUndistortRectifyMap`` with the
same R and K~: the same warp through OpenCV's Kannala-Brandt model.

OpenCV divides by the ray's z without checking its sign, and either lens polynomial folds back past its peak
(``lens``: a plumb_bob fit can peak inside the image), so rays behind the camera and rays past the fold both
land on real source pixels; they are masked out here (``within_lens_view``).
"""

from __future__ import annotations

import functools
import logging
import math
from dataclasses import dataclass

import cv2
import numpy as np

from .camera import Camera
from .checks import check_image, finite_float, positive_int
from .errors import InputError
from .lens import view_angle

logger = logging.getLogger(__name__)

BEHIND_EPS = 1e-6
"""Unit rays with source-camera z at or below this are treated as behind the camera."""

MAPS_CACHE_SIZE = 16


@dataclass(frozen=True)
class CanonicalCamera:
    """The canonical pinhole K~ and output size; every number comes from the model manifest."""

    fx: float
    fy: float
    cx: float
    cy: float
    width: int
    height: int

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            object.__setattr__(self, name, finite_float(name, getattr(self, name)))
        for name in ("fx", "fy"):
            if getattr(self, name) <= 0.0:
                raise InputError(name, f"{name} must be > 0, got {getattr(self, name)!r}")
        for name in ("width", "height"):
            object.__setattr__(self, name, positive_int(name, getattr(self, name)))

    @classmethod
    def from_manifest(cls, d: dict) -> CanonicalCamera:
        """Read keys fx, fy, cx, cy, width, height from the manifest's canonical-camera entry."""
        if not isinstance(d, dict):
            raise ValueError(f"canonical camera manifest entry must be a dict, got {d!r}")
        missing = [key for key in ("fx", "fy", "cx", "cy", "width", "height") if key not in d]
        if missing:
            raise ValueError(f"canonical camera manifest entry lacks keys {missing}: {d!r}")
        return cls(fx=d["fx"], fy=d["fy"], cx=d["cx"], cy=d["cy"], width=d["width"], height=d["height"])

    def K(self) -> np.ndarray:
        """Canonical intrinsic matrix K~, (3, 3) float64."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]], dtype=np.float64)


def rotation_level_from_camera(pitch_deg: float, yaw_deg: float = 0.0, roll_deg: float = 0.0,
                               camera_yaw_deg: float = 0.0) -> np.ndarray:
    """R = R_yaw R_pitch^{-1}: source-camera coordinates -> canonical-view coordinates, (3, 3).

    With a mounted camera's roll r and yaw y (``Camera.roll_deg``, ``Camera.yaw_deg``; REP-103 as in
    ``camera``): R = R_yaw M^T Rz(y) Ry(p) Rx(r) M, M the optical -> body axes (x_b = z_o, y_b = -x_o,
    z_b = -y_o); with r = y = 0 this is R_yaw R_pitch^{-1} below.

    Pitch p (down positive): R_pitch^{-1} = [[1, 0, 0], [0, cos p, sin p], [0, -sin p, cos p]]
    takes the pitched optical axis (0, 0, 1) to (0, sin p, cos p), i.e. below the level horizon
    (camera Y points down).

    Yaw psi (positive = the canonical view turned LEFT, counter-clockwise seen from above):
    R_yaw = [[cos psi, 0, sin psi], [0, 1, 0], [-sin psi, 0, cos psi]] (about camera Y). The
    yawed view's optical axis is the robot-frame bearing +psi; a robot-frame ground point (x, y)
    appears in it as the point rotated by -psi about z (``geometry.to_yawed_view``).
    """
    p = math.radians(finite_float("pitch_deg", pitch_deg))
    psi = math.radians(finite_float("yaw_deg", yaw_deg))
    r, y = math.radians(finite_float("roll_deg", roll_deg)), math.radians(finite_float("yaw_deg", camera_yaw_deg))
    if r == 0.0 and y == 0.0:
        r_pitch_inv = np.array(
            [[1.0, 0.0, 0.0], [0.0, math.cos(p), math.sin(p)], [0.0, -math.sin(p), math.cos(p)]]
        )
    else:
        optical_to_body = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
        rz = np.array([[math.cos(y), -math.sin(y), 0.0], [math.sin(y), math.cos(y), 0.0], [0.0, 0.0, 1.0]])
        ry = np.array([[math.cos(p), 0.0, math.sin(p)], [0.0, 1.0, 0.0], [-math.sin(p), 0.0, math.cos(p)]])
        rx = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(r), -math.sin(r)], [0.0, math.sin(r), math.cos(r)]])
        r_pitch_inv = optical_to_body.T @ rz @ ry @ rx @ optical_to_body  # source optical -> level optical
    r_yaw = np.array(
        [[math.cos(psi), 0.0, math.sin(psi)], [0.0, 1.0, 0.0], [-math.sin(psi), 0.0, math.cos(psi)]]
    )
    return r_yaw @ r_pitch_inv


def _canonical_rays(canonical: CanonicalCamera) -> np.ndarray:
    """Unit rays K~^{-1} (u~, v~, 1) of every canonical pixel, (H~, W~, 3) float64."""
    u, v = np.meshgrid(np.arange(canonical.width, dtype=np.float64), np.arange(canonical.height))
    rays = np.stack(
        [(u - canonical.cx) / canonical.fx, (v - canonical.cy) / canonical.fy, np.ones_like(u)], axis=-1
    )
    return rays / np.linalg.norm(rays, axis=-1, keepdims=True)


def within_lens_view(normalized: np.ndarray, camera: Camera) -> np.ndarray:
    """Which undistorted normalized rays (..., 2) the camera's lens images one to one -> (...) bool: those less
    than its view angle off the optical axis (``lens.view_angle``: the fold of its distortion polynomial, either
    model; every ray for an undistorted pinhole). Used by the canonical warp, the training labels and the source
    overlay, so all call the same pixels seen; whether the ray lands inside the image is the caller's test.

    This replaced a test against the image border traced backwards (``cv2.undistortPoints`` of 4 x 64 border
    pixels): on a lens that folds inside the image the border has no preimage past the fold, the iteration
    returns points that belong to no ray, and the fused graph's and this test cut different pixels (4,515 of a
    480x360 plumb_bob frame). The forward rule is exact for every lens (``tests/runtime/test_lens.py`` checks it
    against ``cv2.projectPoints``).
    """
    if camera.dist is None:
        return np.ones(normalized.shape[:-1], dtype=bool)
    return np.arctan(np.hypot(normalized[..., 0], normalized[..., 1])) < view_angle(camera)


@functools.lru_cache(maxsize=MAPS_CACHE_SIZE)
def _cached_maps(
    camera: Camera, canonical: CanonicalCamera, yaw_deg: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r = rotation_level_from_camera(camera.pitch_deg, yaw_deg, camera.roll_deg, camera.yaw_deg)
    size = (canonical.width, canonical.height)
    if camera.fisheye:
        map_x, map_y = cv2.fisheye.initUndistortRectifyMap(
            camera.K(), camera.dist_array(), r, canonical.K(), size, cv2.CV_32FC1
        )  # (H~, W~) float32 each
    else:
        map_x, map_y = cv2.initUndistortRectifyMap(
            camera.K(), camera.dist_array(), r, canonical.K(), size, cv2.CV_32FC1
        )  # (H~, W~) float32 each
    rays_src = _canonical_rays(canonical) @ r  # R^{-1} = R^T applied to each ray, (H~, W~, 3)
    z = rays_src[..., 2]
    usable = z > BEHIND_EPS
    if camera.dist is not None:
        normalized = rays_src[..., :2] / np.where(usable, z, 1.0)[..., None]  # (H~, W~, 2)
        usable &= within_lens_view(normalized, camera)
    map_x[~usable] = -1.0
    map_y[~usable] = -1.0
    width, height = camera.image_size  # type: ignore[misc]
    valid = usable & (map_x >= 0.0) & (map_x <= width - 1.0) & (map_y >= 0.0) & (map_y <= height - 1.0)
    for array in (map_x, map_y, valid):
        array.flags.writeable = False  # shared through the cache
    logger.debug("canonical maps built: %d of %d pixels valid", int(valid.sum()), valid.size)
    return map_x, map_y, valid


def canonical_maps(
    camera: Camera, canonical: CanonicalCamera, yaw_deg: float = 0.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Remap tables for Eq. 3, cached per (camera, canonical, yaw).

    Returns ``(map_x, map_y, valid)``: float32 (H~, W~) source pixel coordinates (-1 where the
    canonical ray is behind the source camera or outside its calibrated, undistorted extent) and
    bool (H~, W~), true where the map lands inside the source image [0, W-1] x [0, H-1] and
    neither of those holds. The arrays are read-only (shared by the cache).
    """
    if camera.image_size is None:
        raise InputError("image_size", "image_size of the camera must be set to build canonical maps, got None")
    return _cached_maps(camera, canonical, finite_float("yaw_deg", yaw_deg))


def canonicalize(
    image: np.ndarray, camera: Camera, canonical: CanonicalCamera, yaw_deg: float = 0.0
) -> tuple[np.ndarray, np.ndarray]:
    """Warp a source image into the canonical view (Eq. 3).

    image: (H, W, 3) uint8 only (float images are refused, not converted).
    Returns the canonical image (H~, W~, 3) uint8 (0 where invalid) and valid (H~, W~) bool.
    """
    image = check_image(image)
    camera = camera.with_image_size(image.shape[1], image.shape[0])
    map_x, map_y, valid = canonical_maps(camera, canonical, yaw_deg)
    out = cv2.remap(image, map_x, map_y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    out[~valid] = 0
    return out, valid


def prepare_input(
    image: np.ndarray, camera: Camera, canonical: CanonicalCamera, canonicalizes: bool = True, yaw_deg: float = 0.0
) -> tuple[np.ndarray, np.ndarray, float]:
    """The network's view of one image and the scale s of its trajectories, goals and Scope-of-Reach.

    canonicalizes=True: the Eq. 3 warp into ``canonical`` (optionally yawed) and s = camera.height_m, the
    height normalization of Sec. 3.2 (tau~ = tau / s, g~ = (r / s, theta)).
    canonicalizes=False, the Table 2 ablation without canonicalization (Sec. 4.4): the image resized to the
    canonical size with every pixel valid and s = 1 (metric targets); a yaw needs the warp and is refused.
    Training and the planner both call this, so the two cannot drift apart.

    image: (H, W, 3) uint8. Returns (H~, W~, 3) uint8, valid (H~, W~) bool and s in metres (or 1.0).
    """
    if canonicalizes:
        canon, valid = canonicalize(image, camera, canonical, yaw_deg)
        return canon, valid, float(camera.height_m)
    image = check_image(image)
    camera.with_image_size(image.shape[1], image.shape[0])  # the same calibration check as the warp
    if finite_float("yaw_deg", yaw_deg) != 0.0:
        raise InputError("yaw_deg", f"yaw_deg needs the canonical warp (canonicalizes=True), got {yaw_deg!r}")
    resized = cv2.resize(image, (canonical.width, canonical.height), interpolation=cv2.INTER_AREA)
    return resized, np.ones(resized.shape[:2], bool), 1.0
