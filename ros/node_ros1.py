"""The ROS 1 node (rospy): ``python -m canonnav.ros.node_ros1 [_param:=value ...]`` (or ``rosrun`` of this file).

A thin shell around ``live.LiveCore`` and ``adapter.PlanningAdapter``: subscribe, feed TF and odometry, publish the
plans. Parameters and topics: ``params`` (the same as the ROS 2 node's). rospy comes from the robot's ROS 1
install (``source /opt/ros/noetic/setup.bash``; on Debian: ``apt-get install python3-rospy python3-sensor-msgs
python3-nav-msgs python3-visualization-msgs python3-tf2-msgs``), not from PyPI.
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path
from typing import Any

from canonnav.runtime import Planner

from .adapter import PlanningAdapter
from .live import LiveCore, plan_publisher
from .params import NodeParams
from .transforms import TransformBuffer

__all__ = ["RospyKit", "import_rospy", "main"]

DEBIAN_ROS = Path("/usr/lib/python3/dist-packages")
log = logging.getLogger("canonnav.ros.node_ros1")


def import_rospy() -> Any:
    """rospy, from the environment or (a venv on Debian) from Debian's ROS packages; ImportError says how to get it."""
    try:
        import rospy
    except ImportError:
        if not (DEBIAN_ROS / "rospy").is_dir():
            raise ImportError("the ROS 1 node needs rospy from a ROS 1 install: source /opt/ros/noetic/setup.bash, or "
                              "on Debian apt-get install python3-rospy python3-sensor-msgs python3-nav-msgs "
                              "python3-visualization-msgs python3-tf2-msgs") from None
        sys.path.append(str(DEBIAN_ROS))  # after the venv's own packages
        import rospy
    return rospy


class RospyKit:
    """``kit.MessageKit`` of rospy's message classes."""

    ros1 = True
    numpy_arrays = False

    def __init__(self) -> None:
        self.rospy = import_rospy()
        import roslib.message

        self._get = roslib.message.get_message_class
        self._classes: dict[str, Any] = {}

    def new(self, msgtype: str, **fields: Any) -> Any:
        if msgtype == "builtin_interfaces/msg/Time":
            return self.rospy.Time(fields.get("sec", 0), fields.get("nanosec", 0))
        cls = self._classes.get(msgtype)
        if cls is None:
            cls = self._classes[msgtype] = self._get(msgtype.replace("/msg/", "/"))
            if cls is None:
                raise ValueError(f"ROS 1 message type {msgtype} is not installed")
        return cls(**fields)

    def time(self, ns: int) -> Any:
        return self.rospy.Time(int(ns) // 1_000_000_000, int(ns) % 1_000_000_000)


def main(argv: list[str] | None = None) -> int:
    rospy = import_rospy()
    from geometry_msgs.msg import PoseStamped
    from nav_msgs.msg import Odometry
    from nav_msgs.msg import Path as PathMsg
    from sensor_msgs.msg import CameraInfo, CompressedImage, Image
    from tf2_msgs.msg import TFMessage
    from visualization_msgs.msg import MarkerArray

    rospy.init_node("canonnav_planner", argv=argv if argv is not None else sys.argv)
    params = NodeParams.read(lambda name, default: rospy.get_param("~" + name, default))
    planner = Planner.load(params.model_dir or None, providers=params.providers or None,
                           threads=params.threads or None)
    kit = RospyKit()
    adapter = PlanningAdapter(planner, params.adapter_config(), TransformBuffer(tolerance_s=params.tf_tolerance_s))
    pub_path = rospy.Publisher("~path", PathMsg, queue_size=1)
    pub_markers = rospy.Publisher("~markers", MarkerArray, queue_size=1)
    pub_image = rospy.Publisher("~image", Image, queue_size=1) if params.publish_image else None

    publish = plan_publisher(kit, adapter, pub_path, pub_markers, pub_image)
    core = LiveCore(adapter, publish, clock=lambda: rospy.Time.now().to_nsec(), rate_hz=params.rate_hz,
                    max_age_s=params.max_age_s, tf_wait_s=params.tf_tolerance_s).start()
    rospy.Subscriber(params.image_topic, CompressedImage if params.compressed else Image, core.on_image,
                     queue_size=1, buff_size=1 << 24)
    rospy.Subscriber(params.camera_info_topic, CameraInfo, adapter.on_camera_info, queue_size=1)
    rospy.Subscriber("/tf", TFMessage, adapter.on_tf, queue_size=200)
    rospy.Subscriber("/tf_static", TFMessage, lambda m: adapter.on_tf(m, static=True), queue_size=200)
    if params.odom_topic:
        rospy.Subscriber(params.odom_topic, Odometry, adapter.on_odometry, queue_size=50)
    if params.goal_topic and not params.goal_xy:
        rospy.Subscriber(params.goal_topic, PoseStamped, adapter.on_goal, queue_size=1)
    rospy.loginfo("canonnav_planner: model %s, planning on %s", planner.manifest.name, params.image_topic)

    def report() -> None:
        core.stop()
        s = core.stats
        rospy.loginfo("canonnav_planner: %d images, %d plans, %d superseded, %d stale, failed %s", s.images, s.plans,
                      s.superseded, s.stale, s.failed)

    rospy.on_shutdown(report)
    rospy.spin()
    return 0


if __name__ == "__main__":
    sys.exit(main())
