"""The view figures: how much of the canonical view the camera saw, whether the goal is in it, the warning and
the refusal, by hand and through the planner."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from canonnav.runtime import Camera, InputError, Planner, ViewWarning
from canonnav.runtime.canonicalize import CanonicalCamera
from canonnav.runtime.view import check_min_view_fraction, goal_in_view, view_fraction, view_warning

CANON = CanonicalCamera(fx=100.0, fy=100.0, cx=50.0, cy=40.0, width=101, height=81)


def test_the_fraction_counts_seen_pixels():
    valid = np.zeros((4, 5), bool)
    valid[1:3, 1:4] = True
    assert view_fraction(valid) == 6 / 20


@pytest.mark.parametrize("goal, left_half_only, expected", [
    ((5.0, 0.0), False, True),     # straight ahead: column cx
    ((-3.0, 0.0), False, False),   # behind
    ((0.0, 2.0), False, False),    # beside
    ((1.0, 0.49), False, True),    # bearing atan(0.49): column 50 - 49 = 1, inside
    ((1.0, 0.52), False, False),   # column -2: past the left edge of the canonical view
    ((4.0, -1.0), True, False),    # to the right (column 75), where only the left half was seen
    ((4.0, 1.0), True, True),      # to the left (column 25)
])
def test_the_goal_is_in_view_where_its_column_was_seen(goal, left_half_only, expected):
    valid = np.ones((81, 101), bool)
    if left_half_only:
        valid[:, 51:] = False
    assert goal_in_view(np.array(goal), valid, CANON) is expected


def test_the_warning_says_what_and_why():
    assert view_warning(0.6, True, 0.25) is None
    assert view_warning(0.1, True, None) is None  # a manifest without the threshold: no coverage warning
    low = view_warning(0.1, True, 0.25)
    assert "10.0 % of the canonical view" in low and "25 %" in low
    assert "outside what the camera sees" in view_warning(0.6, False, 0.25)
    for bad in (-0.1, 1.0, "0.2", True):
        with pytest.raises(InputError, match="min_view_fraction"):
            check_min_view_fraction(bad)


def _grey(width=320, height=240):
    return np.full((height, width, 3), 110, np.uint8)


def test_a_camera_yawed_90_degrees_plans_with_a_warning(default_planner):
    cam = Camera.from_hfov(320, 240, 90.0, 12.0, 0.6)
    ok = default_planner.plan(_grey(), cam, (5.0, 0.0), seed=0, warn=False)
    assert ok.view_fraction == pytest.approx(0.778, abs=0.01) and ok.goal_in_view and ok.view_warning is None
    yawed = Camera(cam.fx, cam.fy, cam.cx, cam.cy, 12.0, 0.6, yaw_deg=90.0, image_size=(320, 240))
    with pytest.warns(ViewWarning, match="canonical view"):
        plan = default_planner.plan(_grey(), yawed, (5.0, 0.0), seed=0)
    assert plan.view_fraction < 0.05 and not plan.goal_in_view
    assert plan.to_dict()["view_warning"] == plan.view_warning and plan.to_dict()["goal_in_view"] is False


def test_a_goal_behind_the_robot_is_said_so(default_planner):
    cam = Camera.from_hfov(320, 240, 90.0, 12.0, 0.6)
    with pytest.warns(ViewWarning, match="goal lies outside"):
        plan = default_planner.plan(_grey(), cam, (-3.0, 0.0), seed=0)
    assert not plan.goal_in_view and plan.view_fraction > 0.5
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        default_planner.plan(_grey(), cam, (-3.0, 0.0), seed=0, warn=False)  # the caller reports it itself


def test_a_deployment_refuses_below_its_threshold(default_planner):
    strict = Planner(default_planner.manifest, min_view_fraction=0.3)
    narrow = Camera.from_hfov(320, 240, 45.0, 0.0, 0.6)  # 0.17 of the view
    with pytest.raises(InputError) as exc:
        strict.plan(_grey(), narrow, (5.0, 0.0), seed=0, warn=False)
    assert exc.value.field == "camera" and "min_view_fraction 30 %" in str(exc.value)
    assert strict.plan(_grey(), Camera.from_hfov(320, 240, 90.0, 12.0, 0.6), (5.0, 0.0), seed=0, warn=False)
