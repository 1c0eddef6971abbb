"""Write the shipped default's evaluation, recipe and commands into ``models/default/manifest.json``'s
``provenance`` from the committed result files (only ``provenance`` changes; the graphs' sha256 stay valid).

    python experiments/benchmark/default/provenance.py [--check]

``--check`` only compares what would be written with what is there (exit 1 if it differs).
"""

from __future__ import annotations

import dataclasses
import json
import sys
from collections import defaultdict
from pathlib import Path

from canonnav.runtime.manifest import load_manifest
from canonnav.sim.stats import cell_figures, laid_out

ROOT = Path(__file__).resolve().parents[3]
HERE = Path(__file__).resolve().parent
BUMPER = ROOT / "experiments" / "benchmark" / "bumper"
MANIFEST = ROOT / "models" / "default" / "manifest.json"

PROTOCOL = ("canonnav sim eval --configs paper (the paper's 18 cameras per family) --routes 3 --route-length 30 "
            "(outdoor) / 24 (indoor) --recovery-backup 0.5 --threads 1, every planner alike; outdoor 20 m has 3 "
            "distinct subgoals there, so it is also run on --routes 10 --intervals 20 (other reference paths, 10 "
            "subgoals, the 18 cameras as two files of nine), and 6 m on --routes 10 --intervals 6 (outdoor 50 "
            "subgoals, indoor 40 with --route-length 24) for the pitch spread, and the wide grid's eight cameras "
            "outside the rigs' range (experiments/benchmark/wide) the same way in both families; SR % with a 95 % "
            "Wilson interval over cases (the 18 cameras of one subgoal are not independent: the real uncertainty is "
            "wider), collisions per 100 m")
FILES = {  # (label, family) -> result files
    ("three_routes", "outdoor"): [HERE / "crop_r3_outdoor.json", BUMPER / "ctx_r3_out.json",
                                  BUMPER / "twin_r3_out.json", HERE / "twinctx_r3_outdoor.json"],
    ("three_routes", "indoor"): [HERE / "crop_r3_indoor.json", BUMPER / "ctx_r3_in.json",
                                 BUMPER / "twin_r3_in.json", HERE / "twinctx_r3_indoor.json"],
    ("ten_routes_20m", "outdoor"): [HERE / "crop_r10_out20.json", BUMPER / "ctx_r10_out20_h055.json",
                                    HERE / "ctx_r10_out20_h075.json", BUMPER / "twin_r10_out20_h055.json",
                                    HERE / "twin_r10_out20_h075.json"],
}
FILES[("ten_routes_6m", "outdoor")] = [HERE / "crop_r10_out6.json", HERE / "default_r10_out6.json",
                                       HERE / "twin_r10_out6.json", HERE / "twincropctx_r10_out6.json"]  # 50 subgoals
FILES[("ten_routes_6m", "indoor")] = [HERE / "crop_r10_in6.json", HERE / "ctx_r10_in6.json",
                                      HERE / "twin_r10_in6.json", HERE / "twincropctx_r10_in6.json",
                                      HERE / "straight_r10_in6.json"]  # 40 subgoals
WIDE = ROOT / "experiments" / "benchmark" / "wide"  # eight cameras outside every training rig's range, 6 m
FILES[("wide_grid_6m", "outdoor")] = [WIDE / "crop_out6.json", WIDE / "twincropctx_out6.json"]
FILES[("wide_grid_6m", "indoor")] = [WIDE / "crop_in6.json", WIDE / "twincropctx_in6.json"]
FILES[("all_20m", "outdoor")] = FILES[("three_routes", "outdoor")] + FILES[("ten_routes_20m", "outdoor")]  # 13 subgoals
# default_r10_out6.json was run when the previous default (xp-hcanon-ctx) was models/default
RELABEL = {"default_r10_out6.json": {"canonnav:default": "canonnav:xp-hcanon-ctx"}}
NAMES = {"canonnav:xp-hcanon-crop-ctx": "this model", "canonnav:default": "this model", "straight": "straight to goal",
         "canonnav:xp-hcanon-ctx": "previous default, trained without --crop-top (xp-hcanon-ctx)",
         "canonnav:xp-htwin-trav": "no-canonicalization twin (xp-htwin-trav, refit head)",
         "canonnav:xp-htwin-ctx": "no-canonicalization twin with the same context head (xp-htwin-ctx)",
         "canonnav:xp-htwin-crop-ctx": "no-canonicalization twin with the same crop and context head "
                                       "(xp-htwin-crop-ctx)"}


