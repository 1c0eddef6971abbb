"""A ROS bag of a simulated drive, laid out as a real robot's recording (``canonnav sim record``).

The robot drives one of the world's reference routes closed loop (pure pursuit of the expert's path on the
simulator's unicycle) and the bag holds what a RealSense-carrying robot publishes:

- ``/tf_static``: ``base_footprint`` (on the ground) -> ``base_link`` (``BASE_LINK_Z_M`` up) -> ``camera_link``
  (body convention, at the mount) -> ``camera_color_frame`` (``COLOR_OFFSET_M`` to the left, as the RealSense
  driver's colour imager sits) -> ``camera_color_optical_frame`` (the optical rotation); the camera centre is
  the simulator camera's (x_m, y_m, height_m) in ``base_footprint`` and its axes its REP-103 mount;
- ``/tf`` ``odom`` -> ``base_footprint`` and ``/odom`` (``nav_msgs/Odometry``) at ``control_hz``;
- ``/camera/color/image_raw`` (``rgb8``) or ``.../compressed`` (JPEG) and ``/camera/color/camera_info``
  (``plumb_bob`` with zero distortion, or ``equidistant`` for a fisheye rig) at ``camera_hz``, stamped with
  the optical frame;
- ``/goal_pose`` (``geometry_msgs/PoseStamped`` in ``odom``, latched): the route's end.

``odom`` is the world frame at the start pose. ``record_drive`` returns the ground truth (camera, poses in
``odom``, stamps) for tests and comparisons.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from canonnav.ros.bag import BagWriter
from canonnav.ros.messages import transform_stamped
from canonnav.ros.transforms import OPTICAL_TO_BODY, Mount, Transform, transform_from_mount
from canonnav.runtime import Camera

from .camera import CameraConfig
from .control import pure_pursuit
from .expert import Expert
from .robot import Robot, RobotConfig, to_robot_frame, wrap_angle
from .routes import heading_at, reference_paths
from .worlds import make_world

__all__ = ["BASE_LINK_Z_M", "COLOR_OFFSET_M", "FRAMES", "Recording", "record_drive"]

BASE_LINK_Z_M = 0.1
"""base_link's height above base_footprint (a wheel axle)."""
COLOR_OFFSET_M = 0.015
"""camera_link -> camera_color_frame along +y (the RealSense colour imager beside the depth module's centre)."""
FRAMES = {"odom": "odom", "footprint": "base_footprint", "base": "base_link", "camera_link": "camera_link",
          "color": "camera_color_frame", "optical": "camera_color_optical_frame"}
T0_NS = 1_700_000_000 * 1_000_000_000
"""The first stamp (a wall-clock epoch, as a real recording has)."""


@dataclass
class Recording:
    """What was recorded, in ground truth: ``camera`` (the simulator's), odometry poses (x, y, yaw in ``odom``)
    and the stamps of the control steps and of the images (ns)."""

    camera: Camera
    goal_odom: tuple[float, float]
    control_stamps: list[int] = field(default_factory=list)
    poses: list[tuple[float, float, float]] = field(default_factory=list)  # odom, one per control stamp
    image_stamps: list[int] = field(default_factory=list)
    image_poses: list[tuple[float, float, float]] = field(default_factory=list)
    images: list[np.ndarray] = field(default_factory=list)  # (H, W, 3) uint8 RGB as rendered


def _quat_msg(kit, rotation: np.ndarray):
    x, y, z, w = Transform(rotation, np.zeros(3)).quaternion
    return kit.new("geometry_msgs/msg/Quaternion", x=float(x), y=float(y), z=float(z), w=float(w))


def _tf_msg(kit, stamp: int, parent: str, child: str, t: Transform):
    return transform_stamped(kit, stamp, parent, child, t.translation, t.quaternion)


