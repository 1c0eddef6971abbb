"""The lean runtime's subcommands: ``canonnav plan``, ``canonnav info``, ``canonnav bench``.

    canonnav plan --image examples/outdoor_path.png --camera examples/outdoor_path.json --viz plan.png
    canonnav plan --image F --fx 381 --fy 381 --cx 319.5 --cy 239.5 --pitch-deg 12 --height 0.6 --goal 8 0.5
    canonnav plan --image F --hfov 80 --pitch-deg 12 --height 0.6 --goal 8 0.5 --json plan.json
    canonnav info [--model DIR]
    canonnav bench [--model DIR] [--runs 20] [--warmup 3] [--profile prof.json]

``plan`` prints a short summary for a person (its warnings included); ``--json`` prints the whole plan as JSON
instead (its warnings then go to stderr), ``--json OUT`` writes it to OUT beside the summary.

Each is an object with ``build_parser(parser)`` and ``run(args)``; the ``canonnav`` front door
(``canonnav.cli``) collects them with the other packages' subcommands. This module imports nothing of the
project above the runtime. User errors raise :class:`CliError` (or InputError / ModelError / OSError).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from .argtypes import at_least, provider_options
from .bench import compare_fused, enable_profiling, format_fused, format_report, run_bench, system_info, write_profile
from .camera import CAMERA_MODELS, Camera
from .camera_file import INTRINSICS, MissingCameraFields, camera_from_dict, goal_from_dict, read_camera_file
from .errors import CliError, InputError
from .imagefile import read_frame
from .manifest import load_manifest
from .planner import Plan, Planner
from .sampler import SCHEDULERS
from .viz import write_image
from .viz_source import draw_plan_views

__all__ = ["bench", "camera_from_args", "format_summary", "info", "load_planner", "model_args", "plan", "read_image"]

PROG = "canonnav"
CAMERA_FIELDS = {"fx": "--fx", "fy": "--fy", "cx": "--cx", "cy": "--cy", "hfov_deg": "--hfov",
                 "pitch_deg": "--pitch-deg", "height_m": "--height", "dist": "--dist", "roll_deg": "--roll-deg",
                 "yaw_deg": "--yaw-deg", "x_m": "--camera-x", "y_m": "--camera-y", "camera_model": "--camera-model"}
"""Camera file key -> the flag that overrides it."""
BENCH_CAMERA = {"width": 640, "height": 480, "hfov_deg": 80.0, "pitch_deg": 12.0, "height_m": 0.6}
BENCH_GOAL = (4.0, 0.0)


def model_args(p: argparse.ArgumentParser) -> None:
    """The flags that choose and run a model: --model, --threads, --providers, ..., -v (``load_planner`` reads
    them)."""
    p.add_argument("--model", type=Path, default=None, help="model directory (default: the embedded model)")
    p.add_argument("--threads", type=at_least(1), default=None, help="onnxruntime intra-op threads")
    p.add_argument("--providers", nargs="+", default=None, metavar="P",
                   help="onnxruntime execution providers in order of preference (default CPUExecutionProvider); "
                        "those not available here are dropped with a warning")
    p.add_argument("--strict-providers", action="store_true",
                   help="refuse (exit 2) instead when a listed provider is not available")
    p.add_argument("--provider-options", type=provider_options, default=None, metavar="JSON",
                   help="a JSON list, one object of onnxruntime provider options per provider (e.g. OpenVINO's "
                        "device_type and load_config; README 'Speed')")
    p.add_argument("--sampler", choices=("auto", "graph", "loop"), default="auto",
                   help="the fused sampler graph (when the model has one) or the per-step loop")
    p.add_argument("--scheduler", choices=SCHEDULERS, default="ddpm",
                   help="ddpm (default): the model's reverse steps, the paper's sampler; ddim: fewer steps on the "
                        "same weights (--steps), a faster mode that changes the plans (docs/speed.md)")
    p.add_argument("--steps", type=at_least(1), default=None,
                   help="reverse steps of --scheduler ddim (of the model's timesteps, spaced evenly from the last)")
    p.add_argument("--eta", type=float, default=0.0,
                   help="--scheduler ddim: 0 (default) deterministic from the initial noise, 1 the DDPM posterior's")
    p.add_argument("-v", "--verbose", action="count", default=0, help="log more (-v info, -vv debug)")


def _camera_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("camera", "intrinsics in pixels, pitch in degrees (down positive), height in m; "
                                       "flags override --camera FILE.json")
    g.add_argument("--camera", type=Path, default=None, metavar="FILE.json",
                   help="JSON with fx, fy, cx, cy (or hfov_deg), pitch_deg, height_m and optional camera_model, dist, "
                        "image_size, roll_deg, yaw_deg, x_m, y_m, goal")
    for name in INTRINSICS:
        g.add_argument(f"--{name}", type=float, default=None)
    g.add_argument("--hfov", dest="hfov_deg", type=float, default=None, metavar="DEG",
                   help="horizontal field of view of the image edge to edge, degrees, instead of --fx --fy --cx --cy "
                        "(a pinhole with square pixels and the principal point at the image centre)")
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
    model_args(p)
    p.add_argument("--seed", type=int, default=0, help="sampler seed (default 0: reproducible)")
    p.add_argument("--json", type=Path, nargs="?", const=Path("-"), default=None, metavar="OUT",
                   help="the whole plan as JSON (candidates, traversability, scores): alone, on stdout instead of "
                        "the summary; --json OUT writes it to OUT ('-': stdout)")
    p.add_argument("--viz", type=Path, default=None, metavar="OUT.png",
                   help="draw the plan: your frame with the candidates projected back, beside the canonical view")
    p.add_argument("--no-candidates", action="store_true", help="leave the B candidates out of the --json output")
    return p


def _info_parser(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    model_args(p)
    return p


def _bench_parser(p: argparse.ArgumentParser) -> argparse.ArgumentParser:
    model_args(p)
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


def _camera_file(path: Path) -> dict[str, Any]:
    try:
        return read_camera_file(path)
    except InputError as exc:
        raise CliError(f"--camera {exc}") from None


def camera_from_args(args: argparse.Namespace, frame_size: tuple[int, int] | None = None
                     ) -> tuple[Camera, tuple[float, float] | None]:
    """Camera from ``--camera FILE.json`` overridden by explicit flags; plus the goal (flag, else file).

    ``frame_size`` (width, height) of the image is the size ``--hfov`` spans. A flag of one kind of intrinsics
    (``--hfov``, or ``--fx``...) replaces the file's other kind; both kinds as flags are refused."""
    data = _camera_file(args.camera) if args.camera is not None else {}
    source = {key: f"{args.camera}" for key in data}
    given = [key for key in CAMERA_FIELDS if getattr(args, key, None) is not None]
    pinhole = [CAMERA_FIELDS[k] for k in INTRINSICS if k in given]
    if "hfov_deg" in given and pinhole:
        raise CliError(f"--hfov and {' '.join(pinhole)} both given: give the horizontal field of view or the "
                       "intrinsics --fx --fy --cx --cy, not both")
    for key in (INTRINSICS if "hfov_deg" in given else ("hfov_deg",) if pinhole else ()):
        data.pop(key, None)
    for key in given:
        data[key], source[key] = getattr(args, key), CAMERA_FIELDS[key]
    try:
        camera = camera_from_dict(data, frame_size)
    except MissingCameraFields as exc:
        flags = [CAMERA_FIELDS[k] + (" (or --hfov)" if k == "cy" and "fx" in exc.fields else "") for k in exc.fields]
        raise CliError(f"missing camera parameters {' '.join(flags)} (flags or --camera FILE.json)") from None
    except InputError as exc:
        raise CliError(f"{exc} (from {source[exc.field]})" if exc.field in source else str(exc)) from exc
    if args.goal is not None:
        return camera, (float(args.goal[0]), float(args.goal[1]))
    return camera, goal_from_dict(data, source=None if args.camera is None else str(args.camera))


