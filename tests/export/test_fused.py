"""planner.onnx: its torch glue against OpenCV and the runtime, and the whole fused plan against the Python planner.

Parity under the same injected noise on the examples (one distorted, one a rolled fisheye), on 24 simulator
frames with varied cameras (half of them given a distortion vector, a third a rolled and yawed mount, a quarter a
fisheye lens, one folding inside the view) and on three frames through plumb_bob and rational lenses that fold
inside the image: same selected index, path within 1e-4 m, canonical image within one
grey level on >= 99 % of valid pixels (measured: <= 12 of 86,016 pixels differ, by one level), validity masks
equal on >= 99.99 % of pixels (measured: all equal).
"""

from __future__ import annotations

import dataclasses
import json
import re
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from canonnav.export.fisheye_glue import fisheye_distort, fold_angle  # noqa: E402
from canonnav.export.fused_glue import Preprocess  # noqa: E402
from canonnav.export.fused_lens import distort, radial_distorted_radius, standard_fold_angle  # noqa: E402
from canonnav.runtime import Camera, Planner  # noqa: E402
from canonnav.runtime.canonicalize import CanonicalCamera, canonical_maps  # noqa: E402
from canonnav.runtime.errors import InputError  # noqa: E402
from canonnav.runtime.fisheye import fold_angle as runtime_fold_angle  # noqa: E402
from canonnav.runtime.fused import FusedPlanner  # noqa: E402
from canonnav.runtime.lens import fold_in_image  # noqa: E402
from canonnav.runtime.radial import distorted_radius  # noqa: E402
from canonnav.runtime.radial import fold_angle as runtime_standard_fold_angle  # noqa: E402

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
LENSES = {
    "none": np.zeros(14),
    "barrel": np.r_[-0.12, 0.02, 0, 0, 0, np.zeros(9)],
    "pincushion": np.r_[0.08, 0.01, 0.0, 0.0, 0.0, np.zeros(9)],
    "rational": np.r_[0.1, -0.05, 0.001, -0.002, 0.01, 0.02, 0.003, 0.001, np.zeros(6)],
    "full": np.r_[0.1, -0.05, 0.001, -0.002, 0.01, 0.02, 0.003, 0.001, 0.001, -0.001, 0.002, 0.0005, 0.02, -0.03],
}
FOLDING = {  # plumb_bob and rational fits whose radial polynomial peaks inside a typical image (issue 33)
    "plumb_bob_fold": np.r_[-0.28, 0.09, 0.0012, -0.0009, -0.015, np.zeros(9)],
    "strong_barrel_fold": np.r_[-0.35, 0.05, 0.0, 0.0, 0.0, np.zeros(9)],
    "rational_fold": np.r_[-0.4, 0.02, 0.0, 0.0, 0.001, 0.05, 0.01, 0.0, np.zeros(6)],
}

FISHEYES = {"equidistant": (0.0, 0.0, 0.0, 0.0), "wide": (0.02, -0.01, 0.003, -0.001),
            "folding": (-0.3, 0.0, 0.0, 0.0), "strong": (-0.05, 0.01, -0.004, 0.0005)}


def _t(a) -> torch.Tensor:
    return torch.tensor(np.asarray(a), dtype=torch.float32)


@pytest.mark.parametrize("lens", sorted(LENSES))
def test_distortion_matches_opencv(lens) -> None:
    k = LENSES[lens]
    pts = np.random.default_rng(0).uniform(-0.9, 0.9, (200, 3))
    pts[:, 2] = 1.0
    uv, _ = cv2.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), np.eye(3), k)
    xd, yd = distort(_t(pts[:, 0]), _t(pts[:, 1]), _t(k))
    np.testing.assert_allclose(np.c_[xd, yd], uv.reshape(-1, 2), atol=2e-6)


@pytest.mark.parametrize("lens", sorted(LENSES | FOLDING))
def test_standard_fold_angle_matches_the_runtime(lens) -> None:
    k = (LENSES | FOLDING)[lens]
    want = runtime_standard_fold_angle(k)
    assert float(standard_fold_angle(_t(k))) == pytest.approx(want, abs=2e-6)
    assert (want < np.pi / 2) == (lens in FOLDING)
    if want < np.pi / 2:
        assert float(radial_distorted_radius(_t(want), _t(k))) == pytest.approx(distorted_radius(want, k), rel=1e-5)


@pytest.mark.parametrize(("lens", "fisheye"), [(name, False) for name in sorted(FOLDING)]
                         + [("barrel", False), ("folding", True), ("wide", True)])
