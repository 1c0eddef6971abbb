"""``planner.onnx``: the whole plan in one graph, composed from a model directory's own graphs.

    canonnav fuse --model DIR [--out DIR2]      # add planner.onnx to a model directory (or a copy of it)
    canonnav export ... --fused                 # export the four graphs and the fused one

The fused graph chains, in one ONNX file: the canonical warp and goal normalization (``fused_glue.Preprocess``),
the directory's ``encoder`` and ``sor_head`` graphs, the ten reverse DDPM steps unrolled (the directory's
``sampler`` graph if it has one, else ``denoiser.onnx`` unrolled, ``unroll.unroll_denoiser``), the manifest's
trajectory normalization, the ``traversability`` graph and the S1 selection (``fused_glue.Postprocess``).
The network's graphs go in as they are (a quantized encoder stays quantized), so the fused graph plans what
the four-graph runtime plans under the same noise. Its contract: ``docs/onnx-contract.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import shutil
import tempfile
from pathlib import Path

import onnx
import torch
from onnx import TensorProto, helper

from canonnav.models import default_model_dir
from canonnav.runtime import CliError
from canonnav.runtime.camera import input_bounds
from canonnav.runtime.manifest import Manifest, load_manifest
from canonnav.runtime.sampler import DiffusionSampler

from .fused_glue import DIST_COEFFS, Postprocess, Preprocess, SamplerToWaypoints
from .fused_guard import INPUT_CHECKS, InputGuard, PathGate
from .manifest import graph_entry
from .onnx_export import GraphSpec, export_graph
from .unroll import unroll_denoiser

__all__ = ["FUSED_FILE", "build_parser", "fuse_model_dir", "fused_inputs", "run"]

log = logging.getLogger(__name__)

FUSED_FILE = "planner.onnx"


def fused_inputs(m: Manifest) -> list[onnx.ValueInfoProto]:
    """The fused graph's inputs (names, dtypes, shapes): the contract of ``docs/onnx-contract.md``."""
    t, b, n = len(m.diffusion.sampler), m.num_candidates, m.num_waypoints
    f = TensorProto.FLOAT
    return [helper.make_tensor_value_info("image", TensorProto.UINT8, ["height", "width", 3]),
            helper.make_tensor_value_info("intrinsics", f, [4]),
            helper.make_tensor_value_info("distortion", f, [DIST_COEFFS]),
            helper.make_tensor_value_info("pitch_deg", f, []),
            helper.make_tensor_value_info("height_m", f, []),
            helper.make_tensor_value_info("roll_deg", f, []),
            helper.make_tensor_value_info("yaw_deg", f, []),
            helper.make_tensor_value_info("camera_xy", f, [2]),
            helper.make_tensor_value_info("goal", f, [2]),
            helper.make_tensor_value_info("fisheye", TensorProto.BOOL, []),
            helper.make_tensor_value_info("noise", f, [t, b, n, 2]),
            helper.make_tensor_value_info("previous_path", f, [n, 2]),
            helper.make_tensor_value_info("has_previous", TensorProto.BOOL, [])]


GUARDED = ("intrinsics", "distortion", "pitch_deg", "height_m", "roll_deg", "yaw_deg", "camera_xy", "goal", "fisheye",
           "noise", "previous_path")
"""The fused inputs the input guard passes on sanitized (``fused_guard``); the image and has_previous go as they are."""