def load_planner(args: argparse.Namespace) -> Planner:
    """Planner.load of the ``model_args`` flags, without its warm-up (an untrained model warns; the front door
    logs warnings)."""
    return Planner.load(args.model, providers=args.providers, threads=args.threads, warmup=False,
                        provider_options=args.provider_options, sampler=args.sampler,
                        strict_providers=args.strict_providers, scheduler=args.scheduler, steps=args.steps,
                        eta=args.eta)


def model_block(planner: Planner) -> dict[str, Any]:
    m = planner.manifest
    return {"name": m.name, "schema_version": m.schema_version, "manifest_sha256": m.sha256,
            "trained": planner.trained, "sampler": planner.sampler.describe()}


def format_summary(plan: Plan, model: dict[str, Any], warned: list[str], viz: Path | None = None,
                   json_out: Path | None = None) -> str:
    """The few lines ``canonnav plan`` prints for a person: model, selected candidate, path end, goal, warnings,
    and where the picture and the JSON went."""
    sel, end = plan.selected, plan.path[-1]
    tied = f" ({plan.num_tied} tied)" if plan.num_tied > 1 else ""
    horizon = ("beyond the planning horizon: the plan is a step toward it" if plan.goal_beyond_horizon
               else "within the planning horizon")
    lines = [f"model     {model['name']}" + ("" if model["trained"] else " (UNTRAINED: plans are not meaningful)"),
             f"selected  candidate {sel} of {len(plan.scores)}, score {plan.scores[sel]:.3f}{tied}",
             f"path end  ({end[0]:.2f}, {end[1]:.2f}) m (x forward, y left), {len(plan.path)} waypoints",
             f"goal      ({plan.goal[0]:.2f}, {plan.goal[1]:.2f}) m, {horizon}"
             + ("" if plan.goal_in_view else ", outside the camera's view"),
             f"view      the camera saw {100 * plan.view_fraction:.0f} % of the canonical view"]
    lines += [f"warning   {text}" for text in warned] or ["warnings  none"]
    lines.append(f"picture   {viz}" if viz is not None else "picture   none (--viz OUT.png draws one)")
    if json_out is not None:
        lines.append(f"json      {json_out}")
    return "\n".join(lines)


