"""``canonnav``: plan from one image, inspect a model directory, benchmark it, or export one.

    canonnav plan --image examples/outdoor_path.png --camera examples/outdoor_path.json --viz plan.png
    canonnav plan --image F --fx 381 --fy 381 --cx 319.5 --cy 239.5 --pitch-deg 12 --height 0.6 --goal 8 0.5
    canonnav info [--model DIR]
    canonnav bench [--model DIR] [--runs 20] [--warmup 3] [--profile prof.json]
    canonnav export --out DIR ...          (needs the export extra: torch)
    canonnav serve [--model DIR] [--host 127.0.0.1] [--port 8000] [--threads N] [--max-concurrency K]
                                           (needs the server extra: FastAPI + uvicorn)
    canonnav train | labels | validate | labels-picture | evaluate ...   (the train extra)
    canonnav sim generate | eval ...                          (the sim extra)

User errors (bad camera values, unreadable files, a broken model directory) exit with status 2 and
one ``canonnav: error: ...`` line on stderr.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from .bench import enable_profiling, format_report, run_bench, system_info, write_profile
from .camera import Camera
from .errors import CliError, ModelError
from .manifest import load_manifest
from .planner import Planner, UntrainedModelWarning
from .viz import draw_plan, write_image

__all__ = ["build_parser", "main"]

PROG = "canonnav"
CAMERA_FIELDS = {"fx": "--fx", "fy": "--fy", "cx": "--cx", "cy": "--cy", "pitch_deg": "--pitch-deg",
                 "height_m": "--height", "dist": "--dist"}
SERVER_HINT = "canonnav serve needs the server extra: pip install 'canonnav-edge[server]'"
BENCH_CAMERA = {"width": 640, "height": 480, "hfov_deg": 80.0, "pitch_deg": 12.0, "height_m": 0.6}
BENCH_GOAL = (4.0, 0.0)


def _count(minimum: int) -> Callable[[str], int]:
    """argparse type: an int >= minimum."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value

    return parse


def _goal(value: Any, where: str) -> tuple[float, float]:
    """A goal ``[x, y]`` (metres, robot frame) from a flag or the camera file."""
    try:
        x, y = (float(v) for v in value)
    except (TypeError, ValueError):
        raise CliError(f"goal from {where} must be [x, y] in metres, got {value!r}") from None
    return x, y


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", type=Path, default=None, help="model directory (default: the embedded model)")
    p.add_argument("--threads", type=_count(1), default=None, help="onnxruntime intra-op threads")
    p.add_argument("-v", "--verbose", action="count", default=0, help="log more (-v info, -vv debug)")


def _camera_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("camera", "intrinsics in pixels, pitch in degrees (down positive), height in m; "
                                       "flags override --camera FILE.json")
    g.add_argument("--camera", type=Path, default=None, metavar="FILE.json",
                   help="JSON with fx, fy, cx, cy, pitch_deg, height_m and optional dist, image_size, goal")
    for name in ("fx", "fy", "cx", "cy"):
        g.add_argument(f"--{name}", type=float, default=None)
    g.add_argument("--pitch-deg", dest="pitch_deg", type=float, default=None)
    g.add_argument("--height", dest="height_m", type=float, default=None, help="above the ground, m")
    g.add_argument("--dist", type=float, nargs="+", default=None, metavar="K",
                   help="OpenCV distortion k1 k2 p1 p2 [k3 ...]")
    g.add_argument("--goal", type=float, nargs=2, default=None, metavar=("X", "Y"),
                   help="goal in the robot frame, m (x forward, y left)")


def build_parser() -> argparse.ArgumentParser:
    """The ``canonnav`` argument parser (``export`` is parsed by ``canonnav.export.cli``)."""
    parser = argparse.ArgumentParser(prog=PROG, description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="{plan,info,bench,serve," + ",".join(DELEGATED) + "}")
    plan = sub.add_parser("plan", help="plan a path from one image and print it as JSON")
    plan.add_argument("--image", type=Path, required=True, help="image file (read with OpenCV)")
    _camera_args(plan)
    _common(plan)
    plan.add_argument("--seed", type=int, default=0, help="sampler seed (default 0: reproducible)")
    plan.add_argument("--json", type=Path, default=None, metavar="OUT", help="also write the JSON here")
    plan.add_argument("--viz", type=Path, default=None, metavar="OUT.png", help="write a visualization")
    plan.add_argument("--no-candidates", action="store_true", help="leave the B candidates out of the JSON")
    info = sub.add_parser("info", help="print the model manifest summary as JSON")
    _common(info)
    bench = sub.add_parser("bench", help="per-stage latency percentiles over repeated plans")
    _common(bench)
    bench.add_argument("--runs", type=_count(1), default=20, help="timed plans (default 20)")
    bench.add_argument("--warmup", type=_count(0), default=3, help="untimed plans first (default 3)")
    bench.add_argument("--providers", nargs="+", default=None, metavar="P",
                       help="onnxruntime execution providers (default CPUExecutionProvider)")
    bench.add_argument("--profile", type=Path, default=None, metavar="OUT.json",
                       help="onnxruntime per-node profile, merged into one Chrome-trace JSON")
    bench.add_argument("--json", type=Path, default=None, metavar="OUT", help="write the statistics as JSON")
    bench.add_argument("--image", type=Path, default=None,
                       help="benchmark image (needs a camera); default: a synthetic 640x480 one")
    _camera_args(bench)
    for name, (_, extra, text) in DELEGATED.items():
        sub.add_parser(name, help=f"{text} (needs the {extra} extra; canonnav {name} --help)", add_help=False)
    serve = sub.add_parser("serve", help="run the HTTP planning service (needs the server extra)",
                           description="Settings not given as flags come from CANONNAV_* environment "
                                       "variables (docs/server.md).")
    _common(serve)
    serve.add_argument("--host", default=None, help="bind address (default 127.0.0.1)")
    serve.add_argument("--port", type=_count(0), default=None, help="TCP port (default 8000; 0: any free port)")
    serve.add_argument("--max-concurrency", dest="max_concurrency", type=_count(1), default=None, metavar="K",
                       help="plans running at once (default 1)")
    serve.add_argument("--max-queue", dest="max_queue", type=_count(0), default=None,
                       help="requests waiting for a plan slot before 503 (default 8)")
    return parser


