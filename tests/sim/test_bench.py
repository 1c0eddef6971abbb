"""The closed-loop benchmark runs end to end, and the oracle beats straight-to-goal past a blocking wall."""

from __future__ import annotations

import json

import numpy as np
import pytest

from canonnav.runtime import Planner
from canonnav.sim.bench import run_benchmark, setup
from canonnav.sim.camera import CameraConfig
from canonnav.sim.cli import main
from canonnav.sim.expert import Expert, polyline_length, resample_polyline
from canonnav.sim.planners import Decision, Observation, make_planner, model_horizon, straight_path, true_traversability
from canonnav.sim.protocol import BenchConfig, paper_cameras, preset_config
from canonnav.sim.results import summarize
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


@pytest.mark.slow
def test_canonnav_planner_runs_in_the_loop(blocked) -> None:
    world, path, first = blocked
    cfg = BenchConfig(family="outdoor", cameras=(CAMERA,), intervals_m=(first,), routes=1, resolution=(160, 120),
                      timeout_base_s=1.0, timeout_factor=0.3)
    context = setup(cfg, need_images=True, world=world, paths=[path])
    try:
        res = run_benchmark(cfg, [make_planner("canonnav", None, threads=2)], progress=False, context=context)
        true_q = make_planner("canonnav-true-q", None, threads=2)
        true_q.bind(world, context[0].expert)
        image = context[0].renderer.render((0.0, 0.0, 0.0), CAMERA.camera(160, 120), mask=False).rgb
    finally:
        context[0].renderer.close()
    assert len(res["results"]) == 2 and all(np.isfinite(r.distance_m) for r in res["results"])
    frames = res["episode"]["frames"]
    assert frames and frames[0].candidates.shape == (30, 16, 2) and frames[0].image.shape == (120, 160, 3)
    # the diagnostic planner: the model's candidates, the true q of each segment, one of them selected
    obs = Observation(pose=(0.0, 0.0, 0.0), goal_world=(8.0, 0.0), goal_xy=np.array([8.0, 0.0]),
                      camera=CAMERA.camera(160, 120), image=image, previous_path=None, seed=3)
    dec = true_q.plan(obs)
    assert true_q.name == "canonnav-true-q:default"
    np.testing.assert_array_equal(dec.traversability, true_traversability(world, dec.candidates, obs.pose, 0.25))
    assert any(np.array_equal(dec.path, c) for c in dec.candidates)


@pytest.mark.slow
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
    for name in ("table.md", "coverage.md", "delta_sr_hfov.png", "delta_sr_pitch.png", "episode_outdoor.png"):
        assert (out / name).stat().st_size > 0
    coverage = (out / "coverage.md").read_text()
    assert "| outdoor | hfov70_pitch0_h0.55 | 47.8 % |" in coverage, coverage  # the quick grid's narrower camera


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


@pytest.mark.slow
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


def test_true_traversability_hand_worked(blocked) -> None:
    """The wall of ``blocked`` fills x in [3.8, 4.2], |y| <= 3: a disc of 0.25 m touches it from x = 3.55."""
    world = blocked[0]
    ahead = np.stack([np.linspace(0.5, 8.0, 16), np.zeros(16)], -1)  # p_1..p_16 straight through it
    aside = ahead + [0.0, 4.0]  # 4 m to the left: past the wall's end (|y| <= 3) by 1 m
    q = true_traversability(world, np.stack([ahead, aside]), (0.0, 0.0, 0.0), 0.25)
    # segment i runs from p_{i-1} to p_i (p_0 the origin); p_i.x = 0.5 i: segment 7 (3.0 -> 3.5) clears,
    # segment 8 (3.5 -> 4.0) reaches the wall
    touching = np.array([x1 > 3.55 and x0 < 4.45 for x0, x1 in zip(np.r_[0.0, ahead[:-1, 0]], ahead[:, 0])])
    np.testing.assert_array_equal(q[0], (~touching).astype(float))
    assert touching.sum() == 2 and q[1].min() == 1.0  # aside: the origin -> (0.5, 4) segment clears too
    # the robot's pose maps its frame into the world: facing +y from (4, -5), "ahead" runs up x = 4 through
    # the wall (y in [-3, 3]): segment i spans y = -5 + 0.5 (i - 1) .. -5 + 0.5 i and is blocked from i = 4 on
    q_turned = true_traversability(world, ahead[None], (4.0, -5.0, np.pi / 2), 0.25)
    np.testing.assert_array_equal(q_turned[0], [0.0 if -5 + 0.5 * i > -3.25 else 1.0 for i in range(1, 17)])


