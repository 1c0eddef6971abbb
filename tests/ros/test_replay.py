"""A simulated drive recorded as a robot's bag (``canonnav sim record``), replayed (``canonnav replay``): the mount from
the bag's TF is the simulator's camera, the replay's plans are ``Planner.plan`` on the same frames with the
ground-truth cameras, goals and previous paths, all three bag formats go in and out, and a bag that lacks
CameraInfo or TF gets one error naming what is missing."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")
pytest.importorskip("canonnav.sim")  # sets MUJOCO_GL=egl before mujoco is imported
pytest.importorskip("mujoco")

from canonnav.ros.adapter import AdapterConfig  # noqa: E402
from canonnav.ros.bag import bag_format, open_bag  # noqa: E402
from canonnav.ros.camera_info import lens_from_camera_info  # noqa: E402
from canonnav.ros.replay import replay  # noqa: E402
from canonnav.ros.transforms import TransformBuffer, mount_from_transform  # noqa: E402
from canonnav.runtime import path_to_current_frame  # noqa: E402
from canonnav.sim.camera import CameraConfig  # noqa: E402
from canonnav.sim.record import FRAMES, record_drive  # noqa: E402

CAMERA = CameraConfig(hfov_deg=90.0, pitch_deg=14.0, height_m=0.62, roll_deg=3.0, yaw_deg=-5.0, x_m=0.25, y_m=0.04)
FISHEYE = CameraConfig(hfov_deg=150.0, pitch_deg=20.0, height_m=0.5, camera_model="fisheye",
                       dist=(0.02, -0.01, 0.003, -0.001))


@pytest.fixture(scope="module")
def bags(tmp_path_factory):
    """One short drive per format (the ros1 one with JPEG frames), 160x120, 2 images per second."""
    root = tmp_path_factory.mktemp("bags")
    out = {}
    for fmt, camera, compressed in (("mcap", CAMERA, False), ("sqlite3", FISHEYE, False), ("ros1", CAMERA, True)):
        path = root / (f"drive_{fmt}.bag" if fmt == "ros1" else f"drive_{fmt}")
        rec = record_drive(path, camera, seconds=2.0, fmt=fmt, compressed=compressed, resolution=(160, 120))
        out[fmt] = (path, rec)
    return out


def _tf_of(bag: Path) -> TransformBuffer:
    tf = TransformBuffer(cache_s=math.inf)
    with open_bag(bag) as reader:
        conns = [c for c in reader.connections if c.topic in ("/tf", "/tf_static")]
        for conn, _, raw in reader.messages(connections=conns):
            for t in reader.deserialize(raw, conn.msgtype).transforms:
                r, p = t.transform.rotation, t.transform.translation
                from canonnav.ros.kit import stamp_ns
                from canonnav.ros.transforms import Transform

                tf.set_transform(t.header.frame_id, t.child_frame_id, stamp_ns(t.header.stamp),
                                 Transform.from_quaternion((r.x, r.y, r.z, r.w), (p.x, p.y, p.z)),
                                 conn.topic == "/tf_static")
    return tf


@pytest.mark.parametrize("fmt", ["mcap", "sqlite3", "ros1"])
def test_the_mount_from_the_bags_tf_is_the_simulators_camera(bags, fmt):
    path, rec = bags[fmt]
    assert bag_format(path) == fmt
    mount = mount_from_transform(_tf_of(path).lookup(FRAMES["footprint"], FRAMES["optical"], rec.image_stamps[0]))
    cam = rec.camera
    for name in ("pitch_deg", "roll_deg", "yaw_deg"):
        assert getattr(mount, name) == pytest.approx(getattr(cam, name), abs=1e-6), name
    for name in ("height_m", "x_m", "y_m"):
        assert getattr(mount, name) == pytest.approx(getattr(cam, name), abs=1e-9), name
    with open_bag(path) as reader:
        conn = next(c for c in reader.connections if c.msgtype == "sensor_msgs/msg/CameraInfo")
        lens = lens_from_camera_info(reader.deserialize(next(reader.messages(connections=[conn]))[2], conn.msgtype))
    assert (lens["fx"], lens["fy"], lens["cx"], lens["cy"]) == (cam.fx, cam.fy, cam.cx, cam.cy)
    assert (lens["camera_model"], lens["image_size"]) == (cam.camera_model, cam.image_size)


def _expected_plans(planner, rec, frames):
    """Planner.plan on the decoded frames with the ground truth: the simulator's camera, the goal and the previous
    path moved by the true poses, the replay's seeds (seed + k)."""
    out, last = [], None
    for k, (stamp, image) in enumerate(frames):
        i = rec.image_stamps.index(stamp)
        x, y, yaw = rec.image_poses[i]
        c, s = math.cos(yaw), math.sin(yaw)
        gx, gy = rec.goal_odom[0] - x, rec.goal_odom[1] - y
        goal = (c * gx + s * gy, -s * gx + c * gy)
        previous = None
        if last is not None:
            (px, py, pyaw), path = last
            cp, sp = math.cos(pyaw), math.sin(pyaw)
            dx, dy = cp * (x - px) + sp * (y - py), -sp * (x - px) + cp * (y - py)
            previous = path_to_current_frame(path, dx, dy, yaw - pyaw)
        plan = planner.plan(image, rec.camera, goal, previous_path=previous, seed=k, warn=False)
        out.append(plan)
        last = ((x, y, yaw), plan.path)
    return out


