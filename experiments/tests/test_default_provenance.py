"""The shipped default's manifest records its recipe, data, training and evaluation, and that evaluation is the
one the committed result files give (``experiments/benchmark/default/provenance.py``)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from canonnav.models import default_model_dir

ROOT = Path(__file__).resolve().parents[2]


def test_default_provenance_records_recipe_data_training_and_evaluation():
    p = json.loads((default_model_dir() / "manifest.json").read_text())["provenance"]
    assert p["data"]["generator"]["preset"] == "cross-platform" and p["data"]["samples"] == 6144
    assert {"generator_command", "train_command", "refit_commands", "training_machine", "training"} <= set(p)
    assert p["traversability_refit"]["head"]["trav_context"] == 2
    closed = p["evaluation"]["closed_loop"]
    twin = "no-canonicalization twin (xp-htwin-trav, refit head)"
    for family, intervals in (("outdoor", ("6m", "12m")), ("indoor", ("6m", "9m", "12m"))):
        cells = closed["three_routes"][family]
        for d in intervals:  # the claims the README makes: ahead of straight-to-goal and the twin at every interval
            assert cells["this model"][d]["sr"] > cells["straight to goal"][d]["sr"], (family, d)
            assert cells["this model"][d]["sr"] > cells[twin][d]["sr"], (family, d)
    far = closed["all_20m"]["outdoor"]
    assert far["this model"]["20m"]["subgoals"] == 13
    assert far["this model"]["20m"]["sr"] > max(far["straight to goal"]["20m"]["sr"], far[twin]["20m"]["sr"])
    # the SR over pitch at 6 m varies by at most 5 pp (issue 10's bar): outdoors on 15 and on 50 subgoals,
    # indoors on 40 (on the 12 of three routes it is 9.7 pp, inside that cell's wide bootstrap interval)
    assert closed["three_routes"]["outdoor"]["this model"]["pitch_spread_pp"] <= 5.0
    assert closed["ten_routes_6m"]["outdoor"]["this model"]["pitch_spread_pp"] <= 5.0
    indoor = closed["ten_routes_6m"]["indoor"]
    assert indoor["this model"]["6m"]["subgoals"] == 40 and indoor["this model"]["pitch_spread_pp"] <= 5.0
    exact = "no-canonicalization twin with the same crop and context head (xp-htwin-crop-ctx)"
    for family in ("outdoor", "indoor"):  # ahead of both twins on the ten-route 6 m slice and the wide grid
        for label, others in (("ten_routes_6m", (twin, exact)), ("wide_grid_6m", (exact,))):
            cells = closed[label][family]
            for other in others:
                assert cells["this model"]["6m"]["sr"] > cells[other]["6m"]["sr"], (label, family, other)
        ten = closed["ten_routes_6m"][family]
        assert ten["this model"]["6m"]["sr"] > ten["straight to goal"]["6m"]["sr"], family
    assert closed["wide_grid_6m"]["outdoor"]["this model"]["6m"]["subgoals"] == 50


def test_default_provenance_matches_the_committed_results():
    script = ROOT / "experiments" / "benchmark" / "default" / "provenance.py"
    assert subprocess.run([sys.executable, str(script), "--check"]).returncode == 0