def test_bumper_recovery_backs_a_wedged_robot_off_and_lets_a_sliding_one_be(blocked) -> None:
    """Head-on into the wall, straight-to-goal wedges: without recovery it pushes until the timeout (one contact
    event); with it, it backs up 0.5 m after 1 s of contact and tries again, each retry a new contact event,
    never inside the wall. Aimed past the wall's end it slides along the wall and no recovery fires."""
    from canonnav.sim.drive import run_subgoal
    from canonnav.sim.robot import Robot
    from canonnav.sim.routes import Subgoal

    world, path, first = blocked
    common = dict(family="outdoor", cameras=(CAMERA,), intervals_m=(first,), routes=1, start_jitter_deg=0.0,
                  timeout_base_s=10.0, timeout_factor=0.0)
    cam = CAMERA.camera(64, 48)

    def drive(cfg, goal, yaw=0.0):
        ctx, _ = setup(cfg, need_images=False, world=world, paths=[path])
        planner = make_planner("straight")
        planner.bind(world, ctx.expert)
        sg = Subgoal(index=0, interval_m=9.0, goal=goal, start=(0.0, 0.0, yaw), respawn=(*goal, 0.0))
        trace: list = []
        out = run_subgoal(ctx, planner, Robot(world, (0.0, 0.0, yaw)), sg, cam, np.random.default_rng(0),
                          trace=trace)
        return out, np.array(trace)

    off, trace = drive(BenchConfig(**common), (8.0, 0.0))
    assert not off.success and off.collisions == 1 and off.recoveries == 0
    assert trace[:, 0].max() <= 4.0 - 0.2 - 0.25 + 1e-9  # the wall's face less the robot radius
    on = BenchConfig(**common, recovery_backup_m=0.5)
    wedged, trace = drive(on, (8.0, 0.0))
    rec = wedged.recoveries
    # 10 s: each cycle is 1 s wedged, 0.5 m back at 0.4 m/s, ~0.6 s forward again (a new contact event)
    assert not wedged.success and 2 <= rec <= 4 and wedged.collisions in (rec, rec + 1)
    assert trace[:, 0].max() <= 4.0 - 0.2 - 0.25 + 1e-9 and trace[:, 0].min() < 3.55 - 0.45
    assert wedged.distance_m > off.distance_m + 2 * 0.45 * rec - 0.3
    # toward (6, 5) the robot meets the wall at y ~ 3, slides along it round its end: not wedged
    sliding, trace = drive(on, (6.0, 5.0), yaw=float(np.arctan2(5.0, 6.0)))
    assert sliding.success and sliding.collisions >= 1 and sliding.recoveries == 0 and trace[:, 0].max() > 4.5


def test_bumper_recovery_flags_a_wedge_on_a_hand_made_contact_sequence() -> None:
    """Three steps of unbroken contact with under 5 cm of motion start a back-up of ceil(0.5 m / (0.4 m/s *
    0.1 s)) = 13 steps; breaking contact or sliding along (5 cm or more) starts the window over."""
    from canonnav.sim.drive import BumperRecovery

    cfg = BenchConfig(family="outdoor", cameras=(CAMERA,), intervals_m=(6.0,), recovery_backup_m=0.5,
                      recovery_after_s=0.3)
    assert BumperRecovery.from_config(BenchConfig(family="outdoor", cameras=(CAMERA,), intervals_m=(6.0,))) is None
    rec = BumperRecovery.from_config(cfg)
    assert (rec.wedge_steps, rec.backup_steps, rec.speed) == (3, 13, -0.4)
    # contact at steps 0-2, lost at 3: no wedge; contact from 4 on, sliding 6 cm by step 7 (window restarts
    # there), then still until step 10
    contacts = [True, True, True, False, True, True, True, True, True, True, True]
    xs = [0.0, 0.0, 0.0, 0.0, 1.0, 1.02, 1.04, 1.06, 1.06, 1.07, 1.08]
    fired = [k for k, (c, x) in enumerate(zip(contacts, xs)) if rec.observe(k, c, x, 0.0)]
    assert fired == [10] and rec.count == 1 and rec.backing and rec.left == 13
    assert rec.contact_since == (7, 1.06, 0.0)  # kept until the back-up ends


def test_recovery_and_interval_settings_round_trip(tmp_path, capsys) -> None:
    """Off, the settings write no recovery keys (older runs compare equal); on, they do and do not merge with
    an off run; --intervals runs one interval on the same subgoals as the full run; bad values name the flag."""
    from canonnav.sim.protocol import comparable_settings

    cfg = preset_config("outdoor", "quick")
    assert not any(k.startswith(("recovery_", "only_")) for k in cfg.to_json())
    on = preset_config("outdoor", "quick", recovery_backup_m=0.5)
    assert on.to_json()["recovery_backup_m"] == 0.5 and on.to_json()["recovery_after_s"] == 1.0
    assert comparable_settings(cfg.to_json()) == comparable_settings({**cfg.to_json(), "recovery_backup_m": 0.0})
    assert comparable_settings(cfg.to_json()) != comparable_settings(on.to_json())
    with pytest.raises(ValueError, match="recovery_backup_m must be >= 0, got -1"):
        BenchConfig(family="outdoor", cameras=(CAMERA,), intervals_m=(6.0,), recovery_backup_m=-1)
    with pytest.raises(ValueError, match="only_intervals_m must be among"):
        BenchConfig(family="outdoor", cameras=(CAMERA,), intervals_m=(6.0,), only_intervals_m=(7.0,))
    full, one, rec = tmp_path / "full.json", tmp_path / "one.json", tmp_path / "rec.json"
    common = ["eval", "--family", "indoor", "--configs", "quick", "--planner", "straight", "--no-progress"]
    assert main([*common, "--json", str(full)]) == 0
    assert main([*common, "--intervals", "9", "--json", str(one)]) == 0
    assert main([*common, "--intervals", "9", "--recovery-backup", "0.5", "--json", str(rec)]) == 0
    capsys.readouterr()
    rows = {p: json.loads(p.read_text())["families"]["indoor"]["results"] for p in (full, one, rec)}
    assert {r["interval_m"] for r in rows[one]} == {9.0}
    assert [r for r in rows[full] if r["interval_m"] == 9.0] == rows[one]
    assert json.loads(one.read_text())["families"]["indoor"]["config"]["only_intervals_m"] == [9.0]
    assert all("recoveries" in r for r in rows[rec])
    assert main(["report", str(one), str(rec)]) == 2
    assert "recovery_backup_m" in capsys.readouterr().err
    assert main([*common, "--intervals", "20"]) == 2
    assert "--intervals must be among the indoor intervals 6 9 12, got 20" in capsys.readouterr().err
    assert main([*common, "--recovery-backup", "-0.5"]) == 2
    assert "--recovery-backup must be between 0 and 5 m, got -0.5" in capsys.readouterr().err


