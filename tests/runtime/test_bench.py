"""Plan visualization (clipping, projection, what gets drawn where) and the benchmark helpers."""

from __future__ import annotations

import dataclasses
import json
import math
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from canonnav.runtime import Camera, Plan, Planner
from canonnav.runtime.bench import (
    cpu_info,
    enable_profiling,
    format_report,
    run_bench,
    system_info,
    write_profile,
)
from canonnav.runtime.geometry import normalize_by_height, project_canonical
from canonnav.runtime.viz import (
    INSET_PX,
    SCALE,
    clip_polygon,
    clip_segments,
    draw_plan,
    project_to_view,
    q_colours,
    upscale,
    write_image,
)

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
STAGES = ["canonicalize", "encoder", "sor_head", *(f"denoise_{j}" for j in range(10)), "denoise_all",
          "traversability", "selection", "total"]
H_M = 0.6  # the example camera height


@pytest.fixture(scope="module")
def planner() -> Planner:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # UntrainedModelWarning: the embedded tiny model
        return Planner.load(warmup=False, threads=1)


@pytest.fixture(scope="module")
def example() -> tuple[np.ndarray, Camera, tuple[float, float]]:
    cam = json.loads((EXAMPLES / "outdoor_path.json").read_text())
    image = cv2.cvtColor(cv2.imread(str(EXAMPLES / "outdoor_path.png")), cv2.COLOR_BGR2RGB)
    camera = Camera(cam["fx"], cam["fy"], cam["cx"], cam["cy"], cam["pitch_deg"], cam["height_m"])
    return image, camera, tuple(cam["goal"])


@pytest.fixture(scope="module")
def plan(planner: Planner, example) -> Plan:
    image, camera, goal = example
    return planner.plan(image, camera, goal, seed=0)


def fan(plan: Plan, selected: int) -> Plan:
    """The plan with a smooth fan of constant-curvature candidates (what a trained model gives).

    The selected path has q = 1 (green), all others q = 0 (red); the SoR sits ahead and the goal
    far to the right, outside the view.
    """
    b, n = plan.candidates.shape[:2]
    heading = np.linspace(-0.3, 0.3, b)[:, None] * 0.33 * np.arange(1, n + 1)[None]  # (B, N)
    cands = np.stack([np.cumsum(0.33 * np.cos(heading), 1), np.cumsum(0.33 * np.sin(heading), 1)], -1)
    q = np.zeros((b, n))
    q[selected] = 1.0
    scores = np.linspace(0.0, 1.0, b)
    return dataclasses.replace(plan, candidates=cands, path=cands[selected], selected=selected,
                               traversability=q, scores=scores, sor_mean=np.array([3.0, 0.5]),
                               sor_std=np.array([0.6, 0.4]), goal=np.array([6.0, -40.0]))


def overlay_free(shape: tuple[int, ...]) -> np.ndarray:
    """(H, W) bool, False under the legend panel and the bird's-eye inset."""
    free = np.ones(shape[:2], bool)
    free[:100, :360] = False
    free[: INSET_PX + 16, shape[1] - INSET_PX - 16:] = False
    return free


def test_draw_plan_shape_dtype(plan: Plan, planner: Planner) -> None:
    before = plan.canonical_image.copy()
    out = draw_plan(plan, H_M, planner.canonical, trained=False)
    c = planner.canonical
    assert out.shape == (SCALE * c.height, SCALE * c.width, 3) and out.dtype == np.uint8
    np.testing.assert_array_equal(plan.canonical_image, before)  # the plan is not drawn on


def test_selected_path_is_drawn(plan: Plan, planner: Planner) -> None:
    fake = fan(plan, selected=12)
    out = draw_plan(fake, H_M, planner.canonical)
    base = upscale(fake.canonical_image)
    path = np.concatenate([np.zeros((1, 2)), fake.path])
    mids = project_to_view(0.5 * (path[:-1] + path[1:]), H_M, planner.canonical)  # segment midpoints
    h, w = out.shape[:2]
    with np.errstate(invalid="ignore"):
        inside = (mids[:, 0] >= 0) & (mids[:, 0] < w) & (mids[:, 1] >= 0) & (mids[:, 1] < h)
    px = np.round(mids[inside]).astype(int)
    px = px[overlay_free(out.shape)[px[:, 1], px[:, 0]]]
    assert len(px) >= 8, "the fan's selected path should be mostly in view"
    drawn, plain = out[px[:, 1], px[:, 0]].astype(int), base[px[:, 1], px[:, 0]].astype(int)
    assert np.all(np.abs(drawn - plain).sum(1) > 30)
    green = q_colours(np.array(1.0)).astype(int)
    assert np.all(np.abs(drawn - green).max(1) <= 40), "selected path with q = 1 should be drawn green"
    far_off = out[h - 3, 2].astype(int)  # the bottom-left corner is nowhere near a path of the fan
    assert np.abs(far_off - base[h - 3, 2].astype(int)).max() <= 2


