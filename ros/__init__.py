"""CanonNav on a robot: ROS messages in and out, without a ROS install for everything but the live nodes.

- ``camera_info``: ``sensor_msgs/CameraInfo`` -> the lens (plumb_bob, rational_polynomial, equidistant;
  binning and ROI applied);
- ``transforms``: TF (a buffer of ``/tf`` and ``/tf_static``) and the camera mount it gives;
- ``messages``: images in; a plan out as ``nav_msgs/Path``, ``visualization_msgs/MarkerArray`` and an
  annotated image;
- ``adapter``: the one bridge from those messages to ``Planner.plan`` (replay and both nodes use it);
- ``bag`` and ``replay``: ROS 1 / ROS 2 sqlite3 / MCAP bags through ``rosbags`` (the ``ros`` extra);
- ``node_ros1``, ``node_ros2``: the live nodes (rospy, rclpy: from a ROS install, not from PyPI).
"""

from .adapter import AdapterConfig, AdapterError, PlanningAdapter, PlanResult
from .camera_info import camera_from_camera_info, lens_from_camera_info
from .transforms import Mount, Transform, TransformBuffer, TransformError, mount_from_transform, transform_from_mount

__all__ = ["AdapterConfig", "AdapterError", "Mount", "PlanResult", "PlanningAdapter", "Transform", "TransformBuffer",
           "TransformError", "camera_from_camera_info", "lens_from_camera_info", "mount_from_transform",
           "transform_from_mount"]