def test_the_graphs_lens_view_and_fold_equal_the_runtimes(lens, fisheye) -> None:
    """The fused warp's validity mask and lens_fold_deg against the runtime's canonical maps and lens.fold_in_image,
    on lenses that fold inside the image (the case the old border test got wrong by 4,515 pixels)."""
    k = np.r_[FISHEYES[lens], np.zeros(10)] if fisheye else (LENSES | FOLDING)[lens]
    canonical = CanonicalCamera(fx=168.0, fy=168.0, cx=167.5, cy=127.5, width=336, height=256)
    cam = Camera(260.0, 260.0, 240.0, 180.0, 10.0, 0.6, dist=tuple(k[:4]) if fisheye else tuple(k),
                 roll_deg=4.0, camera_model="fisheye" if fisheye else "pinhole", image_size=(480, 360))
    _, _, want = canonical_maps(cam, canonical)
    image = torch.zeros((360, 480, 3), dtype=torch.uint8)
    out = Preprocess(canonical)(image, _t([260.0, 260.0, 240.0, 180.0]), _t(k), _t(10.0), _t(0.6), _t(4.0), _t(0.0),
                                _t([0.0, 0.0]), _t([3.0, 0.0]), torch.tensor(fisheye))
    got, fold = out[1].numpy(), float(out[5])
    assert 0.2 < want.mean() <= 1.0
    assert (got != want).sum() <= 2, f"{lens}: {(got != want).sum()} of {want.size} pixels differ"
    expected = fold_in_image(cam)
    assert (fold > 0) == (expected is not None), lens
    if expected is not None:
        assert fold == pytest.approx(expected, abs=1e-3)


@pytest.mark.parametrize("lens", sorted(FISHEYES))
def test_fisheye_distortion_and_fold_match_opencv_and_the_runtime(lens) -> None:
    k = np.array(FISHEYES[lens])
    pts = np.random.default_rng(0).uniform(-3.0, 3.0, (400, 3))
    pts[:, 2] = 1.0
    pts[0, :2] = 0.0  # the optical axis itself
    uv, _ = cv2.fisheye.projectPoints(pts.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), np.eye(3), k)
    xd, yd, theta = fisheye_distort(_t(pts[:, 0]), _t(pts[:, 1]), _t(k))
    np.testing.assert_allclose(np.c_[xd, yd], uv.reshape(-1, 2), atol=2e-6 * np.abs(uv).max())
    np.testing.assert_allclose(theta, np.arctan(np.hypot(pts[:, 0], pts[:, 1])), atol=1e-6)
    assert float(fold_angle(_t(k))) == pytest.approx(runtime_fold_angle(k), abs=2e-6)


