"""Path selection: expected reach point and candidate scoring (Supplementary S1.1, "Details of Path Selection").

The supplementary's equations in S1.1 are unnumbered; docstrings name them by their symbols (R_i, d_i,
L-hat, C_k, alpha, p-bar, s_goal, s_disp, s_temp, s).

Every candidate is ``tau = {p_0, p_1, ..., p_N}`` in the current robot frame (metres), with
``p_0 = (0, 0)`` the robot origin. Arrays passed in hold ``p_1 .. p_N`` only; ``p_0`` is implied.
``q[:, i-1]`` is the traversability of segment ``p_{i-1} -> p_i``, read as a unit-distance
survival probability, so the segment is traversed with probability ``q_i ** l_i``.

numpy + stdlib only: this module ships in the lean runtime.
"""

from __future__ import annotations

import logging
import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass, fields

import numpy as np

from .errors import InputError

__all__ = [
    "TIE_TOL",
    "Selection",
    "SelectionParams",
    "expected_reach",
    "select_path",
    "temporal_consistency",
]

logger = logging.getLogger(__name__)

TIE_TOL = 1e-9
"""Absolute tolerance of the tie-break (score units, metres, log-probability): float rounding, not a real difference."""


@dataclass(frozen=True)
class SelectionParams:
    """Scoring constants of Supplementary S1.1. No defaults: the exporter writes them into the model manifest."""

    # Scales that map metres to a score in [.., 1].
    rho_goal_m: float  # goal-advance scale rho_goal
    rho_disp_m: float  # displacement scale rho_disp
    # Bearing tolerance of the temporal-consistency term.
    phi_temp_rad: float  # phi_temp
    # Weights of the final score s = l_goal s_goal + l_disp s_disp + l_temp s_temp.
    lambda_goal: float
    lambda_disp: float
    lambda_temp: float

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, numbers.Real):
                raise ValueError(f"SelectionParams.{f.name} must be a real number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"SelectionParams.{f.name} must be finite, got {value!r}")
            if not f.name.startswith("lambda_") and value <= 0:
                raise ValueError(f"SelectionParams.{f.name} must be > 0, got {value!r}")
            object.__setattr__(self, f.name, float(value))

    @classmethod
    def from_manifest(cls, d: Mapping[str, object]) -> SelectionParams:
        """Build from the manifest's selection section, which must hold every field name as a key."""
        names = [f.name for f in fields(cls)]
        missing = [name for name in names if name not in d]
        if missing:
            raise ValueError(f"selection manifest is missing key(s) {missing}; expected all of {names}, got {sorted(d)}"
            )
        return cls(**{name: d[name] for name in names})  # type: ignore[arg-type]


@dataclass(frozen=True, eq=False)
class Selection:
    """Outcome of :func:`select_path` over B candidates (arrays are read-only)."""

    index: int  # argmax of scores; ties broken as in select_path (closest reach point, safest, lowest index)
    scores: np.ndarray  # (B,) s
    s_goal: np.ndarray  # (B,)
    s_disp: np.ndarray  # (B,)
    s_temp: np.ndarray  # (B,)
    reach_length: np.ndarray  # (B,) expected reachable length L-hat, metres
    reach_points: np.ndarray  # (B, 2) expected reach point p-bar
    # |g - p_0| > rho_goal: s_goal saturates before the goal, so progress past rho_goal is not scored
    goal_beyond_horizon: bool
    num_tied: int  # candidates whose score is within TIE_TOL of the best (1: no tie-break needed)


def _check_paths(paths: np.ndarray) -> np.ndarray:
    """Validate candidate waypoints (B, N, 2), B >= 1, N >= 1, finite; return float64."""
    arr = np.asarray(paths, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[0] < 1 or arr.shape[1] < 1 or arr.shape[2] != 2:
        raise InputError("paths", f"paths must have shape (B, N, 2) with B, N >= 1, got {arr.shape}")
    if not np.isfinite(arr).all():
        raise InputError("paths", "paths must be finite, got NaN or inf")
    return arr


def _check_q(q: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Validate traversability (B, N): finite and within [0, 1]. Nothing is clamped."""
    arr = np.asarray(q, dtype=np.float64)
    if arr.shape != shape:
        raise InputError("q", f"q must have shape {shape} to match paths, got {arr.shape}")
    bad = ~(np.isfinite(arr) & (arr >= 0.0) & (arr <= 1.0))
    if bad.any():
        raise InputError("q", f"q must be finite and within [0, 1], got {arr[bad][0]!r}")
    return arr


def _segment_lengths(paths: np.ndarray) -> np.ndarray:
    """l_i = |p_i - p_{i-1}| with p_0 = 0: (B, N, 2) -> (B, N)."""
    starts = np.concatenate([np.zeros_like(paths[:, :1]), paths[:, :-1]], axis=1)
    return np.linalg.norm(paths - starts, axis=-1)


def _log_survival(lengths: np.ndarray, q: np.ndarray) -> np.ndarray:
    """a_i = l_i ln q_i = ln(q_i ** l_i) in [-inf, 0], (B, N); 0 on zero-length segments (even q = 0)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        a = lengths * np.log(q)  # log(0) = -inf; 0 * -inf = nan, replaced below
    return np.where(lengths > 0.0, a, 0.0)


def _expected_travel(lengths: np.ndarray, a: np.ndarray) -> np.ndarray:
    """d_i = int_0^l q^x dx = (1 - q^l) / (-ln q) = l * expm1(a) / a, (B, N).

    Written through h(a) = expm1(a) / a, so q -> 1 (a -> 0) gives d -> l with no 0/0
    (h(0) = 1 exactly) and q = 0 (a = -inf) gives d = 0.
    """
    with np.errstate(divide="ignore", invalid="ignore", under="ignore"):
        h = np.where(a < 0.0, np.expm1(a) / np.where(a < 0.0, a, 1.0), 1.0)
    return lengths * h


def expected_reach(paths: np.ndarray, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Expected reachable length L-hat and reach point p-bar of each candidate (Supplementary S1.1).

    paths: (B, N, 2) waypoints p_1..p_N in metres; p_0 = (0, 0) is prepended.
    q: (B, N) traversability of segment p_{i-1} -> p_i, within [0, 1].
    Returns reach_length (B,) = sum_i R_i d_i with R_i = prod_{j<i} q_j^{l_j}, and
    reach_point (B, 2) by arc-length interpolation at L-hat.
    """
    pts = _check_paths(paths)
    length, point, _ = _reach(pts, _check_q(q, pts.shape[:2]))
    return length, point


def _reach(pts: np.ndarray, qq: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """L-hat (B,), p-bar (B, 2) and ln R_{N+1} = sum_i l_i ln q_i (B,), the log-probability of traversing
    the whole path (-inf where some q_i = 0 on a segment of positive length), of validated arrays."""
    lengths = _segment_lengths(pts)  # (B, N)
    a = _log_survival(lengths, qq)  # (B, N) all <= 0, so cumsum never meets inf - inf
    log_r_all = np.cumsum(a, axis=1)  # (B, N) ln R_2 .. ln R_{N+1}
    # ln R_i as an exclusive prefix sum (no cumsum - a, which is -inf - -inf = nan after q = 0).
    log_r = np.concatenate([np.zeros_like(a[:, :1]), log_r_all[:, :-1]], axis=1)  # (B, N) ln R_1 .. ln R_N
    with np.errstate(under="ignore"):
        reach = np.exp(log_r) * _expected_travel(lengths, a)  # (B, N) R_i d_i
    length = np.cumsum(reach, axis=1)[:, -1]  # (B,)
    # L <= C_N holds exactly in the math; the min only absorbs rounding of the two sums.
    length = np.minimum(length, np.cumsum(lengths, axis=1)[:, -1])
    return length, _point_at_arc_length(pts, lengths, length), log_r_all[:, -1]


def _point_at_arc_length(paths: np.ndarray, lengths: np.ndarray, arc: np.ndarray) -> np.ndarray:
    """Point at arc length ``arc`` (B,) along p_0..p_N, skipping zero-length segments: (B, 2).

    k is the first segment with l_k > 0 and C_k >= L, so C_{k-1} <= L <= C_k and
    alpha = (L - C_{k-1}) / l_k never divides by zero. An all-zero path gives p_0.
    """
    batch = np.arange(paths.shape[0])
    cum = np.cumsum(lengths, axis=1)  # (B, N) C_1..C_N
    cum_prev = np.concatenate([np.zeros_like(cum[:, :1]), cum[:, :-1]], axis=1)  # (B, N) C_0..C_{N-1}
    hit = (cum >= arc[:, None]) & (lengths > 0.0)  # (B, N)
    found = hit.any(axis=1)  # (B,) False only for an all-zero path
    k = np.argmax(hit, axis=1)  # (B,) 0-based segment index
    safe = np.where(found, lengths[batch, k], 1.0)  # (B,) l_k, never 0
    alpha = np.clip((arc - cum_prev[batch, k]) / safe, 0.0, 1.0)
    alpha = np.where(arc >= cum[batch, k], 1.0, alpha)  # lands exactly on p_k, not 1 - eps
    alpha = np.where(found, alpha, 0.0)[:, None]  # (B, 1)
    nodes = np.concatenate([np.zeros_like(paths[:, :1]), paths], axis=1)  # (B, N+1, 2)
    return (1.0 - alpha) * nodes[batch, k] + alpha * nodes[batch, k + 1]


def _wrap_angle(x: np.ndarray) -> np.ndarray:
    """Wrap angles to (-pi, pi]."""
    return x - 2.0 * np.pi * np.ceil((x - np.pi) / (2.0 * np.pi))


def temporal_consistency(
    paths: np.ndarray, previous_path: np.ndarray | None, phi_temp_rad: float
) -> np.ndarray:
    """s_temp = clip(1 - (1/N) sum_i |dphi_i| / phi_temp, 0, 1), (B, N, 2) -> (B,) (Supplementary S1.1).

    dphi_i = atan2(p_i) - atan2(p_{t-1,i}) wrapped to (-pi, pi]; previous_path is the
    previously selected path (N, 2) in the current robot frame. A waypoint at the origin has
    bearing atan2(0, 0) = 0. With previous_path None every candidate gets 0: a constant for all
    candidates, so it does not change the choice, and scores stay comparable across calls
    with no history.
    """
    pts = _check_paths(paths)
    if not (math.isfinite(phi_temp_rad) and phi_temp_rad > 0):
        raise InputError("phi_temp_rad", f"phi_temp_rad must be finite and > 0, got {phi_temp_rad!r}")
    if previous_path is None:
        return np.zeros(pts.shape[0])
    prev = np.asarray(previous_path, dtype=np.float64)
    if prev.shape != pts.shape[1:]:
        raise InputError("previous_path",
                         f"previous_path must have shape {pts.shape[1:]} to match paths, got {prev.shape}")
    if not np.isfinite(prev).all():
        raise InputError("previous_path", "previous_path must be finite, got NaN or inf")
    bearing = np.arctan2(pts[..., 1], pts[..., 0])  # (B, N)
    bearing_prev = np.arctan2(prev[:, 1], prev[:, 0])  # (N,)
    dphi = _wrap_angle(bearing - bearing_prev[None, :])  # (B, N)
    return np.clip(1.0 - np.abs(dphi).mean(axis=1) / phi_temp_rad, 0.0, 1.0)


def _check_goal(goal_xy: np.ndarray) -> np.ndarray:
    """Validate the goal g_t (2,), finite, robot frame."""
    goal = np.asarray(goal_xy, dtype=np.float64)
    if goal.shape != (2,):
        raise InputError("goal_xy", f"goal_xy must have shape (2,), got {goal.shape}")
    if not np.isfinite(goal).all():
        raise InputError("goal_xy", f"goal_xy must be finite, got {goal.tolist()}")
    return goal


def _frozen(x: np.ndarray) -> np.ndarray:
    x.flags.writeable = False
    return x


def select_path(
    paths: np.ndarray,
    q: np.ndarray,
    goal_xy: np.ndarray,
    params: SelectionParams,
    previous_path: np.ndarray | None = None,
) -> Selection:
    """Score B candidates and pick the best (Supplementary S1.1).

    paths (B, N, 2), q (B, N), goal_xy (2,), previous_path (N, 2) or None.
    s_goal = clip((|p_0 - g| - |p-bar - g|) / rho_goal, -inf, 1),
    s_disp = clip(|p-bar - p_0| / rho_disp, 0, 1),
    s = lambda_goal s_goal + lambda_disp s_disp + lambda_temp s_temp; index = argmax s.

    Ties (scores within ``TIE_TOL`` of the best; S1.1 does not say how to break them) go, in order, to
    1. the expected reach point p-bar closest to the goal: the goal advance before the clip at 1. The clip
       makes every candidate that advances >= rho_goal score alike (a far goal ties most of them), and
       the unclipped advance is the quantity s_goal measures, so this ranks them as S1.1 would without
       the cap;
    2. the highest probability of traversing the whole path, R_{N+1} = prod_i q_i^{l_i}: the same
       expected stop, but the robot executes the path beyond p-bar too, so the safer one (not the longer
       L-hat, which at an equal p-bar only means a more winding path);
    3. the lowest index, so the choice is deterministic.
    A real score difference (> TIE_TOL) is never overridden.

    ``goal_beyond_horizon`` is |g - p_0| > rho_goal. Since |p_0 - g| - |p-bar - g| <= min(|g|, |p-bar|)
    (triangle inequality), a goal within rho_goal never saturates s_goal, for any candidate; a goal
    beyond it does, for any p-bar advancing rho_goal or more, so the score then cannot tell reaching
    the goal from stopping rho_goal short of it: read the plan as a step toward the goal. With the
    paper's constants (rho_goal = 5 m, N * spacing = 16 * 0.33 = 5.28 m) that is also about where the
    model's candidates end. It depends on the goal and rho_goal only, so it does not flicker between
    plans of the same goal.
    """
    goal = _check_goal(goal_xy)
    pts = _check_paths(paths)
    length, point, log_end = _reach(pts, _check_q(q, pts.shape[:2]))  # (B,), (B, 2), (B,)
    distance = np.linalg.norm(point - goal, axis=1)  # (B,) |p-bar - g|
    s_goal = np.minimum((np.linalg.norm(goal) - distance) / params.rho_goal_m, 1.0)  # not clipped below
    s_disp = np.minimum(np.linalg.norm(point, axis=1) / params.rho_disp_m, 1.0)
    s_temp = temporal_consistency(pts, previous_path, params.phi_temp_rad)
    scores = params.lambda_goal * s_goal + params.lambda_disp * s_disp + params.lambda_temp * s_temp
    index, tied = _break_ties(scores, distance, log_end)
    beyond = bool(np.linalg.norm(goal) > params.rho_goal_m)
    logger.debug("selected candidate %d of %d, score %.4f (%d tied), goal beyond horizon: %s",
                 index, scores.shape[0], scores[index], tied, beyond)
    return Selection(
        index=index,
        scores=_frozen(scores),
        s_goal=_frozen(s_goal),
        s_disp=_frozen(s_disp),
        s_temp=_frozen(s_temp),
        reach_length=_frozen(length),
        reach_points=_frozen(point),
        goal_beyond_horizon=beyond,
        num_tied=tied,
    )


def _break_ties(scores: np.ndarray, distance: np.ndarray, log_end: np.ndarray) -> tuple[int, int]:
    """Index of the best score, ties broken as in :func:`select_path`, and how many tied: (B,) x 3 -> (int, int).

    distance: |p-bar - g| (B,); log_end: ln R_{N+1} (B,), -inf allowed.
    """
    tied = scores >= scores.max() - TIE_TOL  # (B,) the best is always in
    closest = np.where(tied, distance, np.inf)
    tied_closest = tied & (closest <= closest.min() + TIE_TOL)
    safest = np.where(tied_closest, log_end, -np.inf)
    chosen = tied_closest & (safest >= safest.max() - TIE_TOL)  # -inf - TIE_TOL = -inf: all-blocked ties stay in
    return int(np.argmax(chosen)), int(tied.sum())