def test_candidates_coloured_by_q(plan: Plan, planner: Planner) -> None:
    fake = fan(plan, selected=0)
    out = draw_plan(fake, H_M, planner.canonical)
    other = np.concatenate([np.zeros((1, 2)), fake.candidates[-1]])  # q = 0: red
    mids = project_to_view(0.5 * (other[3:-1] + other[4:]), H_M, planner.canonical)
    px = np.round(mids[np.isfinite(mids).all(1)]).astype(int)
    px = px[(px[:, 0] >= 0) & (px[:, 0] < out.shape[1]) & (px[:, 1] >= 0) & (px[:, 1] < out.shape[0])]
    px = px[overlay_free(out.shape)[px[:, 1], px[:, 0]]]
    assert len(px) >= 3
    colours = out[px[:, 1], px[:, 0]].astype(int)
    assert np.all(colours[:, 0] > colours[:, 1] + 60), "q = 0 candidates should be reddish"


def test_out_of_view_candidates_do_not_crash(plan: Plan, planner: Planner) -> None:
    b, n = plan.candidates.shape[:2]
    behind = np.stack([-0.33 * np.arange(1, n + 1), np.zeros(n)], -1)  # straight backwards
    weird = np.broadcast_to(behind, (b, n, 2)).copy()
    weird[1] = [[1e6, -1e6]] * n  # absurdly far
    weird[2] = 0.0  # zero-length
    weird[3, :, 1] = 50.0  # far to the left, beside the camera
    fake = dataclasses.replace(plan, candidates=weird, path=weird[0], selected=0,
                               sor_mean=np.array([-5.0, 0.0]), sor_std=np.array([1.0, 1.0]),
                               goal=np.array([-3.0, 0.0]))
    out = draw_plan(fake, H_M, planner.canonical, trained=False)
    assert out.shape == (SCALE * planner.canonical.height, SCALE * planner.canonical.width, 3)
    base = upscale(fake.canonical_image)
    free = overlay_free(out.shape)
    assert np.abs(out.astype(int) - base)[free].max() <= 1, "nothing behind the camera may reach the view"
    crossing = np.array([[-1.0 if i % 2 == 0 else 10.0, 0.0] for i in range(n)])  # through the camera plane
    cross = dataclasses.replace(fake, candidates=np.broadcast_to(crossing, (b, n, 2)).copy(), path=crossing)
    out = draw_plan(cross, H_M, planner.canonical)
    u, v = np.round(project_to_view(np.array([5.0, 0.0]), H_M, planner.canonical)).astype(int)
    assert np.abs(out[v, u].astype(int) - base[v, u]).max() > 30, "the in-front part must still be drawn"
    nan_plan = dataclasses.replace(fake, candidates=np.full((b, n, 2), np.nan), path=np.full((n, 2), np.nan))
    assert draw_plan(nan_plan, H_M, planner.canonical).shape == out.shape


def test_sor_drawn_where_projected(plan: Plan, planner: Planner) -> None:
    fake = dataclasses.replace(fan(plan, 12), candidates=np.full_like(plan.candidates, -1.0),
                               path=np.full_like(plan.path, -1.0))
    out = draw_plan(fake, H_M, planner.canonical)
    centre = np.round(project_to_view(fake.sor_mean, H_M, planner.canonical)).astype(int)
    base = upscale(fake.canonical_image)
    assert np.abs(out[centre[1], centre[0]].astype(int) - base[centre[1], centre[0]]).max() > 5  # tinted


def test_project_to_view_is_eq5_upscaled(planner: Planner) -> None:
    pts = np.array([[2.0, 0.5], [5.0, -1.0], [1e9, 0.0]])
    uv, _ = project_canonical(normalize_by_height(pts, H_M), planner.canonical)
    np.testing.assert_allclose(project_to_view(pts, H_M, planner.canonical), uv * SCALE + 0.5)
    horizon = SCALE * planner.canonical.cy + 0.5
    assert project_to_view(pts, H_M, planner.canonical)[2, 1] == pytest.approx(horizon)
    assert np.isnan(project_to_view(np.array([-1.0, 0.0]), H_M, planner.canonical)).all()


def test_clip_segments_hand_worked() -> None:
    rect = [(-1.0, 0.0, 0.0), (1.0, 0.0, 10.0), (0.0, -1.0, 0.0), (0.0, 1.0, 10.0)]  # [0, 10]^2
    a = np.array([[-5.0, 5.0], [2.0, 2.0], [20.0, 20.0], [5.0, -5.0], [np.nan, 0.0]])
    b = np.array([[15.0, 5.0], [3.0, 3.0], [30.0, 30.0], [5.0, 5.0], [1.0, 1.0]])
    ca, cb, keep = clip_segments(a, b, rect)
    assert keep.tolist() == [True, True, False, True, False]
    np.testing.assert_allclose(ca[[0, 1, 3]], [[0.0, 5.0], [2.0, 2.0], [5.0, 0.0]])
    np.testing.assert_allclose(cb[[0, 1, 3]], [[10.0, 5.0], [3.0, 3.0], [5.0, 5.0]])


