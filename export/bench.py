"""``canonnav-export bench``: onnxruntime plan latency side by side with torch eager, in one run.

For a config (``paper`` or ``tiny``, random init): exports the model to a temporary directory, times N
full plans through the lean runtime (per stage), times the same network in torch eager with a Python
sampling loop (Conv1d denoiser, its fastest layout there), and times the denoiser's three layouts (Conv1d,
Conv2d over (1, k), batch folded into the height axis) in onnxruntime and torch at batch B. Prints medians
in ms and the ratios.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import dataclasses
import statistics
import tempfile
import warnings
from pathlib import Path

import numpy as np
import torch

from .config import CONFIG_NAMES, get_config
from .model_dir import build_network, export_model_dir
from .onnx_export import export_graph, graph_specs
from .reference import torch_plan
from .unet import LAYOUTS, ConditionalUnet1D

__all__ = ["build_parser", "main", "run"]


def _median(samples: list[float]) -> float:
    return statistics.median(samples)


def _time(fn, runs: int, warmup: int = 2) -> float:
    import time

    for _ in range(warmup):
        fn()
    out = []
    for _ in range(runs):
        t = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t) * 1e3)
    return _median(out)


def _runtime_stages(planner, runs: int) -> dict[str, float]:
    from canonnav.runtime import Camera

    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (480, 640, 3), dtype=np.uint8)
    camera = Camera(500.0, 500.0, 320.0, 240.0, pitch_deg=10.0, height_m=0.6)
    for s in range(2):
        planner.plan(image, camera, (5.0, 1.0), seed=s)
    stats: dict[str, list[float]] = {}
    for s in range(runs):
        for k, v in planner.plan(image, camera, (5.0, 1.0), seed=s).timings_ms.items():
            stats.setdefault(k, []).append(v)
    stats["denoise_all"] = [sum(v) for v in zip(*(stats[k] for k in stats if k.startswith("denoise_")))]
    return {k: _median(v) for k, v in stats.items()}


def _torch_stages(net, planner, runs: int) -> dict[str, float]:
    rng = np.random.default_rng(0)
    image = rng.integers(0, 256, (planner.canonical.height, planner.canonical.width, 3), dtype=np.uint8)
    shape = (planner.sampler.num_steps, planner.num_candidates, planner.num_waypoints, 2)
    for _ in range(2):
        torch_plan(net, image, np.array([8.0, 0.2]), rng.standard_normal(shape))
    stats: dict[str, list[float]] = {}
    for _ in range(runs):
        for k, v in torch_plan(net, image, np.array([8.0, 0.2]), rng.standard_normal(shape)).timings_ms.items():
            stats.setdefault(k, []).append(v)
    return {k: _median(v) for k, v in stats.items()}


def _unet_formulations(net, out: Path, threads: int, runs: int) -> dict[str, float]:
    """Denoiser at batch B in each layout (same weights): onnxruntime and torch eager, median ms."""
    import onnxruntime as ort

    cfg = net.cfg
    state2d = net.denoiser.state_dict()
    state1d = {k: v[:, :, 0, :] if v.ndim == 4 else v for k, v in state2d.items()}
    spec = next(s for s in graph_specs(net) if s.name == "denoiser")
    b = cfg.num_candidates
    feeds = {"sample": np.random.randn(b, cfg.num_waypoints, 2).astype(np.float32),
             "step": np.full(b, 5, np.int64), "f_cond": np.random.randn(b, cfg.cond_dim).astype(np.float32)}
    tin = [torch.from_numpy(feeds[k]) for k in ("sample", "step", "f_cond")]
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = threads
    opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
    res = {}
    for layout in LAYOUTS:
        unet = ConditionalUnet1D(cfg, layout=layout).eval()
        unet.load_state_dict(state1d if layout == "conv1d" else state2d)
        path = out / f"denoiser_{layout}.onnx"
        export_graph(dataclasses.replace(spec, module=unet), path)
        sess = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
        res[f"ort_{layout}"] = _time(lambda s=sess: s.run(None, feeds), runs)
        with torch.no_grad():
            res[f"torch_{layout}"] = _time(lambda u=unet: u(*tin), runs)
        path.unlink()
    return res


def _model_bytes(planner) -> int:
    """Graphs listed in the manifest plus the manifest itself."""
    graphs = planner.manifest.graphs.values()
    return sum(g.size_bytes for g in graphs) + (planner.manifest.directory / "manifest.json").stat().st_size


def _eager_twin(net):
    """The same weights with the textbook Conv1d denoiser, torch eager's fastest layout."""
    twin = copy.deepcopy(net)
    unet = ConditionalUnet1D(net.cfg, layout="conv1d").eval()
    unet.load_state_dict({k: v[:, :, 0, :] if v.ndim == 4 else v for k, v in net.denoiser.state_dict().items()})
    twin.denoiser = unet
    return twin


