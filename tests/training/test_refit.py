"""``canonnav refit-traversability``: probe geometry, labels as L_trav labels, the refit head's ONNX parity."""

from __future__ import annotations

import dataclasses
import json
import shutil
import warnings

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from canonnav.cli import main as canonnav_main  # noqa: E402
from canonnav.export.config import ModelConfig  # noqa: E402
from canonnav.models import default_model_dir  # noqa: E402
from canonnav.runtime import Camera, Planner  # noqa: E402
from canonnav.runtime.planner import UntrainedModelWarning  # noqa: E402
from canonnav.training.refit import RefitConfig, collect, fit_head, head_metrics, probe_arcs, write_model  # noqa: E402


@pytest.fixture(scope="module")
def planner():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UntrainedModelWarning)
        return Planner.load(None, threads=1)


def test_probe_arcs_are_constant_curvature_at_equal_steps():
    rng = np.random.default_rng(0)
    arcs = probe_arcs(rng, 16, 200, 4.0, 75.0, 90.0).astype(np.float64)
    assert arcs.shape == (200, 16, 2)
    pts = np.concatenate([np.zeros((200, 1, 2)), arcs], axis=1)
    steps = np.linalg.norm(np.diff(pts, axis=1), axis=-1)  # (200, 16) chords
    length = steps.sum(1)
    assert (length > 0.5 * 4.0 * 0.99).all() and (length < 1.25 * 4.0 * 1.0001).all()
    np.testing.assert_allclose(steps, steps[:, :1].repeat(16, 1), rtol=1e-3)  # equal chords on a circle
    # equal chords of a circle turn by equal angles: the heading change between chords is constant
    d = np.diff(pts, axis=1)
    turn = np.diff(np.unwrap(np.arctan2(d[..., 1], d[..., 0]), axis=1), axis=1)  # (200, 15)
    np.testing.assert_allclose(turn, turn[:, :1].repeat(15, 1), atol=1e-3)
    first = np.degrees(np.arctan2(d[:, 0, 1], d[:, 0, 0]))  # the first chord: heading + turn / 32
    assert np.abs(first).max() <= 75.0 + 90.0 / 32 + 1e-6 and np.ptp(first) > 100  # fanned over the view
    assert np.abs(turn.sum(1)).max() <= np.radians(90.0) * 15 / 16 + 1e-6


