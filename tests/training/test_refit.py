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
from canonnav.runtime.manifest import load_manifest, sha256_file  # noqa: E402
from canonnav.runtime.planner import UntrainedModelWarning  # noqa: E402
from canonnav.training.refit import (  # noqa: E402
    HeadData,
    RefitConfig,
    cache_key,
    collect,
    fit_head,
    head_metrics,
    head_q,
    probe_arcs,
    write_model,
)

DEFAULT_NAME = json.loads((default_model_dir() / "manifest.json").read_text())["name"]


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
    # the recorded SDF is the labels' margin: blocked <=> SDF <= d_robot wherever a waypoint is labelled
    lab = hd.targets != 0.5
    np.testing.assert_array_equal(hd.sdf[lab] <= 0.25, hd.targets[lab] == 0.0)
    # the samples' f_I is what the encoder gives the canonical image
    from canonnav.dataset import Shard, camera_from_sample, open_dataset

    smp = Shard(open_dataset(labelled).shards[0]).sample(0)
    rec = planner.record_inputs(smp.image, camera_from_sample(smp), smp.goal, seed=0)
    np.testing.assert_allclose(hd.f_image[0], rec["traversability"][0]["f_image"][0], rtol=2e-3, atol=2e-3)


@pytest.mark.slow
def test_refit_head_exports_with_parity_and_learns(planner, labelled, tmp_path):
    rc = RefitConfig(probes=8, steps=150, images_per_step=6, paths_per_image=16, holdout=0.5)
    hd = collect(planner, labelled, rc, d_robot=0.25, progress=False)
    cfg = dataclasses.replace(ModelConfig.from_dict(planner.manifest.network), trav_ring=(0.3,), trav_ring_points=4,
                              trav_context=1)
    head, fit = fit_head(cfg, hd, rc, progress=False)
    assert fit["steps"] == 150
    train = hd.select(False)
    with torch.no_grad():
        q = head_q(head, hd, train).numpy()
    m = head_metrics(q, hd.targets[train], hd.kind[train])
    assert m["all"]["bce"] < np.log(2)  # better than the constant 0.5 on its own training paths
    out = write_model(default_model_dir(), tmp_path / "refit", head, {"note": "test"})
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["provenance"]["traversability_refit"] == {"source": planner.manifest.name, "note": "test"}
    assert manifest["name"] == planner.manifest.name + "-trav-refit"
    assert manifest["network"]["trav_ring"] == [0.3] and manifest["network"]["trav_ring_points"] == 4
    assert ModelConfig.from_dict(manifest["network"]).trav_ring == (0.3,)  # the torch head can be rebuilt
    assert manifest["network"]["trav_context"] == 1
    # the paper's head (no context) keeps its parameter names: checkpoints from before still load
    from canonnav.export.network import TraversabilityHead

    assert not any(k.startswith("context") for k in TraversabilityHead(dataclasses.replace(cfg, trav_context=0))
                   .state_dict())
    for g in ("encoder", "sor_head", "denoiser"):  # untouched
        assert (out / f"{g}.onnx").read_bytes() == (default_model_dir() / f"{g}.onnx").read_bytes()
    typed = load_manifest(out)  # the typed reader takes it, and every graph's sha256 and size match its file
    for entry in typed.graphs.values():
        assert entry.sha256 == sha256_file(out / entry.file) and entry.size_bytes == (out / entry.file).stat().st_size
    assert typed.graphs["traversability"].sha256 != load_manifest(default_model_dir()).graphs["traversability"].sha256
    assert (out / "manifest.json").read_text() == json.dumps(typed.to_dict(), indent=2) + "\n"  # Manifest.write's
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


@pytest.mark.slow
def test_cli_end_to_end_and_refusals(labelled, tmp_path, capsys):
    out = tmp_path / "m"
    rc = canonnav_main(["refit-traversability", "--model", str(default_model_dir()), "--data", str(labelled),
                        "--out", str(out), "--probes", "4", "--steps", "5", "--holdout", "0.5", "--threads", "1",
                        "--no-progress", "--name", "refit-test"])
    assert rc == 0
    record = json.loads(capsys.readouterr().out)
    assert record["samples"] == 12 and record["held_out_samples"] == 6 and record["steps"] == 5
    assert set(record["check"]["before"]) == {"all", "candidates", "expert", "probes", "sdf_bands"}
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["name"] == "refit-test"
    assert manifest["provenance"]["traversability_refit"] == {"source": DEFAULT_NAME, **record}
    assert canonnav_main(["refit-traversability", "--model", str(default_model_dir()), "--data", str(labelled),
                          "--out", str(out)]) == 2
    assert "exists" in capsys.readouterr().err
    assert canonnav_main(["refit-traversability", "--model", str(default_model_dir()), "--data", str(labelled),
                          "--out", str(tmp_path / "n"), "--steps", "0"]) == 2
    assert "steps must be an integer >= 1, got 0" in capsys.readouterr().err


