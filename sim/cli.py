"""``canonnav sim``: the closed-loop benchmark and the demonstration generator.

    canonnav sim eval --family outdoor indoor --configs quick --planner straight oracle [--json OUT]
    canonnav sim eval --model models/default --family outdoor --configs paper --planner canonnav \\
                      --seeds 3 --out bench_out [--cameras cams.json] [--threads 2]
    canonnav sim eval ... --ray [ADDRESS] [--resume DIR] [--repeats 10]   (cases as Ray tasks: sim/cluster.py)
    canonnav sim report canon.json twin.json baselines.json --out report/    (combine runs made separately)
    canonnav sim record --out drive_bag --camera '{"hfov_deg": 90, "pitch_deg": 12, "height_m": 0.6}' \\
                        [--format mcap|sqlite3|ros1] [--seconds 10] [--compressed]   (a ROS bag of a drive)
    canonnav sim generate --out data/sim --worlds 40 --cameras-per-world 8 --family outdoor indoor --seed 0 \\
                          [--samples-per-camera 32] [--resolution 320x240] [--workers 2 | --ray [ADDRESS]]

``build_parser(parser)`` fills an existing (sub)parser and ``run(args)`` executes it, so the main
``canonnav`` CLI can mount this as a subcommand; ``main(argv)`` runs it standalone. User errors exit
with status 2 and one ``canonnav sim: error: ...`` line.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import sys
from pathlib import Path
from typing import Any

from .presets import PRESETS

__all__ = ["build_parser", "run", "main"]

PROG = "canonnav sim"


class CliError(Exception):
    """A user error: printed as one line, exit status 2."""


def _resolution(text: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected WxH such as 320x240, got {text!r}") from None
    if w < 16 or h < 16:
        raise argparse.ArgumentTypeError(f"resolution must be at least 16x16, got {text!r}")
    return w, h


def _positive(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def build_parser(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """Add the ``eval`` and ``generate`` subcommands to ``parser``."""
    sub = parser.add_subparsers(dest="sim_command", required=True)
    e = sub.add_parser("eval", help="closed-loop benchmark (paper Sec. 4.1-4.3)", allow_abbrev=False)
    e.add_argument("--model", nargs="+", default=[None], help="model directories for --planner canonnav "
                   "(default: the embedded model); each becomes a row")
    e.add_argument("--family", nargs="+", choices=["outdoor", "indoor"], default=["outdoor"])
    e.add_argument("--configs", choices=["paper", "wide", "envelope", "quick"], default="quick",
                   help="camera set and path count: paper (18 cameras, 10 paths), wide (those and 8 unseen), "
                        "envelope (17 corners and edges of hFoV 45-120 deg, pitch -5..35, 0.3-1.5 m, a fisheye, a "
                        "rolled mount; 10 paths) or quick (2 cameras, 1 path)")
    e.add_argument("--cameras", type=Path, default=None,
                   help="JSON list of {hfov_deg, pitch_deg, height_m[, roll_deg, yaw_deg, camera_model, dist, x_m, "
                        "y_m]} replacing the preset's cameras")
    e.add_argument("--planner", nargs="+", choices=["canonnav", "canonnav-true-q", "straight", "oracle"],
                   default=["canonnav"], help="canonnav-true-q: the model's candidates scored with the true "
                   "traversability instead of its head (a diagnostic of the head's perception)")
    e.add_argument("--seeds", "--repeats", dest="seeds", type=_positive, default=1,
                   help="repeats of every case (the paper: 10); SR is reported as mean +- std over cameras")
    e.add_argument("--routes", type=_positive, default=None, help="reference paths (overrides the preset)")
    e.add_argument("--route-length", type=float, default=None, metavar="M",
                   help="length of each reference path, metres (overrides the preset: paper 60 outdoor / 48 indoor)")
    e.add_argument("--world-seed", type=int, default=None, help="benchmark world seed (default 1000)")
    e.add_argument("--intervals", type=float, nargs="+", default=None, metavar="M",
                   help="run only these of the family's subgoal intervals (outdoor 6 12 20, indoor 6 9 12)")
    e.add_argument("--recovery-backup", type=float, default=None, metavar="M",
                   help="bumper recovery: a robot wedged in contact for 1 s backs up M metres and replans "
                        "(default 0: off, the robot keeps pushing until the timeout)")
    e.add_argument("--resolution", type=_resolution, default=(320, 240), help="render size WxH")
    e.add_argument("--threads", type=_positive, default=None, help="onnxruntime intra-op threads")
    e.add_argument("--scheduler", choices=("ddpm", "ddim"), default="ddpm",
                   help="the canonnav planners' sampler: ddpm (the model's steps) or ddim with --steps (a fast "
                        "mode under test; its rows are named canonnav:MODEL@ddimK)")
    e.add_argument("--steps", type=_positive, default=None, help="reverse steps of --scheduler ddim")
    e.add_argument("--eta", type=float, default=0.0, help="--scheduler ddim: 0 deterministic, 1 DDPM-like noise")
    e.add_argument("--json", type=Path, default=None, help="write the summary and every subgoal result")
    e.add_argument("--out", type=Path, default=None,
                   help="folder for table.md, cameras.md, coverage.md, delta_sr_hfov.png, delta_sr_pitch.png, "
                        "episode_<family>.png")
    e.add_argument("--no-progress", action="store_true")
    _ray_flag(e, "cases (planner x interval x path x camera x repeat)")
    e.add_argument("--resume", type=Path, default=None, metavar="DIR",
                   help="with --ray: keep each finished case in DIR and skip those already there")
    r = sub.add_parser("report", help="merge eval --json files of runs made separately (e.g. a model and its "
                                      "twin) into one report", allow_abbrev=False)
    r.add_argument("json_files", type=Path, nargs="+", metavar="EVAL.json")
    r.add_argument("--out", type=Path, default=None,
                   help="folder for table.md, cameras.md, coverage.md, delta_sr_hfov.png, delta_sr_pitch.png")
    r.add_argument("--json", type=Path, default=None, help="write the merged summary and results")
    g = sub.add_parser("generate", help="write a demonstration dataset (canonnav-dataset v1)", allow_abbrev=False)
    g.add_argument("--out", type=Path, required=True)
    g.add_argument("--preset", choices=sorted(PRESETS), default=None,
                   help="a named recipe (cross-platform: 4 fixed training rigs x 12 worlds x 2 families); "
                        "the flags below override its counts")
    g.add_argument("--worlds", type=_positive, default=None, help="worlds per family (required without --preset)")
    g.add_argument("--cameras-per-world", type=_positive, default=None, help="(required without --preset)")
    g.add_argument("--samples-per-camera", type=_positive, default=None, help="default 32")
    g.add_argument("--family", nargs="+", choices=["outdoor", "indoor"], default=None, help="default outdoor")
    g.add_argument("--seed", type=int, default=None, help="default 0")
    g.add_argument("--resolution", type=_resolution, default=(320, 240))
    g.add_argument("--hfov-range", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                   help="horizontal FoV range of the drawn cameras, degrees (default 60 110)")
    g.add_argument("--pitch-range", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                   help="pitch range, degrees, down positive (default -5 25)")
    g.add_argument("--height-range", type=float, nargs=2, default=None, metavar=("LO", "HI"),
                   help="camera height range, metres (default 0.4 1.0: not below the default --min-camera-height "
                        "of canonnav train)")
    g.add_argument("--workers", type=_positive, default=1, help="processes (each renders its own worlds)")
    g.add_argument("--overwrite", action="store_true", help="replace an existing dataset in --out")
    _ray_flag(g, "worlds")
    g.add_argument("--no-progress", action="store_true")
    _record_parser(sub)
    return parser


def _record_parser(sub: Any) -> None:
    r = sub.add_parser("record", help="write a ROS bag of a simulated drive (needs the ros extra too)",
                       allow_abbrev=False)
    r.add_argument("--out", type=Path, required=True, help="the bag: a directory (ROS 2) or a .bag file (ros1)")
    r.add_argument("--camera", default='{"hfov_deg": 90, "pitch_deg": 12, "height_m": 0.6}', metavar="JSON",
                   help="the camera as in --cameras of eval (one object: hfov_deg, pitch_deg, height_m and optional "
                        "roll_deg, yaw_deg, camera_model, dist, x_m, y_m)")
    r.add_argument("--format", choices=["mcap", "sqlite3", "ros1"], default="mcap")
    r.add_argument("--family", choices=["outdoor", "indoor"], default="outdoor")
    r.add_argument("--world-seed", type=int, default=0)
    r.add_argument("--route", type=int, default=0, help="which of the world's reference routes to drive")
    r.add_argument("--seconds", type=float, default=10.0)
    r.add_argument("--camera-hz", type=float, default=2.0)
    r.add_argument("--resolution", type=_resolution, default=(320, 240))
    r.add_argument("--compressed", action="store_true", help="JPEG sensor_msgs/CompressedImage instead of rgb8")
    r.add_argument("--overwrite", action="store_true")


def _ray_flag(parser: argparse.ArgumentParser, what: str) -> None:
    parser.add_argument("--ray", nargs="?", const="local", default=None, metavar="ADDRESS",
                        help=f"shard the {what} as Ray tasks: alone, a local Ray instance on this machine's cores; "
                             "with an address (ray://HEAD:10001, auto), an existing cluster (extra [cluster])")


def _ray_address(args: argparse.Namespace) -> str | None:
    return None if args.ray == "local" else args.ray


def _cameras(path: Path | None):
    if path is None:
        return None
    from .camera import parse_cameras

    try:
        return tuple(parse_cameras(json.loads(path.read_text())))
    except OSError as exc:
        raise CliError(f"--cameras {path}: {exc.strerror}") from None
    except json.JSONDecodeError as exc:
        raise CliError(f"--cameras {path}: not JSON ({exc})") from None
    except ValueError as exc:
        raise CliError(f"--cameras {path}: {exc}") from None


def _sampling(args: argparse.Namespace) -> dict[str, Any]:
    """--scheduler, --steps, --eta as Planner.load's keywords (empty: the model's DDPM steps)."""
    if args.scheduler == "ddpm" and args.steps is None:
        return {}
    return {"scheduler": args.scheduler, "steps": args.steps, "eta": args.eta}


def _planners(args: argparse.Namespace) -> list:
    from canonnav.runtime import ModelError

    from .planners import make_planner

    with_model = ("canonnav", "canonnav-true-q")
    if args.model != [None] and not set(with_model) & set(args.planner):
        raise CliError("--model needs --planner canonnav or canonnav-true-q")
    out = []
    for name in args.planner:
        for model in args.model if name in with_model else [None]:
            try:
                out.append(make_planner(name, model, threads=args.threads, sampling=_sampling(args)))
            except (ModelError, FileNotFoundError, ValueError) as exc:
                raise CliError(f"--model {model}: {exc}") from None
    seen: dict[str, int] = {}
    for p in out:  # two model folders of one name still get their own rows
        seen[p.name] = seen.get(p.name, 0) + 1
        if seen[p.name] > 1:
            p.name = f"{p.name}#{seen[p.name]}"
    return out


def _family_config(args: argparse.Namespace, family: str, cameras):
    from .protocol import INTERVALS_M, preset_config

    overrides: dict[str, Any] = {"resolution": args.resolution}
    if args.routes:
        overrides["routes"] = args.routes
    if args.route_length is not None:
        if not (args.route_length >= max(INTERVALS_M[family])):
            raise CliError(f"--route-length must be at least the longest {family} interval "
                           f"{max(INTERVALS_M[family]):g} m, got {args.route_length!r}")
        overrides["route_length_m"] = args.route_length
    if args.world_seed is not None:
        overrides["world_seed"] = args.world_seed
    if args.intervals is not None:
        unknown = [d for d in args.intervals if d not in INTERVALS_M[family]]
        if unknown:
            raise CliError(f"--intervals must be among the {family} intervals "
                           f"{' '.join(f'{d:g}' for d in INTERVALS_M[family])}, got {unknown[0]:g}")
        overrides["only_intervals_m"] = tuple(d for d in INTERVALS_M[family] if d in args.intervals)
    if args.recovery_backup is not None:
        if not (0 <= args.recovery_backup <= 5):
            raise CliError(f"--recovery-backup must be between 0 and 5 m, got {args.recovery_backup!r}")
        overrides["recovery_backup_m"] = args.recovery_backup
    return preset_config(family, args.configs, cameras=cameras, seeds=args.seeds, **overrides)


def _eval(args: argparse.Namespace) -> int:
    from .bench import run_benchmark
    from .report import draw_episode_strip
    from .results import sr_by, summarize

    if args.resume is not None and args.ray is None:
        raise CliError("--resume needs --ray")
    cameras, planners = _cameras(args.cameras), _planners(args)
    summaries, by_hfov, by_pitch, report = {}, {}, {}, {"families": {}}
    models: dict[str, Any] = {}  # model key -> object ref, shared by the families
    with _maybe_ray(args) as ray:
        for family in args.family:
            cfg = _family_config(args, family, cameras)
            if ray is not None:
                from .cluster import run_benchmark_ray

                specs = _ray_planners(ray, planners, args.threads, models)
                res = run_benchmark_ray(cfg, specs, models, resume=args.resume, progress=not args.no_progress)
            else:
                res = run_benchmark(cfg, planners, progress=not args.no_progress,
                                    record_episode=args.out is not None)
            rows = res["results"]
            summaries[family] = summarize(rows)
            by_hfov[family], by_pitch[family] = sr_by(rows, "hfov_deg"), sr_by(rows, "pitch_deg")
            report["families"][family] = {"config": cfg.to_json(), "summary": summaries[family],
                                          "wall_s": res["wall_s"], "results": [vars(r) for r in rows]}
            if ray is not None:
                report["families"][family]["ray"] = {"cases": res["cases"], "resumed": res["resumed"],
                                                     "cpus": ray.cluster_resources().get("CPU")}
            if args.out is not None and res.get("episode", {}).get("frames"):
                cam = cfg.cameras[0].camera(*cfg.resolution)
                draw_episode_strip(res["episode"], res["world"], cam, args.out / f"episode_{family}.png")
    _write_report(args, summaries, by_hfov, by_pitch, report)
    return 0


def _ray_planners(ray, planners: list, threads: int | None, models: dict[str, Any]) -> list:
    """The workers' PlannerSpecs; each model directory goes to the object store once (``models``: key -> ref)."""
    from .cluster import PlannerSpec, model_files

    specs = []
    for p in planners:
        key = None
        if p.kind in ("canonnav", "canonnav-true-q"):
            key, files = model_files(p.planner.manifest.directory)
            if key not in models:
                models[key] = ray.put(files)
        specs.append(PlannerSpec(p.kind, p.name, key, threads=threads or 1,
                                 sampling=tuple(sorted(getattr(p, "sampling", {}).items()))))
    return specs


