"""Statistics of closed-loop and open-loop results: success rates with their intervals, and paired comparisons.

The closed-loop benchmark's cases are not independent: the cameras of one subgoal share its difficulty (one hard
subgoal fails on most of them). :func:`subgoal_bootstrap` therefore resamples whole subgoals (a cluster bootstrap)
and is the interval to trust; the Wilson interval, which counts every case as independent, is narrower.

Results are the dicts ``canonnav sim eval --json`` writes per case (``interval_m``, ``route``, ``index``,
``camera``, ``pitch_deg``, ``success``, ``distance_m``, ``collisions``, ``recoveries``, ``planner``).

    python -m canonnav.sim.stats cells A.json [B.json ...]
    python -m canonnav.sim.stats paired PLANNER_A PLANNER_B A.json [B.json ...]
"""

from __future__ import annotations

import json
import math
import random
import sys
from collections import defaultdict
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

__all__ = ["case_key", "cell_figures", "collisions_per_100m", "laid_out", "load_results", "paired", "paired_samples",
           "pitch_spread", "pitch_sr", "subgoal_bootstrap", "success_rate", "tier2_gate", "wilson"]


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of k successes in n trials, in %; (nan, nan) for n = 0."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = k / n
    mid, half = p + z * z / (2 * n), z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    den = 1 + z * z / n
    return (100 * (mid - half) / den, 100 * (mid + half) / den)


def subgoal_bootstrap(rs: list[dict], stat: Callable[[list[dict]], float], draws: int = 2000,
                      seed: int = 0, level: float = 0.95) -> tuple[float, float]:
    """``level`` (95 %) percentile interval of ``stat(results)`` when whole subgoals (every case sharing an
    interval, route and subgoal index: all cameras, every planner) are drawn with replacement, as many as there
    are."""
    groups = defaultdict(list)
    for r in rs:
        groups[(r["interval_m"], r["route"], r["index"])].append(r)
    keys, rng, values = sorted(groups), random.Random(seed), []
    for _ in range(draws):
        values.append(stat([r for _k in range(len(keys)) for r in groups[rng.choice(keys)]]))
    values.sort()
    tail = (1.0 - level) / 2
    return (values[int(tail * draws)], values[min(draws - 1, int((1.0 - tail) * draws))])


def success_rate(rs: list[dict]) -> float:
    """SR % of results."""
    return 100 * sum(r["success"] for r in rs) / len(rs)


def pitch_sr(rs: list[dict]) -> dict[float, float]:
    """SR % per pitch (deg, ascending) of the results of one interval."""
    return {p: success_rate([r for r in rs if r["pitch_deg"] == p]) for p in sorted({r["pitch_deg"] for r in rs})}


def pitch_spread(rs: list[dict]) -> float:
    """max - min over pitch of the SR %, the results of one interval."""
    by = pitch_sr(rs).values()
    return max(by) - min(by)


def cell_figures(rs: list[dict]) -> dict:
    """One planner's results -> per interval (metres): successes k, cases n, the Wilson interval, distinct
    subgoals, the subgoal-bootstrap interval, collisions per 100 m and recoveries per subgoal; and the SR per
    pitch at the shortest interval with its spread and the spread's bootstrap interval."""
    intervals = sorted({r["interval_m"] for r in rs})
    cells = {}
    for d in intervals:
        c = [r for r in rs if r["interval_m"] == d]
        k, n = sum(r["success"] for r in c), len(c)
        cells[d] = {"k": k, "n": n, "sr": 100 * k / n, "wilson": wilson(k, n),
                    "subgoals": len({(r["route"], r["index"]) for r in c}),
                    "bootstrap": subgoal_bootstrap(c, success_rate),
                    "coll_per_100m": collisions_per_100m(c),
                    "recoveries_per_subgoal": sum(r.get("recoveries", 0) for r in c) / n}
    short = [r for r in rs if r["interval_m"] == intervals[0]]
    return {"cells": cells, "pitch": pitch_sr(short), "spread": pitch_spread(short),
            "spread_bootstrap": subgoal_bootstrap(short, pitch_spread)}


def laid_out(block: dict) -> list[dict]:
    """One family block of a ``sim eval --json`` file -> its results with each route renamed by its layout
    (``--routes 3`` and ``--routes 10`` lay different paths: route 0 of one is not route 0 of the other)."""
    routes = block["config"]["routes"]
    return [{**r, "route": f"{routes}:{r['route']}"} for r in block["results"]]


def load_results(paths: Sequence[str | Path]) -> dict[tuple[str, str], list[dict]]:
    """``sim eval --json`` files -> (family, planner) -> results pooled over the files, routes ``laid_out``."""
    rows: dict[tuple[str, str], list[dict]] = defaultdict(list)
    for path in paths:
        for family, block in json.loads(Path(path).read_text())["families"].items():
            for r in laid_out(block):
                rows[(family, r["planner"])].append(r)
    return rows


