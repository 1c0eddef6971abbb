"""Source camera geometry phi = (K, R_pitch, h) of a front-facing robot camera (paper Sec. 3.2).

Conventions (fixed across the package):

- robot frame: x forward, y left, z up, meters (REP-103, the robot's base frame, ROS ``base_link``); the
  camera sits at (``x_m``, ``y_m``) in it (default the origin), ``height_m`` above flat ground. The network sees
  the goal and plans its candidates in the camera's ground frame (the base frame moved to the point under the
  camera); they cross that boundary in one place, ``Planner.plan`` (``geometry.to_camera_ground``), and the
  selection is made in the base frame, from the robot;
- its orientation is REP-103 yaw-pitch-roll, Rz(yaw) Ry(pitch) Rx(roll) from a level camera looking along
  robot +x: ``pitch_deg`` > 0 means the camera is tilted DOWN; ``roll_deg`` > 0 is a right-hand turn about
  its forward axis (its right side goes down: the level horizon runs from lower left to upper right in the
  image); ``yaw_deg`` > 0 turns it LEFT (counter-clockwise seen from above). Canonicalization rotates all
  three away: the canonical view is level and looks along robot +x;
- image coordinates are OpenCV's (u right, v down, pixel centres at integers), camera frame
  X right, Y down, Z forward;
- ``camera_model`` names the lens model the distortion coefficients belong to: ``"pinhole"`` (default) is
  OpenCV's standard model, polynomial distortion ``(k1, k2, p1, p2[, k3[, k4, k5, k6[, s1..s4[, tx, ty]]]])``
  or none (ROS ``plumb_bob`` / ``rational_polynomial``); ``"fisheye"`` is OpenCV's ``cv2.fisheye``
  Kannala-Brandt model, exactly ``(k1, k2, k3, k4)`` (ROS ``equidistant``; zeros = the ideal equidistant
  lens). A fisheye lens sees rays up to its usable half field of view (``fisheye.fold_angle``, at most 90 deg:
  OpenCV's fisheye functions cover the front hemisphere only).

Nothing is silently clamped: every bad value raises ``ValueError`` naming the field and quoting it.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from numbers import Integral

import numpy as np

from .checks import finite_float, positive_int
from .errors import InputError

logger = logging.getLogger(__name__)

MAX_ABS_PITCH_DEG = 80.0
"""Pitches at or beyond this magnitude (degrees) are rejected: the level view degenerates."""
MAX_ABS_ROLL_DEG = 45.0
"""Rolls at or beyond this magnitude (degrees) are rejected (a camera on its side is not a forward camera)."""
MAX_ABS_YAW_DEG = 90.0
"""Mount yaws beyond this magnitude (degrees) are rejected: the camera would look backwards."""
MAX_ABS_OFFSET_M = 10.0
"""|x_m|, |y_m| bound of the camera's position in the robot's base frame (metres)."""
MIN_HEIGHT_M = 0.01  # below this, height-normalized coordinates overflow float32
MAX_HEIGHT_M = 20.0
MIN_FOCAL_PX, MAX_FOCAL_PX = 1.0, 1e6
"""fx, fy bounds in pixels, with or without a known image size (the API schemas use the same numbers)."""
MIN_FOV_DEG, MAX_FOV_DEG = 1.0, 179.0
"""With a known image size, the field of view each focal length gives across the image, 2 atan(size / 2f),
must lie within these: outside them the numbers are not a pinhole camera (e.g. fx 1e-3 or 1e308)."""
MAX_PRINCIPAL_OFFSET = 0.25
"""With a known image size, |cx - (W - 1) / 2| <= this x W (and the same for cy): the principal point of a real
camera sits near the image centre, and one at the edge means intrinsics of another resolution (e.g. a
640x480 calibration, cx 319.5, used on 320x240 frames)."""

DIST_LENGTHS = (4, 5, 8, 12, 14)
"""Distortion vector lengths OpenCV accepts."""
CAMERA_MODELS = ("pinhole", "fisheye")
"""Lens models: OpenCV's standard (polynomial distortion) and ``cv2.fisheye`` (Kannala-Brandt, 4 coefficients)."""
FISHEYE_COEFFS = 4
MAX_FISHEYE_FOV_DEG = 360.0
"""With a known image size, the equidistant field of view a fisheye focal length gives across the image, size / f
(radians), must lie within [MIN_FOV_DEG, this]: a circular fisheye image spans more than its lens sees."""