def test_clip_polygon_area() -> None:
    square = np.array([[0.0, 0.0], [4.0, 0.0], [4.0, 4.0], [0.0, 4.0]])
    cut = clip_polygon(square, [(1.0, 1.0, 4.0)])  # keep x + y <= 4: half the square
    assert cv2.contourArea(cut.astype(np.float32)) == pytest.approx(8.0)
    assert len(clip_polygon(square, [(1.0, 0.0, -1.0)])) == 0


def test_q_colours_endpoints() -> None:
    red, yellow, green = q_colours(np.array([0.0, 0.5, 1.0])).astype(int)
    assert red[0] > 200 and red[1] < 50 and green[1] > 200 and green[0] < 50 and min(yellow[:2]) > 200


def test_write_image_roundtrip(tmp_path: Path) -> None:
    image = np.random.default_rng(0).integers(0, 256, (20, 30, 3), dtype=np.uint8)
    write_image(tmp_path / "a.png", image)
    np.testing.assert_array_equal(cv2.cvtColor(cv2.imread(str(tmp_path / "a.png")), cv2.COLOR_BGR2RGB), image)
    with pytest.raises(OSError, match="cannot write"):
        write_image(tmp_path / "a.unknown-suffix", image)
    with pytest.raises(OSError, match="cannot write"):
        write_image(tmp_path / "no" / "such" / "dir.png", image)


def test_run_bench(planner: Planner, example) -> None:
    image, camera, goal = example
    result = run_bench(planner, image, camera, goal, runs=3, warmup=1)
    assert list(result["stages"]) == STAGES and result["runs"] == 3 and result["warmup"] == 1
    for stage, s in result["stages"].items():
        assert 0.0 <= s["p50"] <= s["p90"] <= s["p99"], stage
        assert len(result["samples_ms"][stage]) == 3
    denoise = sum(result["stages"][f"denoise_{j}"]["mean"] for j in range(10))
    assert result["stages"]["denoise_all"]["mean"] == pytest.approx(denoise)
    assert result["stages"]["total"]["mean"] >= denoise
    report = format_report(system_info(planner), result)
    for word in [*STAGES, "onnxruntime", "cores", "threads", "intra-op 1", planner.manifest.name]:
        assert word in report, word
    with pytest.raises(ValueError, match="runs"):
        run_bench(planner, image, camera, goal, runs=0, warmup=0)


def test_cpu_info(tmp_path: Path) -> None:
    fake = tmp_path / "cpuinfo"
    fake.write_text("processor\t: 0\nmodel name\t: Test CPU 9000\nflags\t\t: fpu sse avx2 avx512f amx_tile\n")
    info = cpu_info(fake)
    assert info["model"] == "Test CPU 9000"
    assert info["flags"]["avx2"] and info["flags"]["avx512f"] and info["flags"]["amx_tile"]
    assert not info["flags"]["avx512_vnni"]
    assert cpu_info(tmp_path / "missing")["model"]  # falls back to platform.processor()/machine()


def test_profile_merges_sessions_and_skips_warmup(example, tmp_path: Path) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)
        profiled = Planner.load(warmup=False, threads=1)
    enable_profiling(profiled, tmp_path / "raw")
    for session in profiled.sessions.values():  # the planner's own options, plus profiling
        opts = session.get_session_options()
        assert opts.enable_profiling and opts.intra_op_num_threads == 1 and opts.inter_op_num_threads == 1
    image, camera, goal = example
    run_bench(profiled, image, camera, goal, runs=2, warmup=1)
    summary = write_profile(profiled, tmp_path / "profile.json", runs=2, warmup=1)
    merged = json.loads((tmp_path / "profile.json").read_text())
    assert {e["args"]["name"] for e in merged["traceEvents"] if e.get("ph") == "M"} == set(profiled.sessions)
    steps = profiled.sampler.num_steps
    assert summary["graphs"]["denoiser"] == {**summary["graphs"]["denoiser"], "runs_per_plan": steps,
                                             "model_runs": steps * 3}
    denoiser_nodes = [n for n in summary["nodes"] if n["graph"] == "denoiser"]
    assert denoiser_nodes and all(n["calls"] == 2 * steps for n in denoiser_nodes)  # warm-up left out
    assert all(n["calls"] == 2 for n in summary["nodes"] if n["graph"] == "encoder")
    assert not list((tmp_path / "raw").iterdir())  # raw per-session files merged and removed
    assert math.isfinite(sum(n["ms_per_plan"] for n in summary["nodes"]))
