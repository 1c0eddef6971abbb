"""Driving toward one subgoal (paper Sec. 4.2-4.3): replanning at ``replan_hz``, pure pursuit of the selected path
at ``control_hz``, and the bumper back-up of a wedged robot, until the subgoal is reached or the timeout."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .control import pure_pursuit
from .expert import Expert
from .planners import Observation
from .protocol import BenchConfig
from .robot import Robot, to_robot_frame, to_world_frame
from .routes import Subgoal
from .worlds import World

__all__ = ["BenchContext", "BumperRecovery", "EpisodeFrame", "SubgoalOutcome", "RECOVERY_MIN_MOVE_M",
           "RECOVERY_SPEED_FRAC", "run_subgoal"]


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