def test_head_metrics_by_sdf_band_hand_worked():
    # 1 path x 6 waypoints: SDF -0.1 (inside) 0.1 (margin) 0.2 (margin) 0.4 (near clear) 1.0 1.0 (far clear)
    sdf = np.array([[-0.1, 0.1, 0.2, 0.4, 1.0, 1.0]])
    targets = (sdf > 0.25).astype(np.float64)
    q = np.array([[0.2, 0.9, 0.4, 0.6, 0.3, 0.8]])
    m = head_metrics(q, targets, np.zeros(1, np.int8), sdf, d_robot=0.25)
    bands = m["sdf_bands"]
    assert bands["inside"]["blocked_recall"] == 1.0 and bands["inside"]["waypoints"] == 1
    assert bands["margin"]["blocked_recall"] == 0.5 and bands["margin"]["waypoints"] == 2
    assert bands["near_clear"]["clear_recall"] == 1.0
    assert bands["far_clear"]["clear_recall"] == 0.5
    assert m["all"]["blocked_recall"] == pytest.approx(2 / 3)
    np.testing.assert_allclose(bands["inside"]["bce"], -np.log(0.8))
    assert "sdf_bands" not in head_metrics(q, targets, np.zeros(1, np.int8))


def test_cache_round_trip_and_refuses_another_model(planner, labelled, tmp_path):
    rc = RefitConfig(probes=2, steps=1, holdout=0.5)
    hd = collect(planner, labelled, rc, d_robot=0.25, progress=False)
    key = cache_key(planner, labelled, rc, 0.25)
    path = tmp_path / "c" / "paths.npz"
    hd.save(path, key)
    back = HeadData.load(path, key)
    for f in HeadData.__dataclass_fields__:
        np.testing.assert_array_equal(getattr(back, f), getattr(hd, f))
        assert getattr(back, f).dtype == getattr(hd, f).dtype
    with pytest.raises(ValueError, match="probes: 2 != 3"):
        HeadData.load(path, cache_key(planner, labelled, dataclasses.replace(rc, probes=3), 0.25))
    other = dict(key, graphs=dict(key["graphs"], denoiser="0" * 64))
    with pytest.raises(ValueError, match="graphs"):
        HeadData.load(path, other)
    # the fit settings and the head's shape are not part of the key
    assert cache_key(planner, labelled, dataclasses.replace(rc, steps=9, lr=0.1), 0.25) == key


@pytest.mark.slow
def test_cli_cache_and_hidden(labelled, tmp_path, capsys):
    cache = tmp_path / "paths.npz"
    args = ["refit-traversability", "--model", str(default_model_dir()), "--data", str(labelled), "--probes", "2",
            "--steps", "3", "--holdout", "0.5", "--threads", "1", "--no-progress", "--cache", str(cache)]
    assert canonnav_main(args + ["--out", str(tmp_path / "a")]) == 0
    first = json.loads(capsys.readouterr().out)
    assert first["collected_by"] == "planner" and cache.exists()
    assert canonnav_main(args + ["--out", str(tmp_path / "b"), "--hidden", "8", "--context", "1"]) == 0
    second = json.loads(capsys.readouterr().out)
    assert second["collected_by"] == "cache" and second["head"]["trav_hidden"] == 8
    assert second["check"]["before"] == first["check"]["before"]  # the same paths, the same model head
    assert set(second["check"]["after"]["sdf_bands"]) == {"inside", "margin", "near_clear", "far_clear"}
    assert "after_on_training_samples" in second["check"]
    manifest = json.loads((tmp_path / "b" / "manifest.json").read_text())
    assert manifest["network"]["trav_hidden"] == 8 and manifest["network"]["trav_context"] == 1
    assert second["head"]["trav_context"] == 1
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UntrainedModelWarning)
        Planner.load(tmp_path / "b", threads=1).plan(np.full((120, 160, 3), 128, np.uint8),
                                                    Camera.from_hfov(160, 120, 80.0, 12.0, 0.55), [5.0, 0.0])
    assert canonnav_main(args + ["--out", str(tmp_path / "c"), "--probes", "3"]) == 2
    assert "collected from another model, data or collection setting" in capsys.readouterr().err
    assert canonnav_main(args + ["--out", str(tmp_path / "d"), "--hidden", "0"]) == 2
    assert "trav_hidden must be an integer >= 1, got 0" in capsys.readouterr().err
