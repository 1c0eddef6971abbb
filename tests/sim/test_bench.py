"""The closed-loop benchmark runs end to end, and the oracle beats straight-to-goal past a blocking wall."""

from __future__ import annotations

import json

import numpy as np
import pytest

from canonnav.runtime import Planner
from canonnav.sim.bench import BenchConfig, paper_cameras, preset_config, run_benchmark, setup, summarize
from canonnav.sim.camera import CameraConfig
from canonnav.sim.cli import main
from canonnav.sim.expert import Expert, polyline_length, resample_polyline
from canonnav.sim.planners import Decision, Observation, make_planner, model_horizon, straight_path
from canonnav.sim.routes import split_subgoals
from canonnav.sim.worlds import Obstacle, World

CAMERA = CameraConfig(80.0, 10.0, 0.55)


@pytest.fixture(scope="module")
def blocked():
    """A wall across the direct line (0, 0) -> (8, 0); the route detours around it, then runs straight on."""
    world = World("outdoor", 0, (-6, 20, -8, 8), (Obstacle("box", 4.0, 0.0, 0.0, 0.2, 3.0, 1.5, "m"),))
    leg = Expert(world).plan(np.array([0.0, 0.0]), np.array([8.0, 0.0]))
    first = polyline_length(leg)
    on = resample_polyline(np.array([[8.0, 0.0], [8.0 + first, 0.0]]), 0.33)
    return world, np.vstack([leg, on[1:]]), first


def test_subgoals_split_at_the_interval(blocked) -> None:
    _, path, first = blocked
    subgoals = split_subgoals(path, first)
    assert len(subgoals) == 2
    np.testing.assert_allclose(subgoals[0].goal, (8.0, 0.0), atol=1e-6)
    np.testing.assert_allclose(subgoals[1].goal, (8.0 + first, 0.0), atol=1e-6)
    assert subgoals[1].start == subgoals[0].respawn and abs(subgoals[0].respawn[2]) < 1e-6


def test_oracle_beats_straight_and_respawn_goes_on(blocked) -> None:
    world, path, first = blocked
    cfg = BenchConfig(family="outdoor", cameras=(CAMERA,), intervals_m=(first,), routes=1, start_jitter_deg=0.0)
    context = setup(cfg, need_images=False, world=world, paths=[path])
    res = run_benchmark(cfg, [make_planner("straight"), make_planner("oracle")], progress=False,
                        record_episode=False, context=context)
    summary = summarize(res["results"])
    key = f"{first:g}m"
    straight, oracle = summary["straight"][key], summary["oracle"][key]
    assert oracle["sr"] == 100.0 and oracle["collisions"] == 0
    # straight-to-goal runs into the wall (one contact event, then stuck until the timeout), is respawned
    # at the subgoal behind it and reaches the second one
    assert straight["sr"] == 50.0 and straight["collisions"] == 1
    first_try = [r for r in res["results"] if r.planner == "straight"][0]
    assert not first_try.success and first_try.time_s == pytest.approx(cfg.timeout_s(first), abs=0.11)


def test_canonnav_planner_runs_in_the_loop(blocked) -> None:
    world, path, first = blocked
    cfg = BenchConfig(family="outdoor", cameras=(CAMERA,), intervals_m=(first,), routes=1, resolution=(160, 120),
                      timeout_base_s=1.0, timeout_factor=0.3)
    context = setup(cfg, need_images=True, world=world, paths=[path])
    try:
        res = run_benchmark(cfg, [make_planner("canonnav", None, threads=2)], progress=False, context=context)
    finally:
        context[0].renderer.close()
    assert len(res["results"]) == 2 and all(np.isfinite(r.distance_m) for r in res["results"])
    frames = res["episode"]["frames"]
    assert frames and frames[0].candidates.shape == (30, 16, 2) and frames[0].image.shape == (120, 160, 3)


