"""Two planners on the same cases: per family and interval, each one's SR, the difference A - B with a 95 %
interval from resampling whole subgoals, and the same for the pitch spread at the shortest interval
(``canonnav.sim.stats.paired``, tested in the package).

    python experiments/benchmark/bumper/paired.py PLANNER_A PLANNER_B A.json [B.json ...]
    # the same: python -m canonnav.sim.stats paired PLANNER_A PLANNER_B A.json [B.json ...]

PLANNER is the ``planner`` field of the results (``canonnav:default``, ``straight``, ...). Only cases both
planners ran are compared (same family, interval, route layout, subgoal and camera).
"""

from __future__ import annotations

import sys

from canonnav.sim.stats import main

if __name__ == "__main__":
    raise SystemExit(main(["paired", *sys.argv[1:]]))
