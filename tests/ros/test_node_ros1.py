"""The ROS 1 node live: a real roscore, the node (``python -m canonnav.ros.node_ros1``), and a player that publishes
a recorded bag's messages with ``/clock``; the paths the node publishes equal the replay's for the same frames.

Needs Debian's ROS 1 (``.ci/run`` installs python3-rospy, python3-rosmaster, python3-roslaunch, rosout and the
message packages); skipped with the reason where it is missing.
"""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rosbags")
pytest.importorskip("canonnav.sim")  # sets MUJOCO_GL=egl before mujoco is imported
pytest.importorskip("mujoco")
if shutil.which("roscore") is None or not Path("/usr/lib/python3/dist-packages/rospy").is_dir():
    pytest.skip("ROS 1 is not installed (apt-get install python3-rospy python3-rosmaster python3-roslaunch rosout "
                "python3-sensor-msgs python3-nav-msgs python3-visualization-msgs python3-tf2-msgs; .ci/run does)",
                allow_module_level=True)

from canonnav.ros.adapter import AdapterConfig  # noqa: E402
from canonnav.ros.replay import replay  # noqa: E402
from canonnav.sim.camera import CameraConfig  # noqa: E402
from canonnav.sim.record import record_drive  # noqa: E402

pytestmark = pytest.mark.slow
HERE = Path(__file__).resolve().parent
PATH_TOPIC = "/canonnav_planner/path"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _master(env: dict[str, str]):
    sys.path.append("/usr/lib/python3/dist-packages")
    import rosgraph

    os.environ["ROS_MASTER_URI"] = env["ROS_MASTER_URI"]
    return rosgraph.Master("/canonnav_test", master_uri=env["ROS_MASTER_URI"])


@pytest.fixture()
def roscore(tmp_path):
    port = _free_port()
    env = {**os.environ, "ROS_MASTER_URI": f"http://127.0.0.1:{port}", "ROS_HOME": str(tmp_path / "ros"),
           "ROS_LOG_DIR": str(tmp_path / "log"), "ROS_IP": "127.0.0.1", "PYTHONUNBUFFERED": "1"}
    core = subprocess.Popen(["roscore", "-p", str(port)], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.STDOUT, start_new_session=True)
    master = _master(env)
    deadline = time.time() + 60
    while True:
        try:
            master.getPid()
            break
        except Exception:
            if time.time() > deadline or core.poll() is not None:
                os.killpg(core.pid, signal.SIGKILL)
                pytest.fail("roscore did not come up")
            time.sleep(0.2)
    master.setParam("/use_sim_time", True)
    yield env
    os.killpg(core.pid, signal.SIGINT)
    try:
        core.wait(20)
    except subprocess.TimeoutExpired:
        os.killpg(core.pid, signal.SIGKILL)


def test_the_live_node_publishes_the_replays_paths(roscore, tmp_path, default_planner):
    bag = tmp_path / "drive.bag"
    rec = record_drive(bag, CameraConfig(hfov_deg=90.0, pitch_deg=12.0, height_m=0.6, x_m=0.2), seconds=2.0,
                       fmt="ros1", resolution=(160, 120))
    node_log = open(tmp_path / "node.log", "w")  # noqa: SIM115 (closed below)
    node = subprocess.Popen([sys.executable, "-m", "canonnav.ros.node_ros1", "_seed:=0", "_rate_hz:=0.0",
                             "_threads:=1"], env=roscore, stdout=node_log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    try:
        out = tmp_path / "received.json"
        done = subprocess.run([sys.executable, str(HERE / "ros1_player.py"), str(bag), str(out), PATH_TOPIC],
                              env=roscore, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr + (tmp_path / "node.log").read_text()
        received = json.loads(out.read_text())
    finally:
        os.killpg(node.pid, signal.SIGINT)
        try:
            node.wait(20)
        except subprocess.TimeoutExpired:
            os.killpg(node.pid, signal.SIGKILL)
        node_log.close()
    assert not received["missing"], (tmp_path / "node.log").read_text()
    results = []
    replay(bag, default_planner, AdapterConfig(seed=0), {"goal": "/goal_pose"}, on_plan=results.append)
    assert [p["stamp"] for p in received["paths"]] == [r.stamp_ns for r in results] == rec.image_stamps
    for got, want in zip(received["paths"], results, strict=True):
        np.testing.assert_allclose(got["path"], want.plan.path, atol=1e-9)
    latency = np.median([p["latency_ms"] for p in received["paths"]])
    print(f"ROS 1 node: {len(results)} plans, image publication -> path received p50 {latency:.1f} ms "
          f"({[round(p['latency_ms']) for p in received['paths']]})")
