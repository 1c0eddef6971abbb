"""SR per cell with a 95 % Wilson interval and the subgoal-bootstrap interval, collisions and bumper recoveries,
and the pitch spread at the shortest interval, from ``canonnav sim eval --json`` files (several files: their
results pooled per planner). The statistics live in the package (``canonnav.sim.stats``, tested there).

    python experiments/benchmark/bumper/cells.py A.json [B.json ...]
    # the same: python -m canonnav.sim.stats cells A.json [B.json ...]
"""

from __future__ import annotations

import sys

from canonnav.sim.stats import main

if __name__ == "__main__":
    raise SystemExit(main(["cells", *sys.argv[1:]]))