def case_key(r: dict) -> tuple:
    """What makes two results the same case: interval, route (as laid out), subgoal index, camera."""
    return (r["interval_m"], r["route"], r["index"], r["camera"])


def _pairs(a: list[dict], b: list[dict]) -> list[tuple[dict, dict]]:
    """The cases both A and B ran, (A's result, B's result), in case order."""
    ka, kb = {case_key(r): r for r in a}, {case_key(r): r for r in b}
    return [(ka[k], kb[k]) for k in sorted(set(ka) & set(kb))]


def paired(a: list[dict], b: list[dict]) -> dict:
    """Results of planner A and B in one family -> per interval: cases, subgoals, SR of each, A - B and its
    subgoal-bootstrap interval; under ``"spread"`` the pitch spread at the shortest interval of each, A - B and
    its interval. Only cases both ran are compared."""
    rows = [{**ra, "b_success": rb["success"], "b_pitch": rb["pitch_deg"]} for ra, rb in _pairs(a, b)]

    def as_b(rs: list[dict]) -> list[dict]:
        return [{"success": r["b_success"], "pitch_deg": r["b_pitch"]} for r in rs]

    def diff(rs: list[dict]) -> float:
        return success_rate(rs) - success_rate(as_b(rs))

    def spread_diff(rs: list[dict]) -> float:
        return pitch_spread(rs) - pitch_spread(as_b(rs))

    out: dict = {}
    for d in sorted({r["interval_m"] for r in rows}):
        c = [r for r in rows if r["interval_m"] == d]
        out[d] = {"n": len(c), "subgoals": len({(r["route"], r["index"]) for r in c}), "a": success_rate(c),
                  "b": success_rate(as_b(c)), "diff": diff(c), "diff_95": subgoal_bootstrap(c, diff)}
    if out:
        short = [r for r in rows if r["interval_m"] == min(out)]
        out["spread"] = {"a": pitch_spread(short), "b": pitch_spread(as_b(short)), "diff": spread_diff(short),
                         "diff_95": subgoal_bootstrap(short, spread_diff)}
    return out


def collisions_per_100m(rs: list[dict]) -> float:
    """Collisions per 100 m driven over results."""
    dist = sum(r["distance_m"] for r in rs)
    return 100 * sum(r["collisions"] for r in rs) / dist if dist else 0.0


def tier2_gate(fast: list[dict], fp32: list[dict], sr_margin_pp: float = 3.0, coll_margin: float = 0.10,
               level: float = 0.90) -> dict:
    """Tier 2 of the fast-mode gate (closed loop, one family): the same cases run by the fast mode and by fp32,
    paired case by case. Passes when the ``level`` (90 %) subgoal-bootstrap interval of the SR difference
    (fast - fp32) lies inside +-``sr_margin_pp`` and the interval's upper end of the collisions-per-100 m
    difference is at most ``coll_margin`` (10 %) of fp32's rate. Only cases both ran are compared."""
    rows = [{**ra, "b": rb} for ra, rb in _pairs(fast, fp32)]
    if not rows:
        raise ValueError("the two runs share no case")

    def sr_diff(rs: list[dict]) -> float:
        return success_rate(rs) - success_rate([r["b"] for r in rs])

    def coll_diff(rs: list[dict]) -> float:
        return collisions_per_100m(rs) - collisions_per_100m([r["b"] for r in rs])

    base_coll = collisions_per_100m([r["b"] for r in rows])
    sr_lo, sr_hi = subgoal_bootstrap(rows, sr_diff, level=level)
    coll_lo, coll_hi = subgoal_bootstrap(rows, coll_diff, level=level)
    why = []
    if sr_lo < -sr_margin_pp or sr_hi > sr_margin_pp:
        why.append(f"SR difference {level:.0%} interval [{sr_lo:+.1f}, {sr_hi:+.1f}] pp not inside +-{sr_margin_pp:g}")
    if coll_hi > coll_margin * base_coll:
        why.append(f"collisions/100 m up to {coll_hi:+.1f} over fp32's {base_coll:.1f} (> {coll_margin:.0%})")
    return {"cases": len(rows), "subgoals": len({(r["interval_m"], r["route"], r["index"]) for r in rows}),
            "sr": {"fast": success_rate(rows), "fp32": success_rate([r["b"] for r in rows]), "diff": sr_diff(rows),
                   "interval": (sr_lo, sr_hi)},
            "coll_per_100m": {"fast": collisions_per_100m(rows), "fp32": base_coll, "diff": coll_diff(rows),
                              "interval": (coll_lo, coll_hi)},
            "level": level, "passed": not why, "reasons": why}