@contextlib.contextmanager
def _maybe_ray(args: argparse.Namespace):
    """A Ray session when ``--ray`` was given (None otherwise); its failures as one-line user errors."""
    if args.ray is None:
        yield None
        return
    from canonnav.cluster import ray_session

    try:
        session = ray_session(_ray_address(args))
        ray = session.__enter__()
    except ImportError as exc:
        raise CliError(str(exc)) from None
    except (ConnectionError, RuntimeError, ValueError) as exc:
        raise CliError(f"--ray {args.ray}: {exc}") from None
    try:
        yield ray
    finally:
        session.__exit__(None, None, None)


def _coverage(args: argparse.Namespace, report: dict) -> dict[str, dict[str, float]]:
    """family -> camera label -> the fraction of the (first) model's canonical view the camera sees."""
    from canonnav.models import default_model_dir
    from canonnav.runtime.manifest import load_manifest

    from .camera import parse_cameras
    from .protocol import camera_coverage

    model = next((m for m in getattr(args, "model", [None]) if m is not None), None)
    canonical = load_manifest(model or default_model_dir()).canonical_camera
    out = {}
    for family, block in report["families"].items():
        config = block["config"]
        out[family] = camera_coverage(parse_cameras(config["cameras"]), canonical, tuple(config["resolution"]))
    return out


