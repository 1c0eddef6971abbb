"""The closed-loop benchmark (paper Sec. 4.1-4.3): subgoals along reference paths, replanning, pure pursuit.

Per family, reference paths are split into subgoals at fixed intervals (outdoor 6 / 12 / 20 m, indoor
6 / 9 / 12 m). The robot replans at ``replan_hz``, follows the selected path with pure pursuit at
``control_hz`` and succeeds on a subgoal when it comes within ``success_radius_m`` before the timeout;
after a failure it is respawned at that subgoal and goes on to the next. Metrics per interval: subgoal
success rate (SR, %) and collisions per 100 m travelled, over every camera configuration and seed.
"""

from __future__ import annotations

import dataclasses
import itertools
import logging
import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from tqdm import tqdm

from .camera import CameraConfig
from .control import pure_pursuit
from .expert import Expert, ExpertConfig
from .planners import Observation
from .robot import Robot, RobotConfig, to_robot_frame, to_world_frame
from .routes import Subgoal, reference_paths, split_subgoals
from .worlds import World, make_world

__all__ = ["INTERVALS_M", "HEIGHTS_M", "BenchCase", "BenchConfig", "BenchContext", "BumperRecovery", "SubgoalOutcome",
           "SubgoalResult", "EpisodeFrame", "bench_cases", "comparable_settings", "merge_results", "paper_cameras",
           "quick_cameras", "wide_cameras", "preset_config", "setup", "run_benchmark", "run_route", "run_subgoal",
           "summarize", "sr_by"]

log = logging.getLogger(__name__)

INTERVALS_M = {"outdoor": (6.0, 12.0, 20.0), "indoor": (6.0, 9.0, 12.0)}
HEIGHTS_M = {"outdoor": (0.55, 0.75), "indoor": (0.45, 0.65)}
PAPER_HFOV_DEG, PAPER_PITCH_DEG = (70.0, 80.0, 90.0), (0.0, 10.0, 20.0)


def paper_cameras(family: str) -> tuple[CameraConfig, ...]:
    """The paper's 18 configurations: hFoV 70 / 80 / 90 x pitch 0 / 10 / 20 x the family's two heights."""
    return tuple(CameraConfig(f, p, h) for f, p, h in itertools.product(PAPER_HFOV_DEG, PAPER_PITCH_DEG,
                                                                         HEIGHTS_M[family]))


def wide_cameras(family: str) -> tuple[CameraConfig, ...]:
    """The paper's 18 plus 8 cameras outside every training rig of the cross-platform split
    (``sim.generate.TRAINING_RIGS``: hFoV 62-105 deg, pitch 4-22 deg, height 0.42-0.95 m): narrower (55) and
    wider (110) lenses, level-up (-5) and steeper (30) pitch, lower (0.4 m) and taller (1.2 m) mounts, and
    two corners that combine them."""
    mid = round(sum(HEIGHTS_M[family]) / 2, 3)
    extra = ((55.0, 10.0, mid), (110.0, 10.0, mid), (80.0, -5.0, mid), (80.0, 30.0, mid), (80.0, 10.0, 0.4),
             (80.0, 10.0, 1.2), (55.0, 30.0, 0.4), (110.0, -5.0, 1.2))
    return paper_cameras(family) + tuple(CameraConfig(*c) for c in extra)


def quick_cameras(family: str) -> tuple[CameraConfig, ...]:
    lo, hi = HEIGHTS_M[family]
    return CameraConfig(70.0, 0.0, lo), CameraConfig(90.0, 20.0, hi)


