"""``canonnav replay BAG``: plan on a recorded drive as the robot would have, and write the plans as a bag and a video.

Reads a ROS 1 ``.bag`` or a ROS 2 bag (sqlite3 or MCAP) with ``rosbags``, no ROS install. Topics are found by
type when there is one candidate (``--image-topic`` and the others choose among several). Two passes: the
first reads ``/tf``, ``/tf_static`` and odometry (so TF at an image's stamp is interpolated from both sides,
as a live node that waits for TF would); the second plans on the images at ``--rate`` with CameraInfo and goals
as they arrive, carrying the last path into each new frame for the temporal-consistency score.

The output bag (``--out``; ROS 2 MCAP by default) holds the input's TF and, stamped with each planned image:
``/canonnav/path`` (``nav_msgs/Path``), ``/canonnav/markers`` (``visualization_msgs/MarkerArray``) and
``/canonnav/image`` (the frame with the plan drawn on it); ``--video`` writes the two-panel picture of
``canonnav plan --viz`` per plan as an mp4.
"""

from __future__ import annotations

import argparse
import json
import logging
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from canonnav.runtime import CliError, InputError, load_camera_file
from canonnav.runtime.argtypes import new_parser
from canonnav.runtime.cli import load_planner, model_args
from canonnav.runtime.viz_source import draw_plan_views

from .adapter import AdapterConfig, AdapterError, PlanningAdapter, PlanResult
from .bag import FORMATS, BagWriter, bag_format, open_bag
from .kit import stamp_ns
from .messages import annotated_image, plan_markers, plan_path, rgb_to_image, transform_stamped
from .transforms import CONVENTIONS, TransformBuffer

__all__ = ["IMAGE_TYPES", "ReplaySummary", "Topics", "build_parser", "find_topics", "replay", "run"]

log = logging.getLogger(__name__)

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")
OUTPUT_TOPICS = {"path": "/canonnav/path", "markers": "/canonnav/markers", "image": "/canonnav/image"}


@dataclass(frozen=True)
class Topics:
    image: str
    camera_info: str | None
    odometry: str | None
    goal: str | None


def _pick(conns: list[Any], types: tuple[str, ...], wanted: str | None, what: str, flag: str,
          required: bool) -> str | None:
    topics = sorted({c.topic for c in conns if c.msgtype in types})
    if wanted is not None:
        if wanted not in {c.topic for c in conns}:
            raise CliError(f"{flag} {wanted}: no such topic in the bag (its {what} topics: "
                           f"{', '.join(topics) or 'none'})")
        return wanted
    if len(topics) == 1:
        return topics[0]
    if len(topics) > 1:
        raise CliError(f"the bag has several {what} topics ({', '.join(topics)}): choose one with {flag}")
    if required:
        raise CliError(f"the bag has no {what} topic ({' or '.join(types)})")
    return None


def find_topics(connections: list[Any], image: str | None = None, camera_info: str | None = None,
                odometry: str | None = None, goal: str | None = None) -> Topics:
    """The replay's topics: each given one, or the only one of its type (CliError when ambiguous or missing).

    The CameraInfo beside an image topic ``.../image_raw[/compressed]`` is ``.../camera_info`` when several exist.
    """
    image_topic = _pick(connections, IMAGE_TYPES, image, "image", "--image-topic", True)
    assert image_topic is not None
    infos = {c.topic for c in connections if c.msgtype == "sensor_msgs/msg/CameraInfo"}
    if camera_info is None and len(infos) > 1:
        parts = image_topic.removesuffix("/compressed").rsplit("/", 1)[0]
        camera_info = f"{parts}/camera_info" if f"{parts}/camera_info" in infos else None
    info_topic = _pick(connections, ("sensor_msgs/msg/CameraInfo",), camera_info, "CameraInfo",
                       "--camera-info-topic", False)
    odom_topic = _pick(connections, ("nav_msgs/msg/Odometry",), odometry, "odometry", "--odom-topic", False)
    goal_topic = None
    if goal is not None:
        goal_topic = _pick(connections, ("geometry_msgs/msg/PoseStamped",), goal, "goal", "--goal-topic", True)
    return Topics(image_topic, info_topic, odom_topic, goal_topic)


