"""The shipped default's manifest records its recipe, data, training and evaluation, and that evaluation is the
one the committed result files give (``docs/benchmark/default/provenance.py``)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

from canonnav.models import default_model_dir

ROOT = Path(__file__).resolve().parents[1]


def test_default_provenance_records_recipe_data_training_and_evaluation():
    p = json.loads((default_model_dir() / "manifest.json").read_text())["provenance"]
    assert p["data"]["generator"]["preset"] == "cross-platform" and p["data"]["samples"] == 6144
    assert {"generator_command", "train_command", "refit_commands", "training_machine", "training"} <= set(p)
    assert p["traversability_refit"]["head"]["trav_context"] == 2
    closed = p["evaluation"]["closed_loop"]
    for family, intervals in (("outdoor", ("6m", "12m")), ("indoor", ("6m", "9m", "12m"))):
        cells = closed["three_routes"][family]
        for d in intervals:  # the claim the README makes: ahead of straight-to-goal at every interval
            assert cells["this model"][d]["sr"] > cells["straight to goal"][d]["sr"], (family, d)
    far = closed["all_20m"]["outdoor"]
    assert far["this model"]["20m"]["subgoals"] == 13
    assert far["this model"]["20m"]["sr"] > far["straight to goal"]["20m"]["sr"]


def test_default_provenance_matches_the_committed_results():
    script = ROOT / "docs" / "benchmark" / "default" / "provenance.py"
    assert subprocess.run([sys.executable, str(script), "--check"]).returncode == 0