@dataclass(frozen=True)
class BenchConfig:
    """One family's benchmark: world, reference paths, cameras, protocol constants."""

    family: str
    cameras: tuple[CameraConfig, ...]
    intervals_m: tuple[float, ...]
    routes: int = 10  # reference paths
    route_length_m: float = 60.0
    world_seed: int = 1000  # benchmark worlds are seeded apart from the generator's (0, 1, ...)
    seeds: int = 1  # repeats of every case (planner sampling noise, start heading jitter)
    resolution: tuple[int, int] = (320, 240)
    control_hz: float = 10.0
    replan_hz: float = 2.0
    success_radius_m: float = 1.0
    timeout_base_s: float = 10.0
    timeout_factor: float = 2.5  # timeout = base + factor * interval / max speed
    lookahead_m: float = 0.8
    start_jitter_deg: float = 5.0
    robot: RobotConfig = RobotConfig()
    expert: ExpertConfig = ExpertConfig()
    preset: str = "custom"
    # Bumper recovery (off at 0): after ``recovery_after_s`` of unbroken contact in which the robot moved less
    # than ``RECOVERY_MIN_MOVE_M`` (wedged, not sliding), it backs straight up ``recovery_backup_m`` at
    # ``RECOVERY_SPEED_FRAC`` of its top speed (stopping early if it touches something behind), then replans.
    recovery_backup_m: float = 0.0
    recovery_after_s: float = 1.0
    # Run only these of ``intervals_m`` (empty: all). The reference paths are laid for all of ``intervals_m``
    # either way, so a run of one interval drives the same subgoals as that interval of a full run.
    only_intervals_m: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        extra = [d for d in self.only_intervals_m if d not in self.intervals_m]
        if extra:
            raise ValueError(f"only_intervals_m must be among intervals_m {self.intervals_m}, got {extra[0]!r}")
        if not self.recovery_backup_m >= 0:
            raise ValueError(f"recovery_backup_m must be >= 0, got {self.recovery_backup_m!r}")
        if not self.recovery_after_s > 0:
            raise ValueError(f"recovery_after_s must be > 0, got {self.recovery_after_s!r}")

    @property
    def run_intervals_m(self) -> tuple[float, ...]:
        """The intervals this run drives."""
        return tuple(d for d in self.intervals_m if d in self.only_intervals_m) if self.only_intervals_m \
            else self.intervals_m

    def timeout_s(self, interval_m: float) -> float:
        return self.timeout_base_s + self.timeout_factor * interval_m / self.robot.max_speed

    def to_json(self) -> dict[str, Any]:
        """The config as JSON; a camera's lens and position fields appear only when set, so the settings (and
        the resume keys of ``sim eval --ray --resume``) of runs made before those fields existed stay the same;
        the recovery settings likewise appear only when the recovery is on."""
        config = dataclasses.asdict(self)
        if self.recovery_backup_m == 0:
            config = {k: v for k, v in config.items() if not k.startswith("recovery_")}
        if not self.only_intervals_m:
            del config["only_intervals_m"]
        return _without_defaults(config, ("camera_model", "dist", "x_m", "y_m"))


CAMERA_DEFAULTS = {f.name: f.default for f in dataclasses.fields(CameraConfig) if f.default is not dataclasses.MISSING}
"""The optional fields of a benchmark camera and their defaults (roll, yaw, lens, mount position)."""


def _without_defaults(config: dict[str, Any], names: Iterable[str]) -> dict[str, Any]:
    """``config`` with the camera fields ``names`` dropped from each camera where they hold their default."""
    drop = {k: CAMERA_DEFAULTS[k] for k in names}
    cams = [{k: v for k, v in cam.items() if k not in drop or v != drop[k]} for cam in config.get("cameras", [])]
    return {**config, "cameras": cams}


def comparable_settings(config: dict[str, Any]) -> dict[str, Any]:
    """A run's ``to_json`` settings with every optional camera field at its default dropped: runs written before
    a camera field existed (roll and yaw, the lens, the mount position) compare equal to runs that write it.
    A run without recovery settings ran without recovery."""
    config = {"recovery_backup_m": 0.0, **config}
    if not config["recovery_backup_m"]:
        config = {k: v for k, v in config.items() if not k.startswith("recovery_")}
    if not config.get("only_intervals_m"):
        config.pop("only_intervals_m", None)
    return _without_defaults(config, CAMERA_DEFAULTS)


