"""Rigid transforms as TF publishes them, a small TF buffer, and the camera mount read from it.

A ``Transform`` maps points of a child frame into its parent frame, ``p_parent = R p_child + t``, as a
``geometry_msgs/TransformStamped`` from ``header.frame_id`` (parent) to ``child_frame_id`` (child) does.
Quaternions are ROS's (x, y, z, w).

The mount (``mount_from_transform``): ``canonnav.runtime.Camera`` describes a camera by REP-103 yaw-pitch-roll,
Rz(yaw) Ry(pitch) Rx(roll), of a level camera looking along the base frame's +x, and by the position of its
centre in the base frame. A camera driver publishes the *optical* frame (z forward, x right, y down; REP-103's
``*_optical_frame``): its body-convention axes (x forward, y left, z up) are (z, -x, -y) of the optical axes, so
R_base_body = R_base_optical @ OPTICAL_TO_BODY.T below, and Rz(yaw) Ry(pitch) Rx(roll) = R_base_body. Ry(p) with
p > 0 turns +x toward -z, i.e. the camera looks DOWN: the runtime's pitch sign, with no flip.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

__all__ = ["Mount", "OPTICAL_TO_BODY", "Transform", "TransformBuffer", "TransformError", "mount_from_transform",
           "transform_from_mount"]

OPTICAL_TO_BODY = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])
"""v_body = OPTICAL_TO_BODY @ v_optical: body x (forward) = optical z, body y (left) = -optical x, body z (up) =
-optical y. It is the rotation camera drivers publish from ``camera_*_frame`` to ``camera_*_optical_frame``,
quaternion (x, y, z, w) = (-0.5, 0.5, -0.5, 0.5)."""

CONVENTIONS = ("optical", "body")
"""How the camera frame's axes are laid out: ``optical`` (z forward, x right, y down: the frame an image's
``header.frame_id`` names) or ``body`` (x forward, y left, z up: e.g. ``camera_link``)."""


class TransformError(LookupError):
    """A transform that TF cannot give: an unknown frame, frames not connected, or a time outside the data."""


@dataclass(frozen=True)
class Transform:
    """p_parent = rotation @ p_child + translation.

    Args:
        rotation: (3, 3) rotation matrix.
        translation: (3,) metres.
    """

    rotation: np.ndarray
    translation: np.ndarray

    @classmethod
    def identity(cls) -> Transform:
        return cls(np.eye(3), np.zeros(3))

    @classmethod
    def from_quaternion(cls, xyzw: object, translation: object) -> Transform:
        """From a ROS quaternion (x, y, z, w) (normalized here; a zero quaternion raises ValueError) and (3,)."""
        q = np.asarray(xyzw, dtype=np.float64).reshape(4)
        norm = float(np.linalg.norm(q))
        if not math.isfinite(norm) or norm < 1e-9:
            raise ValueError(f"rotation quaternion (x, y, z, w) must be finite and non-zero, got {q.tolist()!r}")
        t = np.asarray(translation, dtype=np.float64).reshape(3)
        if not np.all(np.isfinite(t)):
            raise ValueError(f"translation must be finite, got {t.tolist()!r}")
        return cls(Rotation.from_quat(q / norm).as_matrix(), t)

    @property
    def quaternion(self) -> np.ndarray:
        """(4,) ROS (x, y, z, w), w >= 0."""
        q = Rotation.from_matrix(self.rotation).as_quat()
        return -q if q[3] < 0 else q

    def __matmul__(self, other: Transform) -> Transform:
        """self (A from B) @ other (B from C) -> A from C."""
        return Transform(self.rotation @ other.rotation, self.rotation @ other.translation + self.translation)

    def inverse(self) -> Transform:
        return Transform(self.rotation.T, -self.rotation.T @ self.translation)

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Points (..., 3) of the child frame -> the parent frame (..., 3)."""
        return np.asarray(points, dtype=np.float64) @ self.rotation.T + self.translation

    def planar(self) -> tuple[float, float, float]:
        """(x, y, yaw) of this transform seen from above: translation x, y and the heading of the child's +x."""
        heading = self.rotation[:, 0]
        return float(self.translation[0]), float(self.translation[1]), math.atan2(heading[1], heading[0])