def _replay(caught: list[warnings.WarningMessage]) -> None:
    """Show recorded warnings the usual way (the front door logs them as ``canonnav: warning: ...``)."""
    for w in caught:
        warnings.showwarning(w.message, w.category, w.filename, w.lineno)


def cmd_plan(args: argparse.Namespace) -> int:
    image = read_image(args.image)
    camera, goal = camera_from_args(args, frame_size=(image.shape[1], image.shape[0]))
    if goal is None:
        raise CliError("no goal: give --goal X Y or a \"goal\" in the --camera file")
    caught: list[warnings.WarningMessage] = []
    try:
        with warnings.catch_warnings(record=True) as caught:  # the summary lists them; --json: stderr
            planner = load_planner(args)
            plan = planner.plan(image, camera, goal, seed=args.seed)
    except BaseException:
        _replay(caught)
        raise
    model = model_block(planner)
    if args.viz is not None:
        write_image(args.viz, draw_plan_views(plan, image, camera, planner.canonical, trained=planner.trained,
                                              unknown_q=planner.manifest.traversability["out_of_view_value"]))
    if args.json is not None:
        text = json.dumps({**plan.to_dict(include_candidates=not args.no_candidates), "model": model})
        if str(args.json) == "-":
            _replay(caught)
            print(text)
            return 0
        args.json.write_text(text + "\n")
    print(format_summary(plan, model, [str(w.message) for w in caught], args.viz, args.json))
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
    camera, goal = camera_from_args(args, frame_size=(image.shape[1], image.shape[0]))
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