def preset_config(family: str, preset: str, cameras: tuple[CameraConfig, ...] | None = None,
                  seeds: int = 1, **overrides: Any) -> BenchConfig:
    """``paper`` (18 cameras, 10 paths), ``wide`` (those and 8 unseen cameras, ``wide_cameras``) or ``quick``
    (2 cameras, one short path: seconds, a CI test)."""
    if family not in INTERVALS_M:
        raise ValueError(f"family must be one of {tuple(INTERVALS_M)}, got {family!r}")
    if preset in ("paper", "wide"):
        base = dict(routes=10, route_length_m=60.0 if family == "outdoor" else 48.0)
        cams = paper_cameras(family) if preset == "paper" else wide_cameras(family)
    elif preset == "quick":
        base = dict(routes=1, route_length_m=20.0 if family == "outdoor" else 12.0)
        cams = quick_cameras(family)
    else:
        raise ValueError(f"configs must be 'paper', 'wide' or 'quick', got {preset!r}")
    base.update(overrides)
    return BenchConfig(family=family, cameras=tuple(cameras) if cameras else cams, intervals_m=INTERVALS_M[family],
                       seeds=seeds, preset=preset, **base)


@dataclass
class SubgoalResult:
    planner: str
    family: str
    camera: str
    hfov_deg: float
    pitch_deg: float
    height_m: float
    interval_m: float
    route: int
    index: int
    seed: int
    success: bool
    collisions: int
    distance_m: float
    time_s: float
    recoveries: int = 0  # bumper back-ups (BenchConfig.recovery_backup_m); 0 in runs made before it existed


@dataclass
class EpisodeFrame:
    """One replanning step of a recorded episode (for the image strip)."""

    pose: tuple[float, float, float]
    goal: tuple[float, float]
    image: np.ndarray | None
    path: np.ndarray  # (M, 2) robot frame at this pose
    candidates: np.ndarray | None
    trajectory: list[tuple[float, float]] = field(default_factory=list)  # executed so far, world


@dataclass
class BenchContext:
    """What every route run of one benchmark config shares, built once by ``setup``.

    Args:
        world: the benchmark world (``make_world(cfg.family, cfg.world_seed)`` unless given to ``setup``).
        expert: the world's expert (oracle paths, reference paths).
        cfg: the benchmark config the context was built for.
        renderer: a ``render.WorldRenderer`` of ``world`` at ``cfg.resolution``, or None when no planner needs
            images and no episode is recorded.
    """

    world: World
    expert: Expert
    cfg: BenchConfig
    renderer: Any


@dataclass(frozen=True)
class SubgoalOutcome:
    """How one drive toward a subgoal ended (``run_subgoal``); ``run_route`` adds the case to make a
    ``SubgoalResult``.

    Args:
        success: came within ``success_radius_m`` of the goal before the timeout.
        collisions: contact events on the way.
        distance_m: distance driven (backing up included).
        time_s: control steps taken times the control period.
        recoveries: bumper back-ups (0 with the recovery off).
    """

    success: bool
    collisions: int
    distance_m: float
    time_s: float
    recoveries: int


RECOVERY_MIN_MOVE_M = 0.05
"""Contact with less net motion than this over ``recovery_after_s`` is wedged (sliding along moves more)."""
RECOVERY_SPEED_FRAC = 0.5
"""Backing-up speed as a fraction of the robot's top speed."""