def input_bounds() -> dict[str, object]:
    """Every bound ``Camera`` checks, as JSON: what ``canonnav fuse`` writes into the manifest (``fused.input_bounds``)
    for other runtimes and clients to validate with, and what ``planner.onnx``'s input guard applies."""
    return {"focal_px": [MIN_FOCAL_PX, MAX_FOCAL_PX], "fov_deg": [MIN_FOV_DEG, MAX_FOV_DEG],
            "fisheye_fov_deg": [MIN_FOV_DEG, MAX_FISHEYE_FOV_DEG], "principal_offset_of_size": MAX_PRINCIPAL_OFFSET,
            "height_m": [MIN_HEIGHT_M, MAX_HEIGHT_M], "abs_pitch_deg_below": MAX_ABS_PITCH_DEG,
            "abs_roll_deg_below": MAX_ABS_ROLL_DEG, "abs_yaw_deg_at_most": MAX_ABS_YAW_DEG,
            "abs_offset_m_at_most": MAX_ABS_OFFSET_M, "dist_lengths": list(DIST_LENGTHS),
            "fisheye_coefficients": FISHEYE_COEFFS, "camera_models": list(CAMERA_MODELS)}


def _as_model(model: object) -> str:
    if not isinstance(model, str) or model not in CAMERA_MODELS:
        raise InputError("camera_model", f"camera_model must be one of {', '.join(CAMERA_MODELS)}, got {model!r}")
    return model


def check_distortion(dist: object, camera_model: str = "pinhole") -> tuple[float, ...] | None:
    """Validate a distortion vector of the camera model (InputError naming ``dist`` or ``camera_model``);
    returns a tuple of floats or None (the check ``Camera`` makes, for settings read before any camera)."""
    return _as_dist(dist, _as_model(camera_model))


def _as_dist(dist: object, model: str = "pinhole") -> tuple[float, ...] | None:
    """Validate a distortion vector of the camera model; returns a tuple of floats or None."""
    if dist is None:
        if model == "fisheye":
            raise InputError("dist", "camera_model fisheye needs dist = [k1, k2, k3, k4] (cv2.fisheye; zeros for "
                                     "the ideal equidistant lens), got None")
        return None
    try:
        values = tuple(np.asarray(dist, dtype=np.float64).ravel().tolist())
    except (TypeError, ValueError) as exc:
        raise InputError("dist", f"dist must be a sequence of numbers, got {dist!r}") from exc
    if model == "fisheye" and len(values) != FISHEYE_COEFFS:
        raise InputError("dist", f"camera_model fisheye takes exactly 4 coefficients [k1, k2, k3, k4] "
                                 f"(cv2.fisheye), got {len(values)} entries: {dist!r}")
    if len(values) not in DIST_LENGTHS:
        raise InputError("dist", f"dist must have length 4, 5, 8, 12 or 14, got {len(values)} entries: {dist!r}")
    if not all(math.isfinite(v) for v in values):
        raise InputError("dist", f"dist entries must be finite, got {dist!r}")
    return values


def _as_image_size(image_size: object) -> tuple[int, int] | None:
    """Validate ``(width, height)`` in pixels; returns a tuple of two ints or None."""
    if image_size is None:
        return None
    bad = InputError("image_size", f"image_size must be (width, height) of two positive ints, got {image_size!r}")
    if isinstance(image_size, str | bytes) or not hasattr(image_size, "__len__") or len(image_size) != 2:
        raise bad
    width, height = image_size
    for value in (width, height):
        if isinstance(value, bool) or not isinstance(value, Integral | np.integer) or int(value) <= 0:
            raise bad
    return int(width), int(height)


