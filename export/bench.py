"""``canonnav-export bench``: every execution mode of one network, side by side in one run.

For a config (``paper`` or ``tiny``, random init) or a model directory (``--model``, e.g. the trained
default): the same plan (the example scene, the same injected noise) in

- torch eager fp32 and torch eager bf16 autocast (a Python sampling loop, Conv1d denoiser);
- onnxruntime fp32, four graphs with the per-step denoiser loop (the reference of the accuracy gate);
- onnxruntime fp32 with the fused ``sampler`` graph; int8-encoder; int8 (``canonnav optimize`` modes); ddimK, the
  fp32 four graphs with the DDIM scheduler at K steps (``--modes ddim5``).

Per mode: plan p50 / p90, encoder, denoise (all steps and per step), ratio to torch eager fp32, achieved
GFLOP/s (FLOPs counted on the torch modules) and the fraction of this machine's GEMM peak measured in the
same run (fp32, bf16, int8); for the onnxruntime fast modes gate v2's tier-1 figures against the fp32 loop
and ``passed`` (``gate``; null for random weights, which cannot judge precision). ``--json OUT`` writes the
same.
"""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from canonnav.runtime import CliError
from canonnav.runtime.bench import cpu_info
from canonnav.runtime.canonicalize import prepare_input
from canonnav.runtime.geometry import goal_to_canonical

from .config import CONFIG_NAMES, ModelConfig, get_config
from .gate import gate_scenes
from .model_dir import build_network, export_model_dir
from .optimize import build_fast_dir
from .reference import torch_plan
from .unet import ConditionalUnet1D

__all__ = ["bench", "build_parser", "main", "run"]

FAST_MODES = ("fp32", "int8-encoder", "int8")
SCHEDULER_MODES = ("ddim5", "ddim4", "ddim3")
"""The DDIM scheduler at K steps on the fp32 four graphs (``Planner(scheduler="ddim", steps=K)``)."""


def _stats(samples: list[float]) -> dict[str, float]:
    return {"p50": statistics.median(samples), "p90": float(np.percentile(samples, 90))}


def _planner_mode(planner, scene, runs: int) -> dict[str, Any]:
    noise = planner.sampler.draw_noise(np.random.default_rng(0), planner.num_candidates, planner.num_waypoints)
    for _ in range(2):
        planner.plan(scene.image, scene.camera, scene.goal, noise=noise, warn=False)
    rows: dict[str, list[float]] = {}
    for _ in range(runs):
        t = planner.plan(scene.image, scene.camera, scene.goal, noise=noise, warn=False).timings_ms
        t = {**t, "denoise_all": t.get("denoise_all", sum(v for k, v in t.items() if k.startswith("denoise_")))}
        for k, v in t.items():
            rows.setdefault(k, []).append(v)
    return {"total": _stats(rows["total"]), "encoder": statistics.median(rows["encoder"]),
            "denoise": statistics.median(rows["denoise_all"])}


def _torch_mode(net, planner, scene, runs: int, bf16: bool) -> dict[str, Any]:
    canon, _, h = prepare_input(scene.image, scene.camera, planner.canonical, planner.canonicalizes)
    goal = goal_to_canonical(np.asarray(scene.goal), h)
    noise = planner.sampler.draw_noise(np.random.default_rng(0), planner.num_candidates, planner.num_waypoints)
    ctx = torch.autocast("cpu", dtype=torch.bfloat16) if bf16 else torch.autocast("cpu", enabled=False)
    rows: dict[str, list[float]] = {}
    with ctx:
        for i in range(runs + 2):
            t = torch_plan(net, canon, goal, noise).timings_ms
            for k, v in t.items():
                if i >= 2:
                    rows.setdefault(k, []).append(v)
    return {"total": _stats(rows["total"]), "encoder": statistics.median(rows["encoder"]),
            "denoise": statistics.median(rows["denoise_all"])}


