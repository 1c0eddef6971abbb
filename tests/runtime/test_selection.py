"""Path selection (Supplementary S1.1) against hand-worked cases and an independent scalar loop."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest

from canonnav.runtime.selection import (
    TIE_TOL,
    Selection,
    SelectionParams,
    expected_reach,
    select_path,
    temporal_consistency,
)

# The paper's values (Supplementary S1.1), as the exporter writes them into the manifest.
PAPER = {
    "rho_goal_m": 5.0,
    "rho_disp_m": 5.0,
    "phi_temp_rad": math.pi / 4,
    "lambda_goal": 0.6,
    "lambda_disp": 0.4,
    "lambda_temp": 0.2,
}


@pytest.fixture
def params() -> SelectionParams:
    return SelectionParams.from_manifest(PAPER)


@pytest.fixture(autouse=True)
def strict_floats():
    """Every test runs with warnings as errors and numpy set to raise on any float error."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with np.errstate(all="raise"):
            yield


def straight_x(n: int = 16, step: float = 1.0) -> np.ndarray:
    """(1, n, 2) waypoints step, 2 step, ..., n step along +x."""
    xs = step * np.arange(1, n + 1, dtype=np.float64)
    return np.stack([xs, np.zeros(n)], axis=-1)[None]


def ray(bearing: float, n: int = 16, step: float = 0.5) -> np.ndarray:
    """(n, 2) waypoints along a ray from the origin at the given bearing."""
    r = step * np.arange(1, n + 1, dtype=np.float64)
    return np.stack([r * math.cos(bearing), r * math.sin(bearing)], axis=-1)


def reference_reach(path: np.ndarray, q: np.ndarray) -> tuple[float, np.ndarray]:
    """Scalar transcription of S1.1 for one path (N, 2), q in (0, 1) strictly (no limits)."""
    nodes = [np.zeros(2)] + list(path)
    lengths = [float(np.linalg.norm(nodes[i] - nodes[i - 1])) for i in range(1, len(nodes))]
    total, survive = 0.0, 1.0
    for li, qi in zip(lengths, q, strict=True):
        total += survive * (1.0 - qi**li) / (-math.log(qi))
        survive *= qi**li
    cum = 0.0
    for k, lk in enumerate(lengths):
        if cum + lk >= total and lk > 0:
            alpha = (total - cum) / lk
            return total, (1 - alpha) * nodes[k] + alpha * nodes[k + 1]
        cum += lk
    return total, nodes[-1]


# ---------------------------------------------------------------- expected reach


@pytest.mark.parametrize("q", [0.9, 0.5, 0.99])
@pytest.mark.parametrize("step", [1.0, 0.5])
def test_straight_uniform_q_is_a_geometric_series(q: float, step: float) -> None:
    # R_i = q^{step (i-1)}, d_i = (1 - q^step) / (-ln q); the series telescopes to
    # L = (1 - q^{16 step}) / (-ln q), e.g. q = 0.9, step 1: 0.8147 / 0.10536 = 7.7325 m.
    length, point = expected_reach(straight_x(16, step), np.full((1, 16), q))
    expected = (1.0 - q ** (16 * step)) / (-math.log(q))
    np.testing.assert_allclose(length, [expected], rtol=1e-13)
    np.testing.assert_allclose(point, [[expected, 0.0]], rtol=1e-13, atol=0)
    if (q, step) == (0.9, 1.0):
        assert length[0] == pytest.approx(7.732479060378434, rel=1e-14)


def test_q_one_reaches_the_end_exactly() -> None:
    paths = np.array([[[1.0, 0.0], [1.0, 2.0], [4.0, 6.0]]])  # lengths 1, 2, 5
    length, point = expected_reach(paths, np.ones((1, 3)))
    assert length[0] == 8.0
    assert point[0].tolist() == [4.0, 6.0]
    length, point = expected_reach(straight_x(16), np.ones((1, 16)))
    assert length[0] == 16.0 and point[0].tolist() == [16.0, 0.0]


def test_q_one_lands_exactly_on_last_waypoint_despite_rounding() -> None:
    # With decimal waypoints C_N - C_{N-1} != l_N in floats, so alpha = (L - C_{N-1}) / l_N can be
    # 1 - 7e-16; the reach point must still be p_N bit for bit.
    rng = np.random.default_rng(0)
    paths = np.round(np.cumsum(rng.uniform(0.1, 1.0, size=(64, 16, 2)), axis=1), 1)
    length, point = expected_reach(paths, np.ones((64, 16)))
    np.testing.assert_array_equal(point, paths[:, -1])
    np.testing.assert_allclose(
        length,
        np.linalg.norm(np.diff(paths, axis=1), axis=-1).sum(1) + np.linalg.norm(paths[:, 0], axis=-1),
        rtol=1e-14,
    )


