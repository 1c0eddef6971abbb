"""The benchmark helpers: per-stage statistics, CPU facts, onnxruntime profiles merged across sessions."""

from __future__ import annotations

import json
import math
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from canonnav.runtime import Camera, Plan, Planner
from canonnav.runtime.bench import (
    cpu_info,
    enable_profiling,
    format_report,
    run_bench,
    system_info,
    write_profile,
)

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
STAGES = ["canonicalize", "encoder", "sor_head", *(f"denoise_{j}" for j in range(10)), "denoise_all",
          "traversability", "selection", "total"]
H_M = 0.6  # the example camera height


@pytest.fixture(scope="module")
def planner() -> Planner:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # UntrainedModelWarning: the embedded tiny model
        return Planner.load(warmup=False, threads=1)


@pytest.fixture(scope="module")
def example() -> tuple[np.ndarray, Camera, tuple[float, float]]:
    cam = json.loads((EXAMPLES / "outdoor_path.json").read_text())
    image = cv2.cvtColor(cv2.imread(str(EXAMPLES / "outdoor_path.png")), cv2.COLOR_BGR2RGB)
    camera = Camera(cam["fx"], cam["fy"], cam["cx"], cam["cy"], cam["pitch_deg"], cam["height_m"])
    return image, camera, tuple(cam["goal"])


@pytest.fixture(scope="module")
def plan(planner: Planner, example) -> Plan:
    image, camera, goal = example
    return planner.plan(image, camera, goal, seed=0)


def test_run_bench(planner: Planner, example) -> None:
    image, camera, goal = example
    result = run_bench(planner, image, camera, goal, runs=3, warmup=1)
    assert list(result["stages"]) == STAGES and result["runs"] == 3 and result["warmup"] == 1
    for stage, s in result["stages"].items():
        assert 0.0 <= s["p50"] <= s["p90"] <= s["p99"], stage
        assert len(result["samples_ms"][stage]) == 3
    denoise = sum(result["stages"][f"denoise_{j}"]["mean"] for j in range(10))
    assert result["stages"]["denoise_all"]["mean"] == pytest.approx(denoise)
    assert result["stages"]["total"]["mean"] >= denoise
    report = format_report(system_info(planner), result)
    for word in [*STAGES, "onnxruntime", "cores", "threads", "intra-op 1", planner.manifest.name]:
        assert word in report, word
    with pytest.raises(ValueError, match="runs"):
        run_bench(planner, image, camera, goal, runs=0, warmup=0)


def test_cpu_info(tmp_path: Path) -> None:
    fake = tmp_path / "cpuinfo"
    fake.write_text("processor\t: 0\nmodel name\t: Test CPU 9000\nflags\t\t: fpu sse avx2 avx512f amx_tile\n")
    info = cpu_info(fake)
    assert info["model"] == "Test CPU 9000"
    assert info["flags"]["avx2"] and info["flags"]["avx512f"] and info["flags"]["amx_tile"]
    assert not info["flags"]["avx512_vnni"]
    assert cpu_info(tmp_path / "missing")["model"]  # falls back to platform.processor()/machine()


def test_profile_merges_sessions_and_skips_warmup(example, tmp_path: Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        profiled = Planner.load(warmup=False, threads=1)
    enable_profiling(profiled, tmp_path / "raw")
    for session in profiled.sessions.values():  # the planner's own options, plus profiling
        opts = session.get_session_options()
        assert opts.enable_profiling and opts.intra_op_num_threads == 1 and opts.inter_op_num_threads == 1
    image, camera, goal = example
    run_bench(profiled, image, camera, goal, runs=2, warmup=1)
    summary = write_profile(profiled, tmp_path / "profile.json", runs=2, warmup=1)
    merged = json.loads((tmp_path / "profile.json").read_text())
    assert {e["args"]["name"] for e in merged["traceEvents"] if e.get("ph") == "M"} == set(profiled.sessions)
    steps = profiled.sampler.num_steps
    assert summary["graphs"]["denoiser"] == {**summary["graphs"]["denoiser"], "runs_per_plan": steps,
                                             "model_runs": steps * 3}
    denoiser_nodes = [n for n in summary["nodes"] if n["graph"] == "denoiser"]
    assert denoiser_nodes and all(n["calls"] == 2 * steps for n in denoiser_nodes)  # warm-up left out
    assert all(n["calls"] == 2 for n in summary["nodes"] if n["graph"] == "encoder")
    assert not list((tmp_path / "raw").iterdir())  # raw per-session files merged and removed
    assert math.isfinite(sum(n["ms_per_plan"] for n in summary["nodes"]))
