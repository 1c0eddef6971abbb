"""Plan visualization: clipping, projection, what gets drawn where, unknown q, the unseen region, the header."""

from __future__ import annotations

import dataclasses
import json
import re
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest

from canonnav.models import default_model_dir
from canonnav.runtime import Camera, Plan, Planner
from canonnav.runtime.geometry import in_view, normalize_by_height, project_canonical
from canonnav.runtime.viz import (
    HATCH,
    INSET_PX,
    SCALE,
    UNKNOWN,
    Inset,
    clip_polygon,
    clip_segments,
    draw_inset,
    draw_plan,
    format_header,
    ground_footprint,
    project_to_view,
    q_colours,
    unknown_mask,
    upscale,
    write_image,
)

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"
H_M = 0.6  # the example camera height
# The caller's "unknown" q: the embedded model's manifest value, as the CLI passes it (0.5 for this model).
UNKNOWN_Q = json.loads((default_model_dir() / "manifest.json").read_text())["traversability"]["out_of_view_value"]
YELLOW = q_colours(np.array(UNKNOWN_Q)).astype(int)  # where q = 0.5 sits on the risk scale


@pytest.fixture(scope="module")
def planner() -> Planner:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UserWarning)  # UntrainedModelWarning and the like
        return Planner.load(warmup=False, threads=1)


@pytest.fixture(scope="module")
def plan(planner: Planner) -> Plan:
    cam = json.loads((EXAMPLES / "outdoor_path.json").read_text())
    image = cv2.cvtColor(cv2.imread(str(EXAMPLES / "outdoor_path.png")), cv2.COLOR_BGR2RGB)
    camera = Camera(cam["fx"], cam["fy"], cam["cx"], cam["cy"], cam["pitch_deg"], cam["height_m"])
    return planner.plan(image, camera, tuple(cam["goal"]), seed=0)


def fan(plan: Plan, selected: int) -> Plan:
    """The plan with a smooth fan of constant-curvature candidates (what a trained model gives).

    The selected path has q = 1 (green), all others q = 0 (red); the SoR sits ahead and the goal
    far to the right, outside the view. Every canonical pixel counts as seen.
    """
    b, n = plan.candidates.shape[:2]
    heading = np.linspace(-0.3, 0.3, b)[:, None] * 0.33 * np.arange(1, n + 1)[None]  # (B, N)
    cands = np.stack([np.cumsum(0.33 * np.cos(heading), 1), np.cumsum(0.33 * np.sin(heading), 1)], -1)
    q = np.zeros((b, n), np.float32)
    q[selected] = 1.0
    scores = np.linspace(0.0, 1.0, b)
    return dataclasses.replace(plan, candidates=cands, path=cands[selected], selected=selected,
                               traversability=q, scores=scores, sor_mean=np.array([3.0, 0.5]),
                               sor_std=np.array([0.6, 0.4]), goal=np.array([6.0, -40.0]),
                               canonical_valid=np.ones_like(plan.canonical_valid))


def only_selected(plan: Plan, path: np.ndarray, q: np.ndarray) -> Plan:
    """The plan with every other candidate behind the camera (drawn nowhere in the view) and q on the path."""
    cands = np.full_like(plan.candidates, -1.0)
    cands[plan.selected] = path
    trav = np.zeros(plan.traversability.shape, np.float32)
    trav[plan.selected] = q
    return dataclasses.replace(plan, candidates=cands, path=path, traversability=trav,
                               canonical_valid=np.ones_like(plan.canonical_valid))


def overlay_free(shape: tuple[int, ...]) -> np.ndarray:
    """(H, W) bool, False under the legend panel and the bird's-eye inset."""
    free = np.ones(shape[:2], bool)
    free[:110, :440] = False
    free[: INSET_PX + 16, shape[1] - INSET_PX - 16:] = False
    return free


def centreline(points_px: np.ndarray, per_segment: int = 40) -> np.ndarray:
    """Integer pixels (M, 2) sampled along the polyline points_px (K, 2), finite points only."""
    t = np.linspace(0.0, 1.0, per_segment)[:, None, None]
    pts = (1 - t) * points_px[None, :-1] + t * points_px[None, 1:]  # (S, K - 1, 2)
    pts = pts.reshape(-1, 2)
    return np.round(pts[np.isfinite(pts).all(1)]).astype(int)


