"""INT8 quantization with onnxruntime's own tools: dynamic for the encoder's MatMuls, static QDQ for the U-Net.

Only ``MatMul`` is quantized: the ViT's linear layers carry nearly all the encoder's FLOPs, and the default
op set produces an invalid QAttention node on these opset-18+ graphs (export-traps.md). Convolutions stay
fp32 (onnxruntime's ConvInteger is slower than its fp32 Conv here). The graph's inputs and outputs are
unchanged, so the runtime needs nothing new; the manifest records what was quantized.
"""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path

import numpy as np
import onnx
from onnxruntime.quantization import (
    CalibrationDataReader,
    CalibrationMethod,
    QuantFormat,
    QuantType,
    quantize_dynamic,
    quantize_static,
)
from onnxruntime.quantization.shape_inference import quant_pre_process

__all__ = ["feeds_sha256", "quantize_graph", "quantize_static_graph", "step_convs"]

log = logging.getLogger(__name__)


def quantize_graph(path: Path) -> dict:
    """Quantize ``path`` in place (MatMul weights int8, activations dynamic uint8); returns the manifest note."""
    tmp = path.with_suffix(".int8.onnx")
    quantize_dynamic(path, tmp, op_types_to_quantize=["MatMul"], per_channel=False, weight_type=QuantType.QInt8)
    before = path.stat().st_size
    tmp.replace(path)
    log.info("quantized %s: %.1f MB -> %.1f MB", path.name, before / 1e6, path.stat().st_size / 1e6)
    return {"method": "onnxruntime.quantization.quantize_dynamic", "op_types": ["MatMul"],
            "weight_type": "int8", "activations": "dynamic uint8"}


class _Feeds(CalibrationDataReader):
    """onnxruntime's calibration reader over a list of feed dicts."""

    def __init__(self, feeds: list[dict[str, np.ndarray]]) -> None:
        self._it = iter(feeds)

    def get_next(self) -> dict[str, np.ndarray] | None:
        return next(self._it, None)


def feeds_sha256(feeds: list[dict[str, np.ndarray]]) -> str:
    """A digest of calibration data (names, shapes and bytes in order), recorded in the manifest."""
    h = hashlib.sha256()
    for feed in feeds:
        for name in sorted(feed):
            h.update(name.encode())
            h.update(str(feed[name].shape).encode())
            h.update(np.ascontiguousarray(feed[name]).tobytes())
    return h.hexdigest()


def step_convs(model: onnx.ModelProto, steps: int) -> list[list[str]]:
    """The Conv node names of an unrolled sampler graph, per reverse step in execution order (T lists).

    The trace emits each step's U-Net whole before the next, so the graph's Convs are T equal runs; that
    each run reads the same weights in the same order is checked, not assumed."""
    convs = [n for n in model.graph.node if n.op_type == "Conv"]
    if steps < 1 or len(convs) % steps:
        raise ValueError(f"{len(convs)} Conv nodes do not split into {steps} reverse steps")
    per = len(convs) // steps
    runs = [convs[j * per:(j + 1) * per] for j in range(steps)]
    weights = [[n.input[1] for n in run] for run in runs]
    if any(w != weights[0] for w in weights[1:]):
        raise ValueError("the sampler graph's Conv nodes are not T runs of the same U-Net")
    return [[n.name for n in run] for run in runs]


def _own_float_weights(model: onnx.ModelProto, nodes: set[str]) -> None:
    """Make the nodes ``nodes`` read their initializer inputs (weight, bias) through fp32 copies of their own.

    Every step of the unrolled sampler reads the same U-Net initializers; the quantizer rewrites a quantized
    node's weight as one shared int8 initializer + DequantizeLinear, which an excluded node reading the same
    name would then also read. One fp32 copy per initializer, shared by all the excluded nodes that read it,
    keeps them fp32 in weights and activations."""
    init = {t.name: t for t in model.graph.initializer}
    copies: dict[str, str] = {}
    for node in model.graph.node:
        if node.name not in nodes:
            continue
        for i, name in enumerate(node.input):
            if name not in init:
                continue
            if name not in copies:
                copy = onnx.TensorProto()
                copy.CopyFrom(init[name])
                copy.name = copies[name] = f"{name}.fp32"
                model.graph.initializer.append(copy)
            node.input[i] = copies[name]


def quantize_static_graph(path: Path, feeds: list[dict[str, np.ndarray]],
                          op_types: tuple[str, ...] = ("Conv",), fp32_steps: tuple[int, ...] = (),
                          steps: int | None = None) -> dict:
    """Static INT8 QDQ of ``path`` in place: per-channel int8 weights, uint8 activations whose ranges come
    from running the fp32 graph on ``feeds`` (recorded from the planner itself, see ``optimize``).

    Only ``op_types`` are quantized (the U-Net's Conv carry its FLOPs; onnxruntime runs them as QLinearConv
    with VNNI/AMX int8 kernels); normalization, Mish and the sampler's arithmetic stay fp32.
    ``fp32_steps``: indices (0 = the first reverse step, at the largest timestep) of an unrolled sampler's
    ``steps`` steps whose convolutions stay fp32 (``step_convs``).
    """
    if not feeds:
        raise ValueError(f"{path.name}: static quantization needs calibration feeds, got none")
    pre = path.with_suffix(".pre.onnx")
    tmp = path.with_suffix(".int8.onnx")
    quant_pre_process(str(path), str(pre), skip_symbolic_shape=True)
    try:
        exclude = []
        if fp32_steps:
            model = onnx.load(str(pre))
            runs = step_convs(model, int(steps or 0))
            exclude = [name for j in fp32_steps for name in runs[j]]
            _own_float_weights(model, set(exclude))
            onnx.save(model, str(pre))
        quantize_static(str(pre), str(tmp), _Feeds(feeds), quant_format=QuantFormat.QDQ, per_channel=True,
                        weight_type=QuantType.QInt8, activation_type=QuantType.QUInt8,
                        op_types_to_quantize=list(op_types), calibrate_method=CalibrationMethod.MinMax,
                        nodes_to_exclude=exclude)
    finally:
        pre.unlink(missing_ok=True)
    before = path.stat().st_size
    tmp.replace(path)
    log.info("quantized %s (static QDQ, %d calibration feeds): %.1f MB -> %.1f MB", path.name, len(feeds),
             before / 1e6, path.stat().st_size / 1e6)
    return {"method": "onnxruntime.quantization.quantize_static", "format": "QDQ", "op_types": list(op_types),
            "weight_type": "int8 per-channel", "activations": "uint8 static (MinMax)",
            "calibration_feeds": len(feeds), "calibration_sha256": feeds_sha256(feeds),
            **({"fp32_steps": sorted(fp32_steps)} if fp32_steps else {})}
