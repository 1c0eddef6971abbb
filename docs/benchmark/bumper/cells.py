"""SR per cell with a 95 % Wilson interval, collisions and bumper recoveries, and the pitch spread at the
shortest interval, from ``canonnav sim eval --json`` files (several files: their results pooled per planner).

    python docs/benchmark/bumper/cells.py A.json [B.json ...]
"""

from __future__ import annotations

import json
import math
import sys
from collections import defaultdict


def wilson(k: int, n: int, z: float = 1.96) -> tuple[float, float]:
    """95 % Wilson score interval of k successes in n, in %."""
    if n == 0:
        return (float("nan"), float("nan"))
    p = k / n
    mid, half = p + z * z / (2 * n), z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    den = 1 + z * z / n
    return (100 * (mid - half) / den, 100 * (mid + half) / den)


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
                    "coll_per_100m": 100 * sum(r["collisions"] for r in c) / dist if dist else 0.0,
                    "recoveries_per_subgoal": sum(r.get("recoveries", 0) for r in c) / n}
    short = [r for r in rs if r["interval_m"] == intervals[0]]
    by_pitch = {}
    for p in sorted({r["pitch_deg"] for r in short}):
        c = [r for r in short if r["pitch_deg"] == p]
        by_pitch[p] = 100 * sum(r["success"] for r in c) / len(c)
    return {"cells": cells, "pitch": by_pitch, "spread": max(by_pitch.values()) - min(by_pitch.values())}


def main(paths: list[str]) -> None:
    rows = defaultdict(list)  # (family, planner) -> results
    for path in paths:
        for family, block in json.load(open(path))["families"].items():
            for r in block["results"]:
                rows[(family, r["planner"])].append(r)
    for (family, planner), rs in sorted(rows.items()):
        f = cell_figures(rs)
        k, n = sum(c["k"] for c in f["cells"].values()), sum(c["n"] for c in f["cells"].values())
        print(f"{family} {planner}: pooled {100 * k / n:.1f} % of {n}")
        for d, c in f["cells"].items():
            lo, hi = c["wilson"]
            print("   ", f"{d:g} m {c['sr']:.1f} [{lo:.0f}-{hi:.0f}] n={c['n']} ({c['subgoals']} subgoals) "
                  f"coll/100m {c['coll_per_100m']:.1f} rec/subgoal {c['recoveries_per_subgoal']:.1f}")
        print("    pitch at", f"{min(f['cells']):g} m:", " / ".join(f"{v:.1f}" for v in f["pitch"].values()),
              f"-> spread {f['spread']:.1f} pp")


if __name__ == "__main__":
    main(sys.argv[1:])