def _write_report(args: argparse.Namespace, summaries: dict, by_hfov: dict, by_pitch: dict, report: dict) -> None:
    from .report import camera_table, coverage_table, format_table, markdown_table, plot_delta_sr

    print(format_table(summaries))
    if args.out is not None:
        args.out.mkdir(parents=True, exist_ok=True)
        (args.out / "table.md").write_text(markdown_table(summaries) + "\n")
        rows = {family: block["results"] for family, block in report["families"].items()}
        (args.out / "cameras.md").write_text(camera_table(rows) + "\n")
        (args.out / "coverage.md").write_text(coverage_table(rows, _coverage(args, report)) + "\n")
        plot_delta_sr(by_hfov, "hfov_deg", args.out / "delta_sr_hfov.png")
        plot_delta_sr(by_pitch, "pitch_deg", args.out / "delta_sr_pitch.png")
        print(f"wrote {args.out}/table.md, cameras.md, coverage.md, delta_sr_hfov.png, delta_sr_pitch.png")
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(report, indent=1) + "\n")


def _report(args: argparse.Namespace) -> int:
    """Merge the results of several ``eval --json`` files; a family's benchmark settings must agree."""
    from .protocol import comparable_settings
    from .results import SubgoalResult, merge_results, sr_by, summarize

    merged: dict[str, dict[str, Any]] = {}
    for path in args.json_files:
        try:
            families = json.loads(path.read_text())["families"]
        except OSError as exc:
            raise CliError(f"{path}: {exc.strerror}") from None
        except (json.JSONDecodeError, KeyError, TypeError):
            raise CliError(f"{path}: not a canonnav sim eval --json file") from None
        for family, block in families.items():
            if family not in merged:
                merged[family] = {"config": block["config"], "wall_s": 0.0, "groups": [], "sources": []}
            m = merged[family]
            mine, theirs = comparable_settings(m["config"]), comparable_settings(block["config"])
            diff = sorted(k for k in set(mine) | set(theirs) if k not in ("preset",) and mine.get(k) != theirs.get(k))
            if diff:
                raise CliError(f"{path}: {family} benchmark settings differ from {m['sources'][0]} in {diff}")
            m["wall_s"] += float(block.get("wall_s", 0.0))
            m["groups"].append(block["results"])
            m["sources"].append(str(path))
    summaries, by_hfov, by_pitch, report = {}, {}, {}, {"families": {}}
    for family, m in merged.items():
        try:  # the same merge as a Ray run's cases (results.merge_results)
            rows = merge_results([SubgoalResult(**r) for r in group] for group in m.pop("groups"))
        except ValueError as exc:
            raise CliError(f"{family}: {exc}; rename one planner's row or drop a file") from None
        m["results"] = [vars(r) for r in rows]
        summaries[family] = summarize(rows)
        by_hfov[family], by_pitch[family] = sr_by(rows, "hfov_deg"), sr_by(rows, "pitch_deg")
        report["families"][family] = {**m, "summary": summaries[family]}
    _write_report(args, summaries, by_hfov, by_pitch, report)
    return 0