def test_a_camera_pitched_up_runs_and_level_or_down_cases_keep_their_seeds(blocked) -> None:
    from canonnav.sim.protocol import wide_cameras
    from canonnav.sim.route_run import case_entropy

    # the seed words as they were before pitched-up cameras were allowed: committed results stay reproducible
    assert case_entropy(0, 2, 6.0, CameraConfig(80.0, 10.0, 0.55)) == [0, 2, 600, 800, 100, 55]
    up = case_entropy(0, 2, 6.0, CameraConfig(80.0, -5.0, 0.55))
    down = case_entropy(0, 2, 6.0, CameraConfig(80.0, 5.0, 0.55))
    assert up[4] == (1 << 32) - 50 and down[4] == 50 and min(up) >= 0
    assert any(c.pitch_deg < 0 for c in wide_cameras("outdoor"))  # --configs wide has one: it must run
    world, path, first = blocked
    cfg = BenchConfig(family="outdoor", cameras=(CameraConfig(80.0, -5.0, 0.55),), intervals_m=(first,), routes=1)
    context = setup(cfg, need_images=False, world=world, paths=[path])
    res = run_benchmark(cfg, [make_planner("straight")], progress=False, record_episode=False, context=context)
    assert len(res["results"]) == 2


def test_a_ddim_planner_is_its_own_row_and_travels_to_ray_workers() -> None:
    """sim eval --scheduler ddim --steps 5: the planner samples with DDIM, its row says so, its spec carries it."""
    from canonnav.sim.cli import _ray_planners

    planner = make_planner("canonnav", None, threads=1, sampling={"scheduler": "ddim", "steps": 5, "eta": 0.0})
    assert planner.name == "canonnav:default@ddim5" and planner.planner.sampler.num_steps == 5
    assert make_planner("canonnav", None, threads=1).name == "canonnav:default"

    class Ray:  # the object store's put, as _ray_planners uses it
        put = staticmethod(lambda files: "ref")

    (spec,) = _ray_planners(Ray, [planner], 1, {})
    assert dict(spec.sampling) == {"scheduler": "ddim", "steps": 5, "eta": 0.0}


def test_the_envelope_preset_spans_the_camera_envelope() -> None:
    """17 cameras: the 8 corners of hFoV 45-120 x pitch -5..35 x 0.3-1.5 m, the 6 face centres, the centre, a
    190-deg fisheye and a rolled pinhole; coverage is the planner's own view fraction for that camera."""
    from canonnav.models import default_model_dir
    from canonnav.runtime import Planner
    from canonnav.runtime.manifest import load_manifest
    from canonnav.sim.protocol import ENVELOPE, camera_coverage, envelope_cameras, preset_config

    cams = envelope_cameras("outdoor")
    assert len(cams) == 17 and len({c.label for c in cams}) == 17
    for key, (lo, hi) in ENVELOPE.items():
        values = {getattr(c, key) for c in cams if c.camera_model == "pinhole"}
        assert min(values) == lo and max(values) == hi, key
    assert sum(c.fisheye for c in cams) == 1 and sum(c.roll_deg != 0 for c in cams) == 1
    assert preset_config("indoor", "envelope").cameras == envelope_cameras("indoor")
    canonical = load_manifest(default_model_dir()).canonical_camera
    coverage = camera_coverage(cams, canonical, (320, 240))
    narrow = next(c for c in cams if c.hfov_deg == 45.0 and c.pitch_deg == 35.0 and c.height_m == 0.3)
    planner = Planner.load(threads=1, warmup=False)
    plan = planner.plan(np.zeros((240, 320, 3), np.uint8), narrow.camera(320, 240), (3.0, 0.0), seed=0, warn=False)
    assert coverage[narrow.label] == pytest.approx(plan.view_fraction)
    assert coverage[narrow.label] < 0.25 < coverage["hfov82.5_pitch15_h0.9"]  # below the view warning
