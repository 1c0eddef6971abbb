"""End to end on a tiny fixed set: labels -> a short training run whose loss falls -> export -> runtime plan."""

from __future__ import annotations

import csv
import json
import warnings

import numpy as np
import pytest

torch = pytest.importorskip("torch")

from canonnav.export.cli import main as export_main  # noqa: E402
from canonnav.runtime import Camera, ModelError, Planner  # noqa: E402
from canonnav.training.cli import main as train_main  # noqa: E402


def _rows(run):
    with open(run / "metrics.csv") as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
def test_short_training_run_loss_falls_and_exports(labelled, tmp_path):
    run = tmp_path / "run"
    args = ["--data", str(labelled), "--out", str(run), "--config", "tiny", "--epochs", "40", "--batch-size", "4",
            "--lr", "1e-3", "--log-every", "1", "--no-augment", "--seed", "0"]
    assert train_main(args) == 0
    rows = _rows(run)
    totals = np.array([float(r["total"]) for r in rows])
    assert set(rows[0]) >= {"diff", "coll", "trav", "pred", "neg", "cons", "smooth", "total", "ema_decay"}
    assert totals[-10:].mean() < 0.7 * totals[:10].mean()
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["model"]["name"] == "tiny" and cfg["data_summary"]["samples"] == 12
    # export the run (latest EMA) and plan with it in the runtime
    out = tmp_path / "model"
    assert export_main(["--checkpoint", str(run), "--out", str(out), "--name", "synthetic"]) == 0
    manifest = json.loads((out / "manifest.json").read_text())
    assert manifest["trained"] is True and manifest["provenance"]["step"] == len(rows)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a trained model loads without the untrained warning
        planner = Planner.load(out, threads=2)
    image = np.full((120, 160, 3), 100, np.uint8)
    plan = planner.plan(image, Camera.from_hfov(160, 120, 80.0, 12.0, 0.55), (6.0, 0.0), seed=0)
    assert plan.path.shape == (16, 2) and np.all(np.isfinite(plan.path))


def test_resume_continues_from_the_latest_checkpoint(labelled, tmp_path):
    run = tmp_path / "run"
    base = ["--data", str(labelled), "--out", str(run), "--config", "tiny", "--batch-size", "6", "--log-every", "1"]
    assert train_main(base + ["--epochs", "1"]) == 0
    first = _rows(run)
    assert train_main(base + ["--epochs", "2"]) == 0
    rows = _rows(run)
    assert [int(r["step"]) for r in rows] == list(range(1, len(rows) + 1))
    assert len(rows) == 2 * len(first) and int(rows[len(first)]["epoch"]) == 1


@pytest.mark.parametrize("flags", [["--ablate", "canonicalization"], ["--ablate", "safety", "progress"],
                                   ["--backbone", "scratch"]])
def test_ablation_switches_train(labelled, tmp_path, flags):
    run = tmp_path / "run"
    args = ["--data", str(labelled), "--out", str(run), "--config", "tiny", "--epochs", "1", "--batch-size", "6",
            "--max-steps", "2", "--log-every", "1", *flags]
    assert train_main(args) == 0
    rows = _rows(run)
    assert len(rows) == 2 and all(np.isfinite(float(r["total"])) for r in rows)
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["model"]["canonicalize"] is ("canonicalization" not in flags)
    objective = cfg["train"]["objective"]
    assert (objective["safety"], objective["progress"]) == (("safety" not in flags), ("progress" not in flags))
    if "scratch" in flags:  # a checkpoint without LoRA adapters exports too
        from canonnav.export.model_dir import build_network, resolve_checkpoint

        weights, model_cfg, _ = resolve_checkpoint(run)
        net = build_network(model_cfg, checkpoint=weights)
        assert not net.encoder.backbone.has_lora