def test_q_zero_on_first_segment_reaches_nothing() -> None:
    q = np.full((1, 16), 0.9)
    q[0, 0] = 0.0
    length, point = expected_reach(straight_x(), q)
    assert length[0] == 0.0
    assert point[0].tolist() == [0.0, 0.0]


@pytest.mark.parametrize("k", [2, 5, 16])
def test_q_zero_on_segment_k_keeps_exactly_the_earlier_terms(k: int) -> None:
    rng = np.random.default_rng(k)
    paths = np.cumsum(rng.uniform(0.2, 1.0, size=(1, 16, 2)), axis=1)
    q = rng.uniform(0.3, 0.99, size=(1, 16))
    q[0, k - 1] = 0.0  # d_k = 0 and R_{i>k} = 0
    q[0, k:] = rng.uniform(0.0, 1.0, size=16 - k)  # whatever follows is unreachable
    length, _ = expected_reach(paths, q)
    earlier, _ = expected_reach(paths[:, : k - 1], q[:, : k - 1])
    assert length[0] == earlier[0]
    assert length[0] == pytest.approx(reference_reach(paths[0, : k - 1], q[0, : k - 1])[0], rel=1e-12)


def test_q_zero_at_k5_on_straight_line() -> None:
    q = np.full((1, 16), 0.9)
    q[0, 4] = 0.0
    length, point = expected_reach(straight_x(), q)
    # first four terms only: (1 - 0.9^4) / (-ln 0.9) = 0.3439 / 0.10536 = 3.2640 m
    assert length[0] == pytest.approx(3.264031101716184, rel=1e-14)
    np.testing.assert_allclose(point, [[3.264031101716184, 0.0]], rtol=1e-14)


def test_q_just_below_one_is_finite_and_matches_taylor() -> None:
    q = 1.0 - 1e-12
    eps = -math.log(q)  # ~1e-12
    length, point = expected_reach(straight_x(), np.full((1, 16), q))
    # (1 - e^{-16 eps}) / eps = 16 - 128 eps + O(eps^2)
    assert np.isfinite(length).all() and np.isfinite(point).all()
    assert length[0] == pytest.approx(16.0 - 128.0 * eps, rel=1e-15)
    assert length[0] < 16.0
    np.testing.assert_allclose(point, [[16.0 - 128.0 * eps, 0.0]], rtol=1e-15)


def test_mixed_exact_one_and_near_one() -> None:
    q = np.where(np.arange(16) % 2 == 0, 1.0, 1.0 - 1e-12)[None]
    length, _ = expected_reach(straight_x(), q)
    assert length[0] == pytest.approx(16.0, rel=1e-10)
    assert np.isfinite(length).all()


@pytest.mark.parametrize("step", [1.0, 2.0])
def test_q_tiny_is_finite(step: float) -> None:
    # q = 1e-300: d_1 = (1 - q^step) / (300 ln 10) = 1 / 690.78 = 0.0014476 m, R_2 <= 1e-300
    # (for step 2, q^2 underflows to 0: no warning may leak).
    length, point = expected_reach(straight_x(16, step), np.full((1, 16), 1e-300))
    assert length[0] == pytest.approx(0.0014476482730108391, rel=1e-13)
    np.testing.assert_allclose(point, [[0.0014476482730108391, 0.0]], rtol=1e-13)


def test_smallest_subnormal_q() -> None:
    length, _ = expected_reach(straight_x(), np.full((1, 16), 5e-324))
    assert length[0] == pytest.approx(1.0 / -math.log(5e-324), rel=1e-12)


def test_repeated_waypoints_contribute_nothing() -> None:
    dup = np.array([[[0.0, 0.0], [1.0, 0.0], [1.0, 0.0], [1.0, 2.0], [1.0, 2.0], [1.0, 2.0]]])
    dedup = np.array([[[1.0, 0.0], [1.0, 2.0]]])
    q_dup = np.array([[0.0, 0.5, 0.0, 0.5, 0.0, 1.0]])  # q on zero-length segments is irrelevant
    length, point = expected_reach(dup, q_dup)
    ref_len, ref_point = expected_reach(dedup, np.array([[0.5, 0.5]]))
    np.testing.assert_allclose(length, ref_len, rtol=1e-15)
    np.testing.assert_allclose(point, ref_point, rtol=1e-15)