@pytest.mark.parametrize("fmt", ["mcap", "sqlite3", "ros1"])
def test_the_replays_plans_are_planner_plan_on_the_same_frames(bags, fmt, default_planner, tmp_path):
    path, rec = bags[fmt]
    results = []
    out = tmp_path / ("out.bag" if fmt == "ros1" else "out")
    summary = replay(path, default_planner, AdapterConfig(seed=0), {"goal": "/goal_pose"}, out=out, fmt=fmt,
                     video=tmp_path / "plans.mp4", on_plan=results.append)
    assert summary.plans == summary.frames == len(rec.image_stamps) and not summary.skipped
    expected = _expected_plans(default_planner, rec, [(r.stamp_ns, r.image) for r in results])
    for got, want in zip(results, expected, strict=True):
        assert got.camera.image_size == rec.camera.image_size
        np.testing.assert_allclose(got.plan.goal, want.goal, atol=1e-9)
        np.testing.assert_allclose(got.plan.candidates, want.candidates, atol=1e-4)
        assert got.plan.selected == want.selected
    if fmt != "ros1":  # the rgb8 frames are the rendered ones (the ros1 bag's are JPEG)
        np.testing.assert_array_equal(results[0].image, rec.images[0])
    # the output bag: the input's TF and the three plan topics, one message per plan
    assert bag_format(out) == fmt
    with open_bag(out) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        conn = next(c for c in reader.connections if c.topic == "/canonnav/path")
        first = reader.deserialize(next(reader.messages(connections=[conn]))[2], conn.msgtype)
    assert counts["/canonnav/path"] == counts["/canonnav/markers"] == counts["/canonnav/image"] == summary.plans
    assert counts["/tf_static"] == 1 and counts["/tf"] > summary.plans
    assert first.header.frame_id == "base_footprint" and len(first.poses) == 17
    np.testing.assert_allclose([(p.pose.position.x, p.pose.position.y) for p in first.poses[1:]], results[0].plan.path)
    assert (tmp_path / "plans.mp4").stat().st_size > 10_000


def _copy_without(src: Path, dst: Path, drop: str) -> None:
    """The bag ``src`` (ROS 2) with topic ``drop`` left out, messages copied raw."""
    from rosbags.rosbag2 import Reader, StoragePlugin, Writer

    with Reader(src) as reader, Writer(dst, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        conns = {}
        for conn in reader.connections:
            if conn.topic != drop:
                conns[conn.id] = writer.add_connection(conn.topic, conn.msgtype, msgdef=conn.msgdef.data,
                                                       rihs01=conn.digest,
                                                       offered_qos_profiles=conn.ext.offered_qos_profiles)
        for conn, t, raw in reader.messages():
            if conn.id in conns:
                writer.write(conns[conn.id], t, raw)


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "canonnav.cli", "replay", *args, "--no-progress"],
                          capture_output=True, text=True, timeout=300)


@pytest.mark.parametrize("drop, says", [("/camera/color/camera_info", "CameraInfo"), ("/tf_static", "camera mount")])
def test_a_bag_without_camera_info_or_tf_gets_one_clear_error(bags, tmp_path, drop, says):
    src, rec = bags["mcap"]
    bag = tmp_path / "bag"
    _copy_without(src, bag, drop)
    done = _cli(str(bag), "--goal", "5,0")
    assert done.returncode == 2, done.stderr
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("canonnav: error: no plan"), done.stderr
    assert says in lines[0] and "--camera FILE" in lines[0], lines[0]
    # ... and how to pass it by hand works: the camera file instead of CameraInfo and TF
    cam = rec.camera
    camera_file = tmp_path / "camera.json"
    camera_file.write_text(json.dumps({"fx": cam.fx, "fy": cam.fy, "cx": cam.cx, "cy": cam.cy,
                                       "pitch_deg": cam.pitch_deg,
                                       "height_m": cam.height_m, "roll_deg": cam.roll_deg, "yaw_deg": cam.yaw_deg,
                                       "x_m": cam.x_m, "y_m": cam.y_m}))
    done = _cli(str(bag), "--goal", "5,0", "--camera", str(camera_file), "--json", "-")
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    assert summary["plans"] == len(rec.image_stamps) and summary["skipped"] == {}


def test_ambiguous_topics_and_a_missing_goal_are_named(bags):
    from canonnav.ros.replay import find_topics
    from canonnav.runtime import CliError

    class Conn:
        def __init__(self, topic, msgtype):
            self.topic, self.msgtype = topic, msgtype

    conns = [Conn("/cam/color/image_raw", "sensor_msgs/msg/Image"),
             Conn("/cam/depth/image_raw", "sensor_msgs/msg/Image"),
             Conn("/cam/color/camera_info", "sensor_msgs/msg/CameraInfo"),
             Conn("/cam/depth/camera_info", "sensor_msgs/msg/CameraInfo")]
    with pytest.raises(CliError, match="several image topics .*--image-topic"):
        find_topics(conns)
    topics = find_topics(conns, image="/cam/color/image_raw")
    assert topics.camera_info == "/cam/color/camera_info"  # beside the image topic
    done = _cli(str(bags["mcap"][0]))
    assert done.returncode == 2 and "--goal" in done.stderr
