"""``canonnav-export bench``'s table from a hand-made result: the CPU line, each mode's ratio to torch eager and
its gate v2 verdict (the timings themselves are measured, never asserted)."""

from __future__ import annotations

import pytest

pytest.importorskip("torch")

from canonnav.export.bench import _derive, format_table  # noqa: E402


def _row(ms: float) -> dict:
    return {"total": {"p50": ms, "p90": ms * 1.1}, "encoder": ms / 4, "denoise": ms / 2}


def test_the_table_names_the_cpu_and_each_modes_verdict() -> None:
    tier1 = {"set_ratio": {"matched": 0.019, "chamfer": 0.073}, "same_candidate": {"clear": 0.9},
             "paired": {"selected_ade": {"high": 0.036}}}
    result = {"config": "tiny", "model": "m", "trained": True, "threads": 2, "runs": 5, "steps": 10,
              "gflop_per_plan": {"encoder": 1.0, "denoise": 2.0},
              "peak_gflops": {"torch_fp32": 100.0, "bf16": 1.0, "fp32": 120.0, "int8": 400.0},
              "cpu": {"model": "AMD EPYC", "flags": {"avx512f": True, "amx_bf16": False}, "usable_cores": 2},
              "modes": {"torch eager fp32": _row(100.0), "onnxruntime fp32 (4 graphs, step loop)": _row(60.0),
                        "onnxruntime int8-encoder (fused sampler)": {**_row(50.0), "passed": False,
                                                                     "gate": {"tier1": tier1}}}}
    _derive(result)
    assert result["modes"]["onnxruntime fp32 (4 graphs, step loop)"]["ratio_to_torch_fp32"] == pytest.approx(100 / 60)
    assert result["modes"]["torch eager fp32"]["fraction_of_peak"] == pytest.approx(30.0 / 100.0)  # torch's peak
    table = format_table(result)
    assert table.splitlines()[0] == "# CPU: AMD EPYC (avx512f; 2 usable cores)"
    assert "0.019/0.073, 90%, +0.036 m, no" in table


def test_a_ddim_row_counts_its_own_steps() -> None:
    result = {"config": "tiny", "model": "m", "trained": True, "threads": 2, "runs": 5, "steps": 10,
              "gflop_per_plan": {"encoder": 1.0, "denoise": 2.0},
              "peak_gflops": {"torch_fp32": 100.0, "bf16": 1.0, "fp32": 120.0, "int8": 400.0},
              "modes": {"torch eager fp32": _row(100.0),
                        "onnxruntime fp32 ddim5 (4 graphs)": {**_row(50.0), "sampler_steps": 5}}}
    _derive(result)
    row = result["modes"]["onnxruntime fp32 ddim5 (4 graphs)"]
    assert row["gflops"] == pytest.approx((1.0 + 2.0 * 5 / 10) / 0.05)  # 5 of the 10 steps' FLOPs
    assert row["denoise_per_step"] == pytest.approx(25.0 / 5)