def test_all_zero_path_reaches_origin() -> None:
    for q in (0.0, 0.5, 1.0):
        length, point = expected_reach(np.zeros((2, 5, 2)), np.full((2, 5), q))
        assert length.tolist() == [0.0, 0.0]
        assert point.tolist() == [[0.0, 0.0], [0.0, 0.0]]


def test_end_on_node_followed_by_repeats() -> None:
    paths = np.array([[[1.0, 0.0], [2.0, 0.0], [2.0, 0.0], [2.0, 0.0]]])
    length, point = expected_reach(paths, np.ones((1, 4)))
    assert length[0] == 2.0 and point[0].tolist() == [2.0, 0.0]


def test_l_shaped_path_by_hand() -> None:
    # p_0 = (0,0) -> p_1 = (1,0) -> p_2 = (1,2); l = (1, 2); q = 0.5 on both; ln 0.5 = -0.693147.
    # d_1 = (1 - 0.5)/0.693147 = 0.721348, R_2 = 0.5, d_2 = (1 - 0.25)/0.693147 = 1.082021
    # L = 0.721348 + 0.5 * 1.082021 = 1.262358 (= 0.875 / ln 2).
    # C_1 = 1 <= L <= C_2 = 3 -> alpha = (1.262358 - 1)/2 = 0.131179 -> p-bar = (1, 0.262358).
    length, point = expected_reach(np.array([[[1.0, 0.0], [1.0, 2.0]]]), np.full((1, 2), 0.5))
    assert length[0] == pytest.approx(1.2623581607778431, rel=1e-14)
    np.testing.assert_allclose(point, [[1.0, 2 * 0.13117908038892157]], rtol=1e-13)


@pytest.mark.parametrize("q, ell", [(0.3, 1.7), (0.9, 0.4), (0.999, 3.0), (0.05, 0.25)])
def test_segment_travel_matches_numerical_integral(q: float, ell: float) -> None:
    # one segment: L = R_1 d_1 = d_1 = int_0^l q^x dx, checked with the trapezoid rule
    x = np.linspace(0.0, ell, 200_001)
    integral = np.trapezoid(q**x, x)
    direction = np.array([0.6, -0.8])  # unit vector: segment length is ell
    length, point = expected_reach((ell * direction)[None, None], np.array([[q]]))
    assert length[0] == pytest.approx(integral, rel=1e-9)
    np.testing.assert_allclose(point[0], integral * direction, rtol=1e-9)


def test_batch_matches_scalar_reference() -> None:
    rng = np.random.default_rng(0)
    paths = np.cumsum(rng.normal(0.0, 0.7, size=(8, 16, 2)), axis=1)
    q = rng.uniform(0.05, 0.999, size=(8, 16))
    length, point = expected_reach(paths, q)
    for b in range(8):
        ref_len, ref_point = reference_reach(paths[b], q[b])
        assert length[b] == pytest.approx(ref_len, rel=1e-12)
        np.testing.assert_allclose(point[b], ref_point, rtol=1e-11, atol=1e-12)
        one_len, one_point = expected_reach(paths[b : b + 1], q[b : b + 1])
        assert one_len[0] == length[b] and (one_point[0] == point[b]).all()


# ---------------------------------------------------------------- scores