def static_chain(camera: Camera) -> list[tuple[str, str, Transform]]:
    """(parent, child, transform) of the mount chain whose optical frame is ``camera``'s."""
    mount = Mount(camera.pitch_deg, camera.roll_deg, camera.yaw_deg, camera.height_m, camera.x_m, camera.y_m)
    footprint_from_color = transform_from_mount(mount, "body")  # camera_color_frame: body axes at the centre
    footprint_from_base = Transform(np.eye(3), np.array([0.0, 0.0, BASE_LINK_Z_M]))
    link_from_color = Transform(np.eye(3), np.array([0.0, COLOR_OFFSET_M, 0.0]))
    base_from_link = footprint_from_base.inverse() @ footprint_from_color @ link_from_color.inverse()
    f = FRAMES
    return [(f["footprint"], f["base"], footprint_from_base), (f["base"], f["camera_link"], base_from_link),
            (f["camera_link"], f["color"], link_from_color),
            (f["color"], f["optical"], Transform(OPTICAL_TO_BODY.copy(), np.zeros(3)))]


def _camera_info(kit, header, camera: Camera):
    k = camera.K()
    p = np.concatenate([k, np.zeros((3, 1))], axis=1)
    model, d = ("equidistant", list(camera.dist or (0.0,) * 4)) if camera.fisheye else ("plumb_bob", [0.0] * 5)
    width, height = camera.image_size
    return kit.new("sensor_msgs/msg/CameraInfo", header=header, height=height, width=width, distortion_model=model,
                   **{("D" if kit.ros1 else "d"): np.asarray(d, np.float64),
                      ("K" if kit.ros1 else "k"): k.ravel(), ("R" if kit.ros1 else "r"): np.eye(3).ravel(),
                      ("P" if kit.ros1 else "p"): p.ravel()})


def _odometry(kit, stamp: int, pose: tuple[float, float, float], v: float, w: float):
    header = kit.new("std_msgs/msg/Header", stamp=kit.time(stamp), frame_id=FRAMES["odom"])
    rot = np.array([[math.cos(pose[2]), -math.sin(pose[2]), 0.0], [math.sin(pose[2]), math.cos(pose[2]), 0.0],
                    [0.0, 0.0, 1.0]])
    pose_msg = kit.new("geometry_msgs/msg/Pose", position=kit.new("geometry_msgs/msg/Point", x=pose[0], y=pose[1]),
                       orientation=_quat_msg(kit, rot))
    twist = kit.new("geometry_msgs/msg/Twist", linear=kit.new("geometry_msgs/msg/Vector3", x=float(v)),
                    angular=kit.new("geometry_msgs/msg/Vector3", z=float(w)))
    return kit.new("nav_msgs/msg/Odometry", header=header, child_frame_id=FRAMES["footprint"],
                   pose=kit.new("geometry_msgs/msg/PoseWithCovariance", pose=pose_msg),
                   twist=kit.new("geometry_msgs/msg/TwistWithCovariance", twist=twist)), rot