def read_image(path: Path) -> np.ndarray:
    """``--image`` file -> (H, W, 3) uint8 RGB."""
    if not path.is_file():
        raise CliError(f"--image {path}: no such file")
    bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if bgr is None:
        raise CliError(f"--image {path}: OpenCV cannot read it as an image")
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def _camera_file(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text())
    except OSError as exc:
        raise CliError(f"--camera {path}: {exc.strerror or exc}") from exc
    except json.JSONDecodeError as exc:
        raise CliError(f"--camera {path}: not valid JSON ({exc})") from exc
    if not isinstance(data, dict):
        raise CliError(f"--camera {path}: expected a JSON object, got {type(data).__name__}")
    return data


def camera_from_args(args: argparse.Namespace) -> tuple[Camera, tuple[float, float] | None]:
    """Camera from ``--camera FILE.json`` overridden by explicit flags; plus the goal (flag, else file)."""
    data = _camera_file(args.camera) if args.camera is not None else {}
    source = {key: f"{args.camera}" for key in data}
    for key, flag in CAMERA_FIELDS.items():
        if getattr(args, key) is not None:
            data[key], source[key] = getattr(args, key), flag
    missing = [CAMERA_FIELDS[k] for k in CAMERA_FIELDS if k != "dist" and data.get(k) is None]
    if missing:
        raise CliError(f"missing camera parameters {' '.join(missing)} (flags or --camera FILE.json)")
    size = data.get("image_size")
    try:
        camera = Camera(*(data[k] for k in ("fx", "fy", "cx", "cy", "pitch_deg", "height_m")),
                        dist=data.get("dist"), image_size=tuple(size) if size is not None else None)
    except ValueError as exc:
        field = str(exc).split(" ", 1)[0]
        raise CliError(f"{exc} (from {source[field]})" if field in source else str(exc)) from exc
    if args.goal is not None:
        return camera, _goal(args.goal, "--goal")
    return camera, None if data.get("goal") is None else _goal(data["goal"], str(args.camera))