@dataclass
class BumperRecovery:
    """The bumper back-up of one subgoal drive (``BenchConfig.recovery_backup_m`` > 0): detects a wedged robot
    and counts down the control steps of backing straight up.

    Args:
        wedge_steps: control steps of unbroken contact after which the net motion is checked.
        backup_steps: control steps of one back-up.
        speed: backing-up speed, m/s (negative: backwards).
        contact_since: (step, x, y) where the current contact window began; None out of contact.
        left: control steps of backing up left (0: driving).
        count: back-ups so far.
    """

    wedge_steps: int
    backup_steps: int
    speed: float
    contact_since: tuple[int, float, float] | None = None
    left: int = 0
    count: int = 0

    @classmethod
    def from_config(cls, cfg: BenchConfig) -> BumperRecovery | None:
        """The recovery ``cfg`` asks for; None when it is off."""
        if cfg.recovery_backup_m <= 0:
            return None
        speed, dt = -RECOVERY_SPEED_FRAC * cfg.robot.max_speed, 1.0 / cfg.control_hz
        return cls(wedge_steps=max(1, round(cfg.recovery_after_s * cfg.control_hz)),
                   backup_steps=max(1, math.ceil(cfg.recovery_backup_m / (-speed * dt))), speed=speed)

    @property
    def backing(self) -> bool:
        return self.left > 0

    def observe(self, k: int, in_contact: bool, x: float, y: float) -> bool:
        """After drive step ``k`` at (x, y): start a back-up (True) if the robot has been in contact for
        ``wedge_steps`` and moved less than ``RECOVERY_MIN_MOVE_M``; sliding along restarts the window."""
        if not in_contact:
            self.contact_since = None
        elif self.contact_since is None:
            self.contact_since = (k, x, y)
        elif k - self.contact_since[0] >= self.wedge_steps:
            if math.hypot(x - self.contact_since[1], y - self.contact_since[2]) < RECOVERY_MIN_MOVE_M:
                self.left, self.count = self.backup_steps, self.count + 1
                return True
            self.contact_since = (k, x, y)
        return False

    def back_up(self, robot: Robot, dt: float) -> bool:
        """One control step straight back; True when the back-up is over (its distance done, or the robot
        touched something behind it)."""
        robot.step(self.speed, 0.0, dt)
        self.left = 0 if robot.in_contact else self.left - 1
        if self.left == 0:
            self.contact_since = None
            return True
        return False


def _plan_once(ctx: BenchContext, planner, robot: Robot, sg: Subgoal, cam, prev_world, seed: int, record):
    pose = robot.pose
    needs = planner.needs_image or (record is not None and ctx.renderer is not None)
    image = ctx.renderer.render(pose, cam, mask=False).rgb if needs else None
    prev = None  # the last selected path, for the temporal-consistency score, when it has the planner's shape
    if prev_world is not None and planner.num_waypoints is not None and len(prev_world) == planner.num_waypoints:
        prev = to_robot_frame(prev_world, pose)
    obs = Observation(pose=pose, goal_world=sg.goal, goal_xy=to_robot_frame(np.array(sg.goal), pose), camera=cam,
                      image=image if planner.needs_image else None, previous_path=prev, seed=seed)
    dec = planner.plan(obs)
    if record is not None:
        record(EpisodeFrame(pose=pose, goal=sg.goal, image=image, path=dec.path, candidates=dec.candidates))
    return to_world_frame(dec.path, pose)


@dataclass
class _Pursuit:
    """Replanning every ``every`` control steps and pure pursuit of the selected path in between."""

    ctx: BenchContext
    planner: Any
    sg: Subgoal
    cam: Any
    rng: np.random.Generator
    record: Callable[[EpisodeFrame], None] | None
    every: int
    next_plan: int = 0  # the control step of the next replan
    path_world: np.ndarray | None = None  # (M, 2) the selected path, world frame

    def replan(self, robot: Robot, k: int) -> None:
        """A new path at step ``k`` (one draw of ``rng``: the planner's seed), the next due ``every`` later."""
        seed = int(self.rng.integers(2**31))
        self.path_world = _plan_once(self.ctx, self.planner, robot, self.sg, self.cam, self.path_world, seed,
                                     self.record)
        self.next_plan = k + self.every

    def drive(self, robot: Robot, k: int, dt: float) -> None:
        """Control step ``k``: replan if due, then one pure-pursuit step along the selected path."""
        if k >= self.next_plan:
            self.replan(robot, k)
        rc = self.ctx.cfg.robot
        v, w = pure_pursuit(to_robot_frame(self.path_world, robot.pose), self.ctx.cfg.lookahead_m, rc.max_speed,
                            rc.max_turn)
        robot.step(v, w, dt)


