"""Two planners on the same cases: per family and interval, each one's SR, the difference A - B with a 95 %
interval from resampling whole subgoals (``cells.subgoal_bootstrap``: the cameras of one subgoal are not
independent), and the same for the pitch spread at the shortest interval.

    python docs/benchmark/bumper/paired.py PLANNER_A PLANNER_B A.json [B.json ...]

PLANNER is the ``planner`` field of the results (``canonnav:default``, ``straight``, ...). Only cases both
planners ran are compared (same family, interval, route layout, subgoal and camera).
"""

from __future__ import annotations

import sys

from cells import load, pitch_spread, subgoal_bootstrap, success_rate


def case_key(r: dict) -> tuple:
    """What makes two results the same case."""
    return (r["interval_m"], r["route"], r["index"], r["camera"])


def paired(a: list[dict], b: list[dict]) -> dict:
    """Results of planner A and B in one family -> per interval: cases, subgoals, SR of each, A - B and its
    subgoal-bootstrap interval; at the shortest interval the pitch spread of each, A - B and its interval."""
    ka, kb = {case_key(r): r for r in a}, {case_key(r): r for r in b}
    both = sorted(set(ka) & set(kb))
    rows = [{**ka[k], "b_success": kb[k]["success"], "b_pitch": kb[k]["pitch_deg"]} for k in both]

    def diff(rs: list[dict]) -> float:
        return success_rate(rs) - success_rate([{"success": r["b_success"]} for r in rs])

    def spread_diff(rs: list[dict]) -> float:
        return pitch_spread(rs) - pitch_spread([{"success": r["b_success"], "pitch_deg": r["b_pitch"]} for r in rs])

    out: dict = {}
    for d in sorted({r["interval_m"] for r in rows}):
        c = [r for r in rows if r["interval_m"] == d]
        out[d] = {"n": len(c), "subgoals": len({(r["route"], r["index"]) for r in c}), "a": success_rate(c),
                  "b": success_rate([{"success": r["b_success"]} for r in c]), "diff": diff(c),
                  "diff_95": subgoal_bootstrap(c, diff)}
    if out:
        short = [r for r in rows if r["interval_m"] == min(out)]
        out["spread"] = {"a": pitch_spread(short),
                         "b": pitch_spread([{"success": r["b_success"], "pitch_deg": r["b_pitch"]} for r in short]),
                         "diff": spread_diff(short), "diff_95": subgoal_bootstrap(short, spread_diff)}
    return out


def main(argv: list[str]) -> None:
    a_name, b_name, paths = argv[0], argv[1], argv[2:]
    rows = load(paths)
    for family in sorted({f for f, _ in rows}):
        res = paired(rows.get((family, a_name), []), rows.get((family, b_name), []))
        if not res:
            continue
        print(f"{family}: {a_name} (A) vs {b_name} (B)")
        for d, c in res.items():
            if d == "spread":
                continue
            print("   ", f"{d:g} m n={c['n']} ({c['subgoals']} subgoals): A {c['a']:.1f}  B {c['b']:.1f}  "
                  f"A-B {c['diff']:+.1f} [{c['diff_95'][0]:+.1f}, {c['diff_95'][1]:+.1f}]")
        s = res["spread"]
        print("    pitch spread at shortest:", f"A {s['a']:.1f}  B {s['b']:.1f}  A-B {s['diff']:+.1f} "
              f"[{s['diff_95'][0]:+.1f}, {s['diff_95'][1]:+.1f}] pp")


if __name__ == "__main__":
    main(sys.argv[1:])
