"""``canonnav optimize``: a faster model directory from an exported one, gated against its fp32 plans.

    canonnav optimize --model DIR --out FAST --precision fp32            # + the fused sampler graph
    canonnav optimize --model DIR --out FAST --precision int8 --calibration CAL_DATA --gate GATE_DATA

Works on the model directory alone (no training run needed): the U-Net is rebuilt from ``denoiser.onnx``
(``recover.unet_from_onnx``, checked against the graph) and traced again as ``sampler.onnx``, the ten
reverse steps unrolled with the FiLM parameters computed once per plan. ``--precision int8`` then
quantizes the sampler's convolutions statically (QDQ, per-channel, calibrated on f_cond recorded from the
planner on the ``--calibration`` dataset's frames) and the encoder's MatMuls dynamically.

The result is judged by gate v2's tier 1 (``gate``): planned against the source's fp32 four-graph plans on
the examples plus the ``--gate`` dataset's frames, four noise draws each, the same noise for both: its
candidate sets must move far less than a new seed moves them, its min-ADE and selected-path ADE to the expert
and its untraversable fraction must be non-inferior to fp32 (paired bootstrap), and where fp32's choice is
clear it must choose the same candidate. A trained model that fails the gate is not written (exit 2 with the
reasons); an untrained one records the figures, since random weights cannot judge precision. The manifest
records ``precision`` per graph, the ``quantization`` parameters with the calibration data's sha256, and the
``accuracy_gate`` figures (``version`` 2).
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import shutil
from pathlib import Path
from typing import Any

import numpy as np

from canonnav.models import default_model_dir
from canonnav.runtime import CliError, Planner
from canonnav.runtime.manifest import GRAPH_NAMES, Manifest, load_manifest

from .config import ModelConfig
from .gate import GateThresholds, Scene, compare_planners, format_gate, gate_scenes, passes
from .manifest import graph_entry
from .onnx_export import export_graph, sampler_spec
from .quantize import quantize_graph, quantize_static_graph
from .recover import unet_from_onnx

__all__ = ["PRECISIONS", "build_fast_dir", "build_parser", "gate_figures", "optimize", "run"]

log = logging.getLogger(__name__)
PRECISIONS = ("fp32", "int8-encoder", "int8")
"""fp32: the fused sampler graph only; int8-encoder: + dynamic INT8 encoder MatMuls; int8: + static QDQ INT8
sampler convolutions."""


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    p = parser or argparse.ArgumentParser(prog="canonnav optimize", description=__doc__, allow_abbrev=False)
    p.add_argument("--model", type=Path, default=None, help="source model directory (default: the embedded model)")
    p.add_argument("--out", type=Path, required=True, help="directory to write (must not be the source)")
    p.add_argument("--precision", choices=PRECISIONS, default="fp32",
                   help="fp32: add the fused sampler graph only; int8-encoder: also INT8 encoder MatMuls (dynamic); "
                        "int8: also INT8 sampler convolutions (static QDQ, needs --calibration)")
    p.add_argument("--calibration", type=Path, default=None, metavar="DATA",
                   help="canonnav dataset whose frames calibrate the int8 ranges (not the gate's frames)")
    p.add_argument("--fp32-steps", type=int, default=0, metavar="K",
                   help="int8: keep the convolutions of the last K reverse steps fp32 (default 0; the last step, "
                        "at timestep 0, moves the plan most)")
    p.add_argument("--calibration-scenes", type=int, default=32, help="frames of --calibration used (default 32)")
    p.add_argument("--gate", type=Path, default=None, metavar="DATA",
                   help="canonnav dataset of gate frames (planned with the examples against fp32)")
    p.add_argument("--min-gate-scenes", type=int, default=200,
                   help="refuse a gate on fewer scenes (default 200: examples and simulator frames of >= 24 cameras)")
    p.add_argument("--name", default=None, help="model name (default: <source name>-<precision>)")
    p.add_argument("--threads", type=int, default=2, help="onnxruntime threads of the gate's planners")
    return p


def _calibration_feeds(reference: Planner, scenes: list[Scene], seed: int = 1000) -> list[dict[str, np.ndarray]]:
    """Sampler inputs of real plans: f_cond from the encoder on each frame, with fresh sampler noise."""
    feeds = []
    for k, scene in enumerate(scenes):
        noise = reference.sampler.draw_noise(np.random.default_rng(seed + k), reference.num_candidates,
                                             reference.num_waypoints)
        recorded = reference.record_inputs(scene.image, scene.camera, scene.goal, noise=noise)
        feeds.append({"f_cond": recorded["sor_head"][0]["f_cond"], "noise": noise})
    return feeds


def _write_graphs(src: Manifest, out: Path, precision: str, calibration: list[Scene], threads: int,
                  sampler_onnx: Path | None = None, fp32_steps: int = 0) -> tuple[dict[str, str], dict[str, Any]]:
    """Copy the four graphs, trace sampler.onnx, quantize for int8; returns (precision, quantization)."""
    out.mkdir(parents=True, exist_ok=True)
    for name in GRAPH_NAMES:
        shutil.copy2(src.graph_path(name), out / src.graphs[name].file)
    if sampler_onnx is not None:  # the fp32 fused sampler of this very source, traced before
        shutil.copy2(sampler_onnx, out / "sampler.onnx")
    else:
        cfg = ModelConfig.from_dict(src.network)
        unet = unet_from_onnx(src.graph_path("denoiser"), cfg)
        export_graph(sampler_spec(unet, src.diffusion, cfg.cond_dim, src.num_waypoints), out / "sampler.onnx")
    modes = {name: src.graph_precision(name) for name in GRAPH_NAMES if src.graph_precision(name) != "fp32"}
    quantization = dict(src.quantization)
    if precision == "int8":
        reference = Planner(src, threads=threads, sampler="loop")
        feeds = _calibration_feeds(reference, calibration)
        steps = len(src.diffusion.sampler)
        kept = tuple(range(steps - fp32_steps, steps))  # the last reverse steps, ending at timestep 0
        quantization["sampler"] = quantize_static_graph(out / "sampler.onnx", feeds, fp32_steps=kept, steps=steps)
        if kept:
            quantization["sampler"]["fp32_timesteps"] = [int(src.diffusion.sampler[j]["timestep"]) for j in kept]
        modes["sampler"] = "int8-qdq"
    if precision in ("int8", "int8-encoder"):
        if "encoder" not in quantization:
            quantization["encoder"] = quantize_graph(out / src.graphs["encoder"].file)
        modes["encoder"] = "int8-dynamic"
    return modes, quantization


def build_fast_dir(src: Manifest, out: Path, precision: str, calibration: list[Scene], name: str | None = None,
                   threads: int = 2, sampler_onnx: Path | None = None, fp32_steps: int = 0) -> Manifest:
    """Write ``out`` (graphs + manifest, not yet gated) for ``precision``; returns its loaded manifest.
    ``fp32_steps`` (int8 only): how many of the last reverse steps keep fp32 convolutions."""
    if out.resolve() == src.directory:
        raise CliError(f"--out {out} is the source model directory; write the fast mode beside it")
    steps = len(src.diffusion.sampler)
    if fp32_steps and precision != "int8":
        raise CliError(f"--fp32-steps {fp32_steps} applies to --precision int8 only, not {precision}")
    if not 0 <= fp32_steps < steps:
        raise CliError(f"--fp32-steps {fp32_steps}: must be 0 to {steps - 1} (this model has {steps} reverse "
                       f"steps; all of them fp32 is --precision int8-encoder)")
    modes, quantization = _write_graphs(src, out, precision, calibration, threads, sampler_onnx, fp32_steps)
    files = {**{k: v.file for k, v in src.graphs.items() if k in GRAPH_NAMES}, "sampler": "sampler.onnx"}
    manifest = dataclasses.replace(
        src, name=name or f"{src.name}-{precision}", graphs={k: graph_entry(out / f) for k, f in files.items()},
        precision=modes, quantization=quantization, fused={},  # planner.onnx is not carried over: fuse the result
        provenance={**src.provenance, "optimized_from": {"name": src.name, "manifest_sha256": src.sha256,
                                                         "precision": precision}})
    manifest.write(out)
    return load_manifest(out)


def optimize(model_dir: Path, out: Path, precision: str, calibration: list[Scene], gate: list[Scene],
             name: str | None = None, threads: int = 2, thresholds: GateThresholds | None = None,
             fp32_steps: int = 0, sampler_onnx: Path | None = None) -> Manifest:
    """Write the faster model directory ``out`` and its gated manifest; raises CliError when the gate fails.
    ``sampler_onnx``: the fp32 ``sampler.onnx`` an earlier ``optimize`` of the same source traced (tracing it
    takes about a minute on 2 cores), used instead of tracing it again."""
    thresholds = thresholds or GateThresholds()
    src = load_manifest(model_dir)
    fast = build_fast_dir(src, out, precision, calibration, name, threads, sampler_onnx=sampler_onnx,
                          fp32_steps=fp32_steps)
    figures = gate_figures(src, fast, gate, threads, thresholds=thresholds)
    if src.trained and not figures["passed"]:
        shutil.rmtree(out)
        raise CliError(f"{precision} fails the accuracy gate against fp32: {'; '.join(figures['reasons'])}")
    if not figures["passed"]:
        log.warning("untrained model: gate figures recorded, not enforced (%s)", "; ".join(figures["reasons"]))
    manifest = dataclasses.replace(load_manifest(out), accuracy_gate=figures)
    manifest.write(out)
    return load_manifest(out)


def gate_figures(src: Manifest, fast: Manifest, scenes: list[Scene], threads: int,
                 reference: Planner | None = None, thresholds: GateThresholds | None = None,
                 cache: dict | None = None, candidate: Planner | None = None) -> dict[str, Any]:
    """Gate v2's tier-1 figures of the fast mode against the source's fp32 loop (``reference`` and its plans,
    ``cache``, when the caller already has them), its verdict and reasons: what the manifest's
    ``accuracy_gate`` records. ``candidate``: the fast mode's planner, when it is not ``fast``'s sampler graph
    (e.g. a DDIM scheduler on the source itself)."""
    thresholds = thresholds or GateThresholds()
    reference = reference or Planner(src, threads=threads, sampler="loop")
    candidate = candidate or Planner(fast, threads=threads, sampler="graph")
    tier1 = compare_planners(reference, candidate, scenes, thresholds, cache=cache)
    ok, why = passes(tier1, thresholds)
    log.info("gate v2 on %d scenes x %d seeds: set ratio %.3f matched / %.3f chamfer, same candidate %.1f%% "
             "where clear; %s", tier1["scenes"], thresholds.seeds, tier1["set_ratio"]["matched"],
             tier1["set_ratio"]["chamfer"], 100 * tier1["same_candidate"]["clear"], "passes" if ok else why)
    return {"version": 2, "tier1": tier1, "thresholds": dataclasses.asdict(thresholds), "passed": ok,
            "reasons": why, "gated": src.trained,
            "scenes": [s.name for s in scenes][:8] + ([f"... {len(scenes)} in all"] if len(scenes) > 8 else [])}


def run(args: argparse.Namespace) -> int:
    if args.precision == "int8" and args.calibration is None:
        raise CliError("--precision int8 needs --calibration DATA (frames whose activations set the int8 ranges)")
    scenes = gate_scenes(args.gate)
    if len(scenes) < args.min_gate_scenes:
        raise CliError(f"the gate has {len(scenes)} scenes (examples + --gate), fewer than --min-gate-scenes "
                       f"{args.min_gate_scenes}")
    calibration = gate_scenes(args.calibration, args.calibration_scenes, examples=False) if args.calibration else []
    manifest = optimize(args.model or default_model_dir(), args.out, args.precision, calibration, scenes,
                        name=args.name, threads=args.threads, fp32_steps=args.fp32_steps)
    print(f"{manifest.directory / 'manifest.json'}  precision {manifest.precision or 'fp32'}; "
          f"{format_gate(manifest.accuracy_gate)}")
    return 0