@pytest.fixture(scope="module")
def fused_default(fused_default_dir):
    """The fused and the four-graph planner of the same directory (the default with planner.onnx added)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return FusedPlanner.load(fused_default_dir, threads=2), Planner.load(fused_default_dir, threads=2, warmup=False)


def _examples():
    for stem in ("outdoor_path", "low_wide_distorted", "rolled_fisheye"):
        meta = json.loads((EXAMPLES / f"{stem}.json").read_text())
        image = cv2.cvtColor(cv2.imread(str(EXAMPLES / f"{stem}.png")), cv2.COLOR_BGR2RGB)
        cam = Camera(meta["fx"], meta["fy"], meta["cx"], meta["cy"], meta["pitch_deg"], meta["height_m"],
                     dist=meta["dist"], roll_deg=meta.get("roll_deg", 0.0),
                     camera_model=meta.get("camera_model", "pinhole"))
        yield stem, image, cam, meta["goal"]


def _sim_frames(count: int = 24):
    """Simulator frames with varied cameras; every other one gets a distortion vector (content need not match)."""
    pytest.importorskip("canonnav.sim")  # sets MUJOCO_GL=egl before mujoco is imported
    pytest.importorskip("mujoco")
    from canonnav.sim.camera import CameraConfig
    from canonnav.sim.render import WorldRenderer
    from canonnav.sim.worlds import make_world

    rng = np.random.default_rng(7)
    lenses = [LENSES["barrel"], LENSES["rational"], LENSES["full"], LENSES["pincushion"]]
    for family in ("outdoor", "indoor"):
        world = make_world(family, 11 if family == "outdoor" else 12)
        with WorldRenderer(world, 320, 240) as renderer:
            for k in range(count // 2):
                mount = CameraConfig(float(rng.uniform(60, 110)), float(rng.uniform(-5, 25)),
                                     float(rng.uniform(0.4, 1.0)))
                cam = mount.camera(320, 240)
                pose = (float(rng.uniform(-4, 4)), float(rng.uniform(-4, 4)), float(rng.uniform(-np.pi, np.pi)))
                frame = renderer.render(pose, cam)
                if k % 2:
                    cam = Camera(cam.fx, cam.fy, cam.cx, cam.cy, cam.pitch_deg, cam.height_m,
                                 dist=tuple(lenses[k // 2 % len(lenses)]))
                if k % 3 == 2:  # a rolled, yawed mount ahead of the origin (the content need not match either)
                    cam = dataclasses.replace(cam, roll_deg=float(rng.uniform(-12, 12)),
                                              yaw_deg=float(rng.uniform(-20, 20)), x_m=0.3, y_m=-0.1)
                if k % 4 == 3:  # a fisheye lens (the content need not match)
                    name = sorted(FISHEYES)[k // 4 % len(FISHEYES) + (family == "indoor")]
                    cam = dataclasses.replace(cam, camera_model="fisheye", dist=FISHEYES[name])
                goal = (float(rng.uniform(1.0, 12.0)), float(rng.uniform(-4.0, 4.0)))
                yield f"{family}{k}", frame.rgb, cam, goal


def _compare(name, fused, planner, image, cam, goal, seed, previous=None) -> dict:
    noise = planner.sampler.draw_noise(np.random.default_rng(seed), planner.num_candidates, planner.num_waypoints)
    a = fused.plan(image, cam, goal, noise=noise, previous_path=previous, warn=False)
    b = planner.plan(image, cam, goal, noise=noise, previous_path=previous, warn=False)
    valid = b.canonical_valid
    grey = np.abs(a.canonical_image.astype(int) - b.canonical_image.astype(int)).max(-1)[valid]
    assert (a.canonical_valid == valid).mean() >= 0.9999, name
    assert (grey <= 1).mean() >= 0.99, f"{name}: {(grey > 1).mean():.4f} of valid pixels differ by > 1 level"
    assert a.selected == b.selected, f"{name}: selected {a.selected} vs {b.selected}"
    assert np.abs(a.path - b.path).max() <= 1e-4, name
    # The rest moves with the canonical image's one-grey-level rounding differences through the encoder.
    np.testing.assert_allclose(a.candidates, b.candidates, atol=1e-3)
    np.testing.assert_allclose(a.traversability, b.traversability, atol=2e-3)
    np.testing.assert_allclose(a.scores, b.scores, atol=2e-3)
    np.testing.assert_allclose(a.reach_points, b.reach_points, atol=2e-3)
    np.testing.assert_allclose(a.sor_mean, b.sor_mean, atol=2e-3)
    assert a.goal_beyond_horizon == b.goal_beyond_horizon
    assert abs(a.view_fraction - b.view_fraction) <= 1e-3 and a.goal_in_view == b.goal_in_view, name
    assert (a.view_warning is None) == (b.view_warning is None), name
    return {"plan": b, "grey_max": int(grey.max(initial=0))}


@pytest.mark.slow
def test_fused_plan_matches_the_python_planner(fused_default) -> None:
    fused, planner = fused_default
    cases = list(_examples()) + list(_sim_frames())
    for (name, image, cam, goal), lens in zip(cases[3:6], sorted(FOLDING), strict=True):  # wide, folding lenses
        wide = Camera(0.6 * cam.fx, 0.6 * cam.fy, cam.cx, cam.cy, cam.pitch_deg, cam.height_m,
                      dist=tuple(FOLDING[lens]))
        assert fold_in_image(wide.with_image_size(image.shape[1], image.shape[0])) is not None, lens
        cases.append((f"{name}-{lens}", image, wide, goal))
    assert len(cases) >= 30
    for k, (name, image, cam, goal) in enumerate(cases):
        out = _compare(name, fused, planner, image, cam, goal, seed=k)
        if k < 3:  # with the plan's own path as the previous one: s_temp in play
            _compare(name + "+prev", fused, planner, image, cam, goal, seed=k + 100, previous=out["plan"].path)


@pytest.mark.slow
def test_fused_manifest_entry_and_refusals(fused_default) -> None:
    fused, _ = fused_default
    m = fused.manifest
    entry = m.graphs["planner"]
    assert entry.file == "planner.onnx" and len(entry.sha256) == 64
    assert [t.name for t in entry.inputs] == ["image", "intrinsics", "distortion", "pitch_deg", "height_m",
                                             "roll_deg", "yaw_deg", "camera_xy", "goal", "fisheye", "noise",
                                             "previous_path", "has_previous"]
    assert entry.inputs[0].shape == ("height", "width", 3) and entry.inputs[0].dtype == "uint8"
    assert m.fused["composed_of"]["encoder"] == m.graphs["encoder"].sha256
    with pytest.raises(ValueError, match="noise"):
        fused.plan(np.zeros((240, 320, 3), np.uint8), Camera(200, 200, 160, 120, 0, 0.5), (3, 0),
                   noise=np.zeros((1, 2, 3, 2), np.float32))
    cam = Camera(200, 200, 160, 120, 0, 0.5)
    for bad in (np.zeros((0, 0, 3), np.uint8), np.zeros((240, 320), np.uint8), np.zeros((240, 320, 3), np.float32)):
        with pytest.raises(InputError) as info:  # the runtime's own image check, field named
            fused.plan(bad, cam, (3, 0), seed=0)
        assert info.value.field == "image" and str(bad.shape) in str(info.value)


@pytest.mark.slow
def test_the_contract_lists_the_graph_ops(fused_default_dir) -> None:
    import onnx

    text = (Path(__file__).resolve().parents[2] / "docs" / "onnx-contract.md").read_text()
    listed = text[text.index("checks against the default model's graph:"):].split(".\n\n")[0]
    ops = {n.op_type for n in onnx.load(str(fused_default_dir / "planner.onnx")).graph.node}
    assert set(re.findall(r"`(\w+)`", listed)) == ops
    assert not ops & {"Loop", "If", "Mod", "Expm1", "GatherND"}


@pytest.mark.slow
def test_bench_times_the_fused_graph_beside_the_four_graphs(fused_default_dir, tmp_path, capsys) -> None:
    from canonnav.cli import main

    out = tmp_path / "bench.json"
    assert main(["bench", "--model", str(fused_default_dir), "--fused", "--runs", "2", "--warmup", "1",
                 "--threads", "1", "--json", str(out)]) == 0
    assert "four-graph / fused p50" in capsys.readouterr().out
    result = json.loads(out.read_text())["fused"]
    assert result["same_selection"] == 1.0 and result["four_graph"]["p50"] > 0 and result["fused"]["p50"] > 0


def test_fuse_refuses_an_ablation_model_and_bench_a_model_without_it(tmp_path, capsys, twin_model_dir) -> None:
    from canonnav.cli import main

    assert main(["fuse", "--model", str(twin_model_dir), "--out", str(tmp_path / "t")]) == 2
    assert "no-canonicalization" in capsys.readouterr().err
    assert main(["bench", "--model", str(twin_model_dir), "--fused", "--runs", "1", "--warmup", "0"]) == 2
    assert "no fused planner.onnx" in capsys.readouterr().err


def test_warp_sampling_matches_cv2_remap() -> None:
    from canonnav.export.fused_glue import _remap_linear

    rng = np.random.default_rng(0)
    img = rng.integers(0, 256, (48, 64, 3), dtype=np.uint8)
    u = rng.uniform(0, 63, (300, 40)).astype(np.float32)
    v = rng.uniform(0, 47, (300, 40)).astype(np.float32)
    u[0, :3], v[0, :3] = [0.0, 63.0, 31.5], [0.0, 47.0, 23.5]  # corners and a half-way point
    ref = cv2.remap(img, u, v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    got = _remap_linear(torch.from_numpy(img), torch.from_numpy(u.ravel()), torch.from_numpy(v.ravel()), _t(64.0),
                        _t(48.0)).numpy().T.reshape(ref.shape)  # (3, P) channels first
    assert np.abs(got - ref).max() <= 1 and (got != ref).mean() < 1e-3


@pytest.mark.slow
def test_the_shipped_planner_onnx_is_what_fuse_makes_of_this_code(fused_default_dir, tmp_path) -> None:
    """The default ships planner.onnx; fusing it again from its four graphs with this code gives the same bytes
    (the fuse is deterministic), so a change to the glue or the guard cannot leave a stale graph shipped."""
    from canonnav.export.fused import fuse_model_dir
    from canonnav.runtime.manifest import load_manifest

    fresh = fuse_model_dir(fused_default_dir, tmp_path / "model")
    shipped = load_manifest(fused_default_dir)
    assert fresh.graphs["planner"].sha256 == shipped.graphs["planner"].sha256, "re-fuse the default: canonnav fuse"
    assert fresh.fused == shipped.fused


def test_the_manifest_publishes_the_runtimes_bounds(fused_default) -> None:
    from canonnav.export.fused_guard import INPUT_CHECKS
    from canonnav.runtime.camera import input_bounds

    fused, _ = fused_default
    assert fused.manifest.fused["input_bounds"] == input_bounds()
    assert fused.manifest.fused["input_checks"] == list(INPUT_CHECKS)


OUT_OF_BOUNDS = {  # the fused feeds that planner.onnx must flag, fed to the graph directly: (feed, value, check)
    "height 0": ("height_m", 0.0, "height_m"), "height NaN": ("height_m", np.nan, "height_m"),
    "height -0.6": ("height_m", -0.6, "height_m"), "height 80": ("height_m", 80.0, "height_m"),
    "goal NaN": ("goal", [np.nan, 0.0], "goal"), "camera_xy NaN": ("camera_xy", [np.nan, 0.0], "camera_xy"),
    "camera_xy 11 m": ("camera_xy", [11.0, 0.0], "camera_xy"),
    "fx 0": ("intrinsics", [0.0, 381.36, 319.5, 239.5], "focal"),
    "fx NaN": ("intrinsics", [np.nan, 381.36, 319.5, 239.5], "focal"),
    "fx 1e-3 of a wide view": ("intrinsics", [1.5, 381.36, 319.5, 239.5], "fov"),
    "cx at the edge": ("intrinsics", [381.36, 381.36, 639.0, 239.5], "principal_point"),
    "pitch 90": ("pitch_deg", 90.0, "pitch_deg"), "pitch NaN": ("pitch_deg", np.nan, "pitch_deg"),
    "roll NaN": ("roll_deg", np.nan, "roll_deg"), "roll 50": ("roll_deg", 50.0, "roll_deg"),
    "yaw 180": ("yaw_deg", 180.0, "yaw_deg"), "distortion NaN": ("distortion", [np.nan] + [0.0] * 13, "distortion"),
    "fisheye with distortion[4:]": ("distortion", [0.02, 0.0, 0.0, 0.0, 0.1] + [0.0] * 9, "fisheye_distortion"),
}


def test_the_graph_flags_every_out_of_bounds_input_and_leaks_no_nan(fused_default) -> None:
    from canonnav.runtime.fused import fused_feeds

    fused, _ = fused_default
    checks = fused.manifest.fused["input_checks"]
    image = cv2.cvtColor(cv2.imread(str(EXAMPLES / "outdoor_path.png")), cv2.COLOR_BGR2RGB)
    noise = fused.sampler.draw_noise(np.random.default_rng(0), fused.num_candidates, fused.num_waypoints)
    base = fused_feeds(image, Camera(381.36, 381.36, 319.5, 239.5, 12.0, 0.6), (8.0, 0.5), noise, None, 14)
    names = [o.name for o in fused.session.get_outputs()]

    def run(**over) -> dict:
        return dict(zip(names, fused.session.run(None, {**base, **over}), strict=True))

    ok = run()
    assert bool(ok["inputs_ok"]) and int(ok["input_errors"]) == 0 and np.abs(ok["path"]).max() > 1.0
    cases = {k: (feed, np.asarray(v, base[feed].dtype), check) for k, (feed, v, check) in OUT_OF_BOUNDS.items()}
    cases["noise NaN"] = ("noise", np.where(np.arange(noise.size).reshape(noise.shape) == 7, np.nan, noise), "noise")
    cases["previous path NaN"] = ("previous_path", np.full((fused.num_waypoints, 2), np.nan, np.float32),
                                  "previous_path")
    for name, (feed, value, check) in cases.items():
        over = {feed: value}
        if feed == "distortion" and check == "fisheye_distortion":
            over["fisheye"] = np.array(True)
        if feed == "previous_path":
            over["has_previous"] = np.array(True)
        out = run(**over)
        failed = [c for i, c in enumerate(checks) if int(out["input_errors"]) >> i & 1]
        assert not bool(out["inputs_ok"]) and check in failed, (name, failed)
        assert np.all(out["path"] == 0.0), name  # the robot stays put
        for key, value in out.items():
            if np.asarray(value).dtype.kind == "f":
                assert np.isfinite(value).all(), (name, key)


def test_a_deployment_refuses_fused_plans_from_too_little_view(fused_default_dir) -> None:
    """FusedPlanner(min_view_fraction=...) refuses as Planner does, in the same words."""
    scene = next(_examples())
    strict = FusedPlanner.load(fused_default_dir, threads=1, min_view_fraction=0.7)
    with pytest.raises(InputError) as info:
        strict.plan(scene[1], scene[2], scene[3], seed=0, warn=False)
    assert info.value.field == "camera" and "min_view_fraction 70 %" in str(info.value)
    with pytest.raises(InputError) as bad:
        FusedPlanner.load(fused_default_dir, min_view_fraction=1.5)
    assert bad.value.field == "min_view_fraction"
