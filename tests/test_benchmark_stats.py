"""The benchmark's statistics (``docs/benchmark/bumper/cells.py``, ``paired.py``) on hand-worked cases: the
subgoal bootstrap resamples whole subgoals, not cases, and the paired difference matches cases."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "docs" / "benchmark" / "bumper"))
from cells import cell_figures, pitch_spread, subgoal_bootstrap, success_rate, wilson  # noqa: E402
from paired import paired  # noqa: E402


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
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "docs" / "benchmark" / "default" / "open_loop_indoor"))
    from open_loop_paired import paired as open_loop_paired

    a = [{"shard": "s", "index": i, "selected_ade_m": v} for i, v in enumerate([1.0, 2.0, 3.0, 4.0])]
    b = [{"shard": "s", "index": i, "selected_ade_m": v} for i, v in enumerate([1.5, 2.5, 2.0, 4.0])]
    p = open_loop_paired(a, b, "selected_ade_m")
    assert p["mean"] == pytest.approx((-0.5 - 0.5 + 1.0 + 0.0) / 4)
    assert p["a_lower_share"] == 0.5
    assert -0.5 <= p["ci95"][0] <= p["mean"] <= p["ci95"][1] <= 1.0  # the bootstrap mean lies within the extremes
    assert open_loop_paired(a, a, "selected_ade_m")["ci95"] == (0.0, 0.0)
    with pytest.raises(ValueError, match="same samples"):
        open_loop_paired(a, b[::-1], "selected_ade_m")


def test_recovery_head_result_as_reported():
    """``docs/benchmark/recovery_head/README.md``'s figures come from its committed files: the recovery-start head
    is behind the default indoors (resolved) and not resolved outdoors, on the same cases."""
    from cells import load

    root = Path(__file__).resolve().parents[1] / "docs" / "benchmark"
    rec, default = root / "recovery_head", root / "default"
    rows = load([str(rec / "rec_r10_in6.json"), str(rec / "rec_r10_out6.json"),
                 str(default / "crop_r10_in6.json"), str(default / "crop_r10_out6.json")])
    new = "canonnav:xp-hcanon-crop-rec"
    indoor = paired(rows[("indoor", new)], rows[("indoor", "canonnav:default")])[6.0]
    outdoor = paired(rows[("outdoor", new)], rows[("outdoor", "canonnav:xp-hcanon-crop-ctx")])[6.0]
    assert (indoor["n"], indoor["subgoals"], outdoor["n"], outdoor["subgoals"]) == (720, 40, 900, 50)
    assert round(indoor["a"], 1) == 64.0 and round(indoor["b"], 1) == 80.1
    assert round(indoor["diff"], 1) == -16.1 and indoor["diff_95"][1] < 0
    assert round(outdoor["a"], 1) == 91.0 and round(outdoor["diff"], 1) == 1.7
    assert outdoor["diff_95"][0] < 0 < outdoor["diff_95"][1]
