"""Ground-plane geometry in the canonical space (paper Sec. 3.2, Eq. 4-5 and height normalization), numpy only.

Robot frame: x forward, y left, z up, meters; the camera is at the origin at height h.

Sign correction to the paper. The paper writes a ground point (x, y) in the canonical camera
frame as (-y, -h, x) and v~ = c~y - f~y h / x (Eq. 4). That takes camera Y pointing UP, but image v (and
OpenCV's camera Y) point DOWN, so it would draw the ground ABOVE the horizon. The ground is
h BELOW the camera, i.e. at Y = +h with Y down: the point is (-y, h, x) and

    u~ = c~x - f~x y / x,    v~ = c~y + f~y h / x      (Eq. 4 with the sign of v fixed),

or, after the height normalization (x~, y~) = (x / h, y / h) (Sec. 3.2, the unnumbered step between Eq. 4
and Eq. 5), u~ = c~x - f~x y~ / x~, v~ = c~y + f~y / x~ (Eq. 5 with the same fix).
"""

from __future__ import annotations

import math

import numpy as np

from .canonicalize import CanonicalCamera
from .checks import finite_float
from .errors import InputError

IN_FRONT_EPS = 1e-6
"""Height-normalized forward distances x~ at or below this are behind/at the camera (Eq. 5 is undefined there).

The one "in front" threshold: the torch twin ``canonnav.export.network.project_canonical`` uses the same value
(``ModelConfig.trav_min_depth``, written to the manifest as ``traversability.min_depth``)."""


def _points(name: str, points: object) -> np.ndarray:
    """A float64 array of shape (..., 2), or ValueError naming the argument."""
    array = np.asarray(points, dtype=np.float64)
    if array.ndim < 1 or array.shape[-1] != 2:
        raise InputError(name, f"{name} must have shape (..., 2), got shape {array.shape}")
    return array


def _height(height_m: object) -> float:
    h = finite_float("height_m", height_m)
    if h <= 0.0:
        raise InputError("height_m", f"height_m must be > 0, got {height_m!r}")
    return h


def normalize_by_height(points: np.ndarray, height_m: float) -> np.ndarray:
    """Height normalization (Sec. 3.2): (x~, y~) = (x / h, y / h). points (..., 2) meters -> (..., 2)."""
    return _points("points", points) / _height(height_m)


def denormalize_by_height(points_tilde: np.ndarray, height_m: float) -> np.ndarray:
    """Inverse height normalization: (x, y) = h (x~, y~). points_tilde (..., 2) -> (..., 2) meters."""
    return _points("points_tilde", points_tilde) * _height(height_m)


def goal_to_canonical(goal_xy: np.ndarray, height_m: float) -> np.ndarray:
    """Goal normalization (Sec. 3.2, after Eq. 5): g~ = (r / h, theta), r = |g|, theta = atan2(gy, gx).

    goal_xy (2,) -> (2,)."""
    goal = np.asarray(goal_xy, dtype=np.float64)
    if goal.shape != (2,):
        raise InputError("goal_xy", f"goal_xy must have shape (2,), got shape {goal.shape}")
    if not np.all(np.isfinite(goal)):
        raise InputError("goal_xy", f"goal_xy must be finite, got {goal.tolist()!r}")
    r = math.hypot(goal[0], goal[1])
    return np.array([r / _height(height_m), math.atan2(goal[1], goal[0])], dtype=np.float64)


def project_canonical(points_tilde: np.ndarray, canonical: CanonicalCamera) -> tuple[np.ndarray, np.ndarray]:
    """Eq. 5 (sign of v corrected, see module docstring): height-normalized ground points -> pixels.

    points_tilde: (..., 2) as (x~, y~). Returns uv (..., 2) float64 and in_front (...) bool;
    where x~ <= IN_FRONT_EPS the point is behind/at the camera, in_front is False and uv is NaN.
    """
    pts = _points("points_tilde", points_tilde)
    x, y = pts[..., 0], pts[..., 1]
    in_front = x > IN_FRONT_EPS
    safe_x = np.where(in_front, x, 1.0)
    u = canonical.cx - canonical.fx * y / safe_x
    v = canonical.cy + canonical.fy / safe_x
    uv = np.stack([u, v], axis=-1)
    uv[~in_front] = np.nan
    return uv, in_front


def in_view(uv: np.ndarray, canonical: CanonicalCamera) -> np.ndarray:
    """True where 0 <= u < W~ and 0 <= v < H~ (NaN is never in view). uv (..., 2) -> (...) bool."""
    pts = _points("uv", uv)
    u, v = pts[..., 0], pts[..., 1]
    with np.errstate(invalid="ignore"):
        inside = (u >= 0.0) & (u < canonical.width) & (v >= 0.0) & (v < canonical.height)
    return inside & np.isfinite(u) & np.isfinite(v)


def to_yawed_view(points: np.ndarray, yaw_deg: float) -> np.ndarray:
    """Ground points as seen by a canonical view yawed by +psi (LEFT, counter-clockwise from above).

    Matches ``canonicalize.rotation_level_from_camera(pitch, yaw_deg)``: the yawed view sees the
    robot-frame point rotated by -psi about z, p' = R(-psi) p. Works on metric or height-normalized
    points alike. points (..., 2) -> (..., 2).
    """
    pts = _points("points", points)
    psi = math.radians(finite_float("yaw_deg", yaw_deg))
    c, s = math.cos(psi), math.sin(psi)
    rot = np.array([[c, s], [-s, c]])  # R(-psi)
    return pts @ rot.T


def to_camera_ground(points: np.ndarray, camera_xy: tuple[float, float]) -> np.ndarray:
    """Base-frame points (..., 2) -> the camera's ground frame (the base frame moved to the point under the
    camera at ``camera_xy``; same axes): p - camera_xy."""
    return np.asarray(points, np.float64) - np.asarray(camera_xy, np.float64)


def from_camera_ground(points: np.ndarray, camera_xy: tuple[float, float]) -> np.ndarray:
    """The inverse of :func:`to_camera_ground`: (..., 2) + camera_xy."""
    return np.asarray(points, np.float64) + np.asarray(camera_xy, np.float64)


def path_to_current_frame(path: np.ndarray, dx: float, dy: float, dyaw: float) -> np.ndarray:
    """Move a path from the previous robot frame into the current one.

    (dx, dy, dyaw) is the odometry delta: the current robot pose expressed in the previous frame
    (meters, meters, radians). p_cur = R(-dyaw) (p_prev - [dx, dy]). path (N, 2) -> (N, 2).
    """
    pts = np.asarray(path, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2:
        raise InputError("path", f"path must have shape (N, 2), got shape {pts.shape}")
    offset = np.array([finite_float("dx", dx), finite_float("dy", dy)])
    yaw = finite_float("dyaw", dyaw)
    c, s = math.cos(yaw), math.sin(yaw)
    rot = np.array([[c, s], [-s, c]])  # R(-dyaw)
    return (pts - offset) @ rot.T