@dataclass
class ReplaySummary:
    """What a replay did (``to_dict`` is the ``--json`` output)."""

    bag: str
    topics: Topics
    frames: int = 0  # images read
    plans: int = 0
    skipped: dict[str, int] = field(default_factory=dict)  # reason -> count
    first_error: dict[str, str] = field(default_factory=dict)  # reason -> its first message
    latency_ms: list[float] = field(default_factory=list)
    wall_s: float = 0.0
    bag_span_s: float = 0.0  # first to last planned image stamp
    out: str | None = None
    video: str | None = None

    def skip(self, reason: str, message: str) -> None:
        self.skipped[reason] = self.skipped.get(reason, 0) + 1
        self.first_error.setdefault(reason, message)

    def to_dict(self) -> dict[str, Any]:
        lat = np.asarray(self.latency_ms) if self.latency_ms else np.full(1, np.nan)
        return {"bag": self.bag, "topics": vars(self.topics), "frames": self.frames, "plans": self.plans,
                "skipped": self.skipped, "first_error": self.first_error,
                "latency_ms": {"p50": round(float(np.percentile(lat, 50)), 2),
                               "p99": round(float(np.percentile(lat, 99)), 2)},
                "wall_s": round(self.wall_s, 3),
                "frames_per_s": round(self.frames / self.wall_s, 3) if self.wall_s else None,
                "plans_per_s": round(self.plans / self.wall_s, 3) if self.wall_s else None,
                "plan_rate_hz": round((self.plans - 1) / self.bag_span_s, 3) if self.bag_span_s else None,
                "out": self.out, "video": self.video}

    def format(self) -> str:
        d = self.to_dict()
        skipped = ", ".join(f"{n} {r}" for r, n in sorted(self.skipped.items())) or "none"
        lines = [f"bag        {self.bag}  (image {self.topics.image}, camera_info {self.topics.camera_info}, "
                 f"odometry {self.topics.odometry})",
                 f"frames     {self.frames} read, {self.plans} planned, skipped: {skipped}",
                 f"latency    p50 {d['latency_ms']['p50']} ms, p99 {d['latency_ms']['p99']} ms per plan",
                 f"throughput {d['frames_per_s']} frames/s, {d['plans_per_s']} plans/s over {d['wall_s']} s; "
                 f"plan rate in bag time {d['plan_rate_hz']} Hz"]
        lines += [f"why        {r}: {m}" for r, m in self.first_error.items()]
        lines += [f"wrote      {p}" for p in (self.out, self.video) if p]
        return "\n".join(lines)


def _copy_tf(kit: Any, msg: Any) -> Any:
    """A TFMessage re-made with the output's message types."""
    return kit.new("tf2_msgs/msg/TFMessage", transforms=[
        transform_stamped(kit, stamp_ns(t.header.stamp), t.header.frame_id, t.child_frame_id,
                          (t.transform.translation.x, t.transform.translation.y, t.transform.translation.z),
                          (t.transform.rotation.x, t.transform.rotation.y, t.transform.rotation.z,
                           t.transform.rotation.w)) for t in msg.transforms])


def _write_plan(bag: BagWriter, result: PlanResult, base_frame: str, unknown_q: float, image: bool) -> None:
    kit = bag.kit
    header = kit.new("std_msgs/msg/Header", stamp=kit.time(result.stamp_ns), frame_id=base_frame)
    bag.write(OUTPUT_TOPICS["path"], "nav_msgs/msg/Path", result.stamp_ns, plan_path(kit, header, result.plan.path))
    bag.write(OUTPUT_TOPICS["markers"], "visualization_msgs/msg/MarkerArray", result.stamp_ns,
              plan_markers(kit, header, result.plan, unknown_q))
    if not image:
        return
    picture = annotated_image(result.plan, result.image, result.camera, unknown_q)
    image_header = kit.new("std_msgs/msg/Header", stamp=kit.time(result.stamp_ns), frame_id=base_frame)
    bag.write(OUTPUT_TOPICS["image"], "sensor_msgs/msg/Image", result.stamp_ns,
              rgb_to_image(kit, image_header, picture))