def inside(px: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    return px[(px[:, 0] >= 0) & (px[:, 0] < shape[1]) & (px[:, 1] >= 0) & (px[:, 1] < shape[0])]


def near(colours: np.ndarray, rgb: np.ndarray, tol: int) -> np.ndarray:
    """(M,) bool: pixels (M, 3) within tol of rgb in every channel."""
    return np.abs(colours.astype(int) - np.asarray(rgb, int)).max(axis=1) <= tol


# ---------------------------------------------------------------- what gets drawn where


def test_draw_plan_shape_dtype(plan: Plan, planner: Planner) -> None:
    before = plan.canonical_image.copy()
    out = draw_plan(plan, H_M, planner.canonical, trained=False, unknown_q=UNKNOWN_Q)
    c = planner.canonical
    assert out.shape == (SCALE * c.height, SCALE * c.width, 3) and out.dtype == np.uint8
    np.testing.assert_array_equal(plan.canonical_image, before)  # the plan is not drawn on


@pytest.mark.parametrize("bad", [1.5, -0.1, float("nan"), "0.5", None])
def test_unknown_q_is_checked(plan: Plan, planner: Planner, bad: object) -> None:
    with pytest.raises(ValueError, match="unknown_q") as info:
        draw_plan(plan, H_M, planner.canonical, unknown_q=bad)  # type: ignore[arg-type]
    assert info.value.field == "unknown_q"  # type: ignore[attr-defined]
    with pytest.raises(TypeError, match="unknown_q"):
        draw_plan(plan, H_M, planner.canonical)  # type: ignore[call-arg]  # no silent default


def test_selected_path_is_drawn(plan: Plan, planner: Planner) -> None:
    fake = fan(plan, selected=12)
    out = draw_plan(fake, H_M, planner.canonical, unknown_q=UNKNOWN_Q)
    base = upscale(fake.canonical_image)
    path = np.concatenate([np.zeros((1, 2)), fake.path])
    mids = project_to_view(0.5 * (path[:-1] + path[1:]), H_M, planner.canonical)  # segment midpoints
    h, w = out.shape[:2]
    px = inside(np.round(mids[np.isfinite(mids).all(1)]).astype(int), out.shape)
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
    out = draw_plan(fake, H_M, planner.canonical, unknown_q=UNKNOWN_Q)
    other = np.concatenate([np.zeros((1, 2)), fake.candidates[-1]])  # q = 0: red
    mids = project_to_view(0.5 * (other[3:-1] + other[4:]), H_M, planner.canonical)
    px = inside(np.round(mids[np.isfinite(mids).all(1)]).astype(int), out.shape)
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
                               goal=np.array([-3.0, 0.0]), canonical_valid=np.ones_like(plan.canonical_valid))
    out = draw_plan(fake, H_M, planner.canonical, trained=False, unknown_q=UNKNOWN_Q)
    assert out.shape == (SCALE * planner.canonical.height, SCALE * planner.canonical.width, 3)
    base = upscale(fake.canonical_image)
    free = overlay_free(out.shape)
    assert np.abs(out.astype(int) - base)[free].max() <= 1, "nothing behind the camera may reach the view"
    crossing = np.array([[-1.0 if i % 2 == 0 else 10.0, 0.0] for i in range(n)])  # through the camera plane
    cross = dataclasses.replace(fake, candidates=np.broadcast_to(crossing, (b, n, 2)).copy(), path=crossing)
    out = draw_plan(cross, H_M, planner.canonical, unknown_q=UNKNOWN_Q)
    u, v = np.round(project_to_view(np.array([5.0, 0.0]), H_M, planner.canonical)).astype(int)
    assert np.abs(out[v, u].astype(int) - base[v, u]).max() > 30, "the in-front part must still be drawn"
    nan_plan = dataclasses.replace(fake, candidates=np.full((b, n, 2), np.nan), path=np.full((n, 2), np.nan))
    assert draw_plan(nan_plan, H_M, planner.canonical, unknown_q=UNKNOWN_Q).shape == out.shape


def test_sor_drawn_where_projected(plan: Plan, planner: Planner) -> None:
    fake = dataclasses.replace(fan(plan, 12), candidates=np.full_like(plan.candidates, -1.0),
                               path=np.full_like(plan.path, -1.0))
    out = draw_plan(fake, H_M, planner.canonical, unknown_q=UNKNOWN_Q)
    centre = np.round(project_to_view(fake.sor_mean, H_M, planner.canonical)).astype(int)
    base = upscale(fake.canonical_image)
    assert np.abs(out[centre[1], centre[0]].astype(int) - base[centre[1], centre[0]]).max() > 5  # tinted


# ---------------------------------------------------------------- unknown q


def straight_path(n: int, step: float = 0.33, y: float = 0.0) -> np.ndarray:
    return np.stack([step * np.arange(1, n + 1), np.full(n, y)], -1)