def run_subgoal(ctx: BenchContext, planner, robot: Robot, sg: Subgoal, cam, rng: np.random.Generator,
                record: Callable[[EpisodeFrame], None] | None = None,
                trace: list | None = None) -> SubgoalOutcome:
    """Drive toward one subgoal until it is reached or the timeout.

    Replans every ``control_hz / replan_hz`` control steps. With ``recovery_backup_m`` > 0 a wedged robot
    (in contact for ``recovery_after_s`` without moving ``RECOVERY_MIN_MOVE_M``) backs straight up and
    replans at once; the time spent backing up counts toward the timeout."""
    cfg = ctx.cfg
    dt = 1.0 / cfg.control_hz
    steps = int(math.ceil(cfg.timeout_s(sg.interval_m) / dt))
    pursuit = _Pursuit(ctx, planner, sg, cam, rng, record, every=max(1, round(cfg.control_hz / cfg.replan_hz)))
    recovery = BumperRecovery.from_config(cfg)
    c0, d0 = robot.collisions, robot.distance_m
    success = False
    for k in range(steps + 1):
        if math.hypot(robot.pose[0] - sg.goal[0], robot.pose[1] - sg.goal[1]) <= cfg.success_radius_m:
            success = True
            break
        if k == steps:
            break
        if recovery is not None and recovery.backing:
            if recovery.back_up(robot, dt):
                pursuit.next_plan = k + 1  # replan at once
        else:
            pursuit.drive(robot, k, dt)
            if recovery is not None:
                recovery.observe(k, robot.in_contact, robot.pose[0], robot.pose[1])
        if trace is not None:
            trace.append(robot.pose[:2])
    return SubgoalOutcome(success=success, collisions=robot.collisions - c0, distance_m=robot.distance_m - d0,
                          time_s=k * dt, recoveries=recovery.count if recovery is not None else 0)


def case_entropy(seed: int, route: int, interval_m: float, camera: CameraConfig) -> list[int]:
    """The seed words of one case's generator (start jitter, planner noise): seed, route, interval in cm, hFoV in
    0.1 deg, pitch in 0.1 deg, height in cm. numpy's SeedSequence takes only non-negative words, so a negative one
    (a camera pitched up, e.g. ``--configs wide``'s -5 deg) enters as its 32-bit two's complement: every
    non-negative word, hence every case of a camera pitched level or down, keeps the seed it always had."""
    words = [seed, route, round(interval_m * 100), round(camera.hfov_deg * 10), round(camera.pitch_deg * 10),
             round(camera.height_m * 100)]
    if any(not -(1 << 31) <= w < (1 << 31) for w in words[2:]):
        raise ValueError(f"camera or interval out of range for a case seed: {words[2:]}")
    return [w if w >= 0 else (1 << 32) + w for w in words]


