"""Latency benchmark of the planner: per-stage percentiles over repeated plans, plus ORT's node profile.

:func:`run_bench` is the reusable part (any loaded :class:`Planner`); :func:`system_info` and
:func:`format_report` make the ``canonnav bench`` header and table; :func:`enable_profiling` and
:func:`write_profile` wrap onnxruntime's own per-node profiler (``SessionOptions.enable_profiling``).
"""

from __future__ import annotations

import json
import logging
import os
import platform
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

from .camera import Camera
from .planner import Planner

__all__ = ["SPEED_FLAGS", "compare_fused", "cpu_info", "enable_profiling", "format_fused", "format_report",
           "run_bench", "system_info", "write_profile"]

log = logging.getLogger(__name__)

SPEED_FLAGS = ("avx2", "avx512f", "avx512_vnni", "avx512_bf16", "amx_tile", "amx_int8", "amx_bf16")
"""CPU flags (``/proc/cpuinfo``) that decide which onnxruntime kernels run; NEON/asimd on ARM."""
ARM_FLAGS = ("asimd", "asimddp", "sve", "i8mm", "bf16")
PERCENTILES = (50, 90, 99)


def cpu_info(cpuinfo: str | Path = "/proc/cpuinfo") -> dict[str, Any]:
    """CPU model, speed-relevant flags (present or not) and core counts."""
    model, flags = "", set()
    try:
        for line in Path(cpuinfo).read_text().splitlines():
            key, _, value = line.partition(":")
            key = key.strip().lower()
            if key in ("model name", "hardware", "cpu model") and not model:
                model = value.strip()
            elif key in ("flags", "features") and not flags:
                flags = set(value.split())
    except OSError:
        log.debug("no %s; CPU model from platform.processor()", cpuinfo)
    names = ARM_FLAGS if flags & {"asimd", "neon"} else SPEED_FLAGS
    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return {"model": model or platform.processor() or platform.machine() or "unknown",
            "flags": {name: name in flags for name in names}, "logical_cores": os.cpu_count(),
            "usable_cores": affinity, "machine": platform.machine()}


def system_info(planner: Planner) -> dict[str, Any]:
    """What the numbers depend on: CPU, onnxruntime and its providers, threads, and the model."""
    m = planner.manifest
    return {
        "cpu": cpu_info(), "onnxruntime": ort.__version__, "providers": list(planner.providers),
        "available_providers": ort.get_available_providers(),
        "intra_op_threads": planner.threads if planner.threads is not None else "onnxruntime default",
        "provider_options": planner.provider_options, "sampler": planner.sampler_mode,
        "scheduler": planner.sampler.describe(),
        "precision": {g: m.graph_precision(g) for g in m.graphs},
        "model": {"name": m.name, "config": m.config, "trained": planner.trained,
                  "num_candidates": planner.num_candidates, "num_waypoints": planner.num_waypoints,
                  "diffusion_steps": planner.sampler.num_steps,
                  "canonical_size": [planner.canonical.width, planner.canonical.height]},
    }


def _stage_order(keys: list[str]) -> list[str]:
    """Plan.timings_ms order with a summed ``denoise_all`` row after the last ``denoise_j``."""
    denoise = [k for k in keys if k.startswith("denoise_")]
    if not denoise or "denoise_all" in keys:  # the fused sampler graph times all steps as one stage
        return keys
    at = keys.index(denoise[-1]) + 1
    return keys[:at] + ["denoise_all"] + keys[at:]


def run_bench(planner: Planner, image: np.ndarray, camera: Camera, goal: Any, runs: int = 20,
              warmup: int = 3, seed: int = 0) -> dict[str, Any]:
    """Plan ``warmup`` times untimed, then ``runs`` times; per-stage p50/p90/p99/mean in ms.

    image (H, W, 3) uint8 RGB. Stages are the keys of ``Plan.timings_ms`` plus ``denoise_all`` (the
    sum of the denoising steps, or the fused sampler graph's one call). Returns ``{"runs", "warmup",
    "stages": {stage: {p50, p90, p99, mean}}, "samples_ms": {stage: [runs floats]}}``.
    """
    if runs < 1 or warmup < 0:
        raise ValueError(f"runs must be >= 1 and warmup >= 0, got runs={runs!r} warmup={warmup!r}")
    for i in range(warmup):
        planner.plan(image, camera, goal, seed=seed + i)
    samples: dict[str, list[float]] = {}
    for i in range(runs):
        timings = dict(planner.plan(image, camera, goal, seed=seed + warmup + i).timings_ms)
        order = _stage_order(list(timings))
        timings.setdefault("denoise_all", sum(v for k, v in timings.items() if k.startswith("denoise_")))
        for key, value in timings.items():
            samples.setdefault(key, []).append(float(value))
    stages = {}
    for key in order:
        values = np.asarray(samples[key])
        stats = {f"p{p}": float(np.percentile(values, p)) for p in PERCENTILES}
        stages[key] = {**stats, "mean": float(values.mean())}
    return {"runs": runs, "warmup": warmup, "stages": stages, "samples_ms": {k: samples[k] for k in order}}


