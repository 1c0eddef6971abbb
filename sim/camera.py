"""The robot camera in the simulator, in ``canonnav.runtime.Camera``'s conventions exactly.

Robot frame x forward, y left, z up; the camera sits at the robot origin ``height_m`` above the ground and
pitches down by ``pitch_deg`` (positive = down), turned by the runtime's REP-103 mount roll and yaw
(``Camera.roll_deg``: right side down positive, ``Camera.yaw_deg``: left positive). OpenCV camera frame:
X right, Y down, Z forward; pixels u right, v down, pixel centres at integers. A MuJoCo camera looks along
its local -z with +y up, so its frame in OpenCV terms is (X, -Y, -Z): ``mujoco_quat`` builds exactly that.
Intrinsics go to MuJoCo as a sensor (``cam_sensorsize``, ``cam_intrinsic``): focal lengths and the
principal point's offset from the image centre, which lets any pinhole K render (fx != fy, an off-centre
principal point).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np

from canonnav.runtime import Camera

__all__ = ["CameraConfig", "PIXEL_PITCH_M", "camera_axes", "camera_extrinsics", "camera_position", "mujoco_quat",
           "mujoco_quat_from_axes", "mujoco_intrinsics", "project_points", "parse_cameras"]

PIXEL_PITCH_M = 1e-5
"""Size of one pixel on MuJoCo's virtual sensor (any value works; intrinsics are stored in metres)."""


@dataclass(frozen=True)
class CameraConfig:
    """A camera mounting as the benchmark and the generator name it: hFoV, pitch (down +), height, the
    mount's roll and yaw (REP-103, default 0: level and forward), and the lens: a pinhole (default) or a
    fisheye (``camera_model="fisheye"``, OpenCV's model with ``dist`` = k1..k4, default the ideal
    equidistant lens), whose hFoV is the equidistant angle across the image width (f = width / hfov)."""

    hfov_deg: float
    pitch_deg: float
    height_m: float
    roll_deg: float = 0.0
    yaw_deg: float = 0.0
    camera_model: str = "pinhole"
    dist: tuple[float, ...] | None = None
    x_m: float = 0.0  # the camera's position in the robot's base frame (default: at its origin)
    y_m: float = 0.0

    def __post_init__(self) -> None:
        if self.camera_model not in ("pinhole", "fisheye"):
            raise ValueError(f"camera_model must be pinhole or fisheye, got {self.camera_model!r}")
        if self.camera_model == "pinhole" and self.dist is not None:
            raise ValueError(f"the simulator renders ideal pinholes only, got dist={self.dist!r}")
        if self.camera_model == "fisheye":
            dist = (0.0, 0.0, 0.0, 0.0) if self.dist is None else tuple(float(k) for k in self.dist)
            if len(dist) != 4 or not all(math.isfinite(k) for k in dist):
                raise ValueError(f"a fisheye's dist must be 4 finite numbers k1..k4, got {self.dist!r}")
            object.__setattr__(self, "dist", dist)
        top = 360.0 if self.camera_model == "fisheye" else 180.0
        if not 0.0 < self.hfov_deg < top:
            raise ValueError(f"hfov_deg must be in (0, {top:g}) for a {self.camera_model}, got {self.hfov_deg!r}")
        if not abs(self.pitch_deg) < 80.0:
            raise ValueError(f"pitch_deg must satisfy |pitch_deg| < 80, got {self.pitch_deg!r}")
        if not self.height_m > 0.0:
            raise ValueError(f"height_m must be > 0, got {self.height_m!r}")
        if not all(math.isfinite(v) for v in (self.roll_deg, self.yaw_deg, self.x_m, self.y_m)):
            raise ValueError(f"roll_deg, yaw_deg, x_m and y_m must be finite, got {self.roll_deg!r}, "
                             f"{self.yaw_deg!r}, {self.x_m!r}, {self.y_m!r}")

    def camera(self, width: int, height: int) -> Camera:
        """The runtime camera for an image of ``width`` x ``height`` pixels (the runtime checks the roll and yaw
        bounds)."""
        if self.fisheye:
            f = width / math.radians(self.hfov_deg)
            return Camera(f, f, (width - 1) / 2.0, (height - 1) / 2.0, self.pitch_deg, self.height_m,
                          dist=self.dist, image_size=(width, height), roll_deg=self.roll_deg, yaw_deg=self.yaw_deg,
                          camera_model="fisheye", x_m=self.x_m, y_m=self.y_m)
        cam = Camera.from_hfov(width, height, self.hfov_deg, self.pitch_deg, self.height_m)
        if self.mounted or self.offset:
            cam = dataclasses.replace(cam, roll_deg=self.roll_deg, yaw_deg=self.yaw_deg, x_m=self.x_m, y_m=self.y_m)
        return cam

    @property
    def offset(self) -> bool:
        """Not at the base frame's origin."""
        return self.x_m != 0.0 or self.y_m != 0.0

    @property
    def fisheye(self) -> bool:
        return self.camera_model == "fisheye"

    @property
    def mounted(self) -> bool:
        """Rolled or yawed (a level forward camera keeps the older JSON and label)."""
        return self.roll_deg != 0.0 or self.yaw_deg != 0.0

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"hfov_deg": self.hfov_deg, "pitch_deg": self.pitch_deg, "height_m": self.height_m}
        if self.mounted:
            out.update(roll_deg=self.roll_deg, yaw_deg=self.yaw_deg)
        if self.fisheye:
            out.update(camera_model="fisheye", dist=list(self.dist or ()))
        if self.offset:
            out.update(x_m=self.x_m, y_m=self.y_m)
        return out

    @property
    def label(self) -> str:
        level = f"hfov{self.hfov_deg:g}_pitch{self.pitch_deg:g}_h{self.height_m:g}"
        label = f"{level}_roll{self.roll_deg:g}_yaw{self.yaw_deg:g}" if self.mounted else level
        if self.fisheye:
            k = self.dist or ()
            label += "_fisheye" + ("" if not any(k) else "_k" + "_".join(f"{v:g}" for v in k))
        if self.offset:
            label += f"_at{self.x_m:g}_{self.y_m:g}"
        return label


