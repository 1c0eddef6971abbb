"""The lean runtime's subcommands: ``canonnav plan``, ``canonnav info``, ``canonnav bench``.

    canonnav plan --image examples/outdoor_path.png --camera examples/outdoor_path.json --viz plan.png
    canonnav plan --image F --fx 381 --fy 381 --cx 319.5 --cy 239.5 --pitch-deg 12 --height 0.6 --goal 8 0.5
    canonnav info [--model DIR]
    canonnav bench [--model DIR] [--runs 20] [--warmup 3] [--profile prof.json]

Each is an object with ``build_parser(parser)`` and ``run(args)``; the ``canonnav`` front door
(``canonnav.cli``) collects them with the other packages' subcommands. This module imports nothing of the
project above the runtime. User errors raise :class:`CliError` (or InputError / ModelError / OSError).
"""

from __future__ import annotations

import argparse
import json
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from .bench import compare_fused, enable_profiling, format_fused, format_report, run_bench, system_info, write_profile
from .camera import CAMERA_MODELS, Camera
from .errors import CliError, InputError
from .imagefile import read_frame
from .manifest import load_manifest
from .planner import Planner
from .viz import draw_plan, write_image

__all__ = ["at_least", "bench", "camera_from_args", "info", "plan", "read_camera_file", "read_image"]

PROG = "canonnav"
CAMERA_FIELDS = {"fx": "--fx", "fy": "--fy", "cx": "--cx", "cy": "--cy", "pitch_deg": "--pitch-deg",
                 "height_m": "--height", "dist": "--dist", "roll_deg": "--roll-deg", "yaw_deg": "--yaw-deg",
                 "x_m": "--camera-x", "y_m": "--camera-y", "camera_model": "--camera-model"}
OPTIONAL_CAMERA_FIELDS = ("dist", "roll_deg", "yaw_deg", "x_m", "y_m", "camera_model")
BENCH_CAMERA = {"width": 640, "height": 480, "hfov_deg": 80.0, "pitch_deg": 12.0, "height_m": 0.6}
BENCH_GOAL = (4.0, 0.0)


def at_least(minimum: int) -> Callable[[str], int]:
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


def _provider_options(text: str) -> list[dict[str, Any]]:
    """argparse type: a JSON list with one object of onnxruntime provider options per provider."""
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise argparse.ArgumentTypeError(f"not valid JSON ({exc}): {text!r}") from None
    if not isinstance(value, list) or not all(isinstance(v, dict) for v in value):
        raise argparse.ArgumentTypeError(f"expected a JSON list of objects, one per provider, got {text!r}")
    return value


def _common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--model", type=Path, default=None, help="model directory (default: the embedded model)")
    p.add_argument("--threads", type=at_least(1), default=None, help="onnxruntime intra-op threads")
    p.add_argument("--providers", nargs="+", default=None, metavar="P",
                   help="onnxruntime execution providers in order of preference (default CPUExecutionProvider); "
                        "those not available here are dropped with a warning")
    p.add_argument("--strict-providers", action="store_true",
                   help="refuse (exit 2) instead when a listed provider is not available")
    p.add_argument("--provider-options", type=_provider_options, default=None, metavar="JSON",
                   help="a JSON list, one object of onnxruntime provider options per provider (e.g. OpenVINO's "
                        "device_type and load_config; README 'Speed')")
    p.add_argument("--sampler", choices=("auto", "graph", "loop"), default="auto",
                   help="the fused sampler graph (when the model has one) or the per-step loop")
    p.add_argument("-v", "--verbose", action="count", default=0, help="log more (-v info, -vv debug)")


