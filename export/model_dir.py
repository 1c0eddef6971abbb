"""Write a complete model directory: the four ONNX graphs plus ``manifest.json``."""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

import torch

from .config import ModelConfig, get_config
from .manifest import build_manifest
from .network import CanonNav
from .onnx_export import GRAPH_NAMES, export_graphs

__all__ = ["build_network", "export_model_dir", "resolve_checkpoint"]

log = logging.getLogger(__name__)


def build_network(config: str | ModelConfig = "tiny", *, seed: int = 0, backbone_weights: str | Path | None = None,
                  checkpoint: str | Path | None = None) -> CanonNav:
    """A network in eval mode: random init from ``seed``, official backbone weights, or a full checkpoint.

    ``checkpoint`` is a CanonNav state dict (``.safetensors`` or a torch file); whether it carries LoRA
    adapters (``lora_`` keys) or a fully trained backbone (``--backbone scratch``) is read from its keys.
    """
    cfg = get_config(config) if isinstance(config, str) else config
    torch.manual_seed(seed)
    state = None
    if checkpoint is not None:
        path = Path(checkpoint)
        if path.suffix == ".safetensors":
            from safetensors.torch import load_file

            state = load_file(str(path))
        else:
            state = torch.load(path, map_location="cpu", weights_only=True)
    lora = state is None or any("lora_" in k for k in state)
    net = CanonNav(cfg, backbone_weights=backbone_weights, lora=lora)
    if state is not None:
        _load_checkpoint(net, state, Path(checkpoint))
    return net.eval()


def _load_checkpoint(net: CanonNav, state: dict[str, torch.Tensor], path: Path) -> None:
    """Strict load with a short error (first offending keys) instead of torch's key dump."""
    own = net.state_dict()
    missing = [k for k in own if k not in state]
    unexpected = [k for k in state if k not in own]
    wrong = [f"{k} {tuple(state[k].shape)} != {tuple(v.shape)}" for k, v in own.items()
             if k in state and state[k].shape != v.shape]
    if missing or unexpected or wrong:
        raise ValueError(
            f"checkpoint {path} does not fit the {net.cfg.name!r} network: {len(missing)} missing keys "
            f"{missing[:3]}, {len(unexpected)} unexpected {unexpected[:3]}, {len(wrong)} wrong shapes {wrong[:3]}"
        )
    net.load_state_dict(state, strict=True)


def export_model_dir(net: CanonNav, out_dir: str | Path, *, name: str, trained: bool,
                     provenance: dict | None = None, quantize: tuple[str, ...] = ()) -> Path:
    """Merge LoRA, export the graphs (INT8-quantizing those named in ``quantize``), write the manifest."""
    unknown = set(quantize) - set(GRAPH_NAMES)
    if unknown:
        raise ValueError(f"quantize: unknown graph(s) {sorted(unknown)}; graphs are {GRAPH_NAMES}")
    out = Path(out_dir)
    net = net.eval()
    net.merge_lora()
    specs = export_graphs(net, out)
    quantization = {}
    if quantize:
        from .quantize import quantize_graph

        quantization = {s.name: quantize_graph(out / s.file) for s in specs if s.name in quantize}
    manifest = build_manifest(net.cfg, specs, out, name=name, trained=trained, provenance=provenance,
                              quantization=quantization)
    path = manifest.write(out)
    log.info("wrote model directory %s", out)
    return path


def resolve_checkpoint(path: str | Path) -> tuple[Path, ModelConfig | None, dict[str, Any]]:
    """A training run dir, one of its checkpoint dirs, or a weights file -> (weights, config, provenance).

    Run layout (``canonnav.training.checkpoint``): ``RUN/config.json``, ``RUN/latest.json``,
    ``RUN/checkpoints/step_N/{ema,model}.safetensors``; a run or checkpoint dir exports the EMA weights.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"checkpoint not found: {path}")
    if path.is_dir() and (path / "latest.json").is_file():
        path = path / json.loads((path / "latest.json").read_text())["path"]
    if path.is_dir():
        path = path / "ema.safetensors"
        if not path.is_file():
            raise FileNotFoundError(f"{path.parent}: no ema.safetensors")
    for run in (path.parent.parent.parent, path.parent):
        if (run / "config.json").is_file():
            cfg = json.loads((run / "config.json").read_text())
            state = path.parent / "state.json"
            prov = {"run": str(run), "weights": path.name, "training": cfg.get("train", {}),
                    "data": cfg.get("data_summary", {}),
                    "step": json.loads(state.read_text())["step"] if state.is_file() else None}
            return path, ModelConfig.from_dict(cfg["model"]), prov
    return path, None, {"weights": str(path)}