def run_route(ctx: BenchContext, planner, path: np.ndarray, route: int, interval_m: float, camera: CameraConfig,
              seed: int, record: Callable[[EpisodeFrame], None] | None = None,
              trace: list | None = None) -> list[SubgoalResult]:
    """All subgoals of one reference path at one interval, with respawns after failures."""
    cfg = ctx.cfg
    cam = camera.camera(*cfg.resolution)
    rng = np.random.default_rng(case_entropy(seed, route, interval_m, camera))
    subgoals = split_subgoals(path, interval_m)
    x, y, yaw = subgoals[0].start
    robot = Robot(ctx.world, (x, y, yaw + math.radians(rng.normal(0.0, cfg.start_jitter_deg))), cfg.robot)
    out = []
    for sg in subgoals:
        outcome = run_subgoal(ctx, planner, robot, sg, cam, rng, record, trace)
        out.append(SubgoalResult(planner=planner.name, family=cfg.family, camera=camera.label,
                                 hfov_deg=camera.hfov_deg, pitch_deg=camera.pitch_deg, height_m=camera.height_m,
                                 interval_m=interval_m, route=route, index=sg.index, seed=seed,
                                 **dataclasses.asdict(outcome)))
        if not outcome.success:
            robot.reset(sg.respawn)
            if trace is not None:
                trace.append(None)  # a respawn: the drawn trajectory breaks here
    return out


def setup(cfg: BenchConfig, need_images: bool, world: World | None = None,
          paths: list[np.ndarray] | None = None) -> tuple[BenchContext, list[np.ndarray]]:
    """World (``make_world(cfg.family, cfg.world_seed)`` unless given), expert, reference paths (laid by
    ``reference_paths`` unless given) and, if needed, a renderer."""
    world = world or make_world(cfg.family, cfg.world_seed)
    expert = Expert(world, cfg.expert)
    if paths is None:
        paths = reference_paths(expert, cfg.routes, cfg.route_length_m, seed=cfg.world_seed,
                                intervals_m=cfg.intervals_m)
    renderer = None
    if need_images:
        from .render import WorldRenderer

        renderer = WorldRenderer(world, *cfg.resolution)
    return BenchContext(world, expert, cfg, renderer), paths


@dataclass(frozen=True)
class BenchCase:
    """One route run of the benchmark: the unit a worker runs alone (``run_route``)."""

    planner: str  # the planner's row name
    interval_m: float
    route: int  # index into the reference paths
    camera: int  # index into cfg.cameras
    seed: int  # the repeat

    def key(self) -> str:
        return f"{self.planner}|{self.interval_m:g}|{self.route}|{self.camera}|{self.seed}"


def bench_cases(cfg: BenchConfig, planners: list[str], paths: list[np.ndarray]) -> list[BenchCase]:
    """Every case in the serial run's order: planner x interval x path x camera x seed (cameras vary fastest
    after seeds, so consecutive runs share subgoals and the oracle's fields stay cached)."""
    return [BenchCase(p, d, r, c, s) for p, d, r, c, s in itertools.product(
        planners, cfg.run_intervals_m, range(len(paths)), range(len(cfg.cameras)), range(cfg.seeds))]


def run_benchmark(cfg: BenchConfig, planners: list, progress: bool = True, record_episode: bool = True,
                  context: tuple[BenchContext, list[np.ndarray]] | None = None) -> dict[str, Any]:
    """Every planner x interval x reference path x camera x seed. Returns results, one recorded episode
    (the first image planner, else the oracle, else the first; camera 0, path 0, the longest interval), the
    world, its paths and the wall time."""
    ctx, paths = context or setup(cfg, need_images=record_episode or any(p.needs_image for p in planners))
    if ctx.renderer is None and any(p.needs_image for p in planners):
        raise ValueError("a planner needs images but the benchmark context has no renderer")
    for p in planners:
        p.bind(ctx.world, ctx.expert)
    fallback = next((p for p in planners if p.name == "oracle"), planners[0])
    rec_planner = next((p for p in planners if p.needs_image), fallback) if record_episode else None
    n_sub = {d: sum(len(split_subgoals(p, d)) for p in paths) for d in cfg.run_intervals_m}
    total = len(planners) * len(cfg.cameras) * cfg.seeds * sum(n_sub.values())
    results: list[SubgoalResult] = []
    episode: dict[str, Any] = {"frames": [], "trace": [], "path": paths[0].tolist(), "planner": None}
    t0 = time.perf_counter()
    by_name = {p.name: p for p in planners}
    with tqdm(total=total, desc=f"{cfg.family} eval", unit="subgoal", disable=not progress) as bar:
        for case in bench_cases(cfg, [p.name for p in planners], paths):
            planner, d, ri, ci, seed = by_name[case.planner], case.interval_m, case.route, case.camera, case.seed
            path, cam = paths[ri], cfg.cameras[ci]
            chosen = planner is rec_planner and ci == 0 and ri == 0 and seed == 0 and d == max(cfg.run_intervals_m)
            rec = episode["frames"].append if chosen else None
            trace = episode["trace"] if chosen else None
            out = run_route(ctx, planner, path, ri, d, cam, seed, record=rec, trace=trace)
            if chosen:
                episode.update(planner=planner.name, camera=cam.to_json(), interval_m=d,
                               subgoals=[sg.goal for sg in split_subgoals(path, d)])
            results += out
            bar.update(len(out))
            bar.set_postfix(planner=planner.name[:20], sr=f"{100 * np.mean([r.success for r in results]):.0f}%")
    wall = time.perf_counter() - t0
    if ctx.renderer is not None and context is None:
        ctx.renderer.close()
    return {"config": cfg, "results": results, "episode": episode, "wall_s": wall, "world": ctx.world,
            "paths": paths}