def test_collect_labels_as_l_trav_does(planner, labelled):
    rc = RefitConfig(probes=6, steps=1, holdout=0.5)
    hd = collect(planner, labelled, rc, d_robot=0.25, progress=False)
    n_samples, b = 12, planner.num_candidates
    assert hd.f_image.shape[0] == n_samples and len(hd.paths) == n_samples * (b + 1 + 6)
    assert hd.holdout.sum() == 6  # one of the two shards
    np.testing.assert_array_equal(np.bincount(hd.kind), [n_samples * b, n_samples, n_samples * 6])
    assert set(np.unique(hd.targets)) <= {0.0, 0.5, 1.0}
    # the expert goes around the box (x 3..4): its waypoints are labelled clear wherever known and in view
    expert = hd.targets[hd.kind == 1]
    assert (expert[expert != 0.5] == 1.0).all() and (expert == 1.0).any()
    # an independent check of one probe: the SDF at a labelled-blocked waypoint is within d_robot of the box
    blocked = np.argwhere(hd.targets == 0.0)
    assert len(blocked)
    p, i = blocked[0]
    s = hd.image[p]
    x, y = hd.paths[p, i] * [0.55, 0.4][s // 6]  # metric: the shard's camera height (conftest platforms)
    assert 3.0 - 0.25 - 0.06 <= x <= 4.0 + 0.25 + 0.06  # inside the box's x band widened by d_robot (+ a cell)
    # the samples' f_I is what the encoder gives the canonical image
    from canonnav.dataset import Shard, camera_from_sample, open_dataset

    smp = Shard(open_dataset(labelled).shards[0]).sample(0)
    rec = planner.record_inputs(smp.image, camera_from_sample(smp), smp.goal, seed=0)
    np.testing.assert_allclose(hd.f_image[0], rec["traversability"][0]["f_image"][0], rtol=2e-3, atol=2e-3)


def test_refit_head_exports_with_parity_and_learns(planner, labelled, tmp_path):
    rc = RefitConfig(probes=8, steps=150, images_per_step=6, paths_per_image=16, holdout=0.5)
    hd = collect(planner, labelled, rc, d_robot=0.25, progress=False)
    cfg = dataclasses.replace(ModelConfig.from_dict(planner.manifest.network), trav_ring=(0.3,), trav_ring_points=4)
    head, fit = fit_head(cfg, hd, rc, progress=False)
    assert fit["steps"] == 150
    train = hd.select(False)
    with torch.no_grad():
        from canonnav.training.refit import _forward

        q = _forward(head, hd, train).numpy()
    m = head_metrics(q, hd.targets[train], hd.kind[train])
    assert m["all"]["bce"] < np.log(2)  # better than the constant 0.5 on its own training paths
    out = write_model(default_model_dir(), tmp_path / "refit", head, {"note": "test"})
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["provenance"]["traversability_refit"] == {"source": planner.manifest.name, "note": "test"}
    assert manifest["name"] == planner.manifest.name + "-trav-refit"
    assert manifest["network"]["trav_ring"] == [0.3] and manifest["network"]["trav_ring_points"] == 4
    assert ModelConfig.from_dict(manifest["network"]).trav_ring == (0.3,)  # the torch head can be rebuilt
    for g in ("encoder", "sor_head", "denoiser"):  # untouched
        assert (out / f"{g}.onnx").read_bytes() == (default_model_dir() / f"{g}.onnx").read_bytes()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UntrainedModelWarning)
        new = Planner.load(out, threads=1)  # the manifest's new hash checks out
    idx = hd.select(True)[:40]
    s = hd.image[idx[0]]
    rows = idx[hd.image[idx] == s]
    (q_onnx,) = new.sessions["traversability"].run(None, {"waypoints": hd.paths[rows],
                                                         "f_image": hd.f_image[s: s + 1].astype(np.float32)})
    with torch.no_grad():
        q_torch = head(torch.from_numpy(hd.paths[rows]), torch.from_numpy(hd.f_image[s: s + 1].astype(np.float32)))
    np.testing.assert_allclose(q_onnx, q_torch.numpy(), atol=1e-5)
    cam = Camera.from_hfov(160, 120, 80.0, 12.0, 0.55)
    plan = new.plan(np.full((120, 160, 3), 128, np.uint8), cam, np.array([6.0, 0.0]), seed=1)
    assert plan.traversability.shape == (planner.num_candidates, planner.num_waypoints)
    with pytest.raises(FileExistsError, match="exists"):
        write_model(default_model_dir(), out, head, {})
    derived = tmp_path / "derived"
    shutil.copytree(default_model_dir(), derived)
    d = json.loads((derived / "manifest.json").read_text())
    d["graphs"]["sampler"] = d["graphs"]["denoiser"]
    (derived / "manifest.json").write_text(json.dumps(d))
    with pytest.raises(ValueError, match="derived graphs"):
        write_model(derived, tmp_path / "x", head, {})


def test_cli_end_to_end_and_refusals(labelled, tmp_path, capsys):
    out = tmp_path / "m"
    rc = canonnav_main(["refit-traversability", "--model", str(default_model_dir()), "--data", str(labelled),
                        "--out", str(out), "--probes", "4", "--steps", "5", "--holdout", "0.5", "--threads", "1",
                        "--no-progress", "--name", "refit-test"])
    assert rc == 0
    record = json.loads(capsys.readouterr().out)
    assert record["samples"] == 12 and record["held_out_samples"] == 6 and record["steps"] == 5
    assert set(record["check"]["before"]) == {"all", "candidates", "expert", "probes"}
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["name"] == "refit-test"
    assert manifest["provenance"]["traversability_refit"] == {"source": "canonnav-tiny-sim", **record}
    assert canonnav_main(["refit-traversability", "--model", str(default_model_dir()), "--data", str(labelled),
                          "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err
    assert canonnav_main(["refit-traversability", "--model", str(default_model_dir()), "--data", str(labelled),
                          "--out", str(tmp_path / "n"), "--steps", "0"]) == 2
    assert "steps must be an integer >= 1, got 0" in capsys.readouterr().err
