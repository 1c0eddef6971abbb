"""Print the paired closed-loop head figures of paired_heads.py's JSON files (one table row per file and model).

    python experiments/benchmark/default/closed_loop_heads/summarize.py drive_default.json drive_prev.json
"""
from __future__ import annotations

import json
import sys

import numpy as np


def figures(plans: list[dict]) -> str:
    if not plans:
        return "no plans"
    tp, pos, fp, neg = np.sum([p["far"] for p in plans], axis=0)
    ta, pa = np.sum([p["all"][:2] for p in plans], axis=0)
    blocked = np.mean([p["sel_blocked4"] for p in plans])
    with_clear = [p["sel_blocked4"] for p in plans if p["any_clear4"]]
    regret = np.mean([p["best_advance"] - p["sel_advance"] for p in plans])
    return (f"{len(plans):4d} plans | blocked recall {ta / max(pa, 1):.2f} (waypoints 3-16: {tp / max(pos, 1):.2f}), "
            f"false-block {fp / max(neg, 1):.2f} | selected blocked {blocked:.2f} "
            f"({np.mean(with_clear) if with_clear else float('nan'):.2f} of {len(with_clear)} plans with a clear one) "
            f"| regret {regret:.2f} m")


def main(paths: list[str]) -> None:
    for path in paths:
        d = json.load(open(path))
        for group, keep in (("deficit subgoals", False), ("control subgoals", True)):
            outcome = [o["success"] for o in d["outcomes"] if o["control"] == keep]
            print(f"{path}: drive {d['drive']}, {group} ({sum(outcome)}/{len(outcome)} reached)")
            for who in ("drive", "other"):
                rows = [r[who] for r in d["plans"] if r["control"] == keep]
                early = [r[who] for r in d["plans"] if r["control"] == keep and r["t"] < 6]
                name = d[who]
                print(f"  {name:22s} all   {figures(rows)}\n  {'':22s} first 6 {figures(early)}")


if __name__ == "__main__":
    main(sys.argv[1:])