@dataclass(frozen=True)
class Mount:
    """A camera's pose on the robot in ``canonnav.runtime.Camera``'s terms (degrees, metres).

    Args:
        pitch_deg: positive = tilted down.
        roll_deg: positive = right side down.
        yaw_deg: positive = turned left.
        height_m: the camera centre's height above the ground.
        x_m, y_m: the camera centre in the base frame (x forward, y left).
    """

    pitch_deg: float
    roll_deg: float
    yaw_deg: float
    height_m: float
    x_m: float
    y_m: float

    def camera_fields(self) -> dict[str, float]:
        """The keyword arguments of ``Camera`` this mount fills."""
        return {"pitch_deg": self.pitch_deg, "roll_deg": self.roll_deg, "yaw_deg": self.yaw_deg,
                "height_m": self.height_m, "x_m": self.x_m, "y_m": self.y_m}


def mount_from_transform(base_from_camera: Transform, convention: str = "optical",
                         base_height_m: float = 0.0) -> Mount:
    """The mount of a camera whose frame is ``base_from_camera`` (TF from the base frame to the camera frame).

    Args:
        base_from_camera: the camera frame in the base frame (p_base = R p_camera + t).
        convention: ``optical`` (z forward, x right, y down) or ``body`` (x forward, y left, z up).
        base_height_m: the base frame's height above the ground (0 for ``base_footprint``; for a ``base_link``
            above the ground, its height, which TF does not know).
    """
    if convention not in CONVENTIONS:
        raise ValueError(f"camera frame convention must be one of {', '.join(CONVENTIONS)}, got {convention!r}")
    body = base_from_camera.rotation @ (OPTICAL_TO_BODY.T if convention == "optical" else np.eye(3))
    yaw, pitch, roll = Rotation.from_matrix(body).as_euler("ZYX")  # intrinsic: Rz(yaw) Ry(pitch) Rx(roll)
    x, y, z = (float(v) for v in base_from_camera.translation)
    return Mount(pitch_deg=math.degrees(pitch), roll_deg=math.degrees(roll), yaw_deg=math.degrees(yaw),
                 height_m=z + float(base_height_m), x_m=x, y_m=y)


def transform_from_mount(mount: Mount, convention: str = "optical", base_height_m: float = 0.0) -> Transform:
    """The inverse of ``mount_from_transform``: the camera frame in the base frame."""
    if convention not in CONVENTIONS:
        raise ValueError(f"camera frame convention must be one of {', '.join(CONVENTIONS)}, got {convention!r}")
    body = Rotation.from_euler("ZYX", [mount.yaw_deg, mount.pitch_deg, mount.roll_deg], degrees=True).as_matrix()
    rotation = body @ OPTICAL_TO_BODY if convention == "optical" else body
    return Transform(rotation, np.array([mount.x_m, mount.y_m, mount.height_m - base_height_m]))


class _Edge:
    """The transforms of one child frame to its parent: one static, or a time series (stamps in ns)."""

    def __init__(self, parent: str, static: bool) -> None:
        self.parent, self.static = parent, static
        self.stamps: list[int] = []
        self.transforms: list[Transform] = []

    def add(self, stamp_ns: int, transform: Transform) -> None:
        if self.static:
            self.stamps, self.transforms = [stamp_ns], [transform]
            return
        i = bisect.bisect_right(self.stamps, stamp_ns)
        if i > 0 and self.stamps[i - 1] == stamp_ns:
            self.transforms[i - 1] = transform
            return
        self.stamps.insert(i, stamp_ns)
        self.transforms.insert(i, transform)

    def at(self, stamp_ns: int, child: str, tolerance_ns: int) -> Transform:
        """This edge at ``stamp_ns``: interpolated (linear position, slerp rotation) between its neighbours."""
        if self.static:
            return self.transforms[0]
        first, last = self.stamps[0], self.stamps[-1]
        if stamp_ns < first - tolerance_ns or stamp_ns > last + tolerance_ns:
            raise TransformError(f"{self.parent} -> {child} is known from {first / 1e9:.3f} s to {last / 1e9:.3f} s, "
                                 f"not at {stamp_ns / 1e9:.3f} s (extrapolation)")
        i = bisect.bisect_left(self.stamps, stamp_ns)
        if i < len(self.stamps) and self.stamps[i] == stamp_ns:
            return self.transforms[i]
        if i == 0 or i == len(self.stamps):
            return self.transforms[min(i, len(self.stamps) - 1)]  # within the tolerance of an end
        (t0, a), (t1, b) = (self.stamps[i - 1], self.transforms[i - 1]), (self.stamps[i], self.transforms[i])
        w = (stamp_ns - t0) / (t1 - t0)
        rot = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([a.rotation, b.rotation])))([w]).as_matrix()[0]
        return Transform(rot, (1.0 - w) * a.translation + w * b.translation)

    def prune(self, before_ns: int) -> None:
        if not self.static and len(self.stamps) > 2:
            keep = max(0, min(bisect.bisect_left(self.stamps, before_ns), len(self.stamps) - 2))
            del self.stamps[:keep], self.transforms[:keep]


