"""The robot camera in the simulator, in ``canonnav.runtime.Camera``'s conventions exactly.

Robot frame x forward, y left, z up; the camera sits at the robot origin ``height_m`` above the ground and
pitches down by ``pitch_deg`` (positive = down). OpenCV camera frame: X right, Y down, Z forward; pixels u
right, v down, pixel centres at integers. A MuJoCo camera looks along its local -z with +y up, so its
frame in OpenCV terms is (X, -Y, -Z): ``mujoco_quat`` builds exactly that. Intrinsics go to MuJoCo as a
sensor (``cam_sensorsize``, ``cam_intrinsic``): focal lengths and the principal point's offset from the
image centre, which lets any pinhole K render (fx != fy, an off-centre principal point).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from canonnav.runtime import Camera

__all__ = ["CameraConfig", "PIXEL_PITCH_M", "camera_axes", "camera_extrinsics", "mujoco_quat",
           "mujoco_intrinsics", "project_points", "parse_cameras"]

PIXEL_PITCH_M = 1e-5
"""Size of one pixel on MuJoCo's virtual sensor (any value works; intrinsics are stored in metres)."""


@dataclass(frozen=True)
class CameraConfig:
    """A camera mounting as the benchmark and the generator name it: hFoV, pitch (down +), height."""

    hfov_deg: float
    pitch_deg: float
    height_m: float

    def __post_init__(self) -> None:
        if not 0.0 < self.hfov_deg < 180.0:
            raise ValueError(f"hfov_deg must be in (0, 180), got {self.hfov_deg!r}")
        if not abs(self.pitch_deg) < 80.0:
            raise ValueError(f"pitch_deg must satisfy |pitch_deg| < 80, got {self.pitch_deg!r}")
        if not self.height_m > 0.0:
            raise ValueError(f"height_m must be > 0, got {self.height_m!r}")

    def camera(self, width: int, height: int) -> Camera:
        """The runtime pinhole camera for an image of ``width`` x ``height`` pixels."""
        return Camera.from_hfov(width, height, self.hfov_deg, self.pitch_deg, self.height_m)

    def to_json(self) -> dict[str, float]:
        return {"hfov_deg": self.hfov_deg, "pitch_deg": self.pitch_deg, "height_m": self.height_m}

    @property
    def label(self) -> str:
        return f"hfov{self.hfov_deg:g}_pitch{self.pitch_deg:g}_h{self.height_m:g}"


def parse_cameras(items: Any) -> list[CameraConfig]:
    """A JSON list of ``{hfov_deg, pitch_deg, height_m}`` -> configs; ValueError names a bad entry."""
    if not isinstance(items, list) or not items:
        raise ValueError(f"cameras must be a non-empty JSON list of {{hfov_deg, pitch_deg, height_m}}, got {items!r}")
    out = []
    for i, item in enumerate(items):
        if not isinstance(item, dict) or set(item) != {"hfov_deg", "pitch_deg", "height_m"}:
            raise ValueError(f"cameras[{i}] must have exactly hfov_deg, pitch_deg, height_m, got {item!r}")
        try:
            out.append(CameraConfig(*(float(item[k]) for k in ("hfov_deg", "pitch_deg", "height_m"))))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"cameras[{i}]: {exc}") from None
    return out


def camera_axes(yaw: float, pitch_deg: float) -> np.ndarray:
    """OpenCV camera axes in the world, rows X (right), Y (down), Z (forward): (3, 3) = R_cam_from_world.

    The robot faces ``yaw`` (radians, counter-clockwise from world +x); pitching down by p turns the
    forward axis about the robot's +y (left) axis, below the horizon.
    """
    p = math.radians(pitch_deg)
    c, s = math.cos(yaw), math.sin(yaw)
    forward = np.array([math.cos(p) * c, math.cos(p) * s, -math.sin(p)])
    right = np.array([s, -c, 0.0])  # robot -y in the world
    down = np.cross(forward, right)  # X x Y = Z
    return np.stack([right, down, forward])


def camera_extrinsics(pose: tuple[float, float, float], camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """R (3, 3), t (3,) with X_cam = R X_world + t, for a robot at ``pose`` = (x, y, yaw) in the world."""
    x, y, yaw = pose
    rot = camera_axes(yaw, camera.pitch_deg)
    return rot, -rot @ np.array([x, y, camera.height_m])


def mujoco_quat(yaw: float, pitch_deg: float) -> np.ndarray:
    """Quaternion (w, x, y, z) of a MuJoCo camera frame whose axes are (X, -Y, -Z) of the OpenCV camera."""
    import mujoco  # here, so camera configs (benchmark reports, generator settings) need no MuJoCo

    axes = camera_axes(yaw, pitch_deg)
    mat = np.stack([axes[0], -axes[1], -axes[2]], axis=1)  # columns: MuJoCo camera x, y, z in the world
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, mat.ravel())
    return quat


def mujoco_intrinsics(camera: Camera) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """MuJoCo's sensor description of a pinhole camera: resolution (2,) int, sensorsize (2,) and
    intrinsic (4,) = (fx, fy, offset_x, offset_y) in metres.

    MuJoCo's pixel edges run 0 .. W, so the OpenCV image centre is ((W - 1) / 2, (H - 1) / 2); MuJoCo's
    principal offset is the centre minus the principal point in both axes (measured: rendered markers land
    on the projected pixel with this sign, tests/sim/test_camera_render.py).
    """
    if camera.image_size is None:
        raise ValueError("camera.image_size must be set to render (use Camera.from_hfov or with_image_size)")
    if camera.dist is not None and any(camera.dist):
        raise ValueError(f"the simulator renders ideal pinholes only, got dist={camera.dist!r}")
    w, h = camera.image_size
    pp = PIXEL_PITCH_M
    offset = ((w - 1) / 2.0 - camera.cx, (h - 1) / 2.0 - camera.cy)
    intrinsic = np.array([camera.fx * pp, camera.fy * pp, offset[0] * pp, offset[1] * pp])
    return np.array([w, h], np.int32), np.array([w * pp, h * pp]), intrinsic


def project_points(points_xyz: np.ndarray, pose: tuple[float, float, float], camera: Camera) -> np.ndarray:
    """World points (N, 3) -> pixels (N, 2) through the robot camera at ``pose``; NaN behind the camera."""
    pts = np.asarray(points_xyz, np.float64).reshape(-1, 3)
    rot, t = camera_extrinsics(pose, camera)
    rvec, _ = cv2.Rodrigues(rot)
    pix, _ = cv2.projectPoints(pts, rvec, t, camera.K(), camera.dist_array())
    pix = pix.reshape(-1, 2)
    pix[(pts @ rot.T + t)[:, 2] <= 1e-6] = np.nan
    return pix
