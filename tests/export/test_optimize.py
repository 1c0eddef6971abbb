"""The fused sampler graph and ``canonnav optimize``: same plans as the per-step loop in fp32, INT8 recorded
and gated, the U-Net rebuilt from a model directory alone."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from canonnav.export.config import get_config  # noqa: E402
from canonnav.export.gate import GateThresholds, compare_planners, example_scenes, passes  # noqa: E402

FEW_SEEDS = GateThresholds(seeds=1)  # the gate's arithmetic is tests/export/test_gate.py's; here: its wiring
from canonnav.export.model_dir import build_network, export_model_dir  # noqa: E402
from canonnav.export.recover import unet_from_onnx  # noqa: E402
from canonnav.export.sampler_graph import UnrolledSampler  # noqa: E402
from canonnav.export.schedule import diffusion_schedule  # noqa: E402
from canonnav.runtime import ModelError, Planner  # noqa: E402
from canonnav.runtime.sampler import DiffusionSampler  # noqa: E402

# Three steps and narrow channels keep the unrolled trace short; the arithmetic is the one of ten steps.
SMALL = {"num_diffusion_steps": 3, "unet_channels": (16, 32, 64), "step_embed_dim": 16}


@pytest.fixture(scope="module")
def small_model(tmp_path_factory):
    from tests.conftest import perturb

    net = build_network(get_config("tiny", **SMALL), seed=3)
    perturb(net)
    with torch.no_grad():  # GroupNorm affines off their (1, 0) init, so the rebuild must really find them
        for name, p in net.denoiser.named_parameters():
            if ".1.weight" in name or ".1.bias" in name:
                p.add_(0.2 * torch.randn_like(p))
    out = tmp_path_factory.mktemp("small")
    export_model_dir(net, out, name="small", trained=False)
    return net, out


@pytest.mark.slow
def test_unrolled_sampler_is_the_runtime_loop(small_model):
    """UnrolledSampler (FiLM once per plan, one row broadcast) == the numpy sampler over B-row U-Net calls."""
    net, out = small_model
    cfg = net.cfg
    schedule = diffusion_schedule(cfg.num_diffusion_steps, cfg.beta_schedule, cfg.clip_sample_range)
    rng = np.random.default_rng(0)
    f = rng.standard_normal((1, cfg.cond_dim), dtype=np.float32)
    noise = rng.standard_normal((cfg.num_diffusion_steps, 5, cfg.num_waypoints, 2), dtype=np.float32)
    with torch.no_grad():
        fused = UnrolledSampler(net.denoiser, schedule)(torch.from_numpy(f), torch.from_numpy(noise)).numpy()

        def denoise(x, step):
            b = x.shape[0]
            return net.denoiser(torch.from_numpy(x), torch.from_numpy(step), torch.from_numpy(f).expand(b, -1)).numpy()

        loop = DiffusionSampler.from_schedule(schedule).sample(denoise, noise)
    # float32 through 10 steps, summed in another order (one FiLM row broadcast vs B rows): on an AMD EPYC
    # the two differ by up to 1.5e-5 (1e-6 on the Intel Xeon this was first run on); a wrong FiLM or schedule
    # is off by > 1e-2
    np.testing.assert_allclose(fused, loop, atol=1e-4)


@pytest.mark.slow
def test_unet_rebuilt_from_onnx_matches_the_network(small_model):
    net, out = small_model
    unet = unet_from_onnx(out / "denoiser.onnx", net.cfg)
    for key, value in net.denoiser.state_dict().items():
        torch.testing.assert_close(unet.state_dict()[key], value, msg=key)
    with pytest.raises(ValueError, match="do not fit"):
        unet_from_onnx(out / "denoiser.onnx", get_config("tiny"))


@pytest.fixture(scope="module")
def optimized(small_model, tmp_path_factory):
    from canonnav.export.optimize import optimize

    _, src = small_model
    scenes = example_scenes()
    root = tmp_path_factory.mktemp("fast")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fp32 = optimize(src, root / "fp32", "fp32", [], scenes, thresholds=FEW_SEEDS)
        int8 = optimize(src, root / "int8", "int8", scenes, scenes, sampler_onnx=fp32.directory / "sampler.onnx",
                        thresholds=FEW_SEEDS)
    return src, fp32, int8


@pytest.mark.slow
def test_fused_fp32_plans_like_the_loop(optimized, example_image):
    src, fp32, _ = optimized
    assert set(fp32.graphs) == {"encoder", "sor_head", "denoiser", "traversability", "sampler"}
    gate = fp32.accuracy_gate
    assert fp32.precision == {} and gate["version"] == 2 and gate["tier1"]["same_candidate"]["all"] == 1.0
    assert gate["tier1"]["set_distance_m"]["matched"] < 1e-4  # float32 reassociation, metres
    assert gate["tier1"]["set_ratio"]["matched"] < 1e-3 and gate["passed"] is True
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        loop, graph = Planner.load(src, warmup=False), Planner.load(fp32.directory, warmup=False)
    assert loop.sampler_mode == "loop" and graph.sampler_mode == "graph" and "denoiser" not in graph.sessions
    scene = example_scenes()[0]
    a = loop.plan(scene.image, scene.camera, scene.goal, seed=4)
    b = graph.plan(scene.image, scene.camera, scene.goal, seed=4)
    np.testing.assert_allclose(a.candidates, b.candidates, atol=1e-3)
    assert "denoise_all" in b.timings_ms and "denoise_0" not in b.timings_ms
    with pytest.raises(ModelError, match="no sampler graph"):
        Planner.load(src, warmup=False, sampler="graph")


@pytest.mark.slow
def test_int8_is_recorded_and_its_gate_figures_kept(optimized):
    src, _, int8 = optimized
    assert int8.precision == {"sampler": "int8-qdq", "encoder": "int8-dynamic"}
    q = int8.quantization["sampler"]
    assert q["format"] == "QDQ" and q["calibration_feeds"] == len(example_scenes())
    assert len(q["calibration_sha256"]) == 64
    gate = int8.accuracy_gate
    assert gate["gated"] is False and gate["scenes"] and gate["version"] == 2  # random weights: reported only
    assert 0.0 < gate["tier1"]["set_distance_m"]["matched"]  # int8 does move the candidates
    assert gate["thresholds"]["max_set_ratio"] == 0.2 and isinstance(gate["passed"], bool)
    summary = int8.summary()
    assert summary["precision"]["sampler"] == "int8-qdq" and summary["precision"]["denoiser"] == "fp32"
    on_disk = json.loads((int8.directory / "manifest.json").read_text())
    assert on_disk["precision"] == int8.precision and on_disk["provenance"]["optimized_from"]["name"] == "small"


def test_a_planner_against_itself_passes_with_ratio_zero(default_planner):
    figures = compare_planners(default_planner, default_planner, example_scenes(), FEW_SEEDS)
    assert figures["set_ratio"] == {"matched": 0.0, "chamfer": 0.0} and figures["same_candidate"]["all"] == 1.0
    assert figures["seed_set_distance_m"]["chamfer"] > 0.01  # another seed does move the candidates
    assert passes(figures) == (True, [])


def test_trained_model_failing_the_gate_is_not_written(tmp_path, monkeypatch):
    """A trained model whose fast mode fails the gate: exit with the reasons, nothing left in --out."""
    from canonnav.export import optimize as opt
    from canonnav.models import default_model_dir
    from canonnav.runtime import CliError

    failing = {"version": 2, "passed": False, "reasons": ["matched set distance 0.90 of a new seed's > 0.2"],
               "gated": True}
    monkeypatch.setattr(opt, "gate_figures", lambda *a, **k: dict(failing))
    monkeypatch.setattr(opt, "build_fast_dir", lambda src, out, *a, **k: out.mkdir(parents=True) or src)
    with pytest.raises(CliError, match="fails the accuracy gate.*0.90 of a new seed"):
        opt.optimize(default_model_dir(), tmp_path / "fast", "int8", [], example_scenes())
    assert not (tmp_path / "fast").exists()


def _quantized_convs(path) -> list[bool]:
    """Per Conv node in graph order: whether its weight arrives through a DequantizeLinear (int8 QDQ)."""
    import onnx

    graph = onnx.load(str(path)).graph
    dequantized = {out for n in graph.node if n.op_type == "DequantizeLinear" for out in n.output}
    return [n.input[1] in dequantized for n in graph.node if n.op_type == "Conv"]


@pytest.mark.slow
def test_int8_with_the_last_step_kept_fp32(optimized, tmp_path):
    """--fp32-steps 1: the convolutions of the last reverse step (timestep 0) stay fp32, every other step's are
    int8; the manifest names the kept step; the mode loads and plans; bad counts are refused naming the flag."""
    from canonnav.export.optimize import build_fast_dir
    from canonnav.runtime import CliError
    from canonnav.runtime.manifest import load_manifest

    src_dir, fp32, int8 = optimized
    src = load_manifest(src_dir)
    scenes = example_scenes()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        mixed = build_fast_dir(src, tmp_path / "mixed", "int8", scenes, fp32_steps=1,
                               sampler_onnx=fp32.graph_path("sampler"))
    steps = SMALL["num_diffusion_steps"]
    flags = _quantized_convs(mixed.graph_path("sampler"))
    per = len(flags) // steps
    assert flags[:-per] == [True] * (len(flags) - per) and flags[-per:] == [False] * per
    assert all(_quantized_convs(int8.graph_path("sampler")))
    q = mixed.quantization["sampler"]
    assert q["fp32_steps"] == [steps - 1] and q["fp32_timesteps"] == [0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        planner = Planner.load(mixed.directory, warmup=False)
    plan = planner.plan(scenes[0].image, scenes[0].camera, scenes[0].goal, seed=1)
    assert plan.candidates.shape == (30, 16, 2) and np.isfinite(plan.candidates).all()
    for bad, precision in ((steps, "int8"), (-1, "int8"), (1, "int8-encoder")):
        with pytest.raises(CliError, match="--fp32-steps"):
            build_fast_dir(src, tmp_path / f"bad{bad}{precision}", precision, scenes, fp32_steps=bad)