@pytest.mark.slow
def test_two_process_gloo_training(labelled, tmp_path):
    """torchrun with 2 CPU processes on the gloo backend: DDP, a distributed sampler, rank-0 checkpoints."""
    import subprocess
    import sys

    run = tmp_path / "ddp"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2",
           "-m", "canonnav.training.cli", "--data", str(labelled), "--out", str(run), "--config", "tiny",
           "--epochs", "1", "--batch-size", "4", "--max-steps", "2", "--log-every", "1"]
    env = {**__import__("os").environ, "OMP_NUM_THREADS": "1"}
    result = subprocess.run(cmd, capture_output=True, text=True, timeout=600, env=env)
    assert result.returncode == 0, result.stderr[-3000:]
    assert len(_rows(run)) == 2  # only rank 0 logs
    assert (run / "latest.json").is_file()


@pytest.mark.parametrize("draws", [1, 3])
def test_diffusion_draws_objective_matches_an_independent_computation(labelled, draws):
    """R (k, eps) draws per image: L_diff is the MSE over all B R draws of the images repeated R times."""
    from torch.utils.data import DataLoader

    from canonnav.export.config import get_config
    from canonnav.export.model_dir import build_network
    from canonnav.export.schedule import ddpm_schedule
    from canonnav.training.data import TrainingDataset
    from canonnav.training.objective import Objective, ObjectiveConfig
    from canonnav.training.trainer import label_grid as _grid

    cfg = get_config("tiny")
    dataset = TrainingDataset(labelled, cfg)
    batch = next(iter(DataLoader(dataset, batch_size=3)))
    net = build_network(cfg, seed=0).eval()
    objective = Objective(net, ObjectiveConfig(diffusion_draws=draws), _grid(dataset))
    _, terms = objective(batch, generator=torch.Generator().manual_seed(7))
    assert all(np.isfinite(v) for v in terms.values())
    # the same draws by hand
    gen = torch.Generator().manual_seed(7)
    abar = torch.tensor(ddpm_schedule(cfg.num_diffusion_steps, cfg.beta_schedule)["alphas_cumprod"],
                        dtype=torch.float32)
    with torch.no_grad():
        _, f_cond = net.encoder(batch["image"], batch["goal"])
        x0 = torch.cat([batch["waypoints"]] * draws) / cfg.trajectory_scale
        k = torch.randint(0, len(abar), (3 * draws,), generator=gen)
        eps = torch.randn(x0.shape, generator=gen)
        a = abar[k][:, None, None]
        eps_pred = net.denoiser(a.sqrt() * x0.clamp(-1, 1) + (1 - a).sqrt() * eps, k, torch.cat([f_cond] * draws))
    assert terms["diff"] == pytest.approx(float(((eps_pred - eps) ** 2).mean()), rel=1e-5)


def test_diffusion_draws_is_validated():
    from canonnav.training.objective import ObjectiveConfig

    with pytest.raises(ValueError, match="diffusion_draws must be an integer >= 1, got 0"):
        ObjectiveConfig(diffusion_draws=0)


def test_cameras_below_the_min_height_are_refused_unless_allowed(labelled, tmp_path, capsys):
    """platform1 (6 samples) is mounted at 0.4 m: below --min-camera-height 0.5 its waypoints beyond
    N * spacing * 0.4 / 0.5 = 4.22 m per axis leave the diffusion range."""
    from canonnav.dataset import Shard, open_dataset
    from canonnav.training.augment import resample_waypoints

    shards = [Shard(p) for p in open_dataset(labelled).shards]
    low = [smp for shard in shards for smp in map(shard.sample, range(len(shard))) if smp.height_m < 0.5]
    reach = 16 * 0.33 / 0.5  # clip 1 x trajectory scale, height-normalized
    clipped = sum(np.abs(resample_waypoints(s.trajectory, 16, 0.33)).max() / s.height_m > reach for s in low)
    assert len(low) == 6 and clipped > 0
    run = tmp_path / "run"
    args = ["--data", str(labelled), "--out", str(run), "--config", "tiny", "--epochs", "1", "--batch-size", "6",
            "--max-steps", "1", "--min-camera-height", "0.5", "--trajectory-representation", "positions",
            "--fixed-diffusion-scale"]
    assert train_main(args) == 2
    err = capsys.readouterr().err
    assert f"6 of 12 samples (1 shard(s)) have cameras below the diffusion range's min_camera_height_m 0.5 m " \
           f"(lowest 0.4 m); {clipped} of them" in err and "--allow-low-cameras" in err
    assert not run.exists()  # refused before anything was written
    assert train_main([*args, "--allow-low-cameras"]) == 0
    report = json.loads((run / "config.json").read_text())["data_summary"]["camera_heights"]
    assert report == {"min_camera_height_m": 0.5, "below": 6, "clipped": clipped, "lowest_m": 0.4}
    assert json.loads((run / "config.json").read_text())["train"]["allow_low_cameras"] is True


