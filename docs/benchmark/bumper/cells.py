"""SR per cell with a 95 % Wilson interval, collisions and bumper recoveries, and the pitch spread at the
shortest interval, from ``canonnav sim eval --json`` files (several files: their results pooled per planner).

    python docs/benchmark/bumper/cells.py A.json [B.json ...]

The Wilson interval counts every case as independent; the 18 cameras of one subgoal are not (one hard subgoal
fails on most of them). ``subgoal_bootstrap`` resamples whole subgoals instead (a cluster bootstrap), and its
interval is the one to trust; both are printed.
"""

from __future__ import annotations

import json
import math
import random
import sys
from collections import defaultdict
from collections.abc import Callable


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of k successes in n, in %."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = k / n
    mid, half = p + z * z / (2 * n), z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    den = 1 + z * z / n
    return (100 * (mid - half) / den, 100 * (mid + half) / den)


def subgoal_bootstrap(rs: list[dict], stat: Callable[[list[dict]], float], draws: int = 2000,
                      seed: int = 0) -> tuple[float, float]:
    """95 % percentile interval of ``stat(results)`` when whole subgoals (every case sharing an interval, route
    and subgoal index: all cameras, every planner) are drawn with replacement, as many as there are."""
    groups = defaultdict(list)
    for r in rs:
        groups[(r["interval_m"], r["route"], r["index"])].append(r)
    keys, rng, values = sorted(groups), random.Random(seed), []
    for _ in range(draws):
        values.append(stat([r for _k in range(len(keys)) for r in groups[rng.choice(keys)]]))
    values.sort()
    return (values[int(0.025 * draws)], values[min(draws - 1, int(0.975 * draws))])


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
    subgoals, collisions per 100 m and recoveries per subgoal; and the SR per pitch at the shortest interval."""
    intervals = sorted({r["interval_m"] for r in rs})
    cells = {}
    for d in intervals:
        c = [r for r in rs if r["interval_m"] == d]
        k, n = sum(r["success"] for r in c), len(c)
        dist = sum(r["distance_m"] for r in c)
        cells[d] = {"k": k, "n": n, "sr": 100 * k / n, "wilson": wilson(k, n),
                    "subgoals": len({(r["route"], r["index"]) for r in c}),
                    "bootstrap": subgoal_bootstrap(c, success_rate),
                    "coll_per_100m": 100 * sum(r["collisions"] for r in c) / dist if dist else 0.0,
                    "recoveries_per_subgoal": sum(r.get("recoveries", 0) for r in c) / n}
    short = [r for r in rs if r["interval_m"] == intervals[0]]
    return {"cells": cells, "pitch": pitch_sr(short), "spread": pitch_spread(short),
            "spread_bootstrap": subgoal_bootstrap(short, pitch_spread)}


def laid_out(block: dict) -> list[dict]:
    """One family block's results with each route renamed by its layout (``--routes 3`` and ``--routes 10`` lay
    different paths: route 0 of one is not route 0 of the other)."""
    routes = block["config"]["routes"]
    return [{**r, "route": f"{routes}:{r['route']}"} for r in block["results"]]


def load(paths: list[str]) -> dict:
    """files -> (family, planner) -> results, routes renamed by ``laid_out``."""
    rows = defaultdict(list)
    for path in paths:
        for family, block in json.load(open(path))["families"].items():
            for r in laid_out(block):
                rows[(family, r["planner"])].append(r)
    return rows


def main(paths: list[str]) -> None:
    rows = load(paths)
    for (family, planner), rs in sorted(rows.items()):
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


if __name__ == "__main__":
    main(sys.argv[1:])