def _glue_specs(m: Manifest) -> list[GraphSpec]:
    c, n, b, t = m.canonical_camera, m.num_waypoints, m.num_candidates, len(m.diffusion.sampler)
    image = torch.randint(0, 256, (37, 53, 3), dtype=torch.uint8)
    camera = (image, torch.tensor([40.0, 40.0, 26.0, 18.0]), torch.zeros(DIST_COEFFS), torch.tensor(10.0),
              torch.tensor(0.5), torch.tensor(3.0), torch.tensor(-2.0), torch.tensor([0.3, -0.1]),
              torch.tensor([4.0, 1.0]), torch.tensor(False))  # image, the camera's inputs, goal, fisheye
    guard = GraphSpec("guard", InputGuard(input_bounds()).eval(),
                      (*camera, torch.randn(t, b, n, 2), torch.randn(n, 2), torch.tensor(True)),
                      ("image", *GUARDED[:9], "noise", "previous_path", "has_previous"),
                      (*GUARDED, "inputs_ok", "input_errors"), {"image": {0: "height", 1: "width"}})
    gate = GraphSpec("gate", PathGate().eval(), (torch.randn(n, 2), torch.tensor(True)), ("path", "ok"), ("path",), {})
    pre = GraphSpec("pre", Preprocess(c).eval(), camera,
                    ("image", "intrinsics", "distortion", "pitch_deg", "height_m", "roll_deg", "yaw_deg", "camera_xy",
                     "goal", "fisheye"),
                    ("canonical", "canonical_valid", "goal_tilde", "scale", "canonical_image", "lens_fold_deg"),
                    {"image": {0: "height", 1: "width"}})
    to_tau = GraphSpec("to_waypoints", SamplerToWaypoints(m.trajectory_normalization).eval(), (torch.randn(b, n, 2),),
                       ("z",), ("tau",), {})
    post = GraphSpec("post", Postprocess(m.selection).eval(),
                     (torch.randn(b, n, 2).abs(), torch.rand(b, n), torch.tensor(0.5), torch.tensor([4.0, 1.0]),
                      torch.randn(n, 2), torch.tensor(True), torch.randn(1, 2), torch.rand(1, 2),
                      torch.tensor([0.3, -0.1])),
                     ("tau", "q", "scale", "goal", "previous_path", "has_previous", "sor_mean", "sor_std", "camera_xy"),
                     Postprocess.OUTPUTS, {})
    return [guard, pre, to_tau, post, gate]


def _prefixed(model: onnx.ModelProto, prefix: str) -> onnx.GraphProto:
    graph = onnx.GraphProto()
    graph.CopyFrom(model.graph)
    return onnx.compose.add_prefix_graph(graph, prefix)


def _compose(parts: list[tuple[str, onnx.ModelProto, dict[str, str]]], inputs: list[onnx.ValueInfoProto],
             outputs: dict[str, str], name: str) -> onnx.ModelProto:
    """One graph from ``parts`` (prefix, model, {its input: the value feeding it}); ``outputs`` maps each output
    name to the value it returns. Values are fused inputs or ``prefix + output`` of an earlier part."""
    nodes, inits, value_info, types = [], [], [], {i.name: i for i in inputs}
    for prefix, model, wiring in parts:
        graph = _prefixed(model, prefix)
        rename = {prefix + k: v for k, v in wiring.items()}
        missing = [i.name for i in graph.input if i.name not in rename]
        if missing:
            raise ValueError(f"fused graph: inputs {missing} of part {prefix!r} are not wired")
        for node in graph.node:
            node.input[:] = [rename.get(x, x) for x in node.input]
            del node.metadata_props[:]  # the exporter's stack traces name this machine's paths: the fuse must
            node.doc_string = ""  # give the same bytes on every machine (tests/export/test_fused.py)
        nodes += list(graph.node)
        inits += list(graph.initializer)
        value_info += list(graph.value_info)
        types.update({o.name: o for o in graph.output})
    out_nodes, out_info = [], []
    for out, src in outputs.items():
        out_nodes.append(helper.make_node("Identity", [src], [out], name=f"output/{out}"))
        info = onnx.ValueInfoProto()
        info.CopyFrom(types[src])
        info.name = out
        out_info.append(info)
    graph = helper.make_graph(nodes + out_nodes, name, inputs, out_info, initializer=inits, value_info=value_info)
    opsets: dict[str, int] = {}
    for _, model, _ in parts:
        for op in model.opset_import:
            opsets[op.domain] = max(opsets.get(op.domain, 0), op.version)
    fused = helper.make_model(graph, opset_imports=[helper.make_opsetid(d, v) for d, v in opsets.items()],
                              producer_name="canonnav-edge fuse")
    fused.ir_version = max(model.ir_version for _, model, _ in parts)
    return fused


def _sampler_graph(m: Manifest) -> onnx.ModelProto:
    """The directory's unrolled sampler (``canonnav optimize``), or ``denoiser.onnx`` unrolled T times."""
    if "sampler" in m.graphs:
        return onnx.load(str(m.graph_path("sampler")))
    return unroll_denoiser(onnx.load(str(m.graph_path("denoiser"))), DiffusionSampler.from_schedule(m.diffusion),
                           m.num_candidates, m.num_waypoints)


def _check_fusable(m: Manifest) -> None:
    if not m.canonicalize:
        raise CliError(f"model {m.name!r} is a no-canonicalization ablation (its input is a resize, not the Eq. 3 "
                       "warp): the fused planner covers canonical models only")


