"""Making and reading ROS messages the same way for a bag (``rosbags``), ROS 1 (``rospy``) and ROS 2 (``rclpy``).

The adapter and the message builders see one small interface, ``MessageKit``: ``new(msgtype, **fields)``
builds a message with every field it is not given at its default, ``time(ns)`` a stamp. Reading needs no kit:
``stamp_ns`` reads a stamp of any of the three.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np

__all__ = ["BagKit", "MessageKit", "stamp_ns"]


def stamp_ns(stamp: Any) -> int:
    """Nanoseconds of a ROS time: ``builtin_interfaces/Time`` (sec, nanosec: rosbags, rclpy) or ``rospy.Time``
    (secs, nsecs)."""
    if hasattr(stamp, "nanosec"):
        return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)
    if hasattr(stamp, "nsecs"):
        return int(stamp.secs) * 1_000_000_000 + int(stamp.nsecs)
    raise TypeError(f"not a ROS time: {stamp!r}")


class MessageKit(Protocol):
    """What the builders need of a ROS flavour."""

    ros1: bool  # ROS 1 field spellings (CameraInfo's K, D; Header's seq)
    numpy_arrays: bool  # numeric arrays are numpy arrays (rosbags), not bytes / lists (rospy, rclpy)

    def new(self, msgtype: str, **fields: Any) -> Any:
        """A message of ``msgtype`` (ROS 2 spelling, ``nav_msgs/msg/Path``) with ``fields``, the rest at defaults."""

    def time(self, ns: int) -> Any:
        """A stamp of ``ns`` nanoseconds."""


_NUMPY = {"bool": np.bool_, "byte": np.uint8, "char": np.uint8, "int8": np.int8, "uint8": np.uint8,
          "int16": np.int16, "uint16": np.uint16, "int32": np.int32, "uint32": np.uint32, "int64": np.int64,
          "uint64": np.uint64, "float32": np.float32, "float64": np.float64}


class BagKit:
    """Messages of a ``rosbags`` typestore (``Stores.ROS2_HUMBLE`` for ROS 2 bags, ``Stores.ROS1_NOETIC`` for
    ROS 1 ones): dataclasses that need every field, so ``new`` fills the missing ones from the type's
    definition (numbers 0, strings empty, arrays zeros, sequences empty, nested messages recursively)."""

    def __init__(self, typestore: Any) -> None:
        self.typestore = typestore
        self.numpy_arrays = True
        self.ros1 = "seq" in {name for name, _ in typestore.fielddefs["std_msgs/msg/Header"][1]}

    def _default(self, node: tuple[Any, Any]) -> Any:
        kind, detail = node
        kind = int(kind)
        if kind == 1:  # BASE: (type name, max length)
            name = detail[0]
            return "" if name in ("string", "wstring") else False if name == "bool" else \
                0.0 if name.startswith("float") else 0
        if kind == 2:  # NAME: a nested message
            return self.new(detail)
        (sub_kind, sub_detail), length = detail
        if int(sub_kind) == 1 and sub_detail[0] in _NUMPY:
            return np.zeros(length if kind == 3 else 0, dtype=_NUMPY[sub_detail[0]])
        return [self._default((sub_kind, sub_detail)) for _ in range(length if kind == 3 else 0)]

    def new(self, msgtype: str, **fields: Any) -> Any:
        try:
            cls, (_, defs) = self.typestore.types[msgtype], self.typestore.fielddefs[msgtype]
        except KeyError:
            raise ValueError(f"message type {msgtype!r} is not in the typestore") from None
        unknown = set(fields) - {name for name, _ in defs}
        if unknown:
            raise TypeError(f"{msgtype} has no field(s) {sorted(unknown)}")
        return cls(**{name: fields[name] if name in fields else self._default(node) for name, node in defs})

    def time(self, ns: int) -> Any:
        return self.new("builtin_interfaces/msg/Time", sec=int(ns) // 1_000_000_000,
                        nanosec=int(ns) % 1_000_000_000)
