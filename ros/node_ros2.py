"""The ROS 2 node (rclpy): ``python3 -m canonnav.ros.node_ros2 --ros-args --params-file canonnav_planner.yaml``, or
``ros2 launch`` of ``launch/canonnav_planner.launch.py`` beside this file.

The same shell as the ROS 1 node around ``live.LiveCore`` and ``adapter.PlanningAdapter``, in ROS 2 conventions:
declared parameters (``params``; the shipped ``config/canonnav_planner.yaml`` lists them all), the sensor-data QoS
for images, transient-local ``/tf_static``, the node's clock (``use_sim_time`` for ``ros2 bag play --clock``).
rclpy comes from the robot's ROS 2 install (``source /opt/ros/humble/setup.bash``), not from PyPI; it cannot be
installed on the machines this project is built on, so this node is not run by the test suite (the ROS 1 node,
on the same core, is run live).
"""

from __future__ import annotations

import array
import sys
from typing import Any

from canonnav.runtime import Planner

from .adapter import PlanningAdapter
from .live import LiveCore, plan_publisher
from .params import NodeParams
from .transforms import TransformBuffer

__all__ = ["RclpyKit", "import_rclpy", "main"]

LIST_TYPES = {"goal_xy": "DOUBLE_ARRAY", "providers": "STRING_ARRAY"}
"""rclpy cannot infer an array parameter's type from an empty default: these are declared with their type."""


def import_rclpy() -> Any:
    try:
        import rclpy
    except ImportError:
        raise ImportError("the ROS 2 node needs rclpy from a ROS 2 install: source /opt/ros/<distro>/setup.bash "
                          "(rclpy is not on PyPI)") from None
    return rclpy


class RclpyKit:
    """``kit.MessageKit`` of rclpy's message classes."""

    ros1 = False
    numpy_arrays = False

    def __init__(self) -> None:
        from builtin_interfaces.msg import Time
        from rosidl_runtime_py.utilities import get_message

        self._time, self._get = Time, get_message
        self._classes: dict[str, Any] = {}

    def new(self, msgtype: str, **fields: Any) -> Any:
        cls = self._classes.get(msgtype)
        if cls is None:
            cls = self._classes[msgtype] = self._get(msgtype)
        if isinstance(fields.get("data"), bytes):  # uint8[]: rclpy's fast path is array('B')
            fields["data"] = array.array("B", fields["data"])
        return cls(**fields)

    def time(self, ns: int) -> Any:
        return self._time(sec=int(ns) // 1_000_000_000, nanosec=int(ns) % 1_000_000_000)


def _getter(node: Any) -> Any:
    from rclpy.exceptions import ParameterUninitializedException
    from rclpy.parameter import Parameter

    def get(name: str, default: Any) -> Any:
        if name in LIST_TYPES:
            node.declare_parameter(name, getattr(Parameter.Type, LIST_TYPES[name]))
            try:
                value = node.get_parameter(name).value
            except ParameterUninitializedException:
                return default
            return default if value is None else list(value)
        return node.declare_parameter(name, default).value

    return get


def main(argv: list[str] | None = None) -> int:
    rclpy = import_rclpy()
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Odometry
    from nav_msgs.msg import Path as PathMsg
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile, qos_profile_sensor_data
    from sensor_msgs.msg import CameraInfo, CompressedImage, Image
    from tf2_msgs.msg import TFMessage
    from visualization_msgs.msg import MarkerArray

    rclpy.init(args=argv)
    node = Node("canonnav_planner")
    params = NodeParams.read(_getter(node))
    planner = Planner.load(params.model_dir or None, providers=params.providers or None,
                           threads=params.threads or None)
    kit = RclpyKit()
    adapter = PlanningAdapter(planner, params.adapter_config(), TransformBuffer(tolerance_s=params.tf_tolerance_s))
    pub_path = node.create_publisher(PathMsg, "~/path", 10)
    pub_markers = node.create_publisher(MarkerArray, "~/markers", 10)
    pub_image = node.create_publisher(Image, "~/image", qos_profile_sensor_data) if params.publish_image else None

    publish = plan_publisher(kit, adapter, pub_path, pub_markers, pub_image)
    core = LiveCore(adapter, publish, clock=lambda: node.get_clock().now().nanoseconds, rate_hz=params.rate_hz,
                    max_age_s=params.max_age_s, tf_wait_s=params.tf_tolerance_s).start()
    static_qos = QoSProfile(depth=100, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    node.create_subscription(CompressedImage if params.compressed else Image, params.image_topic, core.on_image,
                             qos_profile_sensor_data)
    node.create_subscription(CameraInfo, params.camera_info_topic, adapter.on_camera_info, qos_profile_sensor_data)
    node.create_subscription(TFMessage, "/tf", adapter.on_tf, 100)
    node.create_subscription(TFMessage, "/tf_static", lambda m: adapter.on_tf(m, static=True), static_qos)
    if params.odom_topic:
        node.create_subscription(Odometry, params.odom_topic, adapter.on_odometry, 50)
    if params.goal_topic and not params.goal_xy:
        node.create_subscription(PoseStamped, params.goal_topic, adapter.on_goal, 1)
    node.get_logger().info(f"model {planner.manifest.name}, planning on {params.image_topic}")
    try:
        rclpy.spin(node)
    except KeyboardInterrupt:
        pass
    finally:
        core.stop()
        s = core.stats
        node.get_logger().info(f"{s.images} images, {s.plans} plans, {s.superseded} superseded, {s.stale} stale, "
                               f"failed {s.failed}")
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
