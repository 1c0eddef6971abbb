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
from onnxruntime.quantization import (
    CalibrationDataReader,
    CalibrationMethod,
    QuantFormat,
    QuantType,
    quantize_dynamic,
    quantize_static,
)
from onnxruntime.quantization.shape_inference import quant_pre_process

__all__ = ["feeds_sha256", "quantize_graph", "quantize_static_graph"]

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


def quantize_static_graph(path: Path, feeds: list[dict[str, np.ndarray]],
                          op_types: tuple[str, ...] = ("Conv",)) -> dict:
    """Static INT8 QDQ of ``path`` in place: per-channel int8 weights, uint8 activations whose ranges come
    from running the fp32 graph on ``feeds`` (recorded from the planner itself, see ``optimize``).

    Only ``op_types`` are quantized (the U-Net's Conv carry its FLOPs; onnxruntime runs them as QLinearConv
    with VNNI/AMX int8 kernels); normalization, Mish and the sampler's arithmetic stay fp32.
    """
    if not feeds:
        raise ValueError(f"{path.name}: static quantization needs calibration feeds, got none")
    pre = path.with_suffix(".pre.onnx")
    tmp = path.with_suffix(".int8.onnx")
    quant_pre_process(str(path), str(pre), skip_symbolic_shape=True)
    try:
        quantize_static(str(pre), str(tmp), _Feeds(feeds), quant_format=QuantFormat.QDQ, per_channel=True,
                        weight_type=QuantType.QInt8, activation_type=QuantType.QUInt8,
                        op_types_to_quantize=list(op_types), calibrate_method=CalibrationMethod.MinMax)
    finally:
        pre.unlink(missing_ok=True)
    before = path.stat().st_size
    tmp.replace(path)
    log.info("quantized %s (static QDQ, %d calibration feeds): %.1f MB -> %.1f MB", path.name, len(feeds),
             before / 1e6, path.stat().st_size / 1e6)
    return {"method": "onnxruntime.quantization.quantize_static", "format": "QDQ", "op_types": list(op_types),
            "weight_type": "int8 per-channel", "activations": "uint8 static (MinMax)",
            "calibration_feeds": len(feeds), "calibration_sha256": feeds_sha256(feeds)}
