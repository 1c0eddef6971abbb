"""Write a refit model directory: a copy of the source with the new traversability graph and its manifest.

The manifest goes through the typed :class:`~canonnav.runtime.manifest.Manifest` (read by ``load_manifest``,
changed with ``dataclasses.replace``, written by ``Manifest.write``): the new graph's sha256 and size, the
head's shape in ``network``, and a ``provenance.traversability_refit`` record.
"""

from __future__ import annotations

import dataclasses
import hashlib
import logging
import shutil
from pathlib import Path
from typing import Any

from canonnav.export.config import ModelConfig
from canonnav.export.network import TraversabilityHead
from canonnav.runtime.manifest import GRAPH_NAMES, Manifest, load_manifest

log = logging.getLogger(__name__)
__all__ = ["head_fields", "refit_manifest", "write_model"]


def head_fields(cfg: ModelConfig) -> dict[str, Any]:
    """The head's shape: the ``trav_*`` network fields a refit may change (JSON types)."""
    return {"trav_ring": list(cfg.trav_ring), "trav_ring_points": cfg.trav_ring_points,
            "trav_hidden": cfg.trav_hidden, "trav_kernel": cfg.trav_kernel, "trav_context": cfg.trav_context}


def refit_manifest(src: Manifest, graph: bytes, cfg: ModelConfig, record: dict[str, Any],
                   name: str | None = None) -> Manifest:
    """``src`` with ``graph`` (the new traversability.onnx's bytes) and head ``cfg``, named ``name`` (default:
    the source's name + ``-trav-refit``), and ``record`` as ``provenance.traversability_refit``."""
    entry = dataclasses.replace(src.graphs["traversability"], sha256=hashlib.sha256(graph).hexdigest(),
                                size_bytes=len(graph))
    graphs = {k: v for k, v in src.graphs.items() if k != "planner"}  # a fused graph holds the old head
    return dataclasses.replace(
        src, name=name or f"{src.name}-trav-refit", graphs={**graphs, "traversability": entry}, fused={},
        network={**src.network, **head_fields(cfg)},
        provenance={**src.provenance, "traversability_refit": {"source": src.name, **record}})


def write_model(src: Path, out: Path, head: TraversabilityHead, record: dict[str, Any],
                name: str | None = None) -> Path:
    """Copy the model directory ``src`` to ``out`` with ``head`` as its traversability graph, named ``name``
    (default: the source's name + ``-trav-refit``)."""
    from canonnav.export.onnx_export import export_graph, traversability_spec

    manifest = load_manifest(src)
    extra = sorted(set(manifest.graphs) - set(GRAPH_NAMES) - {"planner"})
    if extra or manifest.quantization:
        raise ValueError(f"{src}: has derived graphs ({extra or 'quantized'}); refit the plain exported model, "
                         "then run canonnav optimize / fuse on the result")
    if out.exists():
        raise FileExistsError(f"{out} exists; choose a new --out")
    fused = manifest.graphs.get("planner")  # left out (it holds the old head): canonnav fuse the result again
    shutil.copytree(src, out, ignore=shutil.ignore_patterns(fused.file) if fused is not None else None)
    if fused is not None:
        log.info("%s: %s is left out of the refit model (it holds the old head); run canonnav fuse --model %s",
                 out, fused.file, out)
    path = out / manifest.graphs["traversability"].file
    export_graph(traversability_spec(head), path)
    refit_manifest(manifest, path.read_bytes(), head.cfg, record, name=name).write(out)
    return out
