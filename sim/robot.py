"""A disc robot moved kinematically: unicycle, bounded linear and angular speed, blocked by obstacles.

A step that would make the footprint overlap an obstacle is cut back: the robot slides along the contact
(the motion's x or y part alone) or stays put. A collision is one contact event: the step at which the
robot goes from free to touching counts once, however long it keeps pushing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .worlds import World

__all__ = ["RobotConfig", "Robot", "to_robot_frame", "to_world_frame", "wrap_angle"]

CAP_M = 2.0  # obstacle distances beyond this do not matter to one step (faster look-ups)


def wrap_angle(a: float) -> float:
    return (a + math.pi) % (2 * math.pi) - math.pi


def to_robot_frame(points: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
    """World points (..., 2) -> the frame of a robot at pose (x, y, yaw): x forward, y left."""
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    d = np.asarray(points, np.float64) - (x, y)
    return np.stack([c * d[..., 0] + s * d[..., 1], -s * d[..., 0] + c * d[..., 1]], axis=-1)


def to_world_frame(points: np.ndarray, pose: tuple[float, float, float]) -> np.ndarray:
    """Robot-frame points (..., 2) of a robot at pose (x, y, yaw) -> world points (..., 2)."""
    x, y, yaw = pose
    c, s = math.cos(yaw), math.sin(yaw)
    p = np.asarray(points, np.float64)
    return np.stack([x + c * p[..., 0] - s * p[..., 1], y + s * p[..., 0] + c * p[..., 1]], axis=-1)


@dataclass(frozen=True)
class RobotConfig:
    """Embodiment: footprint radius and speed limits."""

    radius_m: float = 0.25  # disc footprint (the paper's d_robot)
    max_speed: float = 0.8  # m/s
    max_turn: float = 1.5  # rad/s

    def __post_init__(self) -> None:
        for name in ("radius_m", "max_speed", "max_turn"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")


class Robot:
    """State (x, y, yaw) in a world, odometry (distance travelled) and the collision count."""

    def __init__(self, world: World, pose: tuple[float, float, float], config: RobotConfig = RobotConfig()) -> None:
        self.world, self.config = world, config
        self.reset(pose)
        self.collisions = 0
        self.distance_m = 0.0

    def reset(self, pose: tuple[float, float, float]) -> None:
        """Teleport (respawn) to ``pose``; contact state clears."""
        self.pose = (float(pose[0]), float(pose[1]), wrap_angle(float(pose[2])))
        self.in_contact = False

    def _allowed(self, x: float, y: float, d0: float) -> bool:
        """A position is allowed when free, or (spawned overlapping) when it moves out of the overlap."""
        d = float(self.world.distance(np.array([x, y]), cap_m=CAP_M))
        return d >= self.config.radius_m or d > d0

    def step(self, v: float, omega: float, dt: float) -> bool:
        """Drive at (v, omega), clipped to the limits, for ``dt`` s. Returns True when this step starts a
        new contact event (counted in ``collisions``)."""
        cfg = self.config
        v = float(np.clip(v, -cfg.max_speed, cfg.max_speed))
        omega = float(np.clip(omega, -cfg.max_turn, cfg.max_turn))
        x, y, yaw = self.pose
        new_yaw = yaw + omega * dt
        if abs(omega) > 1e-9:  # exact unicycle arc
            r = v / omega
            nx, ny = x + r * (math.sin(new_yaw) - math.sin(yaw)), y - r * (math.cos(new_yaw) - math.cos(yaw))
        else:
            nx, ny = x + v * dt * math.cos(yaw), y + v * dt * math.sin(yaw)
        d0 = float(self.world.distance(np.array([x, y]), cap_m=CAP_M))
        contact = float(self.world.distance(np.array([nx, ny]), cap_m=CAP_M)) < cfg.radius_m
        if contact and not self._allowed(nx, ny, d0):
            if self._allowed(nx, y, d0):  # slide along the contact
                ny = y
            elif self._allowed(x, ny, d0):
                nx = x
            else:
                nx, ny = x, y
        new_event = contact and not self.in_contact
        self.in_contact = contact
        self.collisions += int(new_event)
        self.distance_m += math.hypot(nx - x, ny - y)
        self.pose = (nx, ny, wrap_angle(new_yaw))
        return new_event