def test_unknown_waypoints_are_grey_dashed_not_yellow(plan: Plan, planner: Planner) -> None:
    # A straight selected path 1.3 .. 5.3 m ahead, in view; q = UNKNOWN_Q on its first 8 segments, 1 after.
    n = plan.path.shape[0]
    path = straight_path(n, 0.25) + [1.3, 0.0]
    q = np.where(np.arange(n) < 8, UNKNOWN_Q, 1.0).astype(np.float32)
    fake = only_selected(plan, path, q)
    out = draw_plan(fake, H_M, planner.canonical, unknown_q=UNKNOWN_Q)
    line = inside(centreline(project_to_view(path[1:8], H_M, planner.canonical)), out.shape)  # unknown part
    line = line[overlay_free(out.shape)[line[:, 1], line[:, 0]]]
    assert len(line) > 100
    colours = out[line[:, 1], line[:, 0]]
    grey, white = near(colours, UNKNOWN, 10), near(colours, (255, 255, 255), 10)
    assert grey.mean() > 0.3 and white.mean() > 0.15, "unknown: grey dashes, the white outline between them"
    assert not near(colours, YELLOW, 60).any(), "unknown must not look like q = 0.5 on the risk scale"
    known = inside(centreline(project_to_view(path[9:], H_M, planner.canonical)), out.shape)
    known = known[overlay_free(out.shape)[known[:, 1], known[:, 0]]]
    colours = out[known[:, 1], known[:, 0]]
    assert near(colours, q_colours(np.array(1.0)), 10).mean() > 0.9, "q = 1 stays solid green"
    assert not near(colours, UNKNOWN, 10).any()


def test_unknown_value_comes_from_the_caller(plan: Plan, planner: Planner) -> None:
    # The same plan drawn with unknown_q = 0.3: now the 0.3 segments are the grey dashes and the 0.5
    # segments (a real q of 0.5 for this caller) are yellow.
    n = plan.path.shape[0]
    path = straight_path(n, 0.25) + [1.3, 0.0]
    q = np.where(np.arange(n) < 8, 0.5, 0.3).astype(np.float32)
    out = draw_plan(only_selected(plan, path, q), H_M, planner.canonical, unknown_q=0.3)
    free = overlay_free(out.shape)
    first = inside(centreline(project_to_view(path[1:8], H_M, planner.canonical)), out.shape)
    first = first[free[first[:, 1], first[:, 0]]]
    second = inside(centreline(project_to_view(path[9:], H_M, planner.canonical)), out.shape)
    second = second[free[second[:, 1], second[:, 0]]]
    assert near(out[first[:, 1], first[:, 0]], YELLOW, 10).mean() > 0.9
    assert near(out[second[:, 1], second[:, 0]], UNKNOWN, 10).mean() > 0.3
    assert not near(out[second[:, 1], second[:, 0]], q_colours(np.array(0.3)), 40).any()


def test_unknown_mask_is_exact_in_float32() -> None:
    q = np.array([0.5, np.nextafter(np.float32(0.5), np.float32(1.0)), 0.3, np.float32(0.3)], np.float32)
    assert unknown_mask(q, 0.5).tolist() == [True, False, False, False]
    assert unknown_mask(q, 0.3).tolist() == [False, False, True, True]  # float64 0.3 vs the graph's float32
    assert unknown_mask(q.astype(np.float64), 0.3).tolist() == [False, False, True, True]


# ---------------------------------------------------------------- the unseen region and the inset