@torch.no_grad()
def plan_flops(net, cfg: ModelConfig) -> dict[str, float]:
    """FLOPs of one plan, counted by torch on the modules: encoder pass, T denoiser passes at batch B."""
    image = torch.zeros(1, cfg.canonical_height, cfg.canonical_width, 3, dtype=torch.uint8)
    with FlopCounterMode(display=False) as enc:
        net.encoder(image, torch.tensor([[8.0, 0.1]]))
    b, n = cfg.num_candidates, cfg.num_waypoints
    with FlopCounterMode(display=False) as den:
        net.denoiser(torch.randn(b, n, 2), torch.full((b,), 5), torch.randn(b, cfg.cond_dim))
    return {"encoder": float(enc.get_total_flops()), "denoise": float(den.get_total_flops()) * cfg.num_diffusion_steps}


def _session_rate(path: Path, threads: int, x: np.ndarray, flops: float, runs: int) -> float:
    """GFLOP/s of the one-MatMul graph at ``path`` on onnxruntime's CPU provider at ``threads``."""
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
    for _ in range(2):
        sess.run(None, {"x": x})
    t = time.perf_counter()
    for _ in range(runs):
        sess.run(None, {"x": x})
    return flops * runs / (time.perf_counter() - t) / 1e9


def gemm_peaks(threads: int, size: int = 2048, runs: int = 5) -> dict[str, float]:
    """This machine's GEMM rate in GFLOP/s (GOP/s for int8) at ``threads``, measured with the kernels the modes
    run: ``fp32`` onnxruntime's fp32 MatMul (the runtime's kernel, and the fp32 ceiling the bench compares
    against), ``int8`` its dynamically quantized MatMul (the INT8 modes' kernel), ``bf16`` torch's bf16 matmul
    (AMX or AVX-512 BF16 where present: torch's own modes), and ``torch_fp32`` for the torch eager rows (a BLAS
    that this machine's settings slow, e.g. ``OPENBLAS_CORETYPE``, shows here, not in ``fp32``)."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper
    from onnxruntime.quantization import QuantType, quantize_dynamic

    out, flops = {}, 2.0 * size**3
    for name, dtype in (("torch_fp32", torch.float32), ("bf16", torch.bfloat16)):
        n = size
        probe = torch.randn(512, 512, dtype=dtype)
        probe @ probe  # warm: the timed one below decides
        t = time.perf_counter()
        probe @ probe
        if 2.0 * 512**3 / (time.perf_counter() - t) < 20e9:  # emulated (no bf16 units): a 2048 GEMM takes minutes
            n = 512
        a, b = torch.randn(n, n, dtype=dtype), torch.randn(n, n, dtype=dtype)
        for _ in range(2):
            a @ b
        t = time.perf_counter()
        for _ in range(runs):
            a @ b
        out[name] = 2.0 * n**3 * runs / (time.perf_counter() - t) / 1e9
    w = numpy_helper.from_array(np.random.randn(size, size).astype(np.float32), "w")
    graph = helper.make_graph([helper.make_node("MatMul", ["x", "w"], ["y"])], "g",
                              [helper.make_tensor_value_info("x", TensorProto.FLOAT, [size, size])],
                              [helper.make_tensor_value_info("y", TensorProto.FLOAT, [size, size])], [w])
    x = np.random.randn(size, size).astype(np.float32)
    with tempfile.TemporaryDirectory() as tmp:
        fp32, int8 = Path(tmp) / "m.onnx", Path(tmp) / "q.onnx"
        onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 18)]), fp32)
        quantize_dynamic(fp32, int8, weight_type=QuantType.QInt8)
        out["fp32"] = _session_rate(fp32, threads, x, flops, runs)
        out["int8"] = _session_rate(int8, threads, x, flops, runs)
    return out


def bench(config: str, runs: int, threads: int, model: Path | None = None, modes: tuple[str, ...] = FAST_MODES,
          gate: Path | None = None, calibration: Path | None = None, keep: Path | None = None) -> dict[str, Any]:
    """Every mode's figures (see the module docstring) as one dict."""
    from canonnav.runtime import Planner
    from canonnav.runtime.manifest import load_manifest

    from .onnx_export import export_graph, sampler_spec
    from .optimize import gate_figures
    from .recover import unet_from_onnx

    torch.set_num_threads(threads)
    tmp_ctx = tempfile.TemporaryDirectory()
    root = Path(keep) if keep else Path(tmp_ctx.name)
    root.mkdir(parents=True, exist_ok=True)
    net = None
    if model is None:
        net = build_network(get_config(config), seed=0)
        model = root / "reference"
        if not (model / "manifest.json").is_file():  # --keep: reuse an earlier run's export
            export_model_dir(net, model, name=f"bench-{config}", trained=False)
    src = load_manifest(model)
    cfg = ModelConfig.from_dict(src.network)
    unet = unet_from_onnx(src.graph_path("denoiser"), cfg)
    twin = _eager_twin(cfg, unet, net)
    if not (root / "sampler.onnx").is_file() or keep is None:
        export_graph(sampler_spec(unet, src.diffusion, cfg.cond_dim, src.num_waypoints), root / "sampler.onnx")
    scenes = gate_scenes(gate)
    if not scenes:
        raise CliError("no scenes to time and gate: run from a clone (its examples/) or pass --gate DATA")
    scene = scenes[0]
    calib = gate_scenes(calibration, 32, examples=False) if calibration else scenes[:8]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reference = Planner(src, threads=threads, sampler="loop")
        reference_plans: dict = {}  # the fp32 plans of the gate, shared by every mode
        flops = plan_flops(twin, cfg)
        result: dict[str, Any] = {
            "config": cfg.name, "model": src.name, "trained": src.trained, "threads": threads, "runs": runs,
            "steps": cfg.num_diffusion_steps, "gflop_per_plan": {k: v / 1e9 for k, v in flops.items()},
            "peak_gflops": gemm_peaks(threads), "cpu": cpu_info(), "gate_scenes": len(scenes), "modes": {},
        }
        result["modes"]["torch eager fp32"] = _torch_mode(twin, reference, scene, runs, bf16=False)
        result["modes"]["torch eager bf16 autocast"] = _torch_mode(twin, reference, scene, runs, bf16=True)
        result["modes"]["onnxruntime fp32 (4 graphs, step loop)"] = _planner_mode(reference, scene, runs)
        for mode in modes:
            if mode in SCHEDULER_MODES:
                fast, name = src, f"onnxruntime fp32 {mode} (4 graphs)"
                planner = Planner(src, threads=threads, scheduler="ddim", steps=int(mode.removeprefix("ddim")))
            else:
                fast, name = (build_fast_dir(src, root / mode, mode, calib, threads=threads,
                                             sampler_onnx=root / "sampler.onnx"), f"onnxruntime {mode} (fused sampler)")
                planner = Planner(fast, threads=threads, sampler="graph")
            row = _planner_mode(planner, scene, runs)
            row["gate"] = gate_figures(src, fast, scenes, threads, reference=reference, cache=reference_plans,
                                       candidate=planner)
            row["passed"] = row["gate"]["passed"] if src.trained else None  # random weights cannot judge it
            row["precision"], row["sampler_steps"] = fast.precision, planner.sampler.num_steps
            result["modes"][name] = row
    _derive(result)
    tmp_ctx.cleanup()
    return result