def replay(bag: str | Path, planner: Any, config: AdapterConfig, topics: dict[str, str | None] | None = None,
           rate_hz: float | None = None, out: str | Path | None = None, fmt: str = "mcap",
           video: str | Path | None = None, progress: bool = False, on_plan: Any = None,
           overwrite: bool = False, image: bool = True) -> ReplaySummary:
    """Replay ``bag`` through ``PlanningAdapter(planner, config)``; ``rate_hz`` None plans on every image;
    ``image`` False leaves the annotated image out of the output bag (drawing it is most of the output's cost).

    ``on_plan(result)`` is called with each ``PlanResult`` (tests, custom sinks)."""
    t_start = time.perf_counter()
    with open_bag(bag) as reader:
        found = find_topics(reader.connections, **(topics or {}))
        summary = ReplaySummary(str(bag), found)
        adapter = PlanningAdapter(planner, config, TransformBuffer(cache_s=math.inf))
        tf_conns = [c for c in reader.connections if c.msgtype in TF_TYPES]
        odom_conns = [c for c in reader.connections if c.topic == found.odometry]
        for conn, _, raw in reader.messages(connections=tf_conns + odom_conns):
            msg = reader.deserialize(raw, conn.msgtype)
            if conn.msgtype in TF_TYPES:
                adapter.on_tf(msg, static=conn.topic.endswith("tf_static"))
            else:
                adapter.on_odometry(msg)
        wanted = {found.image, found.camera_info, found.goal}
        conns = [c for c in reader.connections if c.topic in wanted] + (tf_conns if out is not None else [])
        images = sum(c.msgcount for c in conns if c.topic == found.image)
        base_frame = adapter.base_frame
        unknown_q = planner.manifest.traversability["out_of_view_value"]
        writer = BagWriter(out, fmt, overwrite=overwrite) if out is not None else None
        video_writer = None
        bar = _progress(images, progress)
        last_planned: int | None = None
        first_planned: int | None = None
        try:
            if writer is not None:
                writer.__enter__()
            for conn, _, raw in reader.messages(connections=conns):
                msg = reader.deserialize(raw, conn.msgtype)
                if conn.msgtype in TF_TYPES:
                    if writer is not None:
                        writer.write(conn.topic, "tf2_msgs/msg/TFMessage", _tf_stamp(msg), _copy_tf(writer.kit, msg),
                                     latching=conn.topic.endswith("tf_static"))
                    continue
                if conn.topic == found.camera_info:
                    adapter.on_camera_info(msg)
                    continue
                if conn.topic == found.goal:
                    adapter.on_goal(msg)
                    continue
                summary.frames += 1
                bar.update(1)
                stamp = stamp_ns(msg.header.stamp)
                if rate_hz is not None and last_planned is not None and stamp - last_planned < 1e9 / rate_hz - 1e6:
                    summary.skip("rate", f"--rate {rate_hz:g} Hz: images between two plans are not planned on")
                    continue
                try:
                    result = adapter.plan(msg)
                except AdapterError as exc:
                    summary.skip(exc.what, str(exc))
                    continue
                except InputError as exc:
                    summary.skip("camera", f"{exc.field}: {exc}")
                    continue
                last_planned, first_planned = stamp, first_planned if first_planned is not None else stamp
                summary.plans += 1
                summary.latency_ms.append(result.latency_ms)
                if on_plan is not None:
                    on_plan(result)
                if writer is not None:
                    _write_plan(writer, result, base_frame, unknown_q, image)
                if video is not None:
                    picture = draw_plan_views(result.plan, result.image, result.camera, planner.canonical,
                                              planner.trained, unknown_q=unknown_q)
                    if video_writer is None:
                        video_writer = _video(video, rate_hz or 2.0, picture.shape)
                    video_writer.write(cv2.cvtColor(picture, cv2.COLOR_RGB2BGR))
        finally:
            bar.close()
            if writer is not None:
                writer.__exit__(None, None, None)
            if video_writer is not None:
                video_writer.release()
    summary.wall_s = time.perf_counter() - t_start
    summary.bag_span_s = (last_planned - first_planned) / 1e9 if summary.plans > 1 else 0.0
    summary.out = str(out) if out is not None else None
    summary.video = str(video) if video_writer is not None else None
    return summary


def _tf_stamp(msg: Any) -> int:
    return max((stamp_ns(t.header.stamp) for t in msg.transforms), default=0)


def _video(path: str | Path, fps: float, shape: tuple[int, ...]) -> Any:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (shape[1], shape[0]))
    if not writer.isOpened():
        raise CliError(f"--video {path}: OpenCV cannot write an mp4 there")
    return writer


def _progress(total: int, enabled: bool) -> Any:
    from tqdm import tqdm

    return tqdm(total=total, unit="frame", desc="replay", disable=not enabled)


