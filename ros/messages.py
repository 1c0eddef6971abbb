"""ROS messages in and out: images to arrays, a plan to ``nav_msgs/Path``, ``visualization_msgs/MarkerArray`` and an
annotated ``sensor_msgs/Image``, so RViz and Foxglove show what the planner saw and chose.

Everything the plan carries is in the robot's base frame (x forward, y left, metres), so every output's header
is ``(base frame, the image's stamp)``. Markers (namespace ``canonnav``): the 30 candidates as one
``LINE_LIST`` coloured per segment by traversability q (red 0, yellow 0.5, green 1; grey where the model did not
see the waypoint), the selected path as a thick ``LINE_STRIP``, its expected reach point as a sphere, the
Scope-of-Reach 1-sigma ellipse as a ``LINE_STRIP`` and the goal as a sphere.
"""

from __future__ import annotations

from typing import Any

import cv2
import numpy as np

from canonnav.runtime import Camera, InputError, Plan
from canonnav.runtime.viz import SOR, UNKNOWN, q_colours, sor_boundary, unknown_mask
from canonnav.runtime.viz_source import draw_source_view

from .kit import MessageKit

__all__ = ["ENCODINGS", "annotated_image", "image_to_rgb", "plan_markers", "plan_path", "rgb_to_image",
           "transform_stamped"]

ENCODINGS = {"rgb8": cv2.COLOR_BGR2RGB, "bgr8": None, "rgba8": cv2.COLOR_RGBA2BGR, "bgra8": cv2.COLOR_BGRA2BGR,
             "mono8": cv2.COLOR_GRAY2BGR}
"""Raw ``sensor_msgs/Image`` encodings read (8-bit colour and grey; a grey image is planned as RGB of three
equal channels). Value: the OpenCV conversion to BGR (``rgb8``'s entry is its own inverse, BGR<->RGB)."""
_CHANNELS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}
LINE_WIDTH_M, PATH_WIDTH_M, POINT_M = 0.02, 0.06, 0.15


def image_to_rgb(msg: Any) -> np.ndarray:
    """A ``sensor_msgs/Image`` (``ENCODINGS``) or ``sensor_msgs/CompressedImage`` (JPEG, PNG) -> (H, W, 3) uint8 RGB.

    Raises InputError (field ``image``) naming the encoding or the size that does not fit."""
    data = np.frombuffer(bytes(msg.data) if not isinstance(msg.data, np.ndarray) else msg.data.tobytes(), np.uint8)
    if hasattr(msg, "format") and not hasattr(msg, "encoding"):  # CompressedImage
        bgr = cv2.imdecode(data, cv2.IMREAD_COLOR)
        if bgr is None:
            raise InputError("image", f"compressed image of format {msg.format!r} ({data.size} bytes) cannot be "
                                      f"decoded (JPEG and PNG can)")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    encoding = str(msg.encoding)
    if encoding not in ENCODINGS:
        raise InputError("image", f"image encoding {encoding!r} is not supported ({', '.join(ENCODINGS)}; a "
                                  f"compressed topic or image_proc's debayered image_color otherwise)")
    height, width, step, channels = int(msg.height), int(msg.width), int(msg.step), _CHANNELS[encoding]
    if step < width * channels or data.size < step * height:
        raise InputError("image", f"image of {width} x {height} {encoding} needs step >= {width * channels} and "
                                  f"{step * height} bytes, got step {step} and {data.size} bytes")
    pixels = data[: step * height].reshape(height, step)[:, : width * channels].reshape(height, width, channels)
    code = ENCODINGS[encoding]
    bgr = pixels.copy() if code is None else cv2.cvtColor(np.ascontiguousarray(pixels), code)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def rgb_to_image(kit: MessageKit, header: Any, rgb: np.ndarray) -> Any:
    """(H, W, 3) uint8 RGB -> ``sensor_msgs/Image`` ``rgb8``."""
    rgb = np.ascontiguousarray(rgb, dtype=np.uint8)
    return kit.new("sensor_msgs/msg/Image", header=header, height=rgb.shape[0], width=rgb.shape[1],
                   encoding="rgb8", is_bigendian=0, step=3 * rgb.shape[1], data=_bytes(kit, rgb))


def _bytes(kit: MessageKit, array: np.ndarray) -> Any:
    """uint8[] payload: a numpy array for rosbags, bytes for rospy / rclpy."""
    return array.ravel() if kit.numpy_arrays else array.tobytes()


def transform_stamped(kit: MessageKit, stamp_ns: int, parent: str, child: str, xyz: Any, xyzw: Any) -> Any:
    """A ``geometry_msgs/TransformStamped`` parent -> child: translation (3,) metres, rotation (x, y, z, w)."""
    x, y, z = (float(v) for v in xyz)
    qx, qy, qz, qw = (float(v) for v in xyzw)
    return kit.new("geometry_msgs/msg/TransformStamped",
                   header=kit.new("std_msgs/msg/Header", stamp=kit.time(stamp_ns), frame_id=parent),
                   child_frame_id=child,
                   transform=kit.new("geometry_msgs/msg/Transform",
                                     translation=kit.new("geometry_msgs/msg/Vector3", x=x, y=y, z=z),
                                     rotation=kit.new("geometry_msgs/msg/Quaternion", x=qx, y=qy, z=qz, w=qw)))