def bench(config: str, runs: int, threads: int, keep: Path | None = None, quantize_encoder: bool = False) -> dict:
    torch.set_num_threads(threads)
    net = build_network(get_config(config), seed=0)
    net.merge_lora()
    ctx = contextlib.nullcontext(str(keep)) if keep else tempfile.TemporaryDirectory()
    with ctx as tmp:
        out = Path(tmp)
        export_model_dir(copy.deepcopy(net), out, name=f"bench-{config}", trained=False,
                         quantize=("encoder",) if quantize_encoder else ())
        from canonnav.runtime import Planner

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            planner = Planner.load(out, threads=threads)
        result = {
            "config": config, "threads": threads, "runs": runs, "int8_encoder": quantize_encoder,
            "model_dir_bytes": _model_bytes(planner),
            "runtime": _runtime_stages(planner, runs),
            "torch": _torch_stages(_eager_twin(net), planner, runs),
            "denoiser_batch": _unet_formulations(net, out, threads, runs),
        }
    return result


def _print(r: dict) -> None:
    rt, th = r["runtime"], r["torch"]
    precision = "int8 encoder MatMuls, rest fp32" if r["int8_encoder"] else "fp32"
    print(f"# config={r['config']} threads={r['threads']} runs={r['runs']} "
          f"model_dir={r['model_dir_bytes'] / 1e6:.1f} MB ({precision}; torch eager is fp32)")
    print(f"{'stage':<16}{'onnxruntime ms':>16}{'torch eager ms':>16}{'ort/torch':>11}")
    for stage in ("canonicalize", "encoder", "sor_head", "denoise_all", "traversability", "selection", "total"):
        a, b = rt.get(stage), th.get(stage)
        ratio = f"{a / b:.2f}" if a is not None and b else ""
        print(f"{stage:<16}{a if a is not None else float('nan'):>16.2f}"
              f"{b if b is not None else float('nan'):>16.2f}{ratio:>11}")
    per_step = [f"{rt[k]:.1f}" for k in sorted((k for k in rt if k.startswith("denoise_") and k[-1].isdigit()),
                                                key=lambda k: int(k.split("_")[1]))]
    print("onnxruntime denoise steps ms:", " ".join(per_step))
    d = r["denoiser_batch"]
    print("denoiser at batch B, median ms: " + ", ".join(f"{k} {v:.2f}" for k, v in d.items()))
    print(f"onnxruntime conv1d / folded: {d['ort_conv1d'] / d['ort_folded']:.2f}x, conv2d / folded: "
          f"{d['ort_conv2d'] / d['ort_folded']:.2f}x; ort folded / torch eager conv1d: "
          f"{d['ort_folded'] / d['torch_conv1d']:.2f}x")


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    p = parser or argparse.ArgumentParser(prog="canonnav-export bench", description=__doc__)
    p.add_argument("--config", choices=CONFIG_NAMES, default="tiny")
    p.add_argument("--runs", type=int, default=20)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--keep", type=Path, default=None, help="keep the exported model directory here")
    p.add_argument("--json", type=Path, default=None, help="also write the figures as JSON")
    p.add_argument("--quantize-encoder", action="store_true", help="export the encoder with INT8 MatMuls")
    return p


def run(args: argparse.Namespace) -> int:
    result = bench(args.config, args.runs, args.threads, args.keep, args.quantize_encoder)
    _print(result)
    if args.json:
        import json

        args.json.write_text(json.dumps(result, indent=2))
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))
