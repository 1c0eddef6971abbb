"""Gate v2's arithmetic on hand-made candidate sets: set distances, the seed-relative ratio, the paired
non-inferiority interval and the same-candidate rule where the choice is clear."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from canonnav.export.gate import (
    GateThresholds,
    paired_interval,
    passes,
    scene_row,
    set_distances,
    summarize,
)

B, N = 6, 8


def _plan(candidates: np.ndarray, scores: np.ndarray | None = None, q: np.ndarray | None = None) -> SimpleNamespace:
    scores = np.linspace(1.0, 0.5, len(candidates)) if scores is None else np.asarray(scores, float)
    selected = int(np.argmax(scores))
    q = np.full(candidates.shape[:2], 0.9) if q is None else q
    return SimpleNamespace(candidates=candidates, scores=scores, selected=selected, path=candidates[selected],
                           traversability=q)


def _fans(rng: np.random.Generator, spread: float = 0.3) -> np.ndarray:
    """B straight candidates (B, N, 2) fanned around +x, 0.5 m apart along each, random headings."""
    heading = rng.uniform(-spread, spread, B)
    s = 0.5 * np.arange(1, N + 1)
    return np.stack([np.c_[s * np.cos(h), s * np.sin(h)] for h in heading])


def test_set_distances_hand_worked() -> None:
    a = np.zeros((2, 3, 2))
    a[1] += [0.0, 1.0]
    moved = a + [0.1, 0.0]
    assert set_distances(a, moved) == pytest.approx((0.1, 0.1))
    swapped = a[::-1]  # the same set in another order: matched by index it moved 1 m, as a set not at all
    assert set_distances(a, swapped) == pytest.approx((1.0, 0.0))


def test_paired_interval() -> None:
    assert paired_interval(np.full(5, 0.3), np.full(5, 0.1)) == pytest.approx((0.2, 0.2, 0.2))
    rng = np.random.default_rng(0)
    fp32 = rng.uniform(0, 1, 200)
    mean, low, high = paired_interval(fp32 + 0.05 + rng.normal(0, 0.01, 200), fp32)
    assert low < mean < high and abs(mean - 0.05) < 0.003
    assert 0.0022 < high - low < 0.0034  # 2 x 1.96 x 0.01 / sqrt(200)


def _rows(fast_of, seeds: int = 3, scenes: int = 30, expert: bool = True) -> list[dict]:
    """Rows of hand-made scenes: fp32 candidate fans, fp32 with another seed, and ``fast_of(fp32, rng)``."""
    rng = np.random.default_rng(1)
    rows = []
    for k in range(scenes):
        truth = _fans(rng)[0] if expert else None
        for _ in range(seeds):
            ref, other = _fans(rng), _fans(rng)
            a = _plan(ref)
            rows.append({"scene": f"s{k}", **scene_row(a, fast_of(a, rng), _plan(other), truth)})
    return rows


def test_a_mode_identical_to_fp32_passes_with_ratio_zero() -> None:
    figures = summarize(_rows(lambda a, rng: a))
    assert figures["set_ratio"] == {"matched": 0.0, "chamfer": 0.0}
    assert figures["same_candidate"]["all"] == 1.0
    assert all(p["diff"] == p["low"] == p["high"] == 0.0 for p in figures["paired"].values())
    assert set(figures["paired"]) == {"min_ade", "selected_ade", "untraversable"}
    assert passes(figures) == (True, [])


def test_a_mode_that_moves_every_path_a_seeds_worth_fails() -> None:
    def reseeded(a, rng):  # the fp32 set with fresh noise, the same scores: as far as a new seed moves it
        return _plan(_fans(rng), a.scores)

    figures = summarize(_rows(reseeded))
    assert figures["set_ratio"]["matched"] == pytest.approx(1.0, abs=0.2)
    ok, why = passes(figures)
    assert not ok and any("matched set distance" in w for w in why) and any("chamfer" in w for w in why)


def test_a_small_coherent_shift_passes_the_sets_and_is_caught_by_the_expert() -> None:
    shift = 0.01  # 1 cm: far less than a new seed moves the fans (~0.4 m)
    figures = summarize(_rows(lambda a, rng: _plan(a.candidates + [0.0, shift], a.scores)))
    assert figures["set_ratio"]["matched"] < 0.05
    assert passes(figures)[0]
    worse = summarize(_rows(lambda a, rng: _plan(a.candidates + [0.0, 0.2], a.scores)))  # 20 cm off
    ok, why = passes(worse, GateThresholds(max_set_ratio=1.0))  # sets let through: the expert decides
    assert not ok and any(w.startswith("selected_ade") for w in why) and any(w.startswith("min_ade") for w in why)


def test_untraversable_is_judged_by_the_head_and_paired() -> None:
    def unsure(a, rng):
        q = a.traversability.copy()
        q[a.selected, : N // 2] = 0.1  # half the selected path now judged untraversable
        return _plan(a.candidates, a.scores, q)

    figures = summarize(_rows(unsure, expert=False))
    assert figures["paired"]["untraversable"]["diff"] == pytest.approx(0.5)
    assert set(figures["paired"]) == {"untraversable"}  # no expert: no ADE figures
    ok, why = passes(figures)
    assert not ok and why == [w for w in why if w.startswith("untraversable")]


def test_the_same_candidate_is_required_only_where_the_choice_is_clear() -> None:
    def swap_top_two(gap):
        def fast(a, rng):
            scores = a.scores.copy()
            top = np.argsort(scores)[::-1][:2]
            scores[top[0]], scores[top[1]] = scores[top[1]] - 1e-4, scores[top[0]]
            return _plan(a.candidates, scores)

        def rows_with_gap():
            out = []
            for r in _rows(fast):
                out.append({**r, "gap": gap})
            return out
        return rows_with_gap()

    near_tie = summarize(swap_top_two(0.001))
    assert near_tie["same_candidate"]["all"] == 0.0 and near_tie["same_candidate"]["clear_plans"] == 0
    assert not any("same candidate" in w for w in passes(near_tie, GateThresholds(ade_margin_m=1.0))[1])
    clear = summarize(swap_top_two(0.5))
    assert clear["same_candidate"]["clear"] == 0.0
    assert any("same candidate" in w for w in passes(clear, GateThresholds(ade_margin_m=1.0))[1])


def test_another_sampler_is_held_to_a_new_seeds_distance_not_a_fifth_of_it() -> None:
    """A sampler with its own noise path (DDIM): its set as far from fp32's as a new seed's passes the sets; one
    twice as far fails; the matched ratio is reported, not gated."""
    def resampled(a, rng):
        return _plan(_fans(rng), a.scores)

    rows = _rows(resampled)
    figures = summarize(rows, noise_paired=False)
    assert figures["set_ratio"]["matched"] > 0.5 and figures["noise_paired"] is False
    assert not any("set distance" in w or "same candidate" in w for w in passes(figures)[1])  # indices unpaired
    assert any("matched set distance" in w for w in passes(summarize(rows))[1])  # as a precision mode: fails

    def wider(a, rng):
        return _plan(_fans(rng, spread=1.2), a.scores)

    ok, why = passes(summarize(_rows(wider), noise_paired=False), GateThresholds(ade_margin_m=10.0))
    assert not ok and any("chamfer set distance" in w and "another sampler" in w for w in why)


def test_the_gates_examples_keep_their_lens_and_mount() -> None:
    from canonnav.export.gate import example_scenes

    scenes = {s.name: s for s in example_scenes()}
    assert {"outdoor_path", "low_wide_distorted", "rolled_fisheye"} <= set(scenes)
    fisheye = scenes["rolled_fisheye"].camera
    assert fisheye.fisheye and fisheye.roll_deg == 8.0 and len(fisheye.dist) == 4
    assert all(s.trajectory is None for s in scenes.values())  # no expert: only the set and head figures