def test_the_old_ablation_flag_is_gone(labelled, tmp_path, capsys):
    """--no-progress hides progress bars elsewhere; train's local-progress ablation is --ablate progress."""
    with pytest.raises(SystemExit) as info:
        train_main(["--data", str(labelled), "--out", str(tmp_path / "run"), "--no-progress"])
    assert info.value.code == 2 and "--no-progress" in capsys.readouterr().err


def test_smoothness_reads_the_diffusion_space_estimate(labelled, monkeypatch):
    """L_smooth gets z0_hat = tau0_hat / trajectory_scale; L_cons gets the height-normalized tau0_hat."""
    from torch.utils.data import DataLoader

    from canonnav.export.config import get_config
    from canonnav.export.model_dir import build_network
    from canonnav.training import losses
    from canonnav.training.data import TrainingDataset
    from canonnav.training.objective import Objective, ObjectiveConfig
    from canonnav.training.trainer import label_grid as _grid

    seen = {}
    for name in ("smoothness_loss", "sor_consistency_loss"):
        original = getattr(losses, name)

        def spy(waypoints, *rest, _name=name, _original=original, **kw):
            seen[_name] = waypoints.detach().clone()
            return _original(waypoints, *rest, **kw)

        monkeypatch.setattr(losses, name, spy)
    cfg = get_config("tiny")
    dataset = TrainingDataset(labelled, cfg)
    batch = next(iter(DataLoader(dataset, batch_size=4)))
    objective = Objective(build_network(cfg, seed=0).eval(), ObjectiveConfig(min_abar=0.0), _grid(dataset))
    objective(batch, generator=torch.Generator().manual_seed(0))
    z0, tau0 = seen["smoothness_loss"], seen["sor_consistency_loss"]
    assert z0.abs().max() <= cfg.clip_sample_range and tau0.abs().max() > cfg.clip_sample_range
    torch.testing.assert_close(z0 * cfg.trajectory_scale, tau0)


@pytest.mark.parametrize("canonicalize", [True, False])
def test_dataset_items_are_the_planners_input(labelled, canonicalize):
    """Training prepares images, goals and waypoints exactly as the runtime planner does (warp and s = h, or
    the ablation's resize and s = 1)."""
    from canonnav.dataset import Shard, camera_from_sample
    from canonnav.export.config import get_config
    from canonnav.runtime.canonicalize import prepare_input
    from canonnav.runtime.geometry import goal_to_canonical
    from canonnav.training.data import DataConfig, TrainingDataset, canonical_camera

    cfg = get_config("tiny", canonicalize=canonicalize)
    dataset = TrainingDataset(labelled, cfg, DataConfig(augment=False))
    k = len(dataset) - 1  # platform1, 0.4 m
    sample = Shard(dataset.items[k][0]).sample(dataset.items[k][1])
    image, valid, scale = prepare_input(sample.image, camera_from_sample(sample), canonical_camera(cfg), canonicalize)
    assert scale == (0.4 if canonicalize else 1.0)
    item = dataset[k]
    assert np.array_equal(item["image"].numpy(), image) and np.array_equal(item["valid"].numpy(), valid)
    assert float(item["scale"]) == pytest.approx(scale)
    np.testing.assert_allclose(item["goal"].numpy(), goal_to_canonical(sample.goal, scale), rtol=1e-6)
    np.testing.assert_allclose(item["waypoints"].numpy() * scale, dataset.expert_waypoints(k), rtol=1e-5, atol=1e-6)