def build_fused(m: Manifest, path: Path) -> list[str]:
    """Write the fused graph of model ``m`` to ``path``; returns the graphs it was composed of."""
    _check_fusable(m)
    with tempfile.TemporaryDirectory(prefix="canonnav-fuse-") as tmp:
        work = Path(tmp)
        glue = {}
        for spec in _glue_specs(m):
            export_graph(spec, work / spec.file)
            glue[spec.name] = onnx.load(str(work / spec.file))
        net = {g: onnx.load(str(m.graph_path(g))) for g in ("encoder", "sor_head", "traversability")}
        sampler = _sampler_graph(m)
    parts = [
        ("guard/", glue["guard"], {k: k for k in ("image", *GUARDED, "has_previous")}),
        ("pre/", glue["pre"], {"image": "image", **{k: f"guard/{k}" for k in GUARDED[:9]}}),
        ("encoder/", net["encoder"], {"image": "pre/canonical", "goal": "pre/goal_tilde"}),
        ("sor/", net["sor_head"], {"f_cond": "encoder/f_cond"}),
        ("sampler/", sampler, {"f_cond": "encoder/f_cond", "noise": "guard/noise"}),
        ("tau/", glue["to_waypoints"], {"z": "sampler/sample"}),
        ("trav/", net["traversability"], {"waypoints": "tau/tau", "f_image": "encoder/f_image"}),
        ("post/", glue["post"], {"tau": "tau/tau", "q": "trav/q", "scale": "pre/scale", "goal": "guard/goal",
                                 "previous_path": "guard/previous_path", "has_previous": "has_previous",
                                 "sor_mean": "sor/sor_mean", "sor_std": "sor/sor_std",
                                 "camera_xy": "guard/camera_xy"}),
        ("gate/", glue["gate"], {"path": "post/path", "ok": "guard/inputs_ok"}),
    ]
    outputs = {o: f"post/{o}" for o in Postprocess.OUTPUTS}
    outputs.update({"path": "gate/path", "canonical_image": "pre/canonical_image",
                    "canonical_valid": "pre/canonical_valid", "lens_fold_deg": "pre/lens_fold_deg",
                    "inputs_ok": "guard/inputs_ok", "input_errors": "guard/input_errors"})
    fused = _compose(parts, fused_inputs(m), outputs, name=f"{m.name}-planner")
    onnx.checker.check_model(fused)
    onnx.save(fused, str(path))
    log.info("wrote %s (%.1f MB)", path, path.stat().st_size / 1e6)
    return ["encoder", "sor_head", "sampler" if "sampler" in m.graphs else "denoiser", "traversability"]


def fuse_model_dir(model_dir: Path, out: Path | None = None) -> Manifest:
    """Add ``planner.onnx`` to ``model_dir`` (or to a copy of it at ``out``) and list it in the manifest."""
    src = load_manifest(model_dir)
    _check_fusable(src)
    if out is not None and out.resolve() != src.directory:
        if out.exists() and any(out.iterdir()):
            raise CliError(f"--out {out} exists and is not empty")
        shutil.copytree(src.directory, out, dirs_exist_ok=True)
        src = load_manifest(out)
    directory = src.directory
    assert directory is not None
    parts = build_fused(src, directory / FUSED_FILE)
    fused = {"file": FUSED_FILE, "composed_of": {g: src.graphs[g].sha256 for g in parts},
             "precision": {g: src.graph_precision(g) for g in parts}, "distortion_coefficients": DIST_COEFFS,
             "input_checks": list(INPUT_CHECKS), "input_bounds": input_bounds(), "contract": "docs/onnx-contract.md"}
    manifest = dataclasses.replace(src, graphs={**src.graphs, "planner": graph_entry(directory / FUSED_FILE)},
                                   fused=fused)
    manifest.write(directory)
    return load_manifest(directory)


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    p = parser or argparse.ArgumentParser(prog="canonnav fuse", description=__doc__, allow_abbrev=False)
    p.add_argument("--model", type=Path, default=None, help="model directory (default: the embedded model)")
    p.add_argument("--out", type=Path, default=None,
                   help="write a copy of the model directory with planner.onnx here instead of adding it in place")
    return p


def run(args: argparse.Namespace) -> int:
    model = args.model if args.model is not None else default_model_dir()
    manifest = fuse_model_dir(Path(model), args.out)
    entry = manifest.graphs["planner"]
    print(f"{manifest.directory / entry.file} ({entry.size_bytes / 1e6:.1f} MB, sha256 {entry.sha256[:16]}...)")
    return 0
