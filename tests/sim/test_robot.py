"""Unicycle kinematics, speed limits, contact events, pure pursuit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from canonnav.sim.control import MIN_LOOKAHEAD_M, lookahead_point, pure_pursuit
from canonnav.sim.robot import Robot, RobotConfig, to_robot_frame, to_world_frame
from canonnav.sim.worlds import Obstacle, World

WALL = World("outdoor", 0, (-10, 10, -10, 10), (Obstacle("box", 3.0, 0.0, 0.0, 0.2, 3.0, 1.0, "m"),))


def test_unicycle_arc_and_limits() -> None:
    open_world = World("outdoor", 0, (-10, 10, -10, 10), ())
    robot = Robot(open_world, (0.0, 0.0, 0.0), RobotConfig(max_speed=1.0, max_turn=1.0))
    for _ in range(10):
        robot.step(5.0, math.pi / 2, 0.1)  # clipped to v = 1, omega = 1
    x, y, yaw = robot.pose
    assert yaw == pytest.approx(1.0)
    assert (x, y) == pytest.approx((math.sin(1.0), 1.0 - math.cos(1.0)))  # exact arc of radius 1
    assert robot.distance_m == pytest.approx(1.0, rel=1e-3)


def test_collision_counted_once_per_contact_event() -> None:
    robot = Robot(WALL, (2.0, 0.0, 0.0))
    for _ in range(50):  # drive into the wall and keep pushing
        robot.step(0.8, 0.0, 0.1)
    assert robot.collisions == 1
    assert WALL.distance(np.array(robot.pose[:2])) >= robot.config.radius_m  # blocked, never inside
    for _ in range(10):
        robot.step(-0.8, 0.0, 0.1)  # back off
    assert not robot.in_contact
    for _ in range(20):
        robot.step(0.8, 0.0, 0.1)
    assert robot.collisions == 2


def test_robot_slides_along_a_wall() -> None:
    robot = Robot(WALL, (2.5, 0.0, math.radians(30)))
    for _ in range(20):
        robot.step(0.8, 0.0, 0.1)
    assert robot.collisions == 1 and robot.pose[1] > 0.5  # kept moving along y


def test_frames_round_trip() -> None:
    pose = (1.0, -2.0, 0.7)
    pts = np.array([[0.5, 0.2], [3.0, -1.0]])
    np.testing.assert_allclose(to_robot_frame(to_world_frame(pts, pose), pose), pts, atol=1e-12)
    np.testing.assert_allclose(to_robot_frame(np.array([1.0 + math.cos(0.7), -2.0 + math.sin(0.7)]), pose), [1, 0],
                               atol=1e-12)


def test_pure_pursuit() -> None:
    v, w = pure_pursuit(np.array([[0.5, 0.0], [1.0, 0.0], [2.0, 0.0]]), 0.8, 0.8, 1.5)
    assert v == pytest.approx(0.8) and w == pytest.approx(0.0)
    v, w = pure_pursuit(np.array([[0.5, 0.3], [1.0, 0.5]]), 0.8, 0.8, 1.5)
    assert v > 0 and w > 0  # target on the left: turn left
    v, w = pure_pursuit(np.array([[-1.0, -0.2]]), 0.8, 0.8, 1.5)
    assert v == 0.0 and w == pytest.approx(-1.5)  # behind on the right: turn in place


def test_lookahead_does_not_cut_a_corner() -> None:
    # An L-shaped path: 1 m forward, then left. A plain 0.8 m lookahead on the second leg would aim
    # across the corner; the chord rule keeps the target where the straight line follows the path.
    leg1 = np.stack([np.linspace(0.0, 1.0, 11), np.zeros(11)], -1)
    leg2 = np.stack([np.ones(10), np.linspace(0.1, 1.0, 10)], -1)
    path = np.vstack([leg1, leg2]) - (0.6, 0.0)  # the robot 0.6 m before the corner
    target = lookahead_point(path, 0.8)
    assert target[1] == pytest.approx(0.0) and target[0] == pytest.approx(0.4)  # the corner itself
    assert np.hypot(*lookahead_point(path[8:], 0.8)) >= MIN_LOOKAHEAD_M  # never at the robot's feet
