"""The expert's paths are collision-free for the disc robot, thread narrow passages and are resampled."""

from __future__ import annotations

import numpy as np
import pytest

from canonnav.sim.expert import Expert, ExpertConfig, polyline_length, resample_polyline
from canonnav.sim.worlds import Obstacle, World, make_world

RADIUS = ExpertConfig().robot_radius_m


def dense(path: np.ndarray) -> np.ndarray:
    return resample_polyline(path, 0.02)


@pytest.mark.parametrize("family,seed", [("outdoor", 2), ("indoor", 2), ("outdoor", 5)])
def test_expert_paths_are_collision_free(family: str, seed: int) -> None:
    world = make_world(family, seed)
    expert = Expert(world)
    rng = np.random.default_rng(seed)
    planned = 0
    for start, goal in zip(expert.free_points(rng, 12, 0.1), expert.free_points(rng, 12, 0.1)):
        path = expert.plan(start, goal)
        if path is None:
            continue  # a walled-off pair
        planned += 1
        assert np.allclose(path[0], start) and np.allclose(path[-1], goal)
        steps = np.hypot(*np.diff(path, axis=0).T)
        np.testing.assert_allclose(steps[:-1], ExpertConfig().spacing_m, atol=5e-3)  # arc spacing; chords on bends
        assert steps[-1] <= ExpertConfig().spacing_m + 1e-6
        assert world.distance(dense(path)).min() >= RADIUS  # the footprint never touches an obstacle
        assert world.inside(path).all()
    assert planned >= 8


def test_expert_threads_a_narrow_gap_and_keeps_clearance() -> None:
    # A wall across the world with one 0.8 m gap at y = 2: the only way from x = -3 to x = 3.
    wall = (Obstacle("box", 0.0, -2.3, 0.0, 0.15, 3.9, 1.0, "m"), Obstacle("box", 0.0, 4.7, 0.0, 0.15, 2.3, 1.0, "m"))
    world = World("outdoor", 0, (-6, 6, -6, 6), wall)
    gap_lo, gap_hi = -2.3 + 3.9, 4.7 - 2.3
    assert gap_hi - gap_lo == pytest.approx(0.8)
    path = Expert(world).plan(np.array([-3.0, -2.0]), np.array([3.0, -2.0]))
    assert path is not None
    pts = dense(path)
    crossing = pts[np.argmin(np.abs(pts[:, 0]))]
    assert gap_lo + RADIUS <= crossing[1] <= gap_hi - RADIUS
    assert world.distance(pts).min() >= RADIUS
    assert polyline_length(path) >= 2 * np.hypot(3.0, 2.0 + gap_lo + RADIUS) - 1e-6  # the detour via the gap


def test_unreachable_goal_gives_none() -> None:
    box = Obstacle("cylinder", 0.0, 0.0, 0.0, 2.0, 2.0, 1.0, "m")
    assert Expert(World("outdoor", 0, (-5, 5, -5, 5), (box,))).plan(np.array([4.0, 4.0]), np.zeros(2)) is None
