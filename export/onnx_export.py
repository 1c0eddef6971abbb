"""Trace the four graphs of a CanonNav network to ONNX (pinned opset, named inputs/outputs/dynamic axes).

Exporter traps met on this machine (``shared/notes/export-traps.md``): an example batch of 1 makes the
dynamo exporter silently fix the batch, so every graph is traced with a batch of at least 2 and checked
at another batch size by the tests; weights are kept inside each file (``external_data=False``); RoPE is
baked in at the export resolution, so the image size is static (the canonical size never changes).
"""

from __future__ import annotations

import logging
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from canonnav.runtime.sampler import DiffusionSchedule

from .network import CanonNav
from .sampler_graph import UnrolledSampler

__all__ = ["OPSET", "GRAPH_NAMES", "GraphSpec", "export_graph", "export_graphs", "graph_specs", "sampler_spec"]

log = logging.getLogger(__name__)

OPSET = 18  # opset 18 runs on onnxruntime >= 1.14, which covers JetPack 5/6 builds
GRAPH_NAMES = ("encoder", "sor_head", "denoiser", "traversability")
"""What ``canonnav export`` writes; ``canonnav optimize`` adds ``sampler`` (``sampler_spec``)."""


@dataclass(frozen=True)
class GraphSpec:
    """One exported graph: its module, example inputs, names and dynamic axes."""

    name: str
    module: nn.Module
    example: tuple[torch.Tensor, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    dynamic: dict[str, dict[int, str]]

    @property
    def file(self) -> str:
        return f"{self.name}.onnx"


def sampler_spec(unet: nn.Module, schedule: DiffusionSchedule, cond_dim: int, num_waypoints: int) -> GraphSpec:
    """The unrolled reverse loop (``sampler_graph.UnrolledSampler``): f_cond (1, D), noise (T, B, N, 2) -> x_0."""
    t = len(schedule.sampler)
    example = (torch.randn(1, cond_dim), torch.randn(t, 3, num_waypoints, 2))
    return GraphSpec("sampler", UnrolledSampler(unet, schedule).eval(), example, ("f_cond", "noise"), ("sample",),
                     {"noise": {1: "batch"}, "sample": {0: "batch"}})


def graph_specs(net: CanonNav) -> list[GraphSpec]:
    """Graphs in data-path order, with example inputs of batch 2 (image) and 3 (candidates)."""
    cfg = net.cfg
    n = cfg.num_waypoints
    image = torch.randint(0, 256, (2, cfg.canonical_height, cfg.canonical_width, 3), dtype=torch.uint8)
    goal = torch.tensor([[8.0, 0.3], [20.0, -1.0]])
    f_cond = torch.randn(3, cfg.cond_dim)
    sample = torch.randn(3, n, 2)
    step = torch.tensor([9, 4, 0], dtype=torch.int64)
    return [
        GraphSpec("encoder", net.encoder, (image, goal), ("image", "goal"), ("f_image", "f_cond"),
                  {"image": {0: "batch"}, "goal": {0: "batch"}, "f_image": {0: "batch"}, "f_cond": {0: "batch"}}),
        GraphSpec("sor_head", net.sor_head, (f_cond,), ("f_cond",), ("sor_mean", "sor_std"),
                  {"f_cond": {0: "batch"}, "sor_mean": {0: "batch"}, "sor_std": {0: "batch"}}),
        GraphSpec("denoiser", net.denoiser, (sample, step, f_cond), ("sample", "step", "f_cond"), ("epsilon",),
                  {"sample": {0: "batch"}, "step": {0: "batch"}, "f_cond": {0: "batch"}, "epsilon": {0: "batch"}}),
        traversability_spec(net.traversability),
    ]


def traversability_spec(head: nn.Module) -> GraphSpec:
    """The traversability graph of ``head`` (a ``TraversabilityHead``; also re-exported alone by the refit)."""
    cfg = head.cfg
    n = cfg.num_waypoints
    hp, wp = cfg.feature_grid
    waypoints = torch.cat([torch.linspace(0.5, 12.0, n)[None, :, None].expand(3, n, 1), torch.randn(3, n, 1)], -1)
    f_image = torch.randn(1, cfg.image_channels, hp, wp)
    return GraphSpec("traversability", head, (waypoints, f_image), ("waypoints", "f_image"), ("q",),
                     {"waypoints": {0: "batch"}, "q": {0: "batch"}})


def _dynamic_shapes(spec: GraphSpec) -> tuple:
    dims: dict[str, torch.export.Dim] = {}
    shapes = []
    for name in spec.inputs:
        axes = spec.dynamic.get(name)
        if not axes:
            shapes.append(None)
            continue
        shapes.append({ax: dims.setdefault(label, torch.export.Dim(label, min=1, max=4096))
                       for ax, label in axes.items()})
    return tuple(shapes)


def export_graph(spec: GraphSpec, path: Path) -> None:
    """Export one graph with the dynamo exporter, weights inlined."""
    quiet_exporter_logs()
    spec.module.eval()
    with torch.no_grad(), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        program = torch.onnx.export(
            spec.module,
            spec.example,
            input_names=list(spec.inputs),
            output_names=list(spec.outputs),
            dynamic_shapes=_dynamic_shapes(spec),
            opset_version=OPSET,
            dynamo=True,
            external_data=False,
            optimize=True,
            verbose=False,
        )
    program.save(str(path), external_data=False)
    log.info("exported %s (%.1f MB)", path.name, path.stat().st_size / 1e6)


def export_graphs(net: CanonNav, out_dir: Path) -> list[GraphSpec]:
    """Export all four graphs into ``out_dir``; returns their specs (for the manifest)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    specs = graph_specs(net)
    quiet_exporter_logs()
    start = time.perf_counter()
    for i, spec in enumerate(specs, 1):
        log.info("[%d/%d] exporting %s ...", i, len(specs), spec.file)
        export_graph(spec, out_dir / spec.file)
    log.info("exported %d graphs in %.0f s", len(specs), time.perf_counter() - start)
    return specs


def quiet_exporter_logs() -> None:
    """The exporter and onnx-ir log every pass at INFO, and torch.onnx warns once per graph about
    torchvision ops this network never uses; call it after torch is imported (torch resets its loggers)."""
    for name in ("torch.onnx", "torch.onnx._internal.exporter._registration", "onnx_ir", "onnxscript"):
        logging.getLogger(name).setLevel(logging.ERROR)
