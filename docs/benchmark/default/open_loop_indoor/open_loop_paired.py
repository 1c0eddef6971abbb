"""Two models' ``canonnav evaluate --json`` files on the same samples: per figure, the mean of A - B over
samples with a 95 % bootstrap interval (resampling samples), and the share of samples where A is lower.

    python docs/benchmark/default/open_loop_indoor/open_loop_paired.py A.json B.json [--figures F ...]

F defaults to min_ade_m selected_ade_m. The two files must hold the same samples in the same order (same
data, same ``--samples``: ``canonnav evaluate`` picks them deterministically); a mismatch is refused.
"""

from __future__ import annotations

import argparse
import json

import numpy as np


def paired(a: list[dict], b: list[dict], figure: str, draws: int = 2000, seed: int = 0) -> dict:
    """Rows of two evaluations -> {"mean": A - B, "ci95": (lo, hi), "a_lower_share": share of samples with A < B}."""
    if [(r["shard"], r["index"]) for r in a] != [(r["shard"], r["index"]) for r in b]:
        raise ValueError("the two evaluations do not hold the same samples in the same order")
    d = np.array([x[figure] - y[figure] for x, y in zip(a, b)])
    rng = np.random.default_rng(seed)
    means = np.sort([d[rng.integers(0, len(d), len(d))].mean() for _ in range(draws)])
    return {"mean": float(d.mean()), "ci95": (float(means[int(0.025 * draws)]), float(means[int(0.975 * draws) - 1])),
            "a_lower_share": float(np.mean(d < 0))}


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("a")
    ap.add_argument("b")
    ap.add_argument("--figures", nargs="+", default=["min_ade_m", "selected_ade_m"])
    args = ap.parse_args()
    a, b = (json.load(open(p)) for p in (args.a, args.b))
    print(f"A = {a['model']}, B = {b['model']}, {a['data']} ({len(a['rows'])} samples)")
    for f in args.figures:
        p = paired(a["rows"], b["rows"], f)
        print(f"    {f}: A - B {p['mean']:+.3f} m [{p['ci95'][0]:+.3f}, {p['ci95'][1]:+.3f}], A lower in "
              f"{100 * p['a_lower_share']:.0f} %")


if __name__ == "__main__":
    main()