def merge_results(groups: Iterable[list[SubgoalResult]]) -> list[SubgoalResult]:
    """Subgoal results of cases run apart (Ray tasks, resumed runs, runs made separately) as one list, in the
    groups' order; a subgoal that is in two groups (same planner, camera, interval, route, index, seed) is a
    ValueError naming it."""
    out: list[SubgoalResult] = []
    seen: set[tuple] = set()
    for group in groups:
        for r in group:
            key = (r.planner, r.camera, r.interval_m, r.route, r.index, r.seed)
            if key in seen:
                raise ValueError(f"the same case is in more than one file or task (planner {r.planner!r}, "
                                 f"camera {r.camera}, interval {r.interval_m:g} m, route {r.route}, "
                                 f"subgoal {r.index}, seed {r.seed})")
            seen.add(key)
            out.append(r)
    return out


def summarize(results: list[SubgoalResult]) -> dict[str, dict[str, dict[str, float]]]:
    """planner -> interval ('6m') -> {sr, sr_std (over cameras), coll_per_100m, collisions, cases, distance_m,
    recoveries (bumper back-ups, 0 without the recovery)}."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for (planner, d), rows in _group(results, lambda r: (r.planner, r.interval_m)).items():
        per_cam = [100.0 * np.mean([r.success for r in g]) for g in _group(rows, lambda r: r.camera).values()]
        dist = sum(r.distance_m for r in rows)
        coll = sum(r.collisions for r in rows)
        out.setdefault(planner, {})[f"{d:g}m"] = {
            "sr": 100.0 * float(np.mean([r.success for r in rows])), "sr_std": float(np.std(per_cam)),
            "coll_per_100m": 100.0 * coll / dist if dist > 0 else 0.0, "collisions": coll,
            "cases": len(rows), "distance_m": dist, "recoveries": sum(r.recoveries for r in rows)}
    return out


def sr_by(results: list[SubgoalResult], key: str) -> dict[str, dict[str, dict[float, float]]]:
    """planner -> interval -> value of ``key`` (hfov_deg, pitch_deg, height_m) -> SR %."""
    out: dict[str, dict[str, dict[float, float]]] = {}
    for (planner, d, v), rows in _group(results, lambda r: (r.planner, r.interval_m, getattr(r, key))).items():
        sr = 100.0 * float(np.mean([r.success for r in rows]))
        out.setdefault(planner, {}).setdefault(f"{d:g}m", {})[float(v)] = sr
    return out


def _group(rows, key) -> dict:
    """Rows grouped by ``key(row)``, groups in first-seen order (the benchmark's loop order)."""
    groups: dict = {}
    for r in rows:
        groups.setdefault(key(r), []).append(r)
    return groups