def _eager_twin(cfg: ModelConfig, unet: ConditionalUnet1D, net=None):
    """A torch network with the model's denoiser weights (Conv1d layout, torch eager's fastest) and the bench's
    own network's encoder (``net``; for a ``--model`` directory a random one of the same config: timing only)."""
    net = net if net is not None else build_network(cfg, seed=0)
    net.merge_lora()
    conv1d = ConditionalUnet1D(cfg, layout="conv1d").eval()
    conv1d.load_state_dict({k: v[:, :, 0, :] if v.ndim == 4 else v for k, v in unet.state_dict().items()})
    net.denoiser = conv1d
    return net.eval()


def _derive(r: dict[str, Any]) -> None:
    """Ratios to torch eager fp32, GFLOP/s and the fraction of the matching peak."""
    base = r["modes"]["torch eager fp32"]["total"]["p50"]
    for name, row in r["modes"].items():
        steps = row.get("sampler_steps", r["steps"])  # a DDIM row runs fewer denoiser steps
        total_gflop = r["gflop_per_plan"]["encoder"] + r["gflop_per_plan"]["denoise"] * steps / r["steps"]
        peaks = r["peak_gflops"]
        peak = peaks["bf16" if "bf16" in name else "int8" if "int8" in name else
                     "torch_fp32" if name.startswith("torch") and "torch_fp32" in peaks else "fp32"]
        row["ratio_to_torch_fp32"] = base / row["total"]["p50"]
        row["denoise_per_step"] = row["denoise"] / steps
        row["gflops"] = total_gflop / (row["total"]["p50"] / 1e3)
        row["fraction_of_peak"] = row["gflops"] / peak
        row["encoder_gflops"] = r["gflop_per_plan"]["encoder"] / (row["encoder"] / 1e3)
        row["denoise_gflops"] = r["gflop_per_plan"]["denoise"] * steps / r["steps"] / (row["denoise"] / 1e3)


