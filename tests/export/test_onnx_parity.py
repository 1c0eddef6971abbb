"""ONNX (onnxruntime, fp32) vs torch eager for every graph and for a whole plan with injected noise.

The torch side is the UNMERGED network (LoRA adapters active), so the checks also cover the LoRA merge.
"""

from __future__ import annotations

import json
import warnings

import numpy as np
import onnxruntime as ort
import pytest

torch = pytest.importorskip("torch")

from canonnav.export.reference import torch_plan  # noqa: E402
from canonnav.runtime import Camera, Planner  # noqa: E402
from canonnav.runtime.geometry import goal_to_canonical  # noqa: E402

pytestmark = pytest.mark.slow

TOL = 1e-4


def _session(model_dir, name):
    return ort.InferenceSession(str(model_dir / f"{name}.onnx"), providers=["CPUExecutionProvider"])


def _max_err(a, b) -> float:
    return float(np.max(np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64))))


@pytest.fixture(scope="module")
def planner(tiny_export):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return Planner.load(tiny_export[1], threads=2, warmup=False)


@pytest.mark.parametrize("batch", [1, 3])
def test_encoder_parity(tiny_export, batch):
    net, model_dir = tiny_export
    cfg = net.cfg
    rng = np.random.default_rng(batch)
    image = rng.integers(0, 256, (batch, cfg.canonical_height, cfg.canonical_width, 3), dtype=np.uint8)
    goal = np.stack([rng.uniform(0, 60, batch), rng.uniform(-3, 3, batch)], -1).astype(np.float32)
    f_image, f_cond = _session(model_dir, "encoder").run(None, {"image": image, "goal": goal})
    with torch.no_grad():
        ref_image, ref_cond = net.encoder(torch.from_numpy(image), torch.from_numpy(goal))
    assert f_image.shape == (batch, cfg.image_channels, *cfg.feature_grid)
    assert _max_err(f_image, ref_image) <= TOL
    assert _max_err(f_cond, ref_cond) <= TOL
    assert np.std(f_image) > 1e-2  # not a degenerate (near-constant) network


@pytest.mark.parametrize("batch", [1, 5])
def test_sor_head_parity(tiny_export, batch):
    net, model_dir = tiny_export
    f_cond = np.random.default_rng(0).standard_normal((batch, net.cfg.cond_dim)).astype(np.float32)
    mean, std = _session(model_dir, "sor_head").run(None, {"f_cond": f_cond})
    with torch.no_grad():
        ref_mean, ref_std = net.sor_head(torch.from_numpy(f_cond))
    assert _max_err(mean, ref_mean) <= TOL and _max_err(std, ref_std) <= TOL
    assert np.all(std > 0)


@pytest.mark.parametrize("batch", [1, 2, 30])
def test_denoiser_parity(tiny_export, batch):
    net, model_dir = tiny_export
    rng = np.random.default_rng(batch)
    sample = rng.standard_normal((batch, net.cfg.num_waypoints, 2)).astype(np.float32)
    step = rng.integers(0, net.cfg.num_diffusion_steps, batch).astype(np.int64)
    f_cond = rng.standard_normal((batch, net.cfg.cond_dim)).astype(np.float32)
    (eps,) = _session(model_dir, "denoiser").run(None, {"sample": sample, "step": step, "f_cond": f_cond})
    with torch.no_grad():
        ref = net.denoiser(torch.from_numpy(sample), torch.from_numpy(step), torch.from_numpy(f_cond))
    assert eps.shape == (batch, net.cfg.num_waypoints, 2)
    assert _max_err(eps, ref) <= TOL


@pytest.mark.parametrize("batch", [1, 30])
def test_traversability_parity(tiny_export, batch):
    net, model_dir = tiny_export
    cfg = net.cfg
    rng = np.random.default_rng(batch)
    x = rng.uniform(-2, 30, (batch, cfg.num_waypoints))  # includes points behind the camera and too close
    y = rng.uniform(-15, 15, (batch, cfg.num_waypoints))
    waypoints = np.stack([x, y], -1).astype(np.float32)
    f_image = rng.standard_normal((1, cfg.image_channels, *cfg.feature_grid)).astype(np.float32)
    (q,) = _session(model_dir, "traversability").run(None, {"waypoints": waypoints, "f_image": f_image})
    with torch.no_grad():
        ref = net.traversability(torch.from_numpy(waypoints), torch.from_numpy(f_image))
    assert _max_err(q, ref) <= TOL
    assert np.any(q == cfg.trav_out_of_view) and np.any(q != cfg.trav_out_of_view)


