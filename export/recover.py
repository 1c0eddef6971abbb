"""Rebuild the torch U-Net of an exported model directory from its ``denoiser.onnx`` (weights are initializers).

Model directories are self-contained: a shipped model whose training run is gone can still gain new graphs
(the fused sampler, a quantized variant) from its own files. Parameters keep their module names in the
dynamo export, except GroupNorm's affine weights, which the optimizer folds into (1, C, 1, 1) constants
after each LayerNormalization (``unet._FoldedGroupNorm``); those are taken in graph order. The rebuilt
network is checked against the graph on random inputs before it is returned.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import torch
from onnx import numpy_helper

from .config import ModelConfig
from .unet import ConditionalUnet1D

__all__ = ["unet_from_onnx"]


def _group_norm_affines(graph: onnx.GraphProto, inits: dict[str, np.ndarray]) -> list[tuple[np.ndarray, np.ndarray]]:
    """(weight, bias) of each folded GroupNorm, in graph order: LayerNorm -> Reshape, Transpose, Reshape -> Mul, Add."""
    consumers: dict[str, list[onnx.NodeProto]] = {}
    for node in graph.node:
        for name in node.input:
            consumers.setdefault(name, []).append(node)
    out = []
    for node in graph.node:
        if node.op_type != "LayerNormalization":
            continue
        cur = node
        for op in ("Reshape", "Transpose", "Reshape", "Mul", "Add"):
            nxt = [n for n in consumers.get(cur.output[0], []) if n.op_type == op]
            if len(nxt) != 1:
                raise ValueError(f"denoiser graph: GroupNorm after {node.name!r} does not end in {op} as exported")
            cur = nxt[0]
            if op == "Mul":
                weight = next(inits[i] for i in cur.input if i in inits)
        bias = next(inits[i] for i in cur.input if i in inits)
        out.append((weight.reshape(-1), bias.reshape(-1)))
    return out


def unet_from_onnx(path: str | Path, cfg: ModelConfig, check_tol: float = 1e-4) -> ConditionalUnet1D:
    """The folded-layout U-Net whose weights are those of the per-step ``denoiser.onnx`` at ``path``."""
    model = onnx.load(str(path))
    inits = {i.name: numpy_helper.to_array(i) for i in model.graph.initializer}
    unet = ConditionalUnet1D(cfg, "folded").eval()
    state = unet.state_dict()
    norms = [k[: -len(".weight")] for k in state if k.endswith(".weight") and state[k].ndim == 1
             and k[: -len(".weight")] + ".bias" in state and k not in inits]
    affines = _group_norm_affines(model.graph, inits)
    if len(affines) != len(norms):
        raise ValueError(f"{path}: {len(affines)} GroupNorms in the graph, {len(norms)} in the {cfg.name!r} U-Net")
    new = {}
    for key in state:
        if key in inits:
            new[key] = torch.from_numpy(inits[key].copy())
    for prefix, (weight, bias) in zip(norms, affines):
        new[f"{prefix}.weight"], new[f"{prefix}.bias"] = torch.from_numpy(weight.copy()), torch.from_numpy(bias.copy())
    try:
        unet.load_state_dict(new, strict=True)
    except RuntimeError as exc:
        raise ValueError(f"{path}: the graph's weights do not fit the {cfg.name!r} U-Net ({str(exc)[:200]})") from None
    _check(unet, path, cfg, check_tol)
    return unet


@torch.no_grad()
def _check(unet: ConditionalUnet1D, path: str | Path, cfg: ModelConfig, tol: float) -> None:
    rng = np.random.default_rng(0)
    feeds = {"sample": rng.standard_normal((4, cfg.num_waypoints, 2), dtype=np.float32),
             "step": np.array([9, 6, 2, 0], np.int64),
             "f_cond": rng.standard_normal((4, cfg.cond_dim), dtype=np.float32)}
    want = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"]).run(None, feeds)[0]
    got = unet(*(torch.from_numpy(v) for v in feeds.values())).numpy()
    err = float(np.abs(got - want).max())
    if not err <= tol * max(1.0, float(np.abs(want).max())):
        raise ValueError(f"{path}: the rebuilt U-Net differs from the graph by {err:.3g} (tolerance {tol:g})")