def _generate(args: argparse.Namespace) -> int:
    from .generate import CameraRanges, GenerateConfig, generate_dataset, preset

    flags = {"hfov_deg": args.hfov_range, "pitch_deg": args.pitch_range, "height_m": args.height_range}
    try:
        ranges = CameraRanges(**{k: tuple(v) for k, v in flags.items() if v is not None})
    except ValueError as exc:
        raise CliError(str(exc)) from None
    given = {"families": tuple(args.family) if args.family else None, "worlds": args.worlds,
             "cameras_per_world": args.cameras_per_world, "samples_per_camera": args.samples_per_camera,
             "seed": args.seed}
    given = {k: v for k, v in given.items() if v is not None}
    if args.preset is not None:
        if any(v is not None for v in flags.values()):
            raise CliError(f"--preset {args.preset} fixes its cameras; drop --hfov-range/--pitch-range/--height-range")
        cfg = preset(args.preset, resolution=args.resolution, **given)
    else:
        missing = [f"--{k.replace('_', '-')}" for k in ("worlds", "cameras_per_world") if k not in given]
        if missing:
            raise CliError(f"{' and '.join(missing)} required (or --preset NAME)")
        cfg = GenerateConfig(resolution=args.resolution, ranges=ranges, **given)
    try:
        with _maybe_ray(args) as ray:
            info = generate_dataset(cfg, args.out, workers=args.workers, progress=not args.no_progress,
                                    overwrite=args.overwrite, use_ray=ray is not None)
    except FileExistsError as exc:
        raise CliError(str(exc)) from None
    print(json.dumps({"out": str(args.out), "samples": info["samples"], "shards": sum(len(w["shards"]) for w in
                                                                                     info["worlds"]),
                      "wall_s": info["wall_s"], "samples_per_s": info["samples_per_s"]}))
    return 0


def _record(args: argparse.Namespace) -> int:
    from .camera import parse_cameras

    try:
        from .record import record_drive

        camera = parse_cameras([json.loads(args.camera)])[0]
        rec = record_drive(args.out, camera, args.family, args.world_seed, args.route, args.seconds, args.format,
                           args.compressed, args.resolution, camera_hz=args.camera_hz, overwrite=args.overwrite)
    except (ImportError, ValueError, FileExistsError) as exc:  # a missing extra, a bad camera, an existing --out
        raise CliError(str(exc)) from None
    print(json.dumps({"out": str(args.out), "format": args.format, "images": len(rec.image_stamps),
                      "goal_odom": rec.goal_odom, "camera": {k: v for k, v in vars(rec.camera).items()}}))
    return 0


def run(args: argparse.Namespace) -> int:
    """Execute parsed ``canonnav sim`` arguments; a user error prints one line and returns 2."""
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        return {"eval": _eval, "report": _report, "generate": _generate,
                "record": _record}[args.sim_command](args)
    except CliError as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2


def main(argv: list[str] | None = None) -> int:
    parser = build_parser(argparse.ArgumentParser(prog=PROG, description=__doc__.split("\n")[0], allow_abbrev=False))
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