def load_planner(model: Path | None, threads: int | None, providers: list[str] | None = None) -> Planner:
    """Planner.load without its warm-up; an untrained model's warning becomes one stderr line."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", UntrainedModelWarning)
        planner = Planner.load(model, providers=providers, threads=threads, warmup=False)
    for w in caught:
        if issubclass(w.category, UntrainedModelWarning):
            print(f"{PROG}: warning: {w.message}", file=sys.stderr)
        else:
            warnings.showwarning(w.message, w.category, w.filename, w.lineno)
    return planner


def model_block(planner: Planner) -> dict[str, Any]:
    m = planner.manifest
    return {"name": m["name"], "schema_version": m["schema_version"], "manifest_sha256": m.sha256,
            "trained": planner.trained}


def cmd_plan(args: argparse.Namespace) -> int:
    image = read_image(args.image)
    camera, goal = camera_from_args(args)
    if goal is None:
        raise CliError("no goal: give --goal X Y or a \"goal\" in the --camera file")
    planner = load_planner(args.model, args.threads)
    plan = planner.plan(image, camera, goal, seed=args.seed)
    out = plan.to_dict(include_candidates=not args.no_candidates)
    out["model"] = model_block(planner)
    if args.viz is not None:
        write_image(args.viz, draw_plan(plan, camera.height_m, planner.canonical, trained=planner.trained))
    text = json.dumps(out)
    if args.json is not None:
        args.json.write_text(text + "\n")
    print(text)
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    from canonnav.models import default_model_dir

    print(json.dumps(load_manifest(args.model or default_model_dir()).summary(), indent=2))
    return 0


def _bench_inputs(args: argparse.Namespace) -> tuple[np.ndarray, Camera, tuple[float, float]]:
    """The ``--image`` with its camera, or a seeded synthetic 640x480 image with a typical camera."""
    if args.image is None:
        flags = {**CAMERA_FIELDS, "camera": "--camera"}
        given = [flag for key, flag in flags.items() if getattr(args, key) is not None]
        if given:
            raise CliError(f"{' '.join(given)} given without --image (the camera belongs to an image)")
        c = BENCH_CAMERA
        image = np.random.default_rng(0).integers(0, 256, (c["height"], c["width"], 3), dtype=np.uint8)
        camera = Camera.from_hfov(c["width"], c["height"], c["hfov_deg"], c["pitch_deg"], c["height_m"])
        return image, camera, tuple(args.goal) if args.goal is not None else BENCH_GOAL
    image = read_image(args.image)
    camera, goal = camera_from_args(args)
    return image, camera, goal if goal is not None else BENCH_GOAL


def cmd_bench(args: argparse.Namespace) -> int:
    image, camera, goal = _bench_inputs(args)
    planner = load_planner(args.model, args.threads, args.providers)
    info = system_info(planner)
    with tempfile.TemporaryDirectory(prefix="canonnav-profile-") as tmp:
        if args.profile is not None:
            enable_profiling(planner, tmp)
        result = run_bench(planner, image, camera, goal, runs=args.runs, warmup=args.warmup)
        profile = write_profile(planner, args.profile, args.runs, args.warmup) if args.profile else None
    print(format_report(info, result, profiling=profile is not None))
    if profile is not None:
        print(f"\nonnxruntime profile: {args.profile}; top nodes by kernel time per plan:")
        for n in profile["nodes"][:8]:
            print(f"  {n['ms_per_plan']:8.2f} ms  {n['graph']}/{n['node']} ({n['op']}, {n['calls']} calls)")
    if args.json is not None:
        args.json.write_text(json.dumps({"system": info, **result}, indent=2) + "\n")
    return 0


# Commands whose code lives in an optional extra: module (with build_parser(parser) and run(args)), extra.
DELEGATED = {
    "export": ("canonnav.export.cli", "export", "export a model directory (torch)"),
    "train": ("canonnav.training.cli", "train", "train a network on a canonnav dataset"),
    "labels": ("canonnav.training.labels_cli", "train", "compute pseudo-labels of a dataset"),
    "validate": ("canonnav.training.validate", "train", "report every bad sample of a dataset"),
    "labels-picture": ("canonnav.training.picture", "train", "draw a sample's pseudo-labels (Fig. S3)"),
    "evaluate": ("canonnav.training.evaluate", "train", "open-loop accuracy of a model on a dataset"),
    "sim": ("canonnav.sim.cli", "sim", "simulator: generate demonstrations, closed-loop benchmark"),
}


def cmd_delegated(command: str, argv: list[str]) -> int:
    """``canonnav <command> ...`` for the commands of an optional extra, imported only here."""
    module_name, extra, _ = DELEGATED[command]
    try:
        import importlib

        module = importlib.import_module(module_name)
    except ImportError as exc:
        print(f"canonnav {command} needs the {extra} extra: pip install 'canonnav-edge[{extra}]' ({exc})",
              file=sys.stderr)
        return 2
    parser = module.build_parser(argparse.ArgumentParser(prog=f"{PROG} {command}", description=module.__doc__))
    args = parser.parse_args(argv)
    getattr(module, "quiet_exporter_logs", lambda: None)()  # torch.onnx / onnxscript pass logs
    return int(module.run(args))


def cmd_serve(args: argparse.Namespace) -> int:
    """``canonnav serve``: the FastAPI service (``canonnav.server``), imported only here."""
    try:
        from canonnav.server.app import serve
        from canonnav.server.settings import Settings
    except ImportError as exc:
        raise CliError(f"{SERVER_HINT} ({exc})") from None
    flags = {"model_dir": args.model, "host": args.host, "port": args.port, "threads": args.threads,
             "max_concurrency": args.max_concurrency, "max_queue": args.max_queue}
    return serve(Settings(**{k: v for k, v in flags.items() if v is not None}))


COMMANDS = {"plan": cmd_plan, "info": cmd_info, "bench": cmd_bench, "serve": cmd_serve}


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``canonnav`` console script; returns the exit status."""
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        if argv[:1] and argv[0] in DELEGATED:
            logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
            logging.getLogger("canonnav").setLevel(logging.INFO)  # our progress, not onnxscript's passes
            return cmd_delegated(argv[0], argv[1:])
        args = build_parser().parse_args(argv)
        level = (logging.WARNING, logging.INFO, logging.DEBUG)[min(args.verbose, 2)]
        logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")
        return COMMANDS[args.command](args)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2, message already printed)
        return exc.code if isinstance(exc.code, int) else 2
    except (CliError, ValueError, ModelError, OSError) as exc:
        print(f"{PROG}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