class TransformBuffer:
    """``/tf`` and ``/tf_static`` as a tree of frames, looked up at a time, like tf2's buffer.

    Args:
        tolerance_s: how far past the first or last transform of a moving frame a lookup may reach (the last
            one is then used as is).
        cache_s: how much history of each moving frame is kept (``math.inf``: all of it).
    """

    def __init__(self, tolerance_s: float = 0.05, cache_s: float = 30.0) -> None:
        self.tolerance_ns = int(tolerance_s * 1e9)
        self.cache_ns = None if math.isinf(cache_s) else int(cache_s * 1e9)
        self._edges: dict[str, _Edge] = {}

    @property
    def frames(self) -> set[str]:
        return set(self._edges) | {e.parent for e in self._edges.values()}

    def set_transform(self, parent: str, child: str, stamp_ns: int, transform: Transform, static: bool) -> None:
        """Add ``parent -> child`` (a child has one parent, as in TF; a new parent replaces the old one)."""
        parent, child = parent.lstrip("/"), child.lstrip("/")
        if not parent or not child or parent == child:
            raise ValueError(f"a transform needs two different frame names, got {parent!r} -> {child!r}")
        edge = self._edges.get(child)
        if edge is None or edge.parent != parent or edge.static != static:
            edge = self._edges[child] = _Edge(parent, static)
        edge.add(int(stamp_ns), transform)
        if self.cache_ns is not None:
            edge.prune(int(stamp_ns) - self.cache_ns)

    def _chain(self, frame: str) -> list[str]:
        chain = [frame]
        while chain[-1] in self._edges and len(chain) <= len(self._edges):
            chain.append(self._edges[chain[-1]].parent)
        return chain

    def _to_ancestor(self, frame: str, ancestor: str, stamp_ns: int, tolerance_ns: int) -> Transform:
        """ancestor <- frame, composed along the tree."""
        out = Transform.identity()
        while frame != ancestor:
            edge = self._edges[frame]
            out = edge.at(stamp_ns, frame, tolerance_ns) @ out
            frame = edge.parent
        return out

    def lookup(self, target: str, source: str, stamp_ns: int, strict: bool = False) -> Transform:
        """``target <- source`` at ``stamp_ns``: maps points of ``source`` into ``target`` (tf2's
        ``lookup_transform(target, source, time)``). Raises TransformError naming the frames. ``strict``: no
        tolerance past the ends of a moving frame's data (has TF caught up with ``stamp_ns``?)."""
        target, source = target.lstrip("/"), source.lstrip("/")
        known = self.frames
        for name in (target, source):
            if name not in known:
                listed = ", ".join(sorted(known)) or "none"
                raise TransformError(f"frame {name!r} is not in TF (frames known: {listed})")
        up_source, up_target = self._chain(source), self._chain(target)
        common = next((f for f in up_source if f in up_target), None)
        if common is None:
            raise TransformError(f"frames {source!r} and {target!r} are not connected in TF (roots "
                                 f"{up_source[-1]!r} and {up_target[-1]!r})")
        tol = 0 if strict else self.tolerance_ns
        return (self._to_ancestor(target, common, stamp_ns, tol).inverse()
                @ self._to_ancestor(source, common, stamp_ns, tol))

    def lookup_full(self, target: str, target_ns: int, source: str, source_ns: int, fixed: str) -> Transform:
        """``target`` at ``target_ns`` <- ``source`` at ``source_ns`` through a frame fixed in the world (tf2's
        time-travel lookup: where a goal given earlier in a moving frame is now)."""
        return self.lookup(target, fixed, target_ns) @ self.lookup(fixed, source, source_ns)