def test_quick_eval_cli_end_to_end(tmp_path, capsys) -> None:
    out, js = tmp_path / "out", tmp_path / "eval.json"
    rc = main(["eval", "--family", "outdoor", "--configs", "quick", "--planner", "straight", "oracle",
               "--json", str(js), "--out", str(out), "--no-progress"])
    assert rc == 0
    table = capsys.readouterr().out
    assert "Outdoor" in table and "straight" in table and "oracle" in table
    report = json.loads(js.read_text())["families"]["outdoor"]
    for d in ("6m", "12m", "20m"):
        assert report["summary"]["oracle"][d]["sr"] >= report["summary"]["straight"][d]["sr"]
    assert report["summary"]["oracle"]["20m"]["sr"] > report["summary"]["straight"]["20m"]["sr"]
    for name in ("table.md", "delta_sr_hfov.png", "delta_sr_pitch.png", "episode_outdoor.png"):
        assert (out / name).stat().st_size > 0


def test_presets_and_camera_file(tmp_path, capsys) -> None:
    cams = paper_cameras("indoor")
    assert len(cams) == 18 and {c.height_m for c in cams} == {0.45, 0.65}
    assert preset_config("outdoor", "paper").intervals_m == (6.0, 12.0, 20.0)
    assert len(preset_config("indoor", "quick").cameras) == 2
    bad = tmp_path / "cams.json"
    bad.write_text(json.dumps([{"hfov_deg": 80, "pitch_deg": 95, "height_m": 0.5}]))
    assert main(["eval", "--planner", "straight", "--cameras", str(bad), "--no-progress"]) == 2
    assert "cameras[0]" in capsys.readouterr().err
    assert main(["eval", "--planner", "straight", "--route-length", "12", "--no-progress"]) == 2
    assert "--route-length must be at least the longest outdoor interval 20 m, got 12.0" in capsys.readouterr().err
    js = tmp_path / "short.json"
    assert main(["eval", "--planner", "straight", "--family", "indoor", "--route-length", "24", "--json", str(js),
                 "--no-progress"]) == 0
    block = json.loads(js.read_text())["families"]["indoor"]
    assert block["config"]["route_length_m"] == 24.0


def test_report_merges_runs_split_over_processes(tmp_path, capsys) -> None:
    """Two eval runs (one planner each) merge into the same summary one run of both planners gives."""
    both, a, b = tmp_path / "both.json", tmp_path / "a.json", tmp_path / "b.json"
    common = ["eval", "--family", "indoor", "--configs", "quick", "--no-progress"]
    assert main([*common, "--planner", "straight", "oracle", "--json", str(both)]) == 0
    assert main([*common, "--planner", "straight", "--json", str(a)]) == 0
    assert main([*common, "--planner", "oracle", "--json", str(b)]) == 0
    capsys.readouterr()
    out, merged = tmp_path / "report", tmp_path / "merged.json"
    assert main(["report", str(a), str(b), "--out", str(out), "--json", str(merged)]) == 0
    text = capsys.readouterr().out
    assert "straight" in text and "oracle" in text
    want = json.loads(both.read_text())["families"]["indoor"]["summary"]
    assert json.loads(merged.read_text())["families"]["indoor"]["summary"] == want
    for name in ("table.md", "cameras.md", "delta_sr_hfov.png", "delta_sr_pitch.png"):
        assert (out / name).stat().st_size > 0
    # the same case twice, and settings that differ, are refused with the reason
    assert main(["report", str(a), str(a)]) == 2
    assert "the same case is in more than one file" in capsys.readouterr().err
    other = json.loads(b.read_text())
    other["families"]["indoor"]["config"]["success_radius_m"] = 2.0
    c = tmp_path / "c.json"
    c.write_text(json.dumps(other))
    assert main(["report", str(a), str(c)]) == 2
    err = capsys.readouterr().err
    assert "settings differ" in err and "success_radius_m" in err
    # a run written before the cameras had roll / yaw merges with one that writes them at 0; a real roll does not
    older = json.loads(b.read_text())
    for cam in older["families"]["indoor"]["config"]["cameras"]:
        cam.pop("roll_deg", None), cam.pop("yaw_deg", None)
    d = tmp_path / "d.json"
    d.write_text(json.dumps(older))
    assert main(["report", str(a), str(d)]) == 0
    older["families"]["indoor"]["config"]["cameras"][0]["roll_deg"] = 5.0
    d.write_text(json.dumps(older))
    assert main(["report", str(a), str(d)]) == 2
    assert "cameras" in capsys.readouterr().err
    assert main(["report", str(tmp_path / "missing.json")]) == 2