def test_unseen_canonical_pixels_are_hatched(plan: Plan, planner: Planner) -> None:
    valid = np.ones_like(plan.canonical_valid)
    valid[:, : valid.shape[1] // 2] = False  # the source camera saw only the right half
    fake = dataclasses.replace(fan(plan, 12), candidates=np.full_like(plan.candidates, -1.0),
                               path=np.full_like(plan.path, -1.0), goal=np.array([-3.0, 0.0]),
                               sor_mean=np.array([-5.0, 0.0]), canonical_valid=valid)
    out = draw_plan(fake, H_M, planner.canonical, unknown_q=UNKNOWN_Q)
    base = upscale(fake.canonical_image)
    yy, xx = np.indices(out.shape[:2])
    free = overlay_free(out.shape)
    left = free & (xx < out.shape[1] // 2)
    on_line = (xx + yy) % 8 < 2
    assert (out[left & on_line] == HATCH).all()
    np.testing.assert_array_equal(out[left & ~on_line], base[left & ~on_line])
    right = free & (xx >= out.shape[1] // 2)
    np.testing.assert_array_equal(out[right], base[right])


def test_ground_footprint_is_the_in_view_rule(planner: Planner) -> None:
    c = planner.canonical
    poly = ground_footprint(H_M, c, far_m=30.0)
    assert poly.shape == (4, 2)
    rng = np.random.default_rng(0)
    pts = rng.uniform([-2.0, -30.0], [30.0, 30.0], size=(20000, 2))
    uv, _ = project_canonical(normalize_by_height(pts, H_M), c)
    want = in_view(uv, c)
    signed = np.array([cv2.pointPolygonTest(poly.astype(np.float32), (float(x), float(y)), True) for x, y in pts])
    clear = (np.abs(signed) > 1e-3) & (pts[:, 0] < 29.0)  # off the boundary and short of the far edge
    np.testing.assert_array_equal(signed[clear] > 0, want[clear])
    assert want.sum() > 1000 and (~want).sum() > 1000
    assert poly[0, 0] == pytest.approx(H_M * c.fy / (c.height - c.cy))  # nearest visible ground: bottom row
    level = dataclasses.replace(c, cy=float(c.height))  # bottom row on the horizon: no ground at all
    assert ground_footprint(H_M, level).shape == (0, 2)


def test_inset_hatches_out_of_view_ground_and_dashes_unknown(plan: Plan, planner: Planner) -> None:
    n = plan.path.shape[0]
    path = straight_path(n, 0.2)  # 0.2 .. 3.2 m ahead; the first segments lie before the bottom row
    q = np.zeros(n, np.float32)  # all 0: red ...
    near_m = H_M * planner.canonical.fy / (planner.canonical.height - planner.canonical.cy)
    q[path[:, 0] < near_m] = UNKNOWN_Q  # ... except the out-of-view ones, as the graph writes them
    fake = dataclasses.replace(only_selected(plan, path, q), goal=np.array([3.0, 0.0]),
                               sor_mean=np.array([2.0, 0.0]), sor_std=np.array([0.3, 0.3]))
    image = draw_inset(fake, planner.canonical, H_M, unknown_q=UNKNOWN_Q)
    to_px = Inset(fake)
    assert image.shape == (INSET_PX, INSET_PX, 3) and to_px.range_m == 4.0

    def window(x: float, y: float) -> tuple[np.ndarray, np.ndarray]:
        u, v = np.round(to_px(np.array([x, y]))).astype(int)
        yy, xx = np.mgrid[v - 5:v + 6, u - 5:u + 6]
        return image[yy, xx].reshape(-1, 3), ((xx + yy) % 8 < 2).reshape(-1)

    for x, y in [(1.5, 1.8), (1.2, -1.6), (-0.3, 1.5)]:  # left of, right of and behind the view: hatched
        colours, on_line = window(x, y)
        assert (colours[on_line] == HATCH).all() and (colours[~on_line] == 32).all(), (x, y)
    colours, _ = window(2.5, -0.5)  # in view, off the grid and the path
    assert (colours == 32).all()
    line = centreline(to_px(np.concatenate([np.zeros((1, 2)), path[path[:, 0] < near_m]])))
    colours = image[line[:, 1], line[:, 0]]
    assert near(colours, UNKNOWN, 10).any() and near(colours, (255, 255, 255), 10).any()
    assert not near(colours, YELLOW, 60).any()


# ---------------------------------------------------------------- the header


def test_header_reach_is_the_json_reach_point(plan: Plan) -> None:
    for selected in (plan.selected, (plan.selected + 1) % len(plan.scores)):
        fake = dataclasses.replace(plan, selected=selected, path=plan.candidates[selected])
        header = format_header(fake)
        match = re.search(r"reach \((-?\d+\.\d\d), (-?\d+\.\d\d)\) m", header[0])
        assert match, header[0]
        want = fake.to_dict()["reach_point"]
        assert [float(v) for v in match.groups()] == [round(v, 2) for v in want]
        assert f"path {selected}/{len(plan.scores)}" in header[0]
        assert f"score {fake.to_dict()['score']:.3f}" in header[0]
    assert "goal (8.0, 0.5) m" in format_header(plan)[1]


# ---------------------------------------------------------------- geometry helpers and output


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


def test_q_colours_endpoints_and_unknown_is_off_the_scale() -> None:
    red, yellow, green = q_colours(np.array([0.0, 0.5, 1.0])).astype(int)
    assert red[0] > 200 and red[1] < 50 and green[1] > 200 and green[0] < 50 and min(yellow[:2]) > 200
    scale = q_colours(np.linspace(0.0, 1.0, 1001)).astype(int)
    assert np.abs(scale - np.asarray(UNKNOWN)).max(axis=1).min() > 100  # grey is no q colour


def test_write_image_roundtrip(tmp_path: Path) -> None:
    image = np.random.default_rng(0).integers(0, 256, (20, 30, 3), dtype=np.uint8)
    write_image(tmp_path / "a.png", image)
    np.testing.assert_array_equal(cv2.cvtColor(cv2.imread(str(tmp_path / "a.png")), cv2.COLOR_BGR2RGB), image)
    with pytest.raises(OSError, match="cannot write"):
        write_image(tmp_path / "a.unknown-suffix", image)
    with pytest.raises(OSError, match="cannot write"):
        write_image(tmp_path / "no" / "such" / "dir.png", image)