def _plan_with_reference(planner, net, image):
    """The runtime's plan and the torch reference's under the same injected noise, and the camera."""
    camera = Camera(520.0, 515.0, 318.0, 245.0, pitch_deg=12.0, height_m=0.55)
    goal = np.array([6.0, 1.5])
    noise = np.random.default_rng(7).standard_normal(
        (planner.sampler.num_steps, planner.num_candidates, planner.num_waypoints, 2)).astype(np.float32)
    plan = planner.plan(image, camera, goal, noise=noise)
    return plan, torch_plan(net, plan.canonical_image, goal_to_canonical(goal, camera.height_m), noise), camera, noise


def test_whole_plan_parity_with_injected_noise(tiny_export, planner, example_image):
    net, _ = tiny_export
    plan, ref, camera, noise = _plan_with_reference(planner, net, example_image)
    goal = plan.goal
    assert _max_err(plan.candidates / camera.height_m, ref.waypoints) <= 10 * TOL  # 10 chained steps
    assert _max_err(plan.traversability, ref.q) <= TOL
    assert _max_err(plan.sor_mean / camera.height_m, ref.sor_mean[0]) <= TOL
    # the same noise gives the same plan twice; another seed gives another plan
    again = planner.plan(example_image, camera, goal, noise=noise)
    assert np.array_equal(again.candidates, plan.candidates)
    other = planner.plan(example_image, camera, goal, seed=3)
    assert not np.allclose(other.candidates, plan.candidates)


def test_manifest_describes_graphs(tiny_export):
    net, model_dir = tiny_export
    manifest = json.loads((model_dir / "manifest.json").read_text())
    assert manifest["opset"] == 18 and manifest["trained"] is False
    for name, entry in manifest["graphs"].items():
        sess = _session(model_dir, name)
        assert [i["name"] for i in entry["inputs"]] == [i.name for i in sess.get_inputs()]
        assert [o["name"] for o in entry["outputs"]] == [o.name for o in sess.get_outputs()]
    den = manifest["graphs"]["denoiser"]["inputs"]
    assert den[0]["shape"][0] == "batch" and den[1]["dtype"] == "int64"
    assert manifest["graphs"]["encoder"]["inputs"][0]["dtype"] == "uint8"
    assert len(manifest["diffusion"]["sampler"]) == net.cfg.num_diffusion_steps
    scale = manifest["trajectory_normalization"]["scale"][0]
    assert scale == pytest.approx(net.cfg.trajectory_scale)


def test_whole_plan_parity_of_an_increments_model(tmp_path, example_image):
    """A data-fitted increments normalization goes through the manifest into the runtime's sampler output
    exactly as the torch reference maps it (cumulative sum of scaled steps)."""
    from canonnav.export.config import get_config
    from canonnav.export.model_dir import build_network, export_model_dir

    cfg = get_config("tiny", trajectory_representation="increments", diffusion_center=(0.55, 0.0),
                     diffusion_scale=(0.3, 0.5))
    net = build_network(cfg, seed=2)
    export_model_dir(net, tmp_path, name="test-increments", trained=False)
    manifest = json.loads((tmp_path / "manifest.json").read_text())["trajectory_normalization"]
    assert manifest["representation"] == "increments" and manifest["scale"] == [0.3, 0.5]
    assert manifest["min_camera_height_m"] == pytest.approx(0.33 / 0.85, abs=1e-4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        planner = Planner.load(tmp_path, threads=2, warmup=False)
    plan, ref, camera, _ = _plan_with_reference(planner, net, example_image)
    assert _max_err(plan.candidates / camera.height_m, ref.waypoints) <= 10 * TOL
    assert _max_err(plan.traversability, ref.q) <= TOL
    steps = np.diff(plan.candidates / camera.height_m, axis=1, prepend=0.0)
    assert np.all(np.abs(steps - [0.55, 0.0]) <= np.array([0.3, 0.5]) + 1e-5)  # every step within the clip
