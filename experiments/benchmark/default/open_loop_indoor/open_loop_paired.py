"""Two models' ``canonnav evaluate --json`` files on the same samples: per figure, the mean of A - B over
samples with a 95 % bootstrap interval (resampling samples), and the share of samples where A is lower.

    python experiments/benchmark/default/open_loop_indoor/open_loop_paired.py A.json B.json [--figures F ...]

F defaults to min_ade_m selected_ade_m. The two files must hold the same samples in the same order (same
data, same ``--samples``: ``canonnav evaluate`` picks them deterministically); a mismatch is refused.
The paired bootstrap is ``canonnav.sim.stats.paired_samples`` (tested in the package).
"""

from __future__ import annotations

import argparse
import json

from canonnav.sim.stats import paired_samples as paired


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
