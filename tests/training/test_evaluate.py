"""Open-loop evaluation of an exported model on a dataset (``canonnav evaluate``)."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest

from canonnav.cli import main as canonnav_main
from canonnav.dataset import Shard, open_dataset
from canonnav.runtime import Camera, Planner
from canonnav.runtime.planner import UntrainedModelWarning
from canonnav.training.augment import resample_waypoints
from canonnav.training.evaluate import _picks, evaluate, roughness


@pytest.fixture(scope="module")
def planner():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UntrainedModelWarning)
        return Planner.load(None, threads=1)


def test_roughness_hand_worked():
    straight = np.stack([np.arange(1, 5) * 0.5, np.zeros(4)], -1)
    assert roughness(straight) == pytest.approx(0.0)
    # origin, (1, 0), (2, 1): second difference (0, 1) -> 1; then (2, 1), (3, 1): (2,1)-(1,0) vs (1,0) -> (0,-1)
    path = np.array([[1.0, 0.0], [2.0, 1.0], [3.0, 1.0]])
    assert roughness(path) == pytest.approx(1.0)
    assert roughness(np.stack([straight, path[[0, 1, 2, 2]]])).shape == (2,)


def test_picks_spread_over_shards():
    assert _picks([3, 2], 10) == [(0, 0), (0, 1), (0, 2), (1, 0), (1, 1)]
    picks = _picks([6, 6], 3)
    assert picks[0] == (0, 0) and picks[-1] == (1, 5) and len(picks) == 3


def test_evaluate_matches_an_independent_computation(planner, synthetic_dataset):
    result = evaluate(planner, synthetic_dataset, samples=4, progress=False)
    assert result["samples"] == 4 and result["trained"] == planner.trained
    rows = result["rows"]
    for r in rows:
        assert r["min_ade_m"] <= r["selected_ade_m"] + 1e-9
    # recompute the first row by hand with the same seed (0)
    index = open_dataset(synthetic_dataset)
    smp = Shard(index.shards[0]).sample(rows[0]["index"])
    h, w = smp.image.shape[:2]
    cam = Camera(fx=smp.K[0, 0], fy=smp.K[1, 1], cx=smp.K[0, 2], cy=smp.K[1, 2], pitch_deg=smp.pitch_deg,
                 height_m=smp.height_m, image_size=(w, h))
    plan = planner.plan(smp.image, cam, smp.goal, seed=0)
    per_height = planner.manifest.waypoint_spacing_per_height  # the default's waypoints: 0.55 camera heights apart
    spacing = per_height * smp.height_m if per_height is not None else planner.waypoint_spacing_m
    expert = resample_waypoints(smp.trajectory, planner.num_waypoints, spacing)
    ade = [np.mean([np.hypot(*(c[k] - expert[k])) for k in range(len(expert))]) for c in plan.candidates]
    assert rows[0]["min_ade_m"] == pytest.approx(min(ade), rel=1e-6)
    assert rows[0]["selected_ade_m"] == pytest.approx(ade[plan.selected], rel=1e-6)
    assert result["summary"]["min_ade_m"]["mean"] == pytest.approx(np.mean([r["min_ade_m"] for r in rows]))
    lengths = [sum(np.hypot(*(b - a)) for a, b in zip(np.vstack([[0.0, 0.0], c[:-1]]), c)) for c in plan.candidates]
    expert_length = sum(np.hypot(*(b - a)) for a, b in zip(np.vstack([[0.0, 0.0], expert[:-1]]), expert))
    assert rows[0]["length_ratio"] == pytest.approx(np.median(lengths) / expert_length, rel=1e-6)
    assert "length_ratio" in result["summary"]


def test_cli(synthetic_dataset, tmp_path, capsys):
    out = tmp_path / "eval.json"
    assert canonnav_main(["evaluate", "--data", str(synthetic_dataset), "--samples", "2", "--threads", "1",
                          "--no-progress", "--json", str(out)]) == 0
    assert len(json.loads(out.read_text())["rows"]) == 2
    assert canonnav_main(["evaluate", "--data", str(synthetic_dataset), "--samples", "0"]) == 2
    assert "--samples must be at least 1, got 0" in capsys.readouterr().err
    assert canonnav_main(["evaluate", "--data", str(tmp_path / "nope")]) == 2