def test_goal_and_displacement_by_hand(params: SelectionParams) -> None:
    goal = np.array([10.0, 0.0])
    paths = np.stack(
        [
            ray(0.0, 10, 0.5),  # reaches 5 m ahead: advance 5/5 = 1, disp 5/5 = 1
            ray(0.0, 15, 0.5)[5:],  # 3 m first segment, then to 7.5 m: advance 1.5 -> 1, disp 1.5 -> 1
            -ray(0.0, 10, 1.0),  # 10 m away: |p-bar - g| = 20, advance -10/5 = -2 (not clipped), disp 1
            np.repeat(ray(math.pi / 2, 5, 0.6), 2, axis=0),  # 3 m sideways (each waypoint twice):
            # (10 - sqrt(109))/5 = -0.088061, disp 3/5 = 0.6
        ]
    )
    sel = select_path(paths, np.ones((4, 10)), goal, params)
    np.testing.assert_allclose(sel.reach_length, [5.0, 7.5, 10.0, 3.0], rtol=1e-15)
    np.testing.assert_allclose(sel.s_goal, [1.0, 1.0, -2.0, -0.4403065089105507 / 5], rtol=1e-14)
    np.testing.assert_allclose(sel.s_disp, [1.0, 1.0, 1.0, 0.6], rtol=1e-15)
    np.testing.assert_array_equal(sel.s_temp, np.zeros(4))
    np.testing.assert_allclose(sel.scores, 0.6 * sel.s_goal + 0.4 * sel.s_disp, rtol=1e-15)
    assert sel.scores[2] == pytest.approx(0.6 * -2.0 + 0.4 * 1.0)
    # 0 and 1 tie at s = 1 (both clipped); 1's reach point (7.5, 0) is 2.5 m nearer the goal than 0's
    assert sel.index == 1 and sel.num_tied == 2
    assert sel.goal_beyond_horizon  # |g| = 10 m > rho_goal = 5 m


# ---------------------------------------------------------------- temporal consistency