class RecordingPlanner:
    """Straight lines of ``num_waypoints`` points; records the shape of the previous path of every replan."""

    name, needs_image = "recorder", False

    def __init__(self, num_waypoints: int) -> None:
        self.num_waypoints, self.seen = num_waypoints, []

    def bind(self, world, expert) -> None:
        pass

    def plan(self, obs: Observation) -> Decision:
        self.seen.append(None if obs.previous_path is None else obs.previous_path.shape)
        return Decision(path=straight_path(obs.goal_xy, self.num_waypoints, 0.33))


@pytest.mark.parametrize("n", [8, 16, 24])
def test_the_previous_path_comes_back_for_any_number_of_waypoints(blocked, n) -> None:
    world, path, first = blocked
    cfg = BenchConfig(family="outdoor", cameras=(CAMERA,), intervals_m=(first,), routes=1, timeout_base_s=2.0,
                      timeout_factor=0.0)
    planner = RecordingPlanner(n)
    res = run_benchmark(cfg, [planner], progress=False, record_episode=False,
                        context=setup(cfg, need_images=False, world=world, paths=[path]))
    # every subgoal starts without one (the path is reset), every later replan gets its own last path back
    assert planner.seen.count(None) == len(res["results"]) == 2
    assert set(planner.seen) == {None, (n, 2)} and len(planner.seen) > 4


def test_baselines_take_the_models_horizon() -> None:
    n, spacing = model_horizon()
    default = Planner.load(warmup=False)
    assert (n, spacing) == (default.num_waypoints, default.waypoint_spacing_m)
    obs = Observation(pose=(0.0, 0.0, 0.0), goal_world=(20.0, 0.0), goal_xy=np.array([20.0, 0.0]),
                      camera=CAMERA.camera(64, 48), image=None, previous_path=None, seed=0)
    straight = make_planner("straight")
    line = straight.plan(obs).path
    assert straight.num_waypoints == n and line.shape == (n, 2)
    np.testing.assert_allclose(np.hypot(*np.diff(line, axis=0).T), spacing)
    assert make_planner("oracle").num_waypoints is None  # its paths run to the goal: no previous path


def test_camera_table_hand_worked() -> None:
    """Two cameras, two intervals: per-camera SR over all subgoals, mean / std over cameras, and the pitch spread
    at the shortest interval."""
    from canonnav.sim.report import camera_table

    def row(pitch, interval, success):
        return {"planner": "p", "hfov_deg": 80.0, "pitch_deg": pitch, "height_m": 0.5, "interval_m": interval,
                "success": success}

    rows = [row(0.0, 6.0, True), row(0.0, 6.0, True), row(0.0, 12.0, False), row(0.0, 12.0, False),  # 50 %
            row(10.0, 6.0, True), row(10.0, 6.0, False), row(10.0, 12.0, False), row(10.0, 12.0, False)]  # 25 %
    table = camera_table({"indoor": rows})
    assert "| indoor | 80° / 0° / 0.5 m | 50.0 (2/4) |" in table
    assert "| indoor | 80° / 10° / 0.5 m | 25.0 (1/4) |" in table
    # mean 37.5, std 12.5; at 6 m: pitch 0 100 %, pitch 10 50 % -> spread 50 pp over 4 cases
    assert "| indoor | p | 37.5 | 12.5 | 50.0 (0°: 100.0, 10°: 50.0; 4 cases at 6 m) |" in table