def record_drive(out: str | Path, camera: CameraConfig, family: str = "outdoor", world_seed: int = 0, route: int = 0,
                 seconds: float = 10.0, fmt: str = "mcap", compressed: bool = False, resolution=(320, 240),
                 control_hz: float = 10.0, camera_hz: float = 2.0, route_length_m: float = 12.0,
                 lookahead_m: float = 0.8, overwrite: bool = False) -> Recording:
    """Drive ``seconds`` (or to the route's end) along reference route ``route`` of world (``family``,
    ``world_seed``) and write the bag ``out`` in ``fmt`` (``ros.bag.FORMATS``)."""
    from .render import WorldRenderer

    world = make_world(family, world_seed)
    expert = Expert(world)
    path = reference_paths(expert, route + 1, route_length_m, seed=world_seed)[route]
    start = (float(path[0, 0]), float(path[0, 1]), heading_at(path, 0.0))
    robot = Robot(world, start, RobotConfig())
    cam = camera.camera(*resolution)
    every = max(1, round(control_hz / camera_hz))
    cy, sy = math.cos(start[2]), math.sin(start[2])
    rot = np.array([[cy, sy, 0.0], [-sy, cy, 0.0], [0.0, 0.0, 1.0]])  # odom: the world at the start pose
    odom_from_world = Transform(rot, -rot @ np.array([*start[:2], 0.0]))
    goal = odom_from_world.apply(np.array([*path[-1], 0.0]))[:2]
    rec = Recording(camera=cam, goal_odom=(float(goal[0]), float(goal[1])))
    image_topic = "/camera/color/image_raw" + ("/compressed" if compressed else "")
    with BagWriter(out, fmt, overwrite=overwrite) as bag, WorldRenderer(world, *resolution) as renderer:
        kit = bag.kit
        static = kit.new("tf2_msgs/msg/TFMessage", transforms=[_tf_msg(kit, T0_NS, p, c, t)
                                                               for p, c, t in static_chain(cam)])
        bag.write("/tf_static", "tf2_msgs/msg/TFMessage", T0_NS, static, latching=True)
        goal_msg = kit.new("geometry_msgs/msg/PoseStamped",
                           header=kit.new("std_msgs/msg/Header", stamp=kit.time(T0_NS), frame_id=FRAMES["odom"]),
                           pose=kit.new("geometry_msgs/msg/Pose",
                                        position=kit.new("geometry_msgs/msg/Point", x=rec.goal_odom[0],
                                                         y=rec.goal_odom[1]),
                                        orientation=kit.new("geometry_msgs/msg/Quaternion", w=1.0)))
        bag.write("/goal_pose", "geometry_msgs/msg/PoseStamped", T0_NS, goal_msg, latching=True)
        v = w = 0.0
        for k in range(int(round(seconds * control_hz)) + 1):
            stamp = T0_NS + round(k * 1e9 / control_hz)
            x, y, _ = odom_from_world.apply(np.array([*robot.pose[:2], 0.0]))
            pose = (float(x), float(y), wrap_angle(robot.pose[2] - start[2]))
            odom, rot = _odometry(kit, stamp, pose, v, w)
            bag.write("/odom", "nav_msgs/msg/Odometry", stamp, odom)
            bag.write("/tf", "tf2_msgs/msg/TFMessage", stamp, kit.new(
                "tf2_msgs/msg/TFMessage", transforms=[_tf_msg(kit, stamp, FRAMES["odom"], FRAMES["footprint"],
                                                              Transform(rot, np.array([pose[0], pose[1], 0.0])))]))
            rec.control_stamps.append(stamp)
            rec.poses.append(pose)
            if k % every == 0:
                rgb = renderer.render(robot.pose, cam, mask=False).rgb
                header = kit.new("std_msgs/msg/Header", stamp=kit.time(stamp), frame_id=FRAMES["optical"])
                bag.write("/camera/color/camera_info", "sensor_msgs/msg/CameraInfo", stamp,
                          _camera_info(kit, header, cam))
                if compressed:
                    _, jpeg = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                                           [cv2.IMWRITE_JPEG_QUALITY, 95])
                    msg = kit.new("sensor_msgs/msg/CompressedImage", header=header, format="rgb8; jpeg compressed bgr8",
                                  data=np.frombuffer(jpeg.tobytes(), np.uint8))
                    bag.write(image_topic, "sensor_msgs/msg/CompressedImage", stamp, msg)
                else:
                    msg = kit.new("sensor_msgs/msg/Image", header=header, height=rgb.shape[0], width=rgb.shape[1],
                                  encoding="rgb8", step=3 * rgb.shape[1], data=np.ascontiguousarray(rgb).ravel())
                    bag.write(image_topic, "sensor_msgs/msg/Image", stamp, msg)
                rec.image_stamps.append(stamp)
                rec.image_poses.append(pose)
                rec.images.append(rgb)
            v, w = pure_pursuit(to_robot_frame(path, robot.pose), lookahead_m, robot.config.max_speed,
                                robot.config.max_turn)
            if math.hypot(robot.pose[0] - path[-1, 0], robot.pose[1] - path[-1, 1]) < 0.3:
                v = w = 0.0  # at the route's end: stand still
            robot.step(v, w, 1.0 / control_hz)
    return rec
