"""The live nodes' parameters: one list, the same names under ROS 1 (``~name``) and ROS 2 (declared parameters).

| parameter | default | meaning |
|---|---|---|
| ``image_topic`` | ``/camera/color/image_raw`` | ``sensor_msgs/Image`` (or ``CompressedImage`` with ``compressed``) |
| ``compressed`` | false | subscribe ``sensor_msgs/CompressedImage`` (JPEG, PNG) on ``image_topic`` |
| ``camera_info_topic`` | ``/camera/color/camera_info`` | the images' ``sensor_msgs/CameraInfo`` |
| ``odom_topic`` | ``/odom`` | ``nav_msgs/Odometry`` (empty: TF's odom -> base frame only) |
| ``goal_topic`` | ``/goal_pose`` | ``geometry_msgs/PoseStamped`` goals in any frame TF knows |
| ``goal_xy`` | ``[]`` | a goal fixed in ``fixed_frame`` instead (two numbers, metres) |
| ``base_frame`` | ``""`` | the robot's base frame (empty: ``base_footprint`` if TF has it, else ``base_link``) |
| ``base_height_m`` | 0.0 | the base frame's height above the ground (0 for ``base_footprint``) |
| ``camera_frame`` | ``""`` | the camera's TF frame (empty: the image's ``header.frame_id``) |
| ``camera_convention`` | ``optical`` | ``optical`` (z forward, x right, y down) or ``body`` (x forward, y left, z up) |
| ``fixed_frame`` | ``odom`` | the frame fixed in the world that goals and the previous path travel through |
| ``rectified`` | false | the images are rectified: CameraInfo's P, no distortion |
| ``rate_hz`` | 2.0 | at most this many plans per second (0: as fast as the planner goes) |
| ``max_age_s`` | 0.5 | a plan done later than this after its image's stamp is dropped (0: never) |
| ``tf_tolerance_s`` | 0.1 | how far past the newest transform a lookup may reach |
| ``model_dir`` | ``""`` | a model directory (empty: the embedded default) |
| ``providers`` | ``[]`` | onnxruntime execution providers in order of preference (empty: CPU) |
| ``threads`` | 0 | onnxruntime intra-op threads (0: onnxruntime's default) |
| ``seed`` | -1 | the first plan's sampler seed, plan k uses seed + k (-1: random) |
| ``publish_image`` | true | publish the annotated image (``~image``) |

Outputs (in the node's namespace): ``~path`` (``nav_msgs/Path``), ``~markers`` (``visualization_msgs/MarkerArray``),
``~image`` (``sensor_msgs/Image`` rgb8), each stamped with the image's stamp in the base frame.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

from .adapter import AdapterConfig

__all__ = ["NodeParams"]


@dataclass(frozen=True)
class NodeParams:
    image_topic: str = "/camera/color/image_raw"
    compressed: bool = False
    camera_info_topic: str = "/camera/color/camera_info"
    odom_topic: str = "/odom"
    goal_topic: str = "/goal_pose"
    goal_xy: list[float] = field(default_factory=list)
    base_frame: str = ""
    base_height_m: float = 0.0
    camera_frame: str = ""
    camera_convention: str = "optical"
    fixed_frame: str = "odom"
    rectified: bool = False
    rate_hz: float = 2.0
    max_age_s: float = 0.5
    tf_tolerance_s: float = 0.1
    model_dir: str = ""
    providers: list[str] = field(default_factory=list)
    threads: int = 0
    seed: int = -1
    publish_image: bool = True

    @classmethod
    def read(cls, get: Callable[[str, Any], Any]) -> NodeParams:
        """Every parameter through ``get(name, default)`` (``rospy.get_param('~' + name, default)``, or a ROS 2
        node's declared parameter), type-checked against the default's type (ValueError names the parameter)."""
        values = {}
        for f in dataclasses.fields(cls):
            default = f.default if f.default is not dataclasses.MISSING else f.default_factory()  # type: ignore[misc]
            value = get(f.name, default)
            if isinstance(default, bool):
                ok = isinstance(value, bool)
            elif isinstance(default, float):
                ok, value = isinstance(value, int | float) and not isinstance(value, bool), float(value) \
                    if isinstance(value, int | float) else value
            elif isinstance(default, int):
                ok = isinstance(value, int) and not isinstance(value, bool)
            elif isinstance(default, list):
                ok, value = isinstance(value, list | tuple), list(value) if isinstance(value, list | tuple) else value
            else:
                ok = isinstance(value, str)
            if not ok:
                raise ValueError(f"parameter {f.name} must be of type {type(default).__name__}, got {value!r}")
            values[f.name] = value
        params = cls(**values)
        if params.goal_xy and len(params.goal_xy) != 2:
            raise ValueError(f"parameter goal_xy must be [] or [x, y], got {params.goal_xy!r}")
        return params

    def adapter_config(self) -> AdapterConfig:
        return AdapterConfig(base_frame=self.base_frame or None, base_height_m=self.base_height_m,
                             camera_frame=self.camera_frame or None, camera_convention=self.camera_convention,
                             fixed_frame=self.fixed_frame,
                             goal_xy=(float(self.goal_xy[0]), float(self.goal_xy[1])) if self.goal_xy else None,
                             rectified=self.rectified, seed=None if self.seed < 0 else self.seed)
