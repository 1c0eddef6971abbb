"""The committed result files say what the experiment notes say they say, and the files the runs were given are
the ones the benchmark presets define (bookkeeping: run on demand with ``python experiments/check.py``)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from canonnav.sim.stats import load_results, paired

BENCHMARK = Path(__file__).resolve().parents[1] / "benchmark"


def test_recovery_head_result_as_reported():
    """``recovery_head/README.md``'s figures come from its committed files: the recovery-start head is behind the
    default indoors (resolved) and not resolved outdoors, on the same cases."""
    rec, default = BENCHMARK / "recovery_head", BENCHMARK / "default"
    rows = load_results([rec / "rec_r10_in6.json", rec / "rec_r10_out6.json", default / "crop_r10_in6.json",
                         default / "crop_r10_out6.json"])
    new = "canonnav:xp-hcanon-crop-rec"
    indoor = paired(rows[("indoor", new)], rows[("indoor", "canonnav:default")])[6.0]
    outdoor = paired(rows[("outdoor", new)], rows[("outdoor", "canonnav:xp-hcanon-crop-ctx")])[6.0]
    assert (indoor["n"], indoor["subgoals"], outdoor["n"], outdoor["subgoals"]) == (720, 40, 900, 50)
    assert round(indoor["a"], 1) == 64.0 and round(indoor["b"], 1) == 80.1
    assert round(indoor["diff"], 1) == -16.1 and indoor["diff_95"][1] < 0
    assert round(outdoor["a"], 1) == 91.0 and round(outdoor["diff"], 1) == 1.7
    assert outdoor["diff_95"][0] < 0 < outdoor["diff_95"][1]


@pytest.mark.parametrize("family", ["outdoor", "indoor"])
def test_the_wide_grid_camera_files_are_the_wide_presets_unseen_cameras(family) -> None:
    """``wide/cameras_<family>.json`` (what the wide-grid runs passed to ``--cameras``) hold exactly the eight
    cameras ``wide_cameras`` adds to the paper's 18: the files cannot drift from the preset."""
    from canonnav.sim.camera import parse_cameras
    from canonnav.sim.protocol import paper_cameras, wide_cameras

    path = BENCHMARK / "wide" / f"cameras_{family}.json"
    assert tuple(parse_cameras(json.loads(path.read_text()))) == wide_cameras(family)[18:]
    assert wide_cameras(family)[:18] == paper_cameras(family)
