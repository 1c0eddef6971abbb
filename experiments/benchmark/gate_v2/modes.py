"""Gate v2 (tier 1) for every fast-mode recipe built so far, on one model, with the timing of each beside the
fp32 loop in the same run (issue 31, lever 1: re-gate the modes already built).

    MUJOCO_GL=egl canonnav sim generate --out GATE --worlds 3 --cameras-per-world 4 --samples-per-camera 9 \
        --family outdoor indoor --seed 300 --resolution 320x240
    MUJOCO_GL=egl canonnav sim generate --out CAL --worlds 2 --cameras-per-world 4 --samples-per-camera 4 \
        --family outdoor indoor --seed 200 --resolution 320x240
    python experiments/benchmark/gate_v2/modes.py --model models/default --gate GATE --calibration CAL \
        --json experiments/benchmark/gate_v2/default.json [--recipes ddim5 ...]

Every recipe is gated against the same fp32 plans (computed once); a failing recipe's figures are kept (this
script writes what ``canonnav optimize`` would refuse to write). Timing: plan p50 of ``--runs`` plans of the
first scene, each mode alternated with the fp32 loop, ratio to the loop.
"""

from __future__ import annotations

import argparse
import json
import platform
import shutil
import statistics
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

from canonnav.export.gate import GateThresholds, format_gate, gate_scenes
from canonnav.export.optimize import build_fast_dir, gate_figures
from canonnav.runtime import Planner
from canonnav.runtime.manifest import load_manifest

RECIPES = {"fp32": ("fp32", 0), "int8-encoder": ("int8-encoder", 0), "int8": ("int8", 0),
           "int8-fp32-last": ("int8", 1), "int8-fp32-last5": ("int8", 5),
           "ddim5": ("ddim", 5, 0.0), "ddim4": ("ddim", 4, 0.0), "ddim5-eta1": ("ddim", 5, 1.0),
           "ddim3": ("ddim", 3, 0.0)}
"""name: (precision, --fp32-steps) of ``canonnav optimize`` (the fused fp32 sampler, the dynamic int8 encoder,
the int8 QDQ sampler with all ten steps in int8, the last step fp32, the last five fp32), or (ddim, steps, eta):
the fp32 four graphs with the DDIM scheduler (``Planner(scheduler="ddim")``)."""


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def _time(planner: Planner, reference: Planner, scene, runs: int) -> tuple[float, float]:
    """p50 ms of ``planner`` and of ``reference``, alternated plan by plan on ``scene``."""
    fast, ref = [], []
    for k in range(runs + 3):
        for out, p in ((fast, planner), (ref, reference)):
            t = time.perf_counter()
            p.plan(scene.image, scene.camera, scene.goal, seed=k, warn=False)
            if k >= 3:
                out.append((time.perf_counter() - t) * 1e3)
    return statistics.median(fast), statistics.median(ref)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", type=Path, default=Path("models/default"))
    ap.add_argument("--gate", type=Path, required=True)
    ap.add_argument("--calibration", type=Path, required=True)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--runs", type=int, default=15)
    ap.add_argument("--json", type=Path, required=True)
    ap.add_argument("--recipes", nargs="*", choices=sorted(RECIPES), default=list(RECIPES))
    args = ap.parse_args()
    warnings.simplefilter("ignore")
    src = load_manifest(args.model)
    scenes = gate_scenes(args.gate)
    calib = gate_scenes(args.calibration, 32, examples=False)
    thresholds = GateThresholds()
    reference = Planner(src, threads=args.threads, sampler="loop")
    cache: dict = {}
    result = {"model": src.name, "trained": src.trained, "cpu": _cpu(), "threads": args.threads,
              "scenes": len(scenes), "cameras": len({(s.camera.fx, s.camera.pitch_deg, s.camera.height_m)
                                                     for s in scenes}),
              "thresholds": thresholds.__dict__, "recipes": []}
    sampler_onnx = None
    with tempfile.TemporaryDirectory() as tmp:
        for name in args.recipes:
            recipe, t0 = RECIPES[name], time.perf_counter()
            if recipe[0] == "ddim":
                fast = src
                planner = Planner(src, threads=args.threads, scheduler="ddim", steps=recipe[1], eta=recipe[2])
                detail = {"scheduler": planner.sampler.describe()}
            else:
                precision, fp32_steps = recipe
                fast = build_fast_dir(src, Path(tmp) / name, precision, calib, threads=args.threads,
                                      sampler_onnx=sampler_onnx, fp32_steps=fp32_steps)
                if sampler_onnx is None and precision == "fp32":  # traced once, quantized by the int8 recipes
                    sampler_onnx = Path(tmp) / "sampler-fp32.onnx"
                    shutil.copy(fast.graph_path("sampler"), sampler_onnx)
                planner = Planner(fast, threads=args.threads, sampler="graph")
                detail = {"precision": precision, "fp32_steps": fp32_steps, "modes": fast.precision}
            gate = gate_figures(src, fast, scenes, args.threads, reference=reference, thresholds=thresholds,
                                cache=cache, candidate=planner)
            p50, ref50 = _time(planner, reference, scenes[0], args.runs)
            row = {"recipe": name, **detail, "gate": gate, "passed": gate["passed"], "plan_p50_ms": p50,
                   "fp32_loop_p50_ms": ref50, "ratio_to_fp32_loop": ref50 / p50,
                   "minutes": (time.perf_counter() - t0) / 60}
            result["recipes"].append(row)
            print(f"{name}: {p50:.1f} ms vs fp32 loop {ref50:.1f} ms ({ref50 / p50:.2f}x); {format_gate(gate)}",
                  flush=True)
            args.json.write_text(json.dumps(result, indent=1, default=float) + "\n")
    return 0


if __name__ == "__main__":
    np.seterr(all="ignore")
    raise SystemExit(main())
