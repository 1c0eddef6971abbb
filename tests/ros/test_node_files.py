"""The nodes' files agree with the one parameter list: the ROS 2 YAML, the parameters table, the launch file; the
parameters are type-checked; the ROS 2 node says how to get rclpy where it is missing; the message builders make
valid rospy messages where ROS 1 is installed."""

from __future__ import annotations

import ast
import dataclasses
import importlib.util
import re
from pathlib import Path

import numpy as np
import pytest

from canonnav.ros import params as params_module
from canonnav.ros.params import NodeParams

ROS = Path(__file__).resolve().parents[2] / "ros"


def _defaults() -> dict:
    return {f.name: (f.default if f.default is not dataclasses.MISSING else f.default_factory())
            for f in dataclasses.fields(NodeParams)}


def test_the_ros2_yaml_lists_every_parameter_at_its_default():
    from ruamel.yaml import YAML

    data = YAML(typ="safe").load((ROS / "config" / "canonnav_planner.yaml").read_text())
    assert data["canonnav_planner"]["ros__parameters"] == _defaults()


def test_the_parameters_table_lists_every_parameter():
    rows = re.findall(r"^\| ``(\w+)`` \|", params_module.__doc__, flags=re.M)
    assert rows == list(_defaults())


def test_the_launch_file_runs_the_ros2_node_with_the_shipped_parameters():
    text = (ROS / "launch" / "canonnav_planner.launch.py").read_text()
    ast.parse(text)
    assert '"canonnav.ros.node_ros2"' in text and '"config" / "canonnav_planner.yaml"' in text


@pytest.mark.parametrize("name, value", [("rate_hz", "fast"), ("compressed", 1), ("threads", 1.5),
                                         ("providers", "CPUExecutionProvider"), ("goal_xy", [1.0])])
def test_parameters_are_type_checked(name, value):
    with pytest.raises(ValueError, match=f"parameter {name}"):
        NodeParams.read(lambda n, d: value if n == name else d)


def test_parameters_make_the_adapters_config():
    p = NodeParams.read(lambda n, d: {"goal_xy": [4, 1], "seed": 3, "base_frame": "base_link", "rate_hz": 5}.get(n, d))
    cfg = p.adapter_config()
    assert (cfg.goal_xy, cfg.seed, cfg.base_frame, p.rate_hz) == ((4.0, 1.0), 3, "base_link", 5.0)
    assert NodeParams().adapter_config().base_frame is None and NodeParams().adapter_config().seed is None


@pytest.mark.skipif(importlib.util.find_spec("rclpy") is not None, reason="rclpy is installed here")
def test_the_ros2_node_says_how_to_get_rclpy():
    from canonnav.ros import node_ros2

    with pytest.raises(ImportError, match="rclpy from a ROS 2 install"):
        node_ros2.main([])


@pytest.mark.skipif(not Path("/usr/lib/python3/dist-packages/rospy").is_dir(), reason="ROS 1 is not installed")
def test_the_builders_make_rospy_messages_that_serialize(default_planner):
    import io

    from canonnav.ros.messages import annotated_image, plan_markers, plan_path, rgb_to_image
    from canonnav.ros.node_ros1 import RospyKit
    from canonnav.runtime import Camera

    image = np.full((120, 160, 3), 90, np.uint8)
    camera = Camera.from_hfov(160, 120, 90.0, 12.0, 0.6)
    plan = default_planner.plan(image, camera, (4.0, 0.5), seed=0, warn=False)
    kit = RospyKit()
    header = kit.new("std_msgs/msg/Header", stamp=kit.time(1_700_000_000_500_000_000), frame_id="base_link")
    unknown_q = default_planner.manifest.traversability["out_of_view_value"]
    msgs = [plan_path(kit, header, plan.path), plan_markers(kit, header, plan, unknown_q),
            rgb_to_image(kit, header, annotated_image(plan, image, camera, unknown_q))]
    for msg in msgs:
        buf = io.BytesIO()
        msg.serialize(buf)
        again, buf2 = type(msg)(), io.BytesIO()
        again.deserialize(buf.getvalue())
        again.serialize(buf2)
        assert buf2.getvalue() == buf.getvalue()  # (float32 fields round, so compare the wire bytes)
    assert msgs[0].header.stamp.nsecs == 500_000_000 and len(msgs[1].markers) == 5
    assert len(msgs[1].markers[0].points) == 2 * 30 * 16 and msgs[2].encoding == "rgb8"