def _rotate(path: np.ndarray, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return path @ np.array([[c, s], [-s, c]])


def test_temporal_consistency_by_hand() -> None:
    rng = np.random.default_rng(3)
    prev = rng.uniform(0.5, 4.0, size=(16, 1)) * np.stack(
        [np.cos(b := rng.uniform(-1.0, 1.0, 16)), np.sin(b)], axis=-1
    )
    half = prev.copy()
    half[8:] = _rotate(prev[8:], math.pi / 8)
    cands = np.stack(
        [
            prev,  # identical -> 1
            _rotate(prev, math.pi / 8) * 2.5,  # every bearing +pi/8 (radius irrelevant) -> 0.5
            _rotate(prev, -math.pi / 8),  # -pi/8 -> 0.5
            _rotate(prev, math.pi / 3),  # pi/3 > pi/4 -> 1 - 4/3 clipped to 0
            half,  # half off by pi/8 -> 1 - 0.5 * 0.5 = 0.75
        ]
    )
    s = temporal_consistency(cands, prev, math.pi / 4)
    np.testing.assert_allclose(s, [1.0, 0.5, 0.5, 0.0, 0.75], rtol=1e-12, atol=1e-12)


def test_temporal_consistency_wraps_across_pi() -> None:
    # prev bearing pi - 0.05, candidate -pi + 0.05: raw difference -2 pi + 0.1, wrapped 0.1
    prev = np.tile([[math.cos(math.pi - 0.05), math.sin(math.pi - 0.05)]], (4, 1))
    cand = np.tile([[math.cos(-math.pi + 0.05), math.sin(-math.pi + 0.05)]], (4, 1))
    s = temporal_consistency(np.stack([cand, prev]), prev, math.pi / 4)
    np.testing.assert_allclose(s, [1.0 - 0.1 / (math.pi / 4), 1.0], rtol=1e-12)
    # opposite direction: |dphi| = pi whether atan2 gives +pi or -pi (for y = -0.0)
    back = np.array([[[-1.0, 0.0]], [[-1.0, -0.0]]])
    s = temporal_consistency(back, np.array([[1.0, 0.0]]), 2 * math.pi)
    np.testing.assert_allclose(s, [0.5, 0.5], rtol=1e-15)


def test_temporal_consistency_without_history_is_zero() -> None:
    s = temporal_consistency(np.ones((3, 4, 2)), None, math.pi / 4)
    assert s.shape == (3,) and (s == 0.0).all()


# ---------------------------------------------------------------- selection


def test_selection_picks_clear_path(params: SelectionParams) -> None:
    goal = np.array([10.0, 0.0])
    # clear: q = 0.99 over 8 m toward the goal: L = (1 - 0.99^8)/0.01005 = 7.69 -> s = 0.6 + 0.4 = 1
    # blocked: same path with q = 0.05: L = 0.334 -> s = 0.6 * 0.0668 + 0.4 * 0.0668 = 0.067
    # sideways: q = 0.99 along +y: p-bar = (0, 7.69): s = 0.6 * -0.52 + 0.4 * 1 = 0.087
    paths = np.stack([ray(math.pi / 2), ray(0.0), ray(0.0)])  # sideways, blocked, clear
    q = np.stack([np.full(16, 0.99), np.full(16, 0.05), np.full(16, 0.99)])
    sel = select_path(paths, q, goal, params)
    assert isinstance(sel, Selection)
    assert sel.index == 2
    assert sel.scores[2] == pytest.approx(1.0)
    assert sel.scores[0] == pytest.approx(0.087, abs=2e-3)
    assert sel.scores[1] == pytest.approx(0.067, abs=2e-3)
    assert sel.reach_points.shape == (3, 2) and sel.reach_length.shape == (3,)
    with pytest.raises(ValueError):
        sel.scores[0] = 5.0  # read-only


def test_previous_path_flips_a_near_tie(params: SelectionParams) -> None:
    goal = np.array([10.0, 0.0])
    paths = np.stack([ray(0.30, 8), ray(-0.32, 8)])  # 4 m; candidate 0 points slightly closer to goal
    q = np.ones((2, 8))
    alone = select_path(paths, q, goal, params)
    assert alone.index == 0
    assert 0 < alone.scores[0] - alone.scores[1] < 0.02
    sticky = select_path(paths, q, goal, params, previous_path=paths[1])
    np.testing.assert_allclose(sticky.s_temp, [1.0 - 0.62 / (math.pi / 4), 1.0], rtol=1e-12)
    assert sticky.index == 1


def test_exact_tie_takes_first(params: SelectionParams) -> None:
    sel = select_path(np.stack([ray(0.2), ray(0.2)]), np.full((2, 16), 0.8), np.array([3.0, 1.0]), params)
    assert sel.index == 0 and sel.scores[0] == sel.scores[1] and sel.num_tied == 2


# ---------------------------------------------------------------- ties and the goal horizon


def fan(bearings: np.ndarray, n: int = 16, step: float = 0.5) -> np.ndarray:
    """(B, n, 2) straight rays from the origin, one per bearing (rad), 8 m long by default."""
    return np.stack([ray(float(b), n, step) for b in bearings])


def test_far_goal_tie_goes_to_the_reach_point_closest_to_the_goal(params: SelectionParams) -> None:
    # Goal 100 m ahead. Ten 8 m rays within +-0.5 rad all advance >= 8 cos(0.5) - 0.03 = 7.0 m > rho_goal
    # and reach 8 m > rho_disp: s_goal = s_disp = 1, s = 1 for all ten, exactly. The straight one, at
    # index 7, gets 8 m nearer the goal; argmax alone would take index 0 (bearing -0.5).
    bearings = np.array([-0.5, 0.5, -0.4, 0.4, -0.3, 0.3, -0.15, 0.0, 0.15, 0.45])
    goal = np.array([100.0, 0.0])
    sel = select_path(fan(bearings), np.ones((10, 16)), goal, params)
    assert (sel.scores == 1.0).all() and (sel.s_goal == 1.0).all()
    assert sel.num_tied == 10 and sel.index == 7
    assert sel.goal_beyond_horizon
    # a goal 100 m to the right: the ray nearest bearing -pi/2 wins, wherever it sits in the batch
    sel = select_path(fan(bearings), np.ones((10, 16)), np.array([0.0, -100.0]), params)
    assert sel.index == 0


def test_tie_never_overrides_a_real_score_difference(params: SelectionParams) -> None:
    # Both saturate the goal and displacement terms; with a previous path along bearing 0.2 the ray at
    # 0.2 scores 0.2 * s_temp higher than the straight ray, although the straight one is nearer the goal.
    paths = fan(np.array([0.0, 0.2]))
    sel = select_path(paths, np.ones((2, 16)), np.array([100.0, 0.0]), params, previous_path=paths[1])
    assert sel.scores[1] - sel.scores[0] == pytest.approx(0.2 * 0.2 / (math.pi / 4), rel=1e-12)
    assert sel.index == 1 and sel.num_tied == 1


def test_tie_within_tolerance_only() -> None:
    # Two saturated 8 m rays at bearings 0.3 and 0 (the latter nearer the goal), lambda_temp = 1, and a
    # previous path at bearing beta = 0.15 + gap phi / 2: s_temp(0) - s_temp(1) = (beta - (0.3 - beta)) / phi
    # = gap. A 1e-12 gap (rounding-sized) is a tie, which the nearer reach point wins; a 1e-6 gap is real.
    params = SelectionParams(**{**PAPER, "lambda_temp": 1.0})
    paths = fan(np.array([0.3, 0.0]))
    for gap, want in [(1e-12, (1, 2)), (1e-6, (0, 1))]:
        prev = ray(0.15 + gap * (math.pi / 4) / 2)
        sel = select_path(paths, np.ones((2, 16)), np.array([100.0, 0.0]), params, previous_path=prev)
        assert sel.scores[0] - sel.scores[1] == pytest.approx(gap, rel=1e-2)
        assert (sel.index, sel.num_tied) == want, gap
    assert TIE_TOL == 1e-9


def test_equal_reach_points_tie_goes_to_the_safer_path(params: SelectionParams) -> None:
    # Both expect to stop at (6, 0): 0 because it then runs into q = 0, 1 because it then stands still.
    # The robot executes the path beyond p-bar too: 1 (traversed whole with probability 1) is safer.
    # Their L-hat is equal (6 m), so "longest reach, then lowest index" would take 0.
    line = np.stack([np.arange(1.0, 9.0), np.zeros(8)], axis=-1)  # (8, 2) x = 1 .. 8
    blocked, parked = line.copy(), line.copy()
    parked[6:] = [6.0, 0.0]
    q = np.ones((2, 8))
    q[0, 6:] = 0.0
    sel = select_path(np.stack([blocked, parked]), q, np.array([100.0, 0.0]), params)
    np.testing.assert_array_equal(sel.reach_points, [[6.0, 0.0], [6.0, 0.0]])
    np.testing.assert_array_equal(sel.reach_length, [6.0, 6.0])
    assert sel.scores[0] == sel.scores[1] and sel.index == 1 and sel.num_tied == 2


def test_tie_among_blocked_paths_takes_the_first_tied(params: SelectionParams) -> None:
    # 1 and 2 are the same 6 m run into q = 0 (ln R_{N+1} = -inf for both): a tie on every key, so the
    # lowest tied index, 1; 0 goes backwards and is not in the tie (an all-False pick would give 0).
    line = np.stack([np.arange(1.0, 9.0), np.zeros(8)], axis=-1)  # (8, 2) x = 1 .. 8
    q = np.ones((3, 8))
    q[1:, 6:] = 0.0
    sel = select_path(np.stack([-line, line, line]), q, np.array([100.0, 0.0]), params)
    assert sel.index == 1 and sel.num_tied == 2 and sel.scores[1] == sel.scores[2] == 1.0


@pytest.mark.parametrize("goal, beyond", [
    ((5.0, 0.0), False), ((3.0, -4.0), False), ((0.0, 0.0), False), ((5.0 + 1e-9, 0.0), True),
    ((100.0, 0.0), True), ((-6.0, 0.0), True), ((0.0, 5.1), True),
])
def test_goal_beyond_horizon_is_goal_distance_over_rho_goal(params: SelectionParams, goal: tuple,
                                                            beyond: bool) -> None:
    sel = select_path(fan(np.array([0.0, 0.5])), np.full((2, 16), 0.9), np.array(goal), params)
    assert sel.goal_beyond_horizon is beyond


def test_goal_within_horizon_never_saturates(params: SelectionParams) -> None:
    # |g| <= rho_goal: s_goal is the exact unclipped advance / rho_goal for every candidate, even ones
    # that end on the goal; beyond rho_goal the same candidates saturate.
    rng = np.random.default_rng(1)
    paths = np.cumsum(rng.normal(0.3, 0.4, size=(64, 16, 2)), axis=1)
    q = rng.uniform(0.5, 1.0, size=(64, 16))
    for goal in (np.array([3.0, 4.0]), np.array([4.0, -1.0])):
        paths[0] = np.linspace(goal / 16, goal, 16)  # ends on the goal with q = 1
        q[0] = 1.0
        sel = select_path(paths, q, goal, params)
        advance = np.linalg.norm(goal) - np.linalg.norm(sel.reach_points - goal, axis=1)
        np.testing.assert_allclose(sel.s_goal, advance / 5.0, rtol=1e-12, atol=1e-12)
        assert not sel.goal_beyond_horizon and (sel.s_goal < 1.0 + 1e-12).all()
    far = select_path(paths * 3.0, q, np.array([30.0, 30.0]), params)
    assert far.goal_beyond_horizon and (far.s_goal == 1.0).sum() >= 2


# ---------------------------------------------------------------- parameters and validation


def test_params_from_manifest(params: SelectionParams) -> None:
    assert dataclasses.asdict(params) == PAPER
    assert SelectionParams.from_manifest({**PAPER, "other": 1}) == params
    ints = SelectionParams.from_manifest({**PAPER, "rho_goal_m": 5})
    assert type(ints.rho_goal_m) is float
    with pytest.raises(dataclasses.FrozenInstanceError):
        params.rho_goal_m = 1.0  # type: ignore[misc]


def test_params_have_no_defaults() -> None:
    with pytest.raises(TypeError):
        SelectionParams()  # type: ignore[call-arg]


@pytest.mark.parametrize("key", list(PAPER))
def test_manifest_missing_key_is_named(key: str) -> None:
    d = {k: v for k, v in PAPER.items() if k != key}
    with pytest.raises(ValueError, match=f"missing key.*'{key}'"):
        SelectionParams.from_manifest(d)


@pytest.mark.parametrize(
    "field, value",
    [
        ("rho_goal_m", 0.0),
        ("rho_disp_m", -5.0),
        ("phi_temp_rad", float("nan")),
        ("rho_goal_m", float("inf")),
        ("lambda_goal", float("nan")),
        ("lambda_temp", float("-inf")),
        ("lambda_disp", "0.4"),
        ("phi_temp_rad", True),
    ],
)
def test_bad_params_are_named(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=rf"SelectionParams\.{field} .*{value!r}"):
        SelectionParams(**{**PAPER, field: value})


def test_negative_lambda_is_allowed() -> None:
    assert SelectionParams(**{**PAPER, "lambda_temp": -0.1}).lambda_temp == -0.1


GOOD_PATHS = straight_x(4)
GOOD_Q = np.full((1, 4), 0.5)


@pytest.mark.parametrize(
    "paths, q, match",
    [
        (np.zeros((1, 4, 3)), GOOD_Q, r"^paths .*\(1, 4, 3\)"),
        (np.zeros((4, 2)), GOOD_Q, r"^paths .*\(4, 2\)"),
        (np.zeros((0, 4, 2)), np.zeros((0, 4)), r"^paths "),
        (np.where(np.arange(8).reshape(1, 4, 2) == 3, np.nan, 1.0), GOOD_Q, r"^paths must be finite"),
        (np.full((1, 4, 2), np.inf), GOOD_Q, r"^paths must be finite"),
        (GOOD_PATHS, np.full((1, 3), 0.5), r"^q .*\(1, 3\)"),
        (GOOD_PATHS, np.array([[0.5, 1.0 + 1e-12, 0.5, 0.5]]), r"^q must be finite and within \[0, 1\]"),
        (GOOD_PATHS, np.array([[0.5, -0.0, -1e-300, 0.5]]), r"^q must .*-1e-300"),
        (GOOD_PATHS, np.array([[0.5, np.nan, 0.5, 0.5]]), r"^q must"),
        (GOOD_PATHS, np.array([[0.5, np.inf, 0.5, 0.5]]), r"^q must"),
    ],
)
def test_expected_reach_rejects(paths: np.ndarray, q: np.ndarray, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        expected_reach(paths, q)


@pytest.mark.parametrize(
    "goal, match",
    [
        (np.zeros(3), r"^goal_xy .*\(3,\)"),
        (np.zeros((1, 2)), r"^goal_xy .*\(1, 2\)"),
        (np.array([np.nan, 0.0]), r"^goal_xy must be finite"),
    ],
)
def test_select_path_rejects_goal(params: SelectionParams, goal: np.ndarray, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        select_path(GOOD_PATHS, GOOD_Q, goal, params)


@pytest.mark.parametrize(
    "prev, match",
    [
        (np.zeros((3, 2)), r"^previous_path .*\(3, 2\)"),
        (np.zeros((1, 4, 2)), r"^previous_path .*\(1, 4, 2\)"),
        (np.full((4, 2), np.nan), r"^previous_path must be finite"),
    ],
)
def test_previous_path_rejected_with_shape(params: SelectionParams, prev: np.ndarray, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        temporal_consistency(GOOD_PATHS, prev, math.pi / 4)
    with pytest.raises(ValueError, match=match):
        select_path(GOOD_PATHS, GOOD_Q, np.array([1.0, 0.0]), params, previous_path=prev)


@pytest.mark.parametrize("phi", [0.0, -1.0, float("nan"), float("inf")])
def test_temporal_consistency_rejects_phi(phi: float) -> None:
    with pytest.raises(ValueError, match=r"^phi_temp_rad "):
        temporal_consistency(GOOD_PATHS, None, phi)
