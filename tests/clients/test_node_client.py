"""The Node.js client (clients/node) plans what the Python runtime plans, under noise saved from Python.

Runs ``npm ci`` (onnxruntime-node's CPU binaries ship in the package; its CUDA download is skipped) and the
client's CLI on the examples. Without ``node`` and ``npm`` the test is skipped with that reason, never passed.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from canonnav.runtime import Camera, InputError
from canonnav.runtime.cli import read_image

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
CLIENT = ROOT / "clients" / "node"
EXAMPLES = ROOT / "examples"


@pytest.fixture(scope="module")
def node_client():
    node, npm = shutil.which("node"), shutil.which("npm")
    if node is None or npm is None:
        reason = f"node.js client test needs node and npm on PATH (node: {node}, npm: {npm}); .ci/run installs them"
        print(reason)
        pytest.skip(reason)
    env = {k: v for k, v in os.environ.items() if k != "ONNXRUNTIME_NODE_INSTALL"}  # plain npm ci: .npmrc skips it
    done = subprocess.run([npm, "ci", "--no-audit", "--no-fund"], cwd=CLIENT, env=env, capture_output=True,
                          text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    return node


@pytest.mark.parametrize("stem", ["outdoor_path", "low_wide_distorted", "rolled_fisheye", "folding_lens"])
def test_node_client_reproduces_the_python_plan(node_client, fused_default_dir, tmp_path, stem) -> None:
    """The three examples and the first through a plumb_bob lens that folds inside the image (warned in both)."""
    from canonnav.runtime.fused import FusedPlanner

    camera_file = EXAMPLES / f"{stem}.json"
    if stem == "folding_lens":
        stem, camera_file = "outdoor_path", tmp_path / "folding.json"
        meta = json.loads((EXAMPLES / f"{stem}.json").read_text())
        camera_file.write_text(json.dumps({**meta, "dist": [-0.28, 0.09, 0.0012, -0.0009, -0.015]}))
    meta = json.loads(camera_file.read_text())
    cam = Camera(meta["fx"], meta["fy"], meta["cx"], meta["cy"], meta["pitch_deg"], meta["height_m"], dist=meta["dist"],
                 roll_deg=meta.get("roll_deg", 0.0), camera_model=meta.get("camera_model", "pinhole"))
    fused = FusedPlanner.load(fused_default_dir, threads=1)
    noise = fused.sampler.draw_noise(np.random.default_rng(5), fused.num_candidates, fused.num_waypoints)
    np.save(tmp_path / "noise.npy", noise)
    ref = fused.plan(read_image(EXAMPLES / f"{stem}.png"), cam, meta["goal"], noise=noise)
    out = tmp_path / "plan.json"
    done = subprocess.run([node_client, str(CLIENT / "bin" / "plan.mjs"), "--model", str(fused_default_dir),
                           "--image", str(EXAMPLES / f"{stem}.png"), "--camera", str(camera_file),
                           "--noise", str(tmp_path / "noise.npy"), "--threads", "1", "--json", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    summary = json.loads(done.stdout)
    plan = json.loads(out.read_text())
    assert summary["selected"] == plan["selected"] == ref.selected
    assert np.abs(np.asarray(plan["path"]) - ref.path).max() <= 1e-4
    assert np.abs(np.asarray(plan["candidates"]) - ref.candidates).max() <= 1e-4
    assert np.abs(np.asarray(plan["scores"]["total"]) - ref.scores).max() <= 1e-4
    assert summary["model"] == fused.manifest.name
    assert abs(summary["view_fraction"] - ref.view_fraction) <= 1e-3 and summary["goal_in_view"] == ref.goal_in_view
    assert summary["view_warning"] == ref.view_warning
    assert ("folds back" in (ref.view_warning or "")) == (camera_file.name == "folding.json")
    if stem == "outdoor_path":  # a goal behind the robot: the same warning, in the same words
        behind = fused.plan(read_image(EXAMPLES / f"{stem}.png"), cam, (-3.0, 0.0), noise=noise, warn=False)
        done = subprocess.run([node_client, str(CLIENT / "bin" / "plan.mjs"), "--model", str(fused_default_dir),
                               "--image", str(EXAMPLES / f"{stem}.png"), "--camera", str(camera_file),
                               "--noise", str(tmp_path / "noise.npy"), "--goal", "-3", "0", "--threads", "1"],
                              capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        node_behind = json.loads(done.stdout)
        assert node_behind["goal_in_view"] is False and node_behind["view_warning"] == behind.view_warning


def test_node_client_refuses_a_bad_noise_file(node_client, fused_default_dir, tmp_path) -> None:
    np.save(tmp_path / "noise.npy", np.zeros((2, 3), np.float32))
    done = subprocess.run([node_client, str(CLIENT / "bin" / "plan.mjs"), "--model", str(fused_default_dir),
                           "--image", str(EXAMPLES / "outdoor_path.png"), "--camera",
                           str(EXAMPLES / "outdoor_path.json"), "--noise", str(tmp_path / "noise.npy")],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 2 and "noise must hold" in done.stderr


def test_node_client_refuses_a_fisheye_without_four_coefficients(node_client, fused_default_dir, tmp_path) -> None:
    meta = json.loads((EXAMPLES / "rolled_fisheye.json").read_text())
    camera = tmp_path / "camera.json"
    camera.write_text(json.dumps({**meta, "dist": [0.1, 0.0, 0.0, 0.0, 0.0]}))
    done = subprocess.run([node_client, str(CLIENT / "bin" / "plan.mjs"), "--model", str(fused_default_dir),
                           "--image", str(EXAMPLES / "rolled_fisheye.png"), "--camera", str(camera)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 2 and "exactly 4 coefficients" in done.stderr, done.stderr


@pytest.mark.parametrize("field, value", [("height_m", 80.0), ("height_m", 0.0), ("pitch_deg", 90.0),
                                          ("yaw_deg", 180.0), ("fx", 0.5), ("cx", 639.0), ("roll_deg", 50.0),
                                          ("x_m", 11.0)])
def test_node_client_refuses_what_the_python_runtime_refuses_in_its_words(node_client, fused_default_dir, tmp_path,
                                                                          field, value) -> None:
    """The Node client validates with the manifest's bounds and the Python runtime's messages (before the graph's
    own guard): a camera the Python runtime refuses is refused with the same words (up to how each prints the
    value)."""
    meta = json.loads((EXAMPLES / "outdoor_path.json").read_text())
    bad = {**meta, field: value}
    keys = ("fx", "fy", "cx", "cy", "pitch_deg", "height_m", "roll_deg", "yaw_deg", "x_m", "y_m")
    with pytest.raises(InputError) as python:
        Camera(**{k: bad.get(k, 0.0) for k in keys}, dist=bad["dist"], image_size=(640, 480))
    camera = tmp_path / "camera.json"
    camera.write_text(json.dumps(bad))
    done = subprocess.run([node_client, str(CLIENT / "bin" / "plan.mjs"), "--model", str(fused_default_dir),
                           "--image", str(EXAMPLES / "outdoor_path.png"), "--camera", str(camera)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 2, done.stdout
    words = str(python.value).split(", got")[0].split(" got ")[0]
    assert python.value.field == field and words in done.stderr, (str(python.value), done.stderr)


def test_node_client_help_lists_the_flags(node_client) -> None:
    done = subprocess.run([node_client, str(CLIENT / "bin" / "plan.mjs"), "--help"], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0 and "--noise" in done.stdout and "NOT NumPy's stream" in done.stdout