def _pose(kit: MessageKit, x: float = 0.0, y: float = 0.0, yaw: float = 0.0) -> Any:
    return kit.new("geometry_msgs/msg/Pose", position=kit.new("geometry_msgs/msg/Point", x=float(x), y=float(y)),
                   orientation=kit.new("geometry_msgs/msg/Quaternion", z=float(np.sin(yaw / 2)),
                                       w=float(np.cos(yaw / 2))))


def plan_path(kit: MessageKit, header: Any, path: np.ndarray) -> Any:
    """The selected path (N, 2) -> ``nav_msgs/Path`` from the base frame's origin, each pose facing the next
    waypoint (the last keeps the previous heading)."""
    points = np.concatenate([np.zeros((1, 2)), np.asarray(path, np.float64)])  # (N + 1, 2)
    step = np.diff(points, axis=0)
    headings = np.arctan2(step[:, 1], step[:, 0])
    headings = np.concatenate([headings, headings[-1:]])
    poses = [kit.new("geometry_msgs/msg/PoseStamped", header=header, pose=_pose(kit, p[0], p[1], h))
             for p, h in zip(points, headings, strict=True)]
    return kit.new("nav_msgs/msg/Path", header=header, poses=poses)


def _colour(kit: MessageKit, rgb: Any, alpha: float = 1.0) -> Any:
    r, g, b = (float(c) / 255.0 for c in rgb)
    return kit.new("std_msgs/msg/ColorRGBA", r=r, g=g, b=b, a=float(alpha))


def _marker(kit: MessageKit, header: Any, marker_id: int, kind: int, width: float, **fields: Any) -> Any:
    vec = kit.new("geometry_msgs/msg/Vector3", x=width, y=width, z=width)
    fields.setdefault("pose", _pose(kit))
    return kit.new("visualization_msgs/msg/Marker", header=header, ns="canonnav", id=marker_id, type=kind,
                   action=0, scale=vec, **fields)


def _points(kit: MessageKit, xy: np.ndarray) -> list[Any]:
    return [kit.new("geometry_msgs/msg/Point", x=float(p[0]), y=float(p[1])) for p in xy]


LINE_STRIP, LINE_LIST, SPHERE = 4, 5, 2


def plan_markers(kit: MessageKit, header: Any, plan: Plan, unknown_q: float) -> Any:
    """``visualization_msgs/MarkerArray``: ids 0 candidates, 1 selected path, 2 reach point, 3 Scope-of-Reach,
    4 goal (each message replaces the last one's markers of the same ids)."""
    paths = np.concatenate([np.zeros((plan.candidates.shape[0], 1, 2)), plan.candidates], axis=1)  # (B, N + 1, 2)
    q = np.asarray(plan.traversability, np.float64)  # (B, N): q of the waypoint each segment ends at
    colours = q_colours(q).reshape(-1, 3).astype(np.float64)
    colours[unknown_mask(q, unknown_q).ravel()] = UNKNOWN
    a, b = paths[:, :-1].reshape(-1, 2), paths[:, 1:].reshape(-1, 2)
    segment_points = np.stack([a, b], axis=1).reshape(-1, 2)  # (2 B N, 2): a0 b0 a1 b1 ...
    candidates = _marker(kit, header, 0, LINE_LIST, LINE_WIDTH_M, points=_points(kit, segment_points),
                         colors=[_colour(kit, c, 0.8) for c in np.repeat(colours, 2, axis=0)])
    selected = _marker(kit, header, 1, LINE_STRIP, PATH_WIDTH_M, points=_points(kit, paths[plan.selected]),
                       color=_colour(kit, (60, 200, 255)))
    reach = _marker(kit, header, 2, SPHERE, POINT_M, pose=_pose(kit, *plan.reach_points[plan.selected]),
                    color=_colour(kit, (60, 200, 255)))
    ring = sor_boundary(plan.sor_mean, plan.sor_std)
    sor = _marker(kit, header, 3, LINE_STRIP, LINE_WIDTH_M, points=_points(kit, np.concatenate([ring, ring[:1]])),
                  color=_colour(kit, SOR))
    goal = _marker(kit, header, 4, SPHERE, 2 * POINT_M, pose=_pose(kit, *plan.goal), color=_colour(kit, (235, 40, 40)))
    return kit.new("visualization_msgs/msg/MarkerArray", markers=[candidates, selected, reach, sor, goal])


def annotated_image(plan: Plan, image: np.ndarray, camera: Camera, unknown_q: float) -> np.ndarray:
    """The robot's own frame (H, W, 3) uint8 RGB with the plan projected into it (H, W, 3)."""
    return draw_source_view(plan, image, camera, image.shape[0], unknown_q=unknown_q)