def _check_fits_image(values: dict[str, float], image_size: tuple[int, int], model: str = "pinhole") -> None:
    """The intrinsics describe an image of ``image_size``: field of view and principal point (InputError)."""
    for f, c, size, axis in (("fx", "cx", image_size[0], "width"), ("fy", "cy", image_size[1], "height")):
        if model == "fisheye":  # equidistant: theta = r / f
            fov, top = math.degrees(size / values[f]), MAX_FISHEYE_FOV_DEG
        else:
            fov, top = math.degrees(2.0 * math.atan(size / (2.0 * values[f]))), MAX_FOV_DEG
        if not MIN_FOV_DEG <= fov <= top:
            raise InputError(f, f"{f} {values[f]!r} gives a field of view of {fov:.4g} deg across the image "
                                f"{axis} {size}; a {model} camera has {MIN_FOV_DEG:g}-{top:g} deg")
        centre, limit = (size - 1) / 2.0, MAX_PRINCIPAL_OFFSET * size
        if not abs(values[c] - centre) <= limit:
            raise InputError(c, f"{c} must lie within {limit:g} px of the image centre {centre:g} (image {axis} "
                                f"{size}), got {values[c]!r}: intrinsics of another resolution?")


@dataclass(frozen=True)
class Camera:
    """A calibrated front-facing source camera; frozen and hashable (used as a cache key)."""

    # Intrinsics, pixels.
    fx: float
    fy: float
    cx: float
    cy: float
    # Extrinsics reduced to pitch (degrees, positive = tilted down) and height above ground (m).
    pitch_deg: float
    height_m: float
    # Optional distortion coefficients of ``camera_model``: OpenCV's (4, 5, 8, 12 or 14 entries) for a pinhole,
    # exactly (k1, k2, k3, k4) for a fisheye.
    dist: tuple[float, ...] | None = None
    # Optional (width, height) of the source image in pixels; filled from the first image if None.
    image_size: tuple[int, int] | None = None
    # Mount roll and yaw (degrees, REP-103: roll right side down, yaw left positive); 0 = level, forward.
    roll_deg: float = 0.0
    yaw_deg: float = 0.0
    # Position of the camera in the robot's base frame (metres, x forward, y left); 0 = at the origin.
    x_m: float = 0.0
    y_m: float = 0.0
    # The lens model ``dist`` belongs to: "pinhole" (OpenCV's standard) or "fisheye" (cv2.fisheye).
    camera_model: str = "pinhole"

    def __post_init__(self) -> None:
        values = {name: finite_float(name, getattr(self, name)) for name in ("fx", "fy", "cx", "cy")}
        for name in ("fx", "fy"):
            if not MIN_FOCAL_PX <= values[name] <= MAX_FOCAL_PX:
                raise InputError(name, f"{name} must be in [{MIN_FOCAL_PX:g}, {MAX_FOCAL_PX:.0f}] pixels, "
                                       f"got {getattr(self, name)!r}")
        values["height_m"] = finite_float("height_m", self.height_m)
        if not MIN_HEIGHT_M <= values["height_m"] <= MAX_HEIGHT_M:
            raise InputError("height_m", f"height_m must be in [{MIN_HEIGHT_M:g}, {MAX_HEIGHT_M:g}] m "
                                         f"(a ground robot's camera), got {self.height_m!r}")
        values["pitch_deg"] = finite_float("pitch_deg", self.pitch_deg)
        if abs(values["pitch_deg"]) >= MAX_ABS_PITCH_DEG:
            raise InputError("pitch_deg",
                             f"pitch_deg must satisfy |pitch_deg| < {MAX_ABS_PITCH_DEG:g}, got {self.pitch_deg!r}")
        values["roll_deg"] = finite_float("roll_deg", self.roll_deg)
        if abs(values["roll_deg"]) >= MAX_ABS_ROLL_DEG:
            raise InputError("roll_deg",
                             f"roll_deg must satisfy |roll_deg| < {MAX_ABS_ROLL_DEG:g}, got {self.roll_deg!r}")
        values["yaw_deg"] = finite_float("yaw_deg", self.yaw_deg)
        if abs(values["yaw_deg"]) > MAX_ABS_YAW_DEG:
            raise InputError("yaw_deg",
                             f"yaw_deg must satisfy |yaw_deg| <= {MAX_ABS_YAW_DEG:g}, got {self.yaw_deg!r}")
        for name in ("x_m", "y_m"):
            values[name] = finite_float(name, getattr(self, name))
            if abs(values[name]) > MAX_ABS_OFFSET_M:
                raise InputError(name, f"{name} (camera position in the base frame) must satisfy |{name}| <= "
                                       f"{MAX_ABS_OFFSET_M:g} m, got {getattr(self, name)!r}")
        model = _as_model(self.camera_model)
        dist = _as_dist(self.dist, model)
        image_size = _as_image_size(self.image_size)
        if image_size is not None:
            _check_fits_image(values, image_size, model)
        for name, value in values.items():
            object.__setattr__(self, name, value)
        object.__setattr__(self, "dist", dist)
        object.__setattr__(self, "image_size", image_size)

    @classmethod
    def from_hfov(cls, width: int, height: int, hfov_deg: float, pitch_deg: float, height_m: float) -> Camera:
        """Pinhole camera from a horizontal field of view, square pixels, principal point at the centre.

        The hfov spans the image edge to edge (pixel edges at -0.5 and width - 0.5), so
        fx = (width / 2) / tan(hfov / 2) and the centre is ((width - 1) / 2, (height - 1) / 2)
        in OpenCV's integer-pixel-centre coordinates.
        """
        hfov = finite_float("hfov_deg", hfov_deg)
        if not 0.0 < hfov < 180.0:
            raise InputError("hfov_deg", f"hfov_deg must be in (0, 180), got {hfov_deg!r}")
        size = (positive_int("width", width), positive_int("height", height))
        f = 0.5 * size[0] / math.tan(math.radians(hfov) / 2.0)
        return cls(
            fx=f,
            fy=f,
            cx=(size[0] - 1) / 2.0,
            cy=(size[1] - 1) / 2.0,
            pitch_deg=pitch_deg,
            height_m=height_m,
            image_size=size,
        )

    @classmethod
    def from_matrix(cls, K: object, pitch_deg: float, height_m: float, dist: object = None,
                    image_size: tuple[int, int] | None = None, roll_deg: float = 0.0, yaw_deg: float = 0.0,
                    x_m: float = 0.0, y_m: float = 0.0, camera_model: str = "pinhole") -> Camera:
        """Camera from a (3, 3) intrinsic matrix ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]`` (pixels).

        A skew ``s`` other than 0 or a last row other than (0, 0, 1) is refused (field ``K``), never dropped.
        """
        try:
            k = np.asarray(K, dtype=np.float64)
        except (TypeError, ValueError):
            raise InputError("K", f"K must be a (3, 3) numeric matrix, got {K!r}") from None
        if k.shape != (3, 3):
            raise InputError("K", f"K must be a (3, 3) matrix, got shape {k.shape}")
        if k[0, 1] != 0.0 or k[1, 0] != 0.0 or not np.array_equal(k[2], [0.0, 0.0, 1.0]):
            raise InputError("K", f"K must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew), got {k.tolist()!r}")
        return cls(fx=float(k[0, 0]), fy=float(k[1, 1]), cx=float(k[0, 2]), cy=float(k[1, 2]), pitch_deg=pitch_deg,
                   height_m=height_m, dist=dist, image_size=image_size, roll_deg=roll_deg, yaw_deg=yaw_deg, x_m=x_m,
                   y_m=y_m, camera_model=camera_model)

    def K(self) -> np.ndarray:
        """Intrinsic matrix, (3, 3) float64."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]], dtype=np.float64)

    @property
    def fisheye(self) -> bool:
        """True for OpenCV's fisheye (Kannala-Brandt) model."""
        return self.camera_model == "fisheye"

    def dist_array(self) -> np.ndarray | None:
        """Distortion coefficients as a (D,) float64 array ((4,) for a fisheye), or None for an ideal pinhole."""
        if self.dist is None:
            return None
        return np.asarray(self.dist, dtype=np.float64)

    def with_image_size(self, width: int, height: int) -> Camera:
        """This camera with ``image_size = (width, height)``.

        Returns ``self`` when the size is already set and equal; raises ``ValueError`` when a
        different size was set (an image that does not match its calibration).
        """
        size = _as_image_size((width, height))
        if self.image_size == size:
            return self
        if self.image_size is not None:
            raise InputError("image_size", f"image_size is {self.image_size!r} but the image is {size!r}")
        logger.debug("camera image_size filled in as %s", size)
        return dataclasses.replace(self, image_size=size)