def _camera_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("camera", "intrinsics in pixels, pitch in degrees (down positive), height in m; "
                                       "flags override --camera FILE.json")
    g.add_argument("--camera", type=Path, default=None, metavar="FILE.json",
                   help="JSON with fx, fy, cx, cy, pitch_deg, height_m and optional camera_model, dist, image_size, "
                        "roll_deg, yaw_deg, x_m, y_m, goal")
    for name in ("fx", "fy", "cx", "cy"):
        g.add_argument(f"--{name}", type=float, default=None)
    g.add_argument("--pitch-deg", dest="pitch_deg", type=float, default=None)
    g.add_argument("--height", dest="height_m", type=float, default=None, help="above the ground, m")
    g.add_argument("--roll-deg", dest="roll_deg", type=float, default=None,
                   help="mount roll, degrees (REP-103: right side down positive; default 0)")
    g.add_argument("--yaw-deg", dest="yaw_deg", type=float, default=None,
                   help="mount yaw, degrees (left positive; default 0)")
    g.add_argument("--camera-x", dest="x_m", type=float, default=None,
                   help="camera position ahead of the base frame's origin, m (default 0)")
    g.add_argument("--camera-y", dest="y_m", type=float, default=None,
                   help="camera position left of the base frame's origin, m (default 0)")
    g.add_argument("--camera-model", dest="camera_model", default=None, choices=CAMERA_MODELS,
                   help="lens model of --dist: pinhole (OpenCV's standard, default) or fisheye (cv2.fisheye)")
    g.add_argument("--dist", type=float, nargs="+", default=None, metavar="K",
                   help="distortion: OpenCV's k1 k2 p1 p2 [k3 ...], or k1 k2 k3 k4 with --camera-model fisheye")
    g.add_argument("--goal", type=float, nargs=2, default=None, metavar=("X", "Y"),
                   help="goal in the robot frame, m (x forward, y left)")


