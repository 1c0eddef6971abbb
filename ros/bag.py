"""Reading and writing ROS bags without ROS (``rosbags``): ROS 1 ``.bag``, ROS 2 sqlite3 and ROS 2 MCAP.

``BagWriter`` writes any of the three from messages made with its ``kit`` (``kit.BagKit``); ``open_bag`` opens
any of them for reading with ``rosbags.highlevel.AnyReader`` (message types from the bag's own definitions).
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

from .kit import BagKit

__all__ = ["FORMATS", "BagWriter", "bag_format", "open_bag"]

FORMATS = ("mcap", "sqlite3", "ros1")
"""Output bag formats: ROS 2 MCAP (Foxglove, ``ros2 bag play``), ROS 2 sqlite3, ROS 1 ``.bag``."""


def _rosbags() -> Any:
    try:
        import rosbags  # noqa: F401
    except ImportError:
        raise ImportError("reading and writing ROS bags needs the ros extra: "
                          "pip install 'canonnav-edge[ros]'") from None
    return rosbags


def bag_format(path: str | Path) -> str:
    """The format of an existing bag: ``ros1`` (a ``.bag`` file) or the storage of a ROS 2 bag directory."""
    path = Path(path)
    if path.is_file() and path.suffix == ".bag":
        return "ros1"
    if path.is_dir() and (path / "metadata.yaml").is_file():
        text = (path / "metadata.yaml").read_text()
        return "mcap" if "storage_identifier: mcap" in text else "sqlite3"
    raise FileNotFoundError(f"{path} is not a ROS bag (a ROS 1 .bag file, or a ROS 2 bag directory with "
                            f"metadata.yaml)")


class BagWriter:
    """Write messages to a new bag.

    Args:
        path: a ``.bag`` file (``ros1``) or a directory (ROS 2; must not exist; ``overwrite`` removes it).
        fmt: one of ``FORMATS``.
    """

    def __init__(self, path: str | Path, fmt: str = "mcap", overwrite: bool = False) -> None:
        _rosbags()
        from rosbags.typesys import Stores, get_typestore

        if fmt not in FORMATS:
            raise ValueError(f"bag format must be one of {', '.join(FORMATS)}, got {fmt!r}")
        self.path, self.fmt = Path(path), fmt
        if (fmt == "ros1") != (self.path.suffix == ".bag"):
            raise ValueError(f"{self.path}: a ROS 1 bag is a .bag file and a ROS 2 bag a directory (format {fmt})")
        if self.path.exists():
            if not overwrite:
                raise FileExistsError(f"{self.path} exists (a bag is written to a new path)")
            shutil.rmtree(self.path) if self.path.is_dir() else self.path.unlink()
        self.typestore = get_typestore(Stores.ROS1_NOETIC if fmt == "ros1" else Stores.ROS2_HUMBLE)
        if "tf2_msgs/msg/TFMessage" not in self.typestore.types:  # rosbags' Noetic store lacks tf2_msgs
            from rosbags.typesys import get_types_from_msg

            self.typestore.register(get_types_from_msg("geometry_msgs/TransformStamped[] transforms",
                                                       "tf2_msgs/msg/TFMessage"))
        self.kit = BagKit(self.typestore)
        if fmt == "ros1":
            from rosbags.rosbag1 import Writer as Writer1

            self._writer: Any = Writer1(self.path)
        else:
            from rosbags.rosbag2 import StoragePlugin
            from rosbags.rosbag2 import Writer as Writer2

            plugin = StoragePlugin.MCAP if fmt == "mcap" else StoragePlugin.SQLITE3
            self._writer = Writer2(self.path, version=9, storage_plugin=plugin)
        self._connections: dict[str, Any] = {}

    def __enter__(self) -> BagWriter:
        self._writer.open()
        return self

    def __exit__(self, *exc: object) -> None:
        self._writer.close()

    def write(self, topic: str, msgtype: str, stamp_ns: int, msg: Any, latching: bool = False) -> None:
        """One message (``msgtype`` ROS 2 spelling, ``sensor_msgs/msg/Image``) at receive time ``stamp_ns``."""
        conn = self._connections.get(topic)
        if conn is None:
            if self.fmt == "ros1":
                conn = self._writer.add_connection(topic, msgtype, typestore=self.typestore,
                                                   latching=1 if latching else 0)
            else:
                conn = self._writer.add_connection(topic, msgtype, typestore=self.typestore,
                                                   offered_qos_profiles=_qos(latching))
            self._connections[topic] = conn
        data = (self.typestore.serialize_ros1(msg, msgtype) if self.fmt == "ros1"
                else self.typestore.serialize_cdr(msg, msgtype))
        self._writer.write(conn, int(stamp_ns), data)


def _qos(latching: bool) -> list[Any]:
    """ROS 2 QoS of a topic: transient local (``/tf_static``, latched goals) or volatile."""
    from rosbags.rosbag2.metadata import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    never = QosTime(sec=0x7FFFFFFF, nsec=0xFFFFFFFF)
    return [Qos(history=QosHistory.KEEP_LAST, depth=1 if latching else 10, reliability=QosReliability.RELIABLE,
                durability=QosDurability.TRANSIENT_LOCAL if latching else QosDurability.VOLATILE, deadline=never,
                lifespan=never, liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=never,
                avoid_ros_namespace_conventions=False)]


def open_bag(path: str | Path) -> Any:
    """An opened ``rosbags.highlevel.AnyReader`` of a ROS 1 ``.bag`` or a ROS 2 bag directory (use as a context
    manager: ``with open_bag(p) as reader: ...``)."""
    _rosbags()
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    bag_format(path)
    return AnyReader([Path(path)], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