def compare_fused(planner: Planner, fused: Any, image: np.ndarray, camera: Camera, goal: Any, runs: int = 20,
                  warmup: int = 3, seed: int = 0) -> dict[str, Any]:
    """Whole-plan latency of the four-graph ``planner`` and the fused ``planner.onnx`` (a ``FusedPlanner``),
    measured alternately on the same inputs and noise, so both see the same machine state.

    Returns ``{"four_graph": {p50, p90, p99, mean}, "fused": {...}, "ratio_p50": four_graph / fused,
    "same_selection": fraction of the plans where both chose the same candidate}``.
    """
    if runs < 1 or warmup < 0:
        raise ValueError(f"runs must be >= 1 and warmup >= 0, got runs={runs!r} warmup={warmup!r}")
    times: dict[str, list[float]] = {"four_graph": [], "fused": []}
    same = 0
    for i in range(warmup + runs):
        noise = planner.sampler.draw_noise(np.random.default_rng(seed + i), planner.num_candidates,
                                           planner.num_waypoints)
        order = (("four_graph", planner), ("fused", fused)) if i % 2 == 0 else (("fused", fused),
                                                                                 ("four_graph", planner))
        plans = {}
        for name, runner in order:
            plans[name] = runner.plan(image, camera, goal, noise=noise)
            if i >= warmup:
                times[name].append(float(plans[name].timings_ms["total"]))
        same += i >= warmup and plans["fused"].selected == plans["four_graph"].selected
    out: dict[str, Any] = {}
    for name, values in times.items():
        v = np.asarray(values)
        out[name] = {**{f"p{p}": float(np.percentile(v, p)) for p in PERCENTILES}, "mean": float(v.mean())}
    out["ratio_p50"] = out["four_graph"]["p50"] / out["fused"]["p50"]
    out["same_selection"] = same / runs
    return out


def format_fused(result: dict[str, Any]) -> str:
    """The ``canonnav bench --fused`` table: whole-plan percentiles of both paths and their ratio."""
    lines = ["", f"{'whole plan':<16}{'p50 ms':>10}{'p90 ms':>10}{'p99 ms':>10}{'mean ms':>10}"]
    for name in ("four_graph", "fused"):
        s = result[name]
        lines.append(f"{name:<16}{s['p50']:>10.2f}{s['p90']:>10.2f}{s['p99']:>10.2f}{s['mean']:>10.2f}")
    lines.append(f"four-graph / fused p50: {result['ratio_p50']:.3f} (> 1: the fused graph is faster); same "
                 f"candidate selected in {100 * result['same_selection']:.0f} % of the plans")
    return "\n".join(lines)


def format_report(info: dict[str, Any], result: dict[str, Any], profiling: bool = False) -> str:
    """Header lines (CPU, flags, cores, onnxruntime, providers, threads, model) and the stage table."""
    cpu, model = info["cpu"], info["model"]
    flags = "  ".join(f"{k} {'yes' if v else 'no'}" for k, v in cpu["flags"].items())
    lines = [
        f"cpu:         {cpu['model']} ({cpu['machine']})",
        f"cpu flags:   {flags}",
        f"cores:       {cpu['logical_cores']} logical, {cpu['usable_cores']} usable by this process",
        f"onnxruntime: {info['onnxruntime']}  providers {info['providers']} "
        f"(available {info['available_providers']})",
        f"threads:     intra-op {info['intra_op_threads']}, inter-op 1",
        f"model:       {model['name']} (config {model['config']}, trained {model['trained']}), "
        f"B={model['num_candidates']} N={model['num_waypoints']} T={model['diffusion_steps']}, "
        f"canonical {model['canonical_size'][0]}x{model['canonical_size'][1]}",
        f"mode:        sampler {info['sampler']}, precision "
        + ", ".join(f"{g} {p}" for g, p in info["precision"].items())
        + (f", provider options {info['provider_options']}" if info["provider_options"] else ""),
        f"runs:        {result['runs']} after {result['warmup']} warm-up"
        + ("  (onnxruntime profiling ON: times include its overhead)" if profiling else ""),
        "",
        f"{'stage':<16}{'p50 ms':>10}{'p90 ms':>10}{'p99 ms':>10}{'mean ms':>10}",
    ]
    for stage, s in result["stages"].items():
        lines.append(f"{stage:<16}{s['p50']:>10.2f}{s['p90']:>10.2f}{s['p99']:>10.2f}{s['mean']:>10.2f}")
    return "\n".join(lines)


