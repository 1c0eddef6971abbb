"""Optional dynamic INT8 quantization of the encoder's MatMuls (onnxruntime's own quantization tool).

Only ``MatMul`` is quantized: the ViT's linear layers carry nearly all the encoder's FLOPs, and the default
op set produces an invalid QAttention node on these opset-18+ graphs (export-traps.md). Convolutions stay
fp32 (onnxruntime's ConvInteger is slower than its fp32 Conv here). The graph's inputs and outputs are
unchanged, so the runtime needs nothing new; the manifest records what was quantized.
"""

from __future__ import annotations

import logging
from pathlib import Path

from onnxruntime.quantization import QuantType, quantize_dynamic

__all__ = ["quantize_graph"]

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