def parse_cameras(items: Any) -> list[CameraConfig]:
    """A JSON list of ``{hfov_deg, pitch_deg, height_m[, roll_deg, yaw_deg, camera_model, dist, x_m, y_m]}`` ->
    configs;
    ValueError names a bad entry."""
    if not isinstance(items, list) or not items:
        raise ValueError(f"cameras must be a non-empty JSON list of {{hfov_deg, pitch_deg, height_m}}, got {items!r}")
    out = []
    for i, item in enumerate(items):
        required = {"hfov_deg", "pitch_deg", "height_m"}
        optional = {"roll_deg", "yaw_deg", "camera_model", "dist", "x_m", "y_m"}
        if not isinstance(item, dict) or not required <= set(item) <= required | optional:
            raise ValueError(f"cameras[{i}] must have hfov_deg, pitch_deg, height_m and optionally roll_deg, "
                             f"yaw_deg, camera_model, dist, x_m, y_m, got {item!r}")
        try:
            fields = {k: float(v) for k, v in item.items() if k not in ("camera_model", "dist")}
            if "camera_model" in item:
                fields["camera_model"] = item["camera_model"]
            if item.get("dist") is not None:
                fields["dist"] = tuple(float(k) for k in item["dist"])
            out.append(CameraConfig(**fields))
        except (TypeError, ValueError) as exc:
            raise ValueError(f"cameras[{i}]: {exc}") from None
    return out


def camera_axes(yaw: float, pitch_deg: float, roll_deg: float = 0.0, mount_yaw_deg: float = 0.0) -> np.ndarray:
    """OpenCV camera axes in the world, rows X (right), Y (down), Z (forward): (3, 3) = R_cam_from_world.

    The robot faces ``yaw`` (radians, counter-clockwise from world +x); the camera's mount is REP-103
    Rz(mount yaw) Ry(pitch) Rx(roll) of a level camera looking along the robot's +x: pitching down by p turns
    the forward axis about the robot's +y (left) axis, below the horizon; a positive roll lowers its right side.
    """
    p, r, y = math.radians(pitch_deg), math.radians(roll_deg), yaw + math.radians(mount_yaw_deg)
    cy, sy, cp, sp, cr, sr = math.cos(y), math.sin(y), math.cos(p), math.sin(p), math.cos(r), math.sin(r)
    body = (np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
            @ np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
            @ np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]]))  # body axes of the camera in the world
    forward, left, up = body[:, 0], body[:, 1], body[:, 2]
    return np.stack([-left, -up, forward])


def camera_position(pose: tuple[float, float, float], camera: Camera) -> np.ndarray:
    """The camera's centre (3,) in the world for a robot at ``pose`` = (x, y, yaw): the base frame's origin moved by
    the camera's (x_m, y_m) turned by the robot's yaw, ``height_m`` up."""
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([x + c * camera.x_m - s * camera.y_m, y + s * camera.x_m + c * camera.y_m, camera.height_m])


def camera_extrinsics(pose: tuple[float, float, float], camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """R (3, 3), t (3,) with X_cam = R X_world + t, for a robot at ``pose`` = (x, y, yaw) in the world."""
    rot = camera_axes(pose[2], camera.pitch_deg, camera.roll_deg, camera.yaw_deg)
    return rot, -rot @ camera_position(pose, camera)


def mujoco_quat(yaw: float, pitch_deg: float, roll_deg: float = 0.0, mount_yaw_deg: float = 0.0) -> np.ndarray:
    """Quaternion (w, x, y, z) of a MuJoCo camera frame whose axes are (X, -Y, -Z) of the OpenCV camera."""
    return mujoco_quat_from_axes(camera_axes(yaw, pitch_deg, roll_deg, mount_yaw_deg))


def mujoco_quat_from_axes(axes: np.ndarray) -> np.ndarray:
    """Quaternion (w, x, y, z) of a MuJoCo camera whose OpenCV axes in the world are the rows of ``axes`` (3, 3)."""
    import mujoco  # here, so camera configs (benchmark reports, generator settings) need no MuJoCo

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
    if camera.fisheye:
        pix, _ = cv2.fisheye.projectPoints(pts.reshape(-1, 1, 3), rvec, t, camera.K(), camera.dist_array())
    else:
        pix, _ = cv2.projectPoints(pts, rvec, t, camera.K(), camera.dist_array())
    pix = pix.reshape(-1, 2)
    pix[(pts @ rot.T + t)[:, 2] <= 1e-6] = np.nan
    return pix