def enable_profiling(planner: Planner, directory: str | Path) -> None:
    """Rebuild the planner's sessions with onnxruntime's profiler on, otherwise unchanged.

    Each new session takes the ``SessionOptions`` of the one it replaces (whatever the planner
    set: optimization level, threads, spinning) plus ``enable_profiling``; onnxruntime writes one raw
    profile per session into ``directory`` when :func:`write_profile` ends profiling, which merges and
    deletes them.
    """
    out = Path(directory)
    out.mkdir(parents=True, exist_ok=True)
    sessions = {}
    for name, old in planner.sessions.items():
        opts = old.get_session_options()
        opts.enable_profiling = True
        opts.profile_file_prefix = str(out / name)
        sessions[name] = ort.InferenceSession(str(planner.manifest.graph_path(name)), sess_options=opts,
                                              providers=planner.providers)
    planner.replace_sessions(sessions)


def _node_summary(events: list[dict[str, Any]], graph: str, skip_runs: int,
                  plans: int) -> list[dict[str, Any]]:
    """Per-node kernel time over the measured runs (model_run events after the first ``skip_runs``)."""
    run_starts = sorted(e["ts"] for e in events if e.get("cat") == "Session" and e.get("name") == "model_run")
    measured = run_starts[skip_runs:]
    if not measured:
        return []
    nodes: dict[str, dict[str, Any]] = {}
    for e in events:
        if e.get("cat") != "Node" or e["ts"] < measured[0] or not e["name"].endswith("_kernel_time"):
            continue
        name = e["name"][: -len("_kernel_time")]
        args = e.get("args", {})
        node = nodes.setdefault(name, {"graph": graph, "node": name, "op": args.get("op_name", ""),
                                       "provider": args.get("provider", ""), "calls": 0, "total_ms": 0.0})
        node["calls"] += 1
        node["total_ms"] += e["dur"] / 1e3
    for node in nodes.values():
        node["ms_per_plan"] = node["total_ms"] / max(1, plans)
    return list(nodes.values())


def write_profile(planner: Planner, out_path: str | Path, runs: int, warmup: int) -> dict[str, Any]:
    """End profiling, merge the per-session traces into one Chrome-trace JSON at ``out_path``.

    ``traceEvents`` holds every event (one pid per graph, timestamps on a common clock, viewable in
    Perfetto / chrome://tracing); ``canonnav.nodes`` ranks nodes by kernel time over the measured runs
    (the first ``warmup`` plans' runs are left out). Returns the ``canonnav`` block.
    """
    starts = {name: sess.get_profiling_start_time_ns() for name, sess in planner.sessions.items()}
    t0 = min(starts.values())
    trace: list[dict[str, Any]] = []
    graphs, nodes = {}, []
    for pid, (name, sess) in enumerate(planner.sessions.items()):
        raw = Path(sess.end_profiling())
        events = json.loads(raw.read_text())
        model_runs = sum(1 for e in events if e.get("cat") == "Session" and e.get("name") == "model_run")
        per_plan = model_runs // max(1, runs + warmup)
        offset = (starts[name] - t0) / 1e3
        trace.append({"name": "process_name", "ph": "M", "pid": pid, "args": {"name": name}})
        trace.extend({**e, "pid": pid, "ts": e["ts"] + offset} for e in events)
        nodes.extend(_node_summary(events, name, skip_runs=per_plan * warmup, plans=runs))
        graphs[name] = {"runs_per_plan": per_plan, "model_runs": model_runs, "raw_profile": raw.name}
        raw.unlink()
    nodes.sort(key=lambda n: -n["total_ms"])
    summary = {"plans": runs, "warmup_plans": warmup, "graphs": graphs, "nodes": nodes}
    merged = {"traceEvents": trace, "displayTimeUnit": "ms", "canonnav": summary}
    Path(out_path).write_text(json.dumps(merged))
    return summary