def cells(results: list[dict]) -> dict:
    """Per planner and interval: SR, its Wilson interval, cases, distinct subgoals, collisions per 100 m,
    recoveries per subgoal (``cells.cell_figures``, rounded); per planner the SR over pitch at the shortest
    interval and its spread."""
    by = defaultdict(list)
    for r in results:
        by[NAMES.get(r["planner"], r["planner"])].append(r)
    out = {}
    for planner, rs in sorted(by.items()):
        f = cell_figures(rs)
        row = {f"{d:g}m": {"sr": round(c["sr"], 1), "sr_95": [round(v, 1) for v in c["wilson"]], "cases": c["n"],
                           "subgoals": c["subgoals"], "coll_per_100m": round(c["coll_per_100m"], 1),
                           "recoveries_per_subgoal": round(c["recoveries_per_subgoal"], 2)}
               for d, c in f["cells"].items()}
        row["pitch_sr_at_shortest"] = {f"{p:g}": round(v, 1) for p, v in f["pitch"].items()}
        row["pitch_spread_pp"] = round(f["spread"], 1)
        out[planner] = row
    return out


def open_loop(path: Path, data: str) -> dict:
    d = json.loads(path.read_text())
    return {"data": data, "samples": d["samples"], "command": "canonnav evaluate --model models/default --data DATA "
            "--samples 256 --threads 1", "summary": d["summary"]}


def evaluation() -> dict:
    closed: dict = {"protocol": PROTOCOL}
    for (label, family), paths in FILES.items():
        results = []
        for p in paths:
            rename = RELABEL.get(p.name, {})
            results += [{**r, "planner": rename.get(r["planner"], r["planner"])}
                        for r in laid_out(json.loads(p.read_text())["families"][family])
                        if label != "all_20m" or r["interval_m"] == 20.0]
        closed.setdefault(label, {})[family] = cells(results)
    return {
        "open_loop": {
            "training_rigs_unseen_worlds": open_loop(HERE / "hx_cropctx.json", "canonnav sim generate --preset "
                                                     "cross-platform --out HX --worlds 2 --samples-per-camera 16 "
                                                     "--seed 901"),
            "unseen_cameras": open_loop(HERE / "unseen_cropctx.json", "canonnav sim generate --out UNSEEN --worlds 2 "
                                        "--cameras-per-world 8 --samples-per-camera 8 --family outdoor indoor "
                                        "--seed 902 --resolution 320x240 --hfov-range 55 110 --pitch-range -5 30 "
                                        "--height-range 0.4 1.2"),
        },
        "closed_loop": closed,
    }


RECIPE = {
    "generator_command": "canonnav sim generate --preset cross-platform --out XP --workers 2 && canonnav labels XP "
                         "--workers 2",
    "train_command": "OMP_NUM_THREADS=1 canonnav train --data XP --config tiny --epochs 70 --batch-size 32 --lr 1e-3 "
                     "--backbone scratch --workers 1 --checkpoint-every 100 --diffusion-draws 8 --max-steps 1463 "
                     "--waypoint-spacing-per-height 0.55 --crop-top 0.5 --crop-top-min-deg 0 --out RUN; canonnav "
                     "export --checkpoint RUN --out models/xp-hcanon-crop --name canonnav-tiny-xp-hspacing-crop",
    "refit_commands": [
        "canonnav refit-traversability --model models/xp-hcanon-crop --data XP --out models/default --context 2 "
        "--ring 0.3 0.6 --steps 6000 --cache paths.npz --threads 1",
    ],
    "training_machine": "2-core Intel Xeon, CPU only, OMP_NUM_THREADS=1; 1,463 steps (the step count the same recipe "
                        "without --crop-top reached in 62 min; its no-crop twin xp-hcanon-ctx and the "
                        "no-canonicalization twins xp-htwin (62 min, 1,443 steps) / xp-htwin-crop (1,463) had the "
                        "same data), sharing "
                        "the CPU with evaluations; head refit 6,000 steps, one thread, 12.9 + 54.2 min",
    "shipped_as_default": "2026-12-18: the best canonical model measured (README, 'Measured benchmark of the default "
                          "model'); it beats straight-to-goal at every interval of both families on the protocol "
                          "in evaluation.closed_loop; it replaced xp-hcanon-ctx (same recipe without --crop-top)",
}


def provenance(current: dict) -> dict:
    return {**current, **RECIPE, "evaluation": evaluation()}


def main(argv: list[str]) -> int:
    manifest = load_manifest(MANIFEST.parent)  # checks every graph's sha256 too
    new = dataclasses.replace(manifest, provenance=provenance(manifest.provenance))
    if "--check" in argv:
        return 0 if new.to_dict() == json.loads(MANIFEST.read_text()) else 1
    new.write(MANIFEST.parent)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