def test_the_fitted_normalization_covers_every_camera_of_the_data(labelled, tmp_path):
    """The default: increments with center / scale fitted to the data; no camera is below its range."""
    run = tmp_path / "run"
    args = ["--data", str(labelled), "--out", str(run), "--config", "tiny", "--epochs", "1", "--batch-size", "6",
            "--max-steps", "1"]
    assert train_main(args) == 0
    saved = json.loads((run / "config.json").read_text())
    model = saved["model"]
    assert model["trajectory_representation"] == "increments" and model["diffusion_scale"] is not None
    assert saved["data_summary"]["camera_heights"]["below"] == 0
    assert saved["data_summary"]["camera_heights"]["min_camera_height_m"] <= 0.4  # the lowest camera
    (run / "config.json").write_text(json.dumps({**saved, "model": {**model, "diffusion_scale": [0.5, 0.5]}}))
    assert train_main([*args[:-1], "2"]) == 0  # resuming keeps the run's normalization, not a new fit
    assert json.loads((run / "config.json").read_text())["model"]["diffusion_scale"] == [0.5, 0.5]


@pytest.mark.parametrize("canonicalize", [True, False])
def test_waypoint_spacing_per_height(labelled, canonicalize):
    """--waypoint-spacing-per-height k: each item's expert waypoints lie k * its camera height apart along the
    path (both cameras of the data, the canonical model and its twin alike), and the exported manifest says so."""
    from canonnav.export.config import get_config
    from canonnav.export.manifest import build_manifest
    from canonnav.runtime.manifest import Manifest
    from canonnav.training.data import DataConfig, TrainingDataset

    k = 0.5
    cfg = get_config("tiny", canonicalize=canonicalize, waypoint_spacing_per_height=k)
    dataset = TrainingDataset(labelled, cfg, DataConfig(augment=False))
    for index in (0, len(dataset) - 1):  # 0.55 m and 0.4 m cameras
        h = float(dataset.heights[index])
        wp = dataset.expert_waypoints(index)
        steps = np.linalg.norm(np.diff(wp, axis=0, prepend=np.zeros((1, 2))), axis=1)
        np.testing.assert_allclose(steps[:5], k * h, rtol=0.02)  # near-straight start of the synthetic path
        item = dataset[index]
        scale = float(item["scale"])
        np.testing.assert_allclose(item["waypoints"].numpy() * scale, wp, rtol=1e-5, atol=1e-6)
    assert cfg.normalization().min_camera_height_m == 0.0  # every camera height holds the same normalized step
    assert build_manifest(cfg, [], labelled, name="t", trained=False).to_dict()["waypoint_spacing_per_height"] == k
    from canonnav.models import default_model_dir

    # a manifest written before the field (every model before height-spaced waypoints): the default's without it
    legacy = json.loads((default_model_dir() / "manifest.json").read_text())
    del legacy["waypoint_spacing_per_height"]
    assert Manifest.from_dict(legacy).waypoint_spacing(0.8) == legacy["waypoint_spacing_m"]
    again = Manifest.from_dict({**legacy, "waypoint_spacing_per_height": k})
    assert again.waypoint_spacing_per_height == k and again.waypoint_spacing(0.8) == pytest.approx(0.4)
    assert Manifest.from_dict(again.to_dict()).waypoint_spacing_per_height == k
    for bad in (-1, 0, True, "0.5"):
        with pytest.raises(ModelError, match="waypoint_spacing_per_height"):
            Manifest.from_dict({**legacy, "waypoint_spacing_per_height": bad})
    with pytest.raises(ValueError, match="waypoint_spacing_per_height"):
        get_config("tiny", waypoint_spacing_per_height=0.0)
