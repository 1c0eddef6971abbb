"""Ray: the closed-loop benchmark and the demonstration generator sharded over a cluster (extra ``[cluster]``).

    canonnav sim eval ... --ray                  # a local Ray instance on this machine's cores
    canonnav sim eval ... --ray ray://HEAD:10001 # an existing cluster (or ``auto`` inside one)
    canonnav sim generate ... --ray [ADDRESS]

A benchmark case is one route run: planner x interval x reference path x camera x repeat
(``bench.BenchCase``). Its subgoals are driven one after another by the same robot (a failure respawns it
at the next subgoal's start), so the route, not the subgoal, is the unit a worker runs alone. Each case
seeds its own generator from the case (``route_run.run_route``), so the merged result equals the serial run's
case for case, whatever the order the workers finish in (with the same onnxruntime ``--threads``; each
worker defaults to 1). Each task is retried by Ray when its worker process dies (``max_retries``); a
``--resume`` folder keeps every finished case, so an interrupted run redoes only the unfinished ones. The
model directory goes to the object store once; each worker process writes it to a local folder and loads
its planners once, and builds the world, its reference paths and the renderer once per benchmark config.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from canonnav.cluster import ray_get, ray_map

__all__ = ["PlannerSpec", "model_files", "run_benchmark_ray"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class PlannerSpec:
    """What a worker needs to build one benchmark planner: its CLI name, its table row, its model files."""

    kind: str  # canonnav, straight or oracle
    row: str  # the name in the results (after the serial run's de-duplication)
    model_key: str | None = None  # sha256 of the model directory's files; the files travel in the object store
    threads: int | None = 1
    sampling: tuple[tuple[str, Any], ...] = ()  # Planner.load's scheduler, steps, eta (sorted items)


def model_files(model_dir: Path) -> tuple[str, dict[str, bytes]]:
    """(sha256 over names and contents, {relative name: bytes}) of a model directory's files."""
    files = {str(p.relative_to(model_dir)): p.read_bytes() for p in sorted(model_dir.rglob("*")) if p.is_file()}
    digest = hashlib.sha256()
    for name, data in files.items():
        digest.update(name.encode() + b"\0" + hashlib.sha256(data).digest())
    return digest.hexdigest(), files


_WORKER: dict[str, Any] = {}
"""Per worker process: model folders written, planners built, benchmark contexts set up."""


def _planner(spec: PlannerSpec, models: dict[str, Any]):
    from .planners import make_planner

    key = (spec.kind, spec.row, spec.model_key, spec.threads, spec.sampling)
    cache = _WORKER.setdefault("planners", {})
    if key not in cache:
        model_dir = None
        if spec.model_key is not None:
            model_dir = Path(tempfile.gettempdir()) / f"canonnav-ray-model-{spec.model_key[:16]}"
            if not (model_dir / "manifest.json").exists():
                files = ray_get(models[spec.model_key])
                tmp = Path(tempfile.mkdtemp(prefix=model_dir.name + "-", dir=model_dir.parent))
                for name, data in files.items():
                    (tmp / name).parent.mkdir(parents=True, exist_ok=True)
                    (tmp / name).write_bytes(data)
                try:
                    tmp.rename(model_dir)  # atomic: a second worker on this node finds it whole
                except OSError:
                    pass  # another worker was first
        planner = make_planner(spec.kind, model_dir, threads=spec.threads, sampling=dict(spec.sampling))
        planner.name = spec.row
        cache[key] = planner
    return cache[key]


def _context(cfg):
    from .bench import setup

    key = json.dumps(cfg.to_json(), sort_keys=True)
    contexts = _WORKER.setdefault("contexts", {})
    if key not in contexts:
        contexts[key] = setup(cfg, need_images=True)
    return contexts[key]


def _run_case(cfg, spec: PlannerSpec, models: dict[str, Any], case) -> list[dict[str, Any]]:
    from .route_run import run_route

    ctx, paths = _context(cfg)
    planner = _planner(spec, models)
    planner.bind(ctx.world, ctx.expert)
    camera = cfg.cameras[case.camera]
    return [vars(r) for r in run_route(ctx, planner, paths[case.route], case.route, case.interval_m, camera,
                                       case.seed)]


def run_benchmark_ray(cfg, specs: list[PlannerSpec], models: dict[str, Any], resume: Path | None = None,
                      progress: bool = True) -> dict[str, Any]:
    """The benchmark of ``cfg`` for ``specs`` as Ray tasks, one per case; ``models`` maps each spec's
    model_key to its files' object ref. Returns the results in the serial run's order and the wall time."""
    import time

    from .bench import bench_cases, setup
    from .results import SubgoalResult, merge_results

    _, paths = setup(cfg, need_images=False)
    cases = bench_cases(cfg, [s.row for s in specs], paths)
    done = _load_resume(resume, cfg, specs) if resume is not None else {}
    todo = [i for i, c in enumerate(cases) if c.key() not in done]
    if done:
        log.warning("resuming: %d of %d cases already finished in %s", len(cases) - len(todo), len(cases), resume)
    by_row = {s.row: s for s in specs}
    jobs = [(cfg, by_row[cases[i].planner], models, cases[i]) for i in todo]
    t0 = time.perf_counter()
    sink = _resume_sink(resume, cfg, specs)
    for j, rows in ray_map(_run_case, jobs, f"{cfg.family} eval (ray)", "case", progress=progress):
        case = cases[todo[j]]
        done[case.key()] = rows
        sink(case.key(), rows)
    results = merge_results([SubgoalResult(**r) for r in done[c.key()]] for c in cases)
    return {"config": cfg, "results": results, "wall_s": time.perf_counter() - t0, "cases": len(cases),
            "resumed": len(cases) - len(todo)}


def _resume_path(folder: Path, cfg, specs: list[PlannerSpec]) -> Path:
    """The resume file of one benchmark: keyed by its config and by its planners (their rows, the sha256 of
    their model files, their threads), so a changed model or setting never resumes another's cases."""
    key = {"config": cfg.to_json(), "planners": [[s.kind, s.row, s.model_key, s.threads] for s in specs]}
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]
    return folder / f"cases-{cfg.family}-{digest}.jsonl"


def _load_resume(folder: Path, cfg, specs: list[PlannerSpec]) -> dict[str, list[dict[str, Any]]]:
    path = _resume_path(folder, cfg, specs)
    out: dict[str, list[dict[str, Any]]] = {}
    if path.exists():
        for line in path.read_text().splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue  # a line cut by the interruption
            out[row["case"]] = row["results"]
    return out


def _resume_sink(folder: Path | None, cfg, specs: list[PlannerSpec]) -> Callable[[str, list], None]:
    if folder is None:
        return lambda key, rows: None
    folder.mkdir(parents=True, exist_ok=True)
    path = _resume_path(folder, cfg, specs)

    def write(key: str, rows: list) -> None:
        with path.open("a") as f:
            f.write(json.dumps({"case": key, "results": rows}) + "\n")
            f.flush()
            os.fsync(f.fileno())

    return write
