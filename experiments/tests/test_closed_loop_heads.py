"""The closed-loop head check (``experiments/benchmark/default/closed_loop_heads/``) on a hand-worked wall: a head's
blocked recall and false blocks are counted against the true traversability, the selected candidate's blockage
and its true goal advance are read off the right candidate."""

from __future__ import annotations

import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from canonnav.runtime.selection import SelectionParams
from canonnav.sim.worlds import Obstacle, World

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmark" / "default" / "closed_loop_heads"))
from paired_heads import judge  # noqa: E402
from summarize import figures  # noqa: E402

PARAMS = SelectionParams(rho_goal_m=5.0, rho_disp_m=5.0, phi_temp_rad=np.pi / 4, lambda_goal=0.6, lambda_disp=0.4,
                         lambda_temp=0.2)


def test_judge_counts_against_the_true_traversability() -> None:
    # wall x in [3.8, 4.2], |y| <= 3; a 0.25 m disc touches it from x = 3.55
    world = World("outdoor", 0, (-6, 20, -8, 8), (Obstacle("box", 4.0, 0.0, 0.0, 0.2, 3.0, 1.5, "m"),))
    ahead = np.stack([np.linspace(0.5, 8.0, 16), np.zeros(16)], -1)  # segments 8 and 9 (3.5 -> 4.5) blocked
    aside = ahead * [0.5, 0.0] + [0.0, 4.0] * np.linspace(0.1, 1.0, 16)[:, None]  # bends left past the wall's end
    q_head = np.ones((2, 16))
    q_head[0, 8] = 0.2  # the head sees one of the two blocked waypoints of "ahead"
    q_head[1, 0] = 0.1  # and calls a clear one of "aside" blocked
    plan = SimpleNamespace(candidates=np.stack([ahead, aside]), traversability=q_head, goal=np.array([8.0, 0.0]),
                           selected=0)
    out = judge(plan, (0.0, 0.0, 0.0), world, 0.25, PARAMS)
    assert out["all"] == [1, 2, 1, 30]  # tp, blocked, fp, clear
    assert out["far"] == [1, 2, 0, 26]  # from the third waypoint on: the false block at waypoint 1 drops out
    assert out["sel_blocked4"] is False and out["any_clear4"] is True  # blocked from waypoint 8, not within 4
    # true reach of "ahead" ends at the wall: p-bar at x = 3.5 (segment 8 has q = 0, L-hat = 3.5 m)
    assert out["sel_advance"] == pytest.approx(3.5, abs=1e-6)
    assert out["best_advance"] >= out["sel_advance"]
    plan.selected = 1
    aside_out = judge(plan, (0.0, 0.0, 0.0), world, 0.25, PARAMS)
    end = aside[-1]
    assert aside_out["sel_advance"] == pytest.approx(8.0 - np.linalg.norm(end - [8.0, 0.0]), abs=1e-6)


def test_figures_pool_the_counts() -> None:
    plans = [{"all": [1, 2, 1, 30], "far": [1, 2, 0, 26], "sel_blocked4": True, "any_clear4": True,
              "sel_advance": 1.0, "best_advance": 2.0},
             {"all": [0, 2, 0, 30], "far": [0, 2, 0, 26], "sel_blocked4": False, "any_clear4": False,
              "sel_advance": 2.0, "best_advance": 2.0}]
    text = figures(plans)
    assert "blocked recall 0.25 (waypoints 3-16: 0.25)" in text
    assert "selected blocked 0.50 (1.00 of 1 plans with a clear one)" in text and "regret 0.50 m" in text
    assert figures([]) == "no plans"
