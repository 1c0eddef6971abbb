"""The one bridge between a robot's ROS messages and ``Planner.plan``: used by ``canonnav replay`` and both nodes.

It is fed what the robot publishes (``CameraInfo``, ``/tf`` and ``/tf_static``, ``Odometry``, a goal
``PoseStamped``) and, for each image to plan on, builds the call the robot would make by hand:

- the camera: the lens from the latest CameraInfo (``camera_info``), the mount from TF at the image's stamp
  (base frame <- the image's ``header.frame_id``, an optical frame unless configured otherwise; ``transforms``);
- the goal in the base frame at the image's stamp: a fixed point ``goal_xy`` of the odometry frame, or the last
  goal ``PoseStamped`` in any frame, carried through the fixed (odometry) frame from its own stamp;
- the previous path for temporal consistency: the last plan's path moved into the current base frame by the
  motion between the two stamps (``path_to_current_frame``), when the two plans are at most
  ``previous_max_age_s`` apart.

What it cannot build raises ``AdapterError`` naming what is missing and how to pass it by hand.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from canonnav.runtime import Camera, Plan, path_to_current_frame

from .camera_info import camera_from_camera_info, rectification_rotation
from .kit import stamp_ns
from .messages import image_to_rgb
from .transforms import CONVENTIONS, Transform, TransformBuffer, TransformError, mount_from_transform

__all__ = ["AdapterConfig", "AdapterError", "PlanResult", "PlanningAdapter"]


class AdapterError(RuntimeError):
    """An input the plan needs is missing or unusable. ``what`` names it (``camera_info``, ``tf``, ``goal``,
    ``odometry``, ``image``); the message says how to supply it."""

    def __init__(self, what: str, message: str) -> None:
        super().__init__(message)
        self.what = what


class PlannerLike(Protocol):
    manifest: Any
    canonical: Any
    trained: bool

    def plan(self, image_rgb: np.ndarray, camera: Camera, goal_xy: Any, previous_path: Any = None,
             seed: int | None = None, noise: np.ndarray | None = None, warn: bool = True) -> Plan: ...


@dataclass(frozen=True)
class AdapterConfig:
    """How the robot's frames and topics map onto a plan.

    Args:
        base_frame: the robot's base frame, in which goals and paths are expressed; None = ``base_footprint``
            when TF has it (REP-120: the robot on the ground), else ``base_link``.
        base_height_m: the base frame's height above the ground (0 for ``base_footprint``; TF cannot know it).
        camera_frame: the camera's TF frame; None = the image's ``header.frame_id``.
        camera_convention: ``optical`` (z forward, x right, y down, as images are stamped) or ``body``
            (x forward, y left, z up, e.g. ``camera_link``).
        fixed_frame: the frame fixed in the world (``odom``): ``goal_xy`` is in it, goals and the previous path
            travel through it.
        goal_xy: a goal fixed in ``fixed_frame`` (x, y metres); None = goals from a goal topic.
        rectified: the images are rectified (``image_rect``): CameraInfo's P, no distortion.
        previous_max_age_s: a previous path older than this is not used for temporal consistency.
        seed: the sampler's seed of the first plan (the k-th plan uses seed + k); None = random.
        camera: a camera given by hand: replaces CameraInfo and TF (its mount must then be right).
    """

    base_frame: str | None = None
    base_height_m: float = 0.0
    camera_frame: str | None = None
    camera_convention: str = "optical"
    fixed_frame: str = "odom"
    goal_xy: tuple[float, float] | None = None
    rectified: bool = False
    previous_max_age_s: float = 2.0
    seed: int | None = None
    camera: Camera | None = None

    def __post_init__(self) -> None:
        if self.camera_convention not in CONVENTIONS:
            raise ValueError(f"camera_convention must be one of {', '.join(CONVENTIONS)}, got "
                             f"{self.camera_convention!r}")
        if not (math.isfinite(self.base_height_m) and 0.0 <= self.base_height_m < 20.0):
            raise ValueError(f"base_height_m must be in [0, 20) m, got {self.base_height_m!r}")
        if self.goal_xy is not None and not all(math.isfinite(float(v)) for v in self.goal_xy):
            raise ValueError(f"goal_xy must be two finite numbers, got {self.goal_xy!r}")
        if not self.previous_max_age_s >= 0.0:
            raise ValueError(f"previous_max_age_s must be >= 0, got {self.previous_max_age_s!r}")


@dataclass
class PlanResult:
    """One plan and what it was made from (everything in the base frame, at the image's stamp)."""

    stamp_ns: int
    plan: Plan
    camera: Camera
    image: np.ndarray  # (H, W, 3) uint8 RGB
    goal_xy: np.ndarray  # (2,)
    previous_path: np.ndarray | None  # (N, 2) the last path in this frame, or None
    seed: int | None
    latency_ms: float  # from the image message to the plan, this process's wall clock


class PlanningAdapter:
    """Feed it the robot's messages; ``plan(image_msg)`` returns a ``PlanResult`` or raises ``AdapterError``."""

    def __init__(self, planner: PlannerLike, config: AdapterConfig | None = None,
                 tf: TransformBuffer | None = None) -> None:
        self.planner, self.config = planner, config or AdapterConfig()
        self.tf = tf or TransformBuffer()
        self.camera_info: Any = None
        self.goal: tuple[str, int, np.ndarray] | None = None  # frame, stamp, (3,) point
        self.last: PlanResult | None = None
        self.plans = 0
        self.lock = threading.RLock()  # a live node's callbacks and its planning thread share this state

    @property
    def base_frame(self) -> str:
        """The configured base frame, or ``base_footprint`` when TF has it, else ``base_link``."""
        if self.config.base_frame:
            return self.config.base_frame
        return "base_footprint" if "base_footprint" in self.tf.frames else "base_link"

    # -- inputs --------------------------------------------------------------------------------------------
    def on_camera_info(self, msg: Any) -> None:
        with self.lock:
            self.camera_info = msg

    def on_tf(self, msg: Any, static: bool = False) -> None:
        """A ``tf2_msgs/TFMessage`` of ``/tf`` (or ``/tf_static`` with ``static``)."""
        with self.lock:
            for t in msg.transforms:
                r, p = t.transform.rotation, t.transform.translation
                self.tf.set_transform(t.header.frame_id, t.child_frame_id, stamp_ns(t.header.stamp),
                                      Transform.from_quaternion((r.x, r.y, r.z, r.w), (p.x, p.y, p.z)), static)

    def on_odometry(self, msg: Any) -> None:
        """A ``nav_msgs/Odometry``: the pose of ``child_frame_id`` in ``header.frame_id``, as TF would give it."""
        q, p = msg.pose.pose.orientation, msg.pose.pose.position
        with self.lock:
            self.tf.set_transform(msg.header.frame_id, msg.child_frame_id or self.base_frame,
                                  stamp_ns(msg.header.stamp), Transform.from_quaternion((q.x, q.y, q.z, q.w),
                                                                                        (p.x, p.y, p.z)), False)

    def on_goal(self, msg: Any) -> None:
        """A ``geometry_msgs/PoseStamped`` goal (its position; any frame TF knows)."""
        p = msg.pose.position
        point = np.array([p.x, p.y, p.z], np.float64)
        if not np.all(np.isfinite(point)):
            raise AdapterError("goal", f"goal position must be finite, got {point.tolist()!r}")
        with self.lock:
            self.goal = (msg.header.frame_id.lstrip("/"), stamp_ns(msg.header.stamp), point)

    # -- the plan's inputs ---------------------------------------------------------------------------------
    def _lookup(self, target: str, source: str, stamp: int, why: str) -> Transform:
        try:
            return self.tf.lookup(target, source, stamp)
        except TransformError as exc:
            raise AdapterError("tf", f"no transform {target} <- {source} at {stamp / 1e9:.3f} s for {why}: {exc}. "
                                     f"Publish it on /tf or /tf_static (or give the camera by hand: --camera FILE)"
                               ) from None

    def camera(self, frame_id: str, stamp: int) -> Camera:
        """The camera of an image stamped ``(frame_id, stamp)``: lens from CameraInfo, mount from TF."""
        cfg = self.config
        if cfg.camera is not None:
            return cfg.camera
        if self.camera_info is None:
            raise AdapterError("camera_info", "no CameraInfo received before this image (is it recorded?): "
                                              "name its topic "
                                              "(--camera-info-topic) or give the camera by hand (--camera FILE)")
        frame = cfg.camera_frame or frame_id.lstrip("/")
        if not frame:
            raise AdapterError("tf", "the image's header.frame_id is empty: name the camera's frame (--camera-frame)")
        base_from_camera = self._lookup(self.base_frame, frame, stamp, "the camera mount")
        if cfg.rectified:  # the rectified image's axes: x_rect = R x_optical
            base_from_camera = base_from_camera @ Transform(rectification_rotation(self.camera_info).T, np.zeros(3))
        mount = mount_from_transform(base_from_camera, cfg.camera_convention, cfg.base_height_m)
        return camera_from_camera_info(self.camera_info, mount.camera_fields(), cfg.rectified)

    def goal_xy(self, stamp: int) -> np.ndarray:
        """(2,) the goal in the base frame at ``stamp``."""
        cfg = self.config
        if cfg.goal_xy is not None:
            base_from_fixed = self._lookup(self.base_frame, cfg.fixed_frame, stamp, "the goal (--goal X,Y)")
            return base_from_fixed.apply(np.array([*cfg.goal_xy, 0.0]))[:2]
        if self.goal is None:
            raise AdapterError("goal", "no goal yet: give one fixed in the odometry frame (--goal X,Y) or publish a "
                                       "geometry_msgs/PoseStamped on the goal topic (--goal-topic)")
        frame, goal_stamp, point = self.goal
        if frame == self.base_frame and goal_stamp == 0:  # unstamped: relative to the robot now
            return point[:2]
        try:
            moved = self.tf.lookup_full(self.base_frame, stamp, frame, goal_stamp, cfg.fixed_frame)
        except TransformError as exc:
            raise AdapterError("tf", f"cannot carry the goal from {frame} at {goal_stamp / 1e9:.3f} s to "
                                     f"{self.base_frame} at {stamp / 1e9:.3f} s through {cfg.fixed_frame}: {exc}"
                               ) from None
        return moved.apply(point)[:2]

    def previous_path(self, stamp: int) -> np.ndarray | None:
        """The last plan's path in the base frame at ``stamp`` (None if there is none, or it is too old, or the
        motion since is unknown)."""
        last, cfg = self.last, self.config
        if last is None or not 0 <= stamp - last.stamp_ns <= cfg.previous_max_age_s * 1e9:
            return None
        if stamp == last.stamp_ns:
            return last.plan.path
        try:
            then_from_now = self.tf.lookup_full(self.base_frame, last.stamp_ns, self.base_frame, stamp, cfg.fixed_frame)
        except TransformError:
            return None
        dx, dy, dyaw = then_from_now.planar()
        return path_to_current_frame(last.plan.path, dx, dy, dyaw)

    def tf_ready(self, frame_id: str, stamp: int) -> bool:
        """TF has caught up with ``stamp`` for this image: the mount and, when needed, the fixed frame are known
        at it without reaching past the data (a live node waits for this, as tf2's message filter does)."""
        cfg, base = self.config, self.base_frame
        pairs = [] if cfg.camera is not None else [(base, cfg.camera_frame or frame_id.lstrip("/"))]
        if cfg.goal_xy is not None or self.goal is not None or self.last is not None:
            pairs.append((base, cfg.fixed_frame))
        with self.lock:
            try:
                for target, source in pairs:
                    self.tf.lookup(target, source, stamp, strict=True)
            except TransformError:
                return False
        return True

    # -- planning ------------------------------------------------------------------------------------------
    def plan(self, image_msg: Any, noise: np.ndarray | None = None) -> PlanResult:
        """Plan on one ``sensor_msgs/Image`` or ``CompressedImage``."""
        t0 = time.perf_counter()
        stamp = stamp_ns(image_msg.header.stamp)
        with self.lock:  # the inputs, consistent with each other; the plan itself runs without the lock
            camera = self.camera(image_msg.header.frame_id, stamp)
            goal = self.goal_xy(stamp)
            previous = self.previous_path(stamp)
            seed = None if self.config.seed is None else self.config.seed + self.plans
        try:
            image = image_to_rgb(image_msg)
        except ValueError as exc:
            raise AdapterError("image", str(exc)) from None
        if camera.image_size is not None and camera.image_size != (image.shape[1], image.shape[0]):
            raise AdapterError("camera_info", f"the image is {image.shape[1]} x {image.shape[0]} but CameraInfo "
                                              f"describes {camera.image_size[0]} x {camera.image_size[1]} (after "
                                              f"binning and ROI): is it the image's own CameraInfo?")
        plan = self.planner.plan(image, camera, goal, previous_path=previous, seed=seed, noise=noise)
        result = PlanResult(stamp, plan, camera, image, goal, previous, seed, 1e3 * (time.perf_counter() - t0))
        with self.lock:
            self.last, self.plans = result, self.plans + 1
        return result