def paired_samples(a: list[dict], b: list[dict], figure: str, draws: int = 2000, seed: int = 0) -> dict:
    """Open-loop rows of two ``canonnav evaluate --json`` runs on the same samples -> ``{"mean": mean of A - B,
    "ci95": (lo, hi) by resampling samples, "a_lower_share": share of samples with A < B}``. ValueError when the
    two do not hold the same samples in the same order."""
    if [(r["shard"], r["index"]) for r in a] != [(r["shard"], r["index"]) for r in b]:
        raise ValueError("the two evaluations do not hold the same samples in the same order")
    d = np.array([x[figure] - y[figure] for x, y in zip(a, b)])
    rng = np.random.default_rng(seed)
    means = np.sort([d[rng.integers(0, len(d), len(d))].mean() for _ in range(draws)])
    return {"mean": float(d.mean()), "ci95": (float(means[int(0.025 * draws)]), float(means[int(0.975 * draws) - 1])),
            "a_lower_share": float(np.mean(d < 0))}


def _print_cells(paths: list[str]) -> None:
    for (family, planner), rs in sorted(load_results(paths).items()):
        f = cell_figures(rs)
        k, n = sum(c["k"] for c in f["cells"].values()), sum(c["n"] for c in f["cells"].values())
        print(f"{family} {planner}: pooled {100 * k / n:.1f} % of {n}")
        for d, c in f["cells"].items():
            (lo, hi), (blo, bhi) = c["wilson"], c["bootstrap"]
            print("   ", f"{d:g} m {c['sr']:.1f} [{lo:.0f}-{hi:.0f}; subgoals {blo:.0f}-{bhi:.0f}] n={c['n']} "
                  f"({c['subgoals']} subgoals) "
                  f"coll/100m {c['coll_per_100m']:.1f} rec/subgoal {c['recoveries_per_subgoal']:.1f}")
        print("    pitch at", f"{min(f['cells']):g} m:", " / ".join(f"{v:.1f}" for v in f["pitch"].values()),
              f"-> spread {f['spread']:.1f} pp", "[subgoals {:.1f}-{:.1f}]".format(*f["spread_bootstrap"]))


def _print_paired(a_name: str, b_name: str, paths: list[str]) -> None:
    rows = load_results(paths)
    for family in sorted({f for f, _ in rows}):
        res = paired(rows.get((family, a_name), []), rows.get((family, b_name), []))
        if not res:
            continue
        print(f"{family}: {a_name} (A) vs {b_name} (B)")
        for d, c in res.items():
            if d != "spread":
                print("   ", f"{d:g} m n={c['n']} ({c['subgoals']} subgoals): A {c['a']:.1f}  B {c['b']:.1f}  "
                      f"A-B {c['diff']:+.1f} [{c['diff_95'][0]:+.1f}, {c['diff_95'][1]:+.1f}]")
        s = res["spread"]
        print("    pitch spread at shortest:", f"A {s['a']:.1f}  B {s['b']:.1f}  A-B {s['diff']:+.1f} "
              f"[{s['diff_95'][0]:+.1f}, {s['diff_95'][1]:+.1f}] pp")


def _print_tier2(fast: str, fp32: str, paths: list[str]) -> None:
    rows = load_results(paths)
    for family in sorted({f for f, _ in rows}):
        if (family, fast) not in rows or (family, fp32) not in rows:
            continue
        g = tier2_gate(rows[family, fast], rows[family, fp32])
        sr, coll = g["sr"], g["coll_per_100m"]
        print(f"{family}: {fast} vs {fp32}, {g['cases']} cases ({g['subgoals']} subgoals): SR {sr['fast']:.1f} vs "
              f"{sr['fp32']:.1f}, diff {sr['diff']:+.1f} [{sr['interval'][0]:+.1f}, {sr['interval'][1]:+.1f}] pp; "
              f"coll/100 m {coll['fast']:.1f} vs {coll['fp32']:.1f}, diff {coll['diff']:+.1f} "
              f"[{coll['interval'][0]:+.1f}, {coll['interval'][1]:+.1f}] ({g['level']:.0%}): "
              f"{'passes' if g['passed'] else 'fails: ' + '; '.join(g['reasons'])}")


def main(argv: list[str] | None = None) -> int:
    """``cells FILE...``, ``paired PLANNER_A PLANNER_B FILE...`` or ``tier2 FAST FP32 FILE...``; prints the
    figures."""
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) >= 2 and argv[0] == "cells":
        _print_cells(argv[1:])
    elif len(argv) >= 4 and argv[0] == "paired":
        _print_paired(argv[1], argv[2], argv[3:])
    elif len(argv) >= 4 and argv[0] == "tier2":
        _print_tier2(argv[1], argv[2], argv[3:])
    else:
        print("usage: python -m canonnav.sim.stats cells FILE... | paired PLANNER_A PLANNER_B FILE... | "
              "tier2 FAST FP32 FILE...", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