def _plan_parser(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    p.add_argument("--image", type=Path, required=True, help="image file (read with OpenCV)")
    _camera_args(p)
    _common(p)
    p.add_argument("--seed", type=int, default=0, help="sampler seed (default 0: reproducible)")
    p.add_argument("--json", type=Path, default=None, metavar="OUT",
                   help="write the whole plan as JSON (candidates, traversability, scores) to OUT, '-' for stdout; "
                        "without it a summary is printed")
    p.add_argument("--viz", type=Path, default=None, metavar="OUT.png", help="write a visualization")
    p.add_argument("--no-candidates", action="store_true", help="leave the B candidates out of the --json output")
    return p


def _info_parser(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    _common(p)
    return p


def _bench_parser(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    _common(p)
    p.add_argument("--runs", type=at_least(1), default=20, help="timed plans (default 20)")
    p.add_argument("--warmup", type=at_least(0), default=3, help="untimed plans first (default 3)")
    p.add_argument("--profile", type=Path, default=None, metavar="OUT.json",
                   help="onnxruntime per-node profile, merged into one Chrome-trace JSON")
    p.add_argument("--json", type=Path, default=None, metavar="OUT", help="write the statistics as JSON")
    p.add_argument("--fused", action="store_true",
                   help="also time the model's fused planner.onnx (canonnav fuse) beside the four graphs, alternately")
    p.add_argument("--image", type=Path, default=None,
                   help="benchmark image (needs a camera); default: a synthetic 640x480 one")
    _camera_args(p)
    return p


def read_image(path: Path) -> np.ndarray:
    """``--image`` file -> (H, W, 3) uint8 RGB."""
    if not path.is_file():
        raise CliError(f"--image {path}: no such file")
    try:
        return read_frame(path)  # the service's decoder: EXIF orientation ignored, truncated files refused
    except InputError as exc:
        raise CliError(f"--image {exc}") from None


def read_camera_file(path: Path) -> dict[str, Any]:
    """A camera JSON object (fx, fy, cx, cy, pitch_deg, height_m, optional dist, image_size, goal); CliError
    naming ``--camera`` when it cannot be read or is not an object."""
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
    data = read_camera_file(args.camera) if args.camera is not None else {}
    source = {key: f"{args.camera}" for key in data}
    for key, flag in CAMERA_FIELDS.items():
        if getattr(args, key) is not None:
            data[key], source[key] = getattr(args, key), flag
    missing = [CAMERA_FIELDS[k] for k in CAMERA_FIELDS if k not in OPTIONAL_CAMERA_FIELDS and data.get(k) is None]
    if missing:
        raise CliError(f"missing camera parameters {' '.join(missing)} (flags or --camera FILE.json)")
    size = data.get("image_size")
    try:
        camera = Camera(*(data[k] for k in ("fx", "fy", "cx", "cy", "pitch_deg", "height_m")),
                        dist=data.get("dist"), image_size=tuple(size) if size is not None else None,
                        roll_deg=data.get("roll_deg", 0.0), yaw_deg=data.get("yaw_deg", 0.0),
                        x_m=data.get("x_m", 0.0), y_m=data.get("y_m", 0.0),
                        camera_model=data.get("camera_model", "pinhole"))
    except InputError as exc:
        raise CliError(f"{exc} (from {source[exc.field]})" if exc.field in source else str(exc)) from exc
    if args.goal is not None:
        return camera, _goal(args.goal, "--goal")
    return camera, None if data.get("goal") is None else _goal(data["goal"], str(args.camera))


def load_planner(args: argparse.Namespace) -> Planner:
    """Planner.load of the ``_common`` flags, without its warm-up (an untrained model warns; the front door
    logs warnings)."""
    return Planner.load(args.model, providers=args.providers, threads=args.threads, warmup=False,
                        provider_options=args.provider_options, sampler=args.sampler,
                        strict_providers=args.strict_providers)


def model_block(planner: Planner) -> dict[str, Any]:
    m = planner.manifest
    return {"name": m.name, "schema_version": m.schema_version, "manifest_sha256": m.sha256,
            "trained": planner.trained}


def cmd_plan(args: argparse.Namespace) -> int:
    image = read_image(args.image)
    camera, goal = camera_from_args(args)
    if goal is None:
        raise CliError("no goal: give --goal X Y or a \"goal\" in the --camera file")
    planner = load_planner(args)
    plan = planner.plan(image, camera, goal, seed=args.seed)
    model = model_block(planner)
    if args.viz is not None:
        write_image(args.viz, draw_plan(plan, camera.height_m, planner.canonical, trained=planner.trained,
                                        camera_xy=(camera.x_m, camera.y_m),
                                        unknown_q=planner.manifest.traversability["out_of_view_value"]))
    if args.json is None:
        print(json.dumps({**plan.to_dict(include_candidates=False), "model": model}))
        return 0
    text = json.dumps({**plan.to_dict(include_candidates=not args.no_candidates), "model": model})
    if str(args.json) == "-":
        print(text)
    else:
        args.json.write_text(text + "\n")
        print(json.dumps({**plan.to_dict(include_candidates=False), "model": model, "json": str(args.json)}))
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
    planner = load_planner(args)
    info = system_info(planner)
    with tempfile.TemporaryDirectory(prefix="canonnav-profile-") as tmp:
        if args.profile is not None:
            enable_profiling(planner, tmp)
        result = run_bench(planner, image, camera, goal, runs=args.runs, warmup=args.warmup)
        profile = write_profile(planner, args.profile, args.runs, args.warmup) if args.profile else None
    print(format_report(info, result, profiling=profile is not None))
    fused = None
    if args.fused:
        from .fused import FusedPlanner

        runner = FusedPlanner(planner.manifest, providers=planner.providers, threads=planner.threads)
        fused = compare_fused(planner, runner, image, camera, goal, runs=args.runs, warmup=args.warmup)
        print(format_fused(fused))
    if profile is not None:
        print(f"\nonnxruntime profile: {args.profile}; top nodes by kernel time per plan:")
        for n in profile["nodes"][:8]:
            print(f"  {n['ms_per_plan']:8.2f} ms  {n['graph']}/{n['node']} ({n['op']}, {n['calls']} calls)")
    if args.json is not None:
        extra = {"fused": fused} if fused is not None else {}
        args.json.write_text(json.dumps({"system": info, **result, **extra}, indent=2) + "\n")
    return 0


class Subcommand(NamedTuple):
    """What the front door needs of a subcommand: add its arguments, then run it (exit status)."""

    build_parser: Callable[[argparse.ArgumentParser], argparse.ArgumentParser]
    run: Callable[[argparse.Namespace], int]


plan = Subcommand(_plan_parser, cmd_plan)
info = Subcommand(_info_parser, cmd_info)
bench = Subcommand(_bench_parser, cmd_bench)
