"""The benchmark's statistics (``canonnav.sim.stats``) on hand-worked cases: the subgoal bootstrap resamples
whole subgoals, not cases, the paired differences match cases (closed loop) and samples (open loop)."""

from __future__ import annotations

import json

import pytest

from canonnav.sim.stats import (
    cell_figures,
    load_results,
    main,
    paired,
    paired_samples,
    pitch_spread,
    subgoal_bootstrap,
    success_rate,
    tier2_gate,
    wilson,
)


def case(index: int, pitch: float, success: bool, interval: float = 6.0, planner: str = "a") -> dict:
    return {"planner": planner, "interval_m": interval, "route": 0, "index": index, "camera": f"p{pitch}",
            "pitch_deg": pitch, "success": success, "distance_m": 6.0, "collisions": 0}


def test_bootstrap_resamples_subgoals_not_cases():
    # 2 subgoals x 18 cameras: one always reached, one never. Cases look like 36 independent coin flips
    # (Wilson 34-66 %), but only two things were really drawn: half of the resamples of 2 subgoals are
    # all-one-kind, so the interval spans 0-100 %.
    rs = [case(0, p, True) for p in range(18)] + [case(1, p, False) for p in range(18)]
    assert success_rate(rs) == 50.0
    lo, hi = wilson(18, 36)
    assert 33 < lo < 35 and 65 < hi < 67
    assert subgoal_bootstrap(rs, success_rate) == (0.0, 100.0)
    same = [case(i, p, True) for i in range(5) for p in range(3)]
    assert subgoal_bootstrap(same, success_rate) == (100.0, 100.0)


def test_pitch_spread_and_cell_figures():
    rs = [case(i, p, (p == 0) or i < 2) for i in range(4) for p in (0.0, 10.0, 20.0)]
    # pitch 0: 4/4, pitch 10 and 20: 2/4 -> spread 50 pp
    assert pitch_spread(rs) == pytest.approx(50.0)
    f = cell_figures(rs)
    assert f["spread"] == pytest.approx(50.0) and f["cells"][6.0]["subgoals"] == 4
    assert f["cells"][6.0]["bootstrap"][0] <= f["cells"][6.0]["sr"] <= f["cells"][6.0]["bootstrap"][1]


def test_paired_difference_matches_cases():
    a = [case(i, p, True) for i in range(3) for p in (0.0, 20.0)]
    b = [case(i, p, i == 0, planner="b") for i in range(3) for p in (0.0, 20.0)]
    b.append(case(9, 0.0, True, planner="b"))  # only B ran it: not compared
    res = paired(a, b)
    assert res[6.0]["n"] == 6 and res[6.0]["subgoals"] == 3
    assert res[6.0]["a"] == 100.0 and res[6.0]["b"] == pytest.approx(100 / 3)
    assert res[6.0]["diff"] == pytest.approx(200 / 3)
    lo, hi = res[6.0]["diff_95"]
    assert lo == pytest.approx(0.0) and hi == pytest.approx(100.0)  # all-subgoal-0 and no-subgoal-0 resamples
    assert res["spread"]["diff"] == 0.0
    assert paired(a, a)[6.0]["diff_95"] == (0.0, 0.0)


def test_open_loop_paired_difference():
    a = [{"shard": "s", "index": i, "selected_ade_m": v} for i, v in enumerate([1.0, 2.0, 3.0, 4.0])]
    b = [{"shard": "s", "index": i, "selected_ade_m": v} for i, v in enumerate([1.5, 2.5, 2.0, 4.0])]
    p = paired_samples(a, b, "selected_ade_m")
    assert p["mean"] == pytest.approx((-0.5 - 0.5 + 1.0 + 0.0) / 4)
    assert p["a_lower_share"] == 0.5
    assert -0.5 <= p["ci95"][0] <= p["mean"] <= p["ci95"][1] <= 1.0  # the bootstrap mean lies within the extremes
    assert paired_samples(a, a, "selected_ade_m")["ci95"] == (0.0, 0.0)
    with pytest.raises(ValueError, match="same samples"):
        paired_samples(a, b[::-1], "selected_ade_m")


def test_results_files_pool_by_route_layout_and_print(tmp_path, capsys):
    """Route 0 of ``--routes 3`` and of ``--routes 10`` are different paths: pooled files keep them apart."""
    def block(routes: int, success: bool) -> dict:
        return {"config": {"routes": routes}, "results": [case(0, 0.0, success), case(0, 20.0, success)]}

    (tmp_path / "a.json").write_text(json.dumps({"families": {"indoor": block(3, True)}}))
    (tmp_path / "b.json").write_text(json.dumps({"families": {"indoor": block(10, False)}}))
    rows = load_results([tmp_path / "a.json", tmp_path / "b.json"])
    assert cell_figures(rows[("indoor", "a")])["cells"][6.0]["subgoals"] == 2
    assert main(["cells", str(tmp_path / "a.json"), str(tmp_path / "b.json")]) == 0
    assert "indoor a: pooled 50.0 % of 4" in capsys.readouterr().out
    assert main(["paired", "a", "a", str(tmp_path / "a.json")]) == 0
    assert "A-B +0.0" in capsys.readouterr().out
    assert main([]) == 2


def test_tier2_gate_hand_worked():
    """The fast-mode gate's closed-loop tier: identical runs pass with a zero interval; a mode that loses two of
    forty subgoals outright (5 pp) fails the +-3 pp rule; one that collides twice as often fails the 10 %."""
    fp32 = [case(i, p, True) for i in range(40) for p in (0.0, 20.0)]
    same = tier2_gate([{**r, "planner": "fast"} for r in fp32], fp32)
    assert same["passed"] and same["sr"]["interval"] == (0.0, 0.0) and same["cases"] == 80 and same["subgoals"] == 40
    worse = [{**r, "success": r["index"] >= 2} for r in fp32]
    g = tier2_gate(worse, fp32)
    assert g["sr"]["diff"] == pytest.approx(-5.0) and not g["passed"] and "SR difference" in g["reasons"][0]
    bumpy = [{**r, "collisions": 1} for r in fp32]
    base = [{**r, "collisions": 1 if r["index"] % 2 else 0} for r in fp32]
    g = tier2_gate(bumpy, base)
    assert g["coll_per_100m"]["fp32"] == pytest.approx(100 * 40 / 480) and not g["passed"]
    assert any("collisions" in w for w in g["reasons"])
    with pytest.raises(ValueError, match="no case"):
        tier2_gate(fp32, [{**r, "index": r["index"] + 100} for r in fp32])


def test_the_bootstrap_level_narrows_the_interval():
    rs = [case(i, 0.0, i % 3 == 0) for i in range(60)]
    lo95, hi95 = subgoal_bootstrap(rs, success_rate)
    lo90, hi90 = subgoal_bootstrap(rs, success_rate, level=0.90)
    assert lo95 <= lo90 < hi90 <= hi95 and (hi90 - lo90) < (hi95 - lo95)