def _goal(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--goal takes X,Y in metres, got {text!r}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise argparse.ArgumentTypeError(f"--goal must be finite, got {text!r}")
    return x, y


def build_parser(p: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    p = p or new_parser("canonnav replay", __doc__.split("\n\n")[0])
    p.add_argument("bag", type=Path, help="a ROS 1 .bag file or a ROS 2 bag directory (sqlite3 or MCAP)")
    t = p.add_argument_group("topics", "found by type when the bag has one of each")
    t.add_argument("--image-topic", default=None, help="sensor_msgs/Image or CompressedImage")
    t.add_argument("--camera-info-topic", default=None, help="sensor_msgs/CameraInfo of those images")
    t.add_argument("--odom-topic", default=None, help="nav_msgs/Odometry (TF's odom -> base frame is used too)")
    goal = t.add_mutually_exclusive_group(required=True)
    goal.add_argument("--goal", type=_goal, default=None, metavar="X,Y",
                      help="a goal fixed in the odometry frame (--fixed-frame), metres")
    goal.add_argument("--goal-topic", default=None, help="geometry_msgs/PoseStamped goals, in any frame TF knows")
    f = p.add_argument_group("frames")
    f.add_argument("--base-frame", default=None,
                   help="the robot's base frame (default: base_footprint if TF has it, else base_link)")
    f.add_argument("--base-height", type=float, default=0.0, metavar="M",
                   help="the base frame's height above the ground (0 for base_footprint)")
    f.add_argument("--camera-frame", default=None, help="the camera's TF frame (default: the image's frame_id)")
    f.add_argument("--camera-convention", choices=CONVENTIONS, default="optical",
                   help="axes of the camera frame: optical (z forward, x right, y down) or body (x forward)")
    f.add_argument("--fixed-frame", default="odom", help="the frame fixed in the world (default odom)")
    f.add_argument("--rectified", action="store_true", help="the images are rectified: CameraInfo's P, no distortion")
    f.add_argument("--camera", type=Path, default=None, metavar="FILE.json",
                   help="the camera by hand (canonnav plan's camera file), instead of CameraInfo and TF")
    p.add_argument("--rate", type=float, default=None, metavar="HZ", help="plans per second of bag time "
                   "(default: every image)")
    p.add_argument("--seed", type=int, default=0, help="the first plan's sampler seed (plan k: seed + k)")
    p.add_argument("--out", type=Path, default=None, help="write the plans as a bag here")
    p.add_argument("--format", choices=FORMATS, default="mcap", help="the output bag's format (default mcap)")
    p.add_argument("--overwrite", action="store_true", help="replace --out if it exists")
    p.add_argument("--no-image", action="store_true", help="leave the annotated image out of --out")
    p.add_argument("--video", type=Path, default=None, metavar="OUT.mp4", help="the plan pictures as a video")
    p.add_argument("--json", type=Path, default=None, metavar="OUT", help="the summary as JSON (- for stdout)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    model_args(p)
    return p


def run(args: argparse.Namespace) -> int:
    if args.rate is not None and not (math.isfinite(args.rate) and args.rate > 0):
        raise CliError(f"--rate must be a positive number of Hz, got {args.rate!r}")
    try:
        bag_format(args.bag)
    except FileNotFoundError as exc:
        raise CliError(str(exc)) from None
    camera = load_camera_file(args.camera).camera if args.camera is not None else None
    try:
        config = AdapterConfig(base_frame=args.base_frame, base_height_m=args.base_height,
                               camera_frame=args.camera_frame, camera_convention=args.camera_convention,
                               fixed_frame=args.fixed_frame, goal_xy=args.goal, rectified=args.rectified,
                               seed=args.seed, camera=camera)
    except ValueError as exc:
        raise CliError(str(exc)) from None
    planner = load_planner(args)
    topics = {"image": args.image_topic, "camera_info": args.camera_info_topic, "odometry": args.odom_topic,
              "goal": args.goal_topic}
    try:
        summary = replay(args.bag, planner, config, topics, args.rate, args.out, args.format, args.video,
                         progress=not args.no_progress, overwrite=args.overwrite, image=not args.no_image)
    except (ValueError, FileExistsError) as exc:  # the output's path; input errors are counted per frame
        raise CliError(str(exc)) from None
    if summary.plans == 0:  # nothing to show: say why in one line
        if summary.frames == 0:
            raise CliError(f"no plan made: the bag has no message on {summary.topics.image}")
        reason = max(summary.skipped, key=summary.skipped.get)
        raise CliError(f"no plan made from {summary.frames} images: {summary.first_error[reason]}")
    if args.json is not None:
        text = json.dumps(summary.to_dict(), indent=2)
        if str(args.json) == "-":
            print(text)
            return 0
        args.json.write_text(text + "\n")
    print(summary.format())
    return 0