def format_table(r: dict[str, Any]) -> str:
    peaks = ", ".join(f"{k} {v:.0f}" for k, v in r["peak_gflops"].items())
    cpu = r.get("cpu", {})
    isa = ", ".join(k for k, v in cpu.get("flags", {}).items() if v) or "no flags read"
    lines = [f"# CPU: {cpu.get('model', 'unknown')} ({isa}; {cpu.get('usable_cores', '?')} usable cores)",
             f"# {r['model']} ({r['config']}, {'trained' if r['trained'] else 'random weights'}), "
             f"{r['threads']} threads, {r['runs']} plans per mode; plan = "
             f"{sum(r['gflop_per_plan'].values()):.1f} GFLOP (encoder {r['gflop_per_plan']['encoder']:.1f}, "
             f"denoise {r['gflop_per_plan']['denoise']:.1f}); GEMM peak GFLOP/s: {peaks}",
             f"{'mode':<42}{'p50':>8}{'p90':>8}{'enc':>7}{'den':>8}{'/step':>7}{'x torch':>8}{'GFLOP/s':>9}"
             f"{'%peak':>7}  gate v2: set ratio matched/chamfer, same where clear, sel. ADE diff high, pass"]
    for name, m in r["modes"].items():
        gate = ""
        if "gate" in m:
            t = m["gate"]["tier1"]
            sel = t["paired"].get("selected_ade", {}).get("high")
            gate = (f"{t['set_ratio']['matched']:.3f}/{t['set_ratio']['chamfer']:.3f}, "
                    f"{t['same_candidate']['clear']:.0%}, {'-' if sel is None else f'{sel:+.3f} m'}, "
                    f"{ {True: 'yes', False: 'no', None: 'not gated'}[m['passed']]}")
        lines.append(f"{name:<42}{m['total']['p50']:>8.1f}{m['total']['p90']:>8.1f}{m['encoder']:>7.1f}"
                     f"{m['denoise']:>8.1f}{m['denoise_per_step']:>7.1f}{m['ratio_to_torch_fp32']:>8.2f}"
                     f"{m['gflops']:>9.0f}{100 * m['fraction_of_peak']:>6.0f}%  {gate}")
    return "\n".join(lines)


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    p = parser or argparse.ArgumentParser(prog="canonnav-export bench", description=__doc__, allow_abbrev=False)
    p.add_argument("--config", choices=CONFIG_NAMES, default="tiny", help="random-init network (without --model)")
    p.add_argument("--model", type=Path, default=None, help="a model directory instead (e.g. models/default)")
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--modes", nargs="*", choices=FAST_MODES + SCHEDULER_MODES, default=list(FAST_MODES),
                   help="fast modes to run: canonnav optimize's precisions, or ddimK (the DDIM scheduler at K steps)")
    p.add_argument("--gate", type=Path, default=None, metavar="DATA", help="gate frames (with the examples)")
    p.add_argument("--calibration", type=Path, default=None, metavar="DATA",
                   help="int8 calibration frames (default: the examples)")
    p.add_argument("--keep", type=Path, default=None,
                   help="keep the model directories here (a second run with the same --keep reuses the export)")
    p.add_argument("--json", type=Path, default=None, help="also write the figures as JSON")
    return p


def run(args: argparse.Namespace) -> int:
    result = bench(args.config, args.runs, args.threads, args.model, tuple(args.modes), args.gate,
                   args.calibration, args.keep)
    print(format_table(result))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n")
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
