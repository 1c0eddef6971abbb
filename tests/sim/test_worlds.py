"""World generation is deterministic per seed; the 2D geometry agrees with the obstacles it describes."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from canonnav.sim.scene import build_mjcf
from canonnav.sim.worlds import Obstacle, World, make_world


@pytest.mark.parametrize("family", ["outdoor", "indoor"])
def test_same_seed_same_world_and_mjcf(family: str) -> None:
    a, b = make_world(family, 7), make_world(family, 7)
    assert a == b
    assert a.to_json() == b.to_json()
    assert build_mjcf(a) == build_mjcf(b)
    c = make_world(family, 8)
    assert c != a and build_mjcf(c) != build_mjcf(a)


@pytest.mark.parametrize("family", ["outdoor", "indoor"])
def test_world_compiles_and_has_content(family: str) -> None:
    world = make_world(family, 3)
    model = mujoco.MjModel.from_xml_string(build_mjcf(world))
    assert model.ngeom == 1 + len(world.patches) + len(world.obstacles) + (world.ceiling_m is not None)
    assert len(world.obstacles) > 30 and len(world.materials) >= 8
    assert (world.ceiling_m is not None) == (family == "indoor")


def test_families_differ_for_one_seed() -> None:
    assert make_world("outdoor", 1).obstacles != make_world("indoor", 1).obstacles


def test_signed_distance_of_box_and_cylinder() -> None:
    world = World("outdoor", 0, (-5, 5, -5, 5), (
        Obstacle("box", 1.0, 0.0, math.pi / 2, 0.5, 0.2, 1.0, "m"),  # rotated: 0.4 wide in x, 1.0 long in y
        Obstacle("cylinder", -2.0, 0.0, 0.0, 0.3, 0.3, 1.0, "m")))
    pts = np.array([[1.0, 0.0], [1.5, 0.0], [1.0, 1.5], [-2.0, 0.0], [-2.0, 1.0], [1.2, 0.5]])
    np.testing.assert_allclose(world.distance(pts), [-0.2, 0.3, 1.0, -0.3, 0.7, 0.0], atol=1e-12)
    assert world.collides(np.array([1.4, 0.0]), 0.25)
    assert not world.collides(np.array([1.5, 0.0]), 0.25)


def test_distance_grid_matches_distance_below_the_cap() -> None:
    world = make_world("outdoor", 4)
    origin, res, shape = np.array([-12.0, -9.0]), 0.1, (150, 120)
    ii, jj = np.meshgrid(np.arange(shape[0]), np.arange(shape[1]), indexing="ij")
    centres = origin + (np.stack([ii, jj], -1) + 0.5) * res
    np.testing.assert_allclose(world.distance_grid(origin, res, shape, 2.0), np.minimum(world.distance(centres), 2.0),
                               atol=1e-12)


def test_capped_distance_is_the_distance_clipped() -> None:
    world = make_world("indoor", 4)
    pts = np.random.default_rng(0).uniform(-8, 8, (500, 2))
    np.testing.assert_allclose(world.distance(pts, cap_m=0.8), np.minimum(world.distance(pts), 0.8), atol=1e-12)
    one = pts[:1]
    assert world.distance(one, cap_m=5.0)[0] == pytest.approx(min(world.distance(one)[0], 5.0))


def test_indoor_layouts_never_fail_on_short_rooms() -> None:
    """Regression: a short last room left no room for a door and ``rng.uniform(lo, hi)`` got hi < lo
    (``canonnav sim generate --worlds 2 --seed 200 --family outdoor indoor`` failed with 'high - low < 0')."""
    import numpy as np

    from canonnav.sim.layouts import indoor_layout

    for seed in range(300):
        indoor_layout(np.random.default_rng(seed))
