"""Optional INT8 encoder: close to fp32 (not exact), recorded in the manifest, loaded by the runtime."""

from __future__ import annotations

import copy
import json
import warnings

import numpy as np
import onnxruntime as ort
import pytest

torch = pytest.importorskip("torch")

from canonnav.export.model_dir import export_model_dir  # noqa: E402
from canonnav.runtime import Camera, Planner  # noqa: E402

pytestmark = pytest.mark.slow


def _cosine(a, b) -> float:
    a, b = np.ravel(a).astype(np.float64), np.ravel(b).astype(np.float64)
    return float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))


def test_quantized_encoder_tracks_fp32(tiny_export, tmp_path):
    net, fp32_dir = tiny_export
    out = tmp_path / "int8"
    export_model_dir(copy.deepcopy(net), out, name="test-int8", trained=False, quantize=("encoder",))
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["quantization"]["encoder"]["op_types"] == ["MatMul"]
    assert "denoiser" not in manifest["quantization"]
    fp32_size = (fp32_dir / "encoder.onnx").stat().st_size
    assert manifest["graphs"]["encoder"]["size_bytes"] < 0.6 * fp32_size

    rng = np.random.default_rng(0)
    feeds = {"image": rng.integers(0, 256, (2, 256, 336, 3), dtype=np.uint8),
             "goal": np.array([[10.0, 0.3], [4.0, -0.5]], np.float32)}
    ref = ort.InferenceSession(str(fp32_dir / "encoder.onnx"), providers=["CPUExecutionProvider"]).run(None, feeds)
    q = ort.InferenceSession(str(out / "encoder.onnx"), providers=["CPUExecutionProvider"]).run(None, feeds)
    for a, b in zip(ref, q):
        assert not np.array_equal(a, b)  # it really is quantized
        # > 0.999 on the Intel Xeon (VNNI int8 kernels); 0.9984 on this AMD EPYC, whose int8 path differs
        assert _cosine(a, b) > 0.997

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        planner = Planner.load(out, threads=2)
    assert planner.manifest.summary()["quantization"]["encoder"]["weight_type"] == "int8"
    plan = planner.plan(feeds["image"][0][:200], Camera(300.0, 300.0, 168.0, 100.0, 5.0, 0.5), (3.0, 0.0), seed=0)
    assert plan.path.shape == (16, 2)


def test_unknown_graph_to_quantize_is_refused(tiny_export, tmp_path):
    net, _ = tiny_export
    with pytest.raises(ValueError, match="unknown graph"):
        export_model_dir(copy.deepcopy(net), tmp_path / "x", name="x", trained=False, quantize=("backbone",))
