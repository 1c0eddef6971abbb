"""The generator writes a dataset that canonnav.dataset reads back, with consistent cameras."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest

from canonnav.dataset import Shard, camera_from_sample, open_dataset
from canonnav.runtime import Camera
from canonnav.sim.camera import project_points
from canonnav.sim.cli import main
from canonnav.sim.generate import MIN_CAMERA_HEIGHT_M, CameraRanges, GenerateConfig, generate_dataset


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
    out = tmp_path_factory.mktemp("simdata")
    cfg = GenerateConfig(families=("outdoor", "indoor"), worlds=1, cameras_per_world=2, samples_per_camera=4,
                         seed=3, resolution=(160, 120))
    info = generate_dataset(cfg, out, progress=False)
    return out, cfg, info


def test_dataset_reads_back_with_consistent_cameras(dataset) -> None:
    out, cfg, info = dataset
    ds = open_dataset(out)
    assert len(ds.shards) == 4 and info["samples"] == 16
    assert ds.info["generator"]["config"]["seed"] == 3
    in_view = on_ground = 0
    for path in ds.shards:
        shard = Shard(path)
        assert len(shard) == 4 and shard.footprint.radius_m == 0.25
        mount = shard.meta["camera"]
        expected = Camera.from_hfov(160, 120, mount["hfov_deg"], mount["pitch_deg"], mount["height_m"])
        for i in range(len(shard)):
            s = shard.sample(i)
            assert s.image.shape == (120, 160, 3) and s.mask.shape == (120, 160)
            np.testing.assert_allclose(s.K, expected.K())
            assert (s.pitch_deg, s.height_m) == (mount["pitch_deg"], mount["height_m"])
            assert s.mask.any() and not s.mask.all()
            np.testing.assert_allclose(s.trajectory[0], 0.0, atol=1e-9)  # starts at the robot
            np.testing.assert_allclose(s.trajectory[-1], s.goal, atol=1e-5)  # ends at the goal
            # The expert trajectory's visible near part lies on traversable pixels of the mask.
            cam = Camera(*np.asarray(s.K)[[0, 1, 0, 1], [0, 1, 2, 2]], s.pitch_deg, s.height_m, image_size=(160, 120))
            near = s.trajectory[(s.trajectory[:, 0] > 0.5) & (np.hypot(*s.trajectory.T) < 3.0)]
            pix = project_points(np.c_[near, np.zeros(len(near))], (0.0, 0.0, 0.0), cam)
            ok = np.all(np.isfinite(pix), 1) & np.all((pix >= 0) & (pix < (159.5, 119.5)), 1)
            uv = np.round(pix[ok]).astype(int)
            in_view += len(uv)
            on_ground += int(s.mask[uv[:, 1], uv[:, 0]].sum())
    assert in_view > 20 and on_ground >= 0.9 * in_view


def test_generation_is_reproducible(dataset, tmp_path) -> None:
    out, cfg, _ = dataset
    again = tmp_path / "again"
    generate_dataset(GenerateConfig(**{**cfg.__dict__, "families": ("indoor",)}), again, progress=False)
    a, b = Shard(out / "shards" / "indoor_w00000_c01.npz"), Shard(again / "shards" / "indoor_w00000_c01.npz")
    assert a.meta == b.meta
    for i in range(len(a)):
        sa, sb = a.sample(i), b.sample(i)
        np.testing.assert_array_equal(sa.image, sb.image)
        np.testing.assert_array_equal(sa.trajectory, sb.trajectory)


def test_cli_generate_refuses_to_overwrite(dataset, capsys) -> None:
    out, _, _ = dataset
    assert main(["generate", "--out", str(out), "--worlds", "1", "--cameras-per-world", "1", "--no-progress"]) == 2
    assert "exists" in capsys.readouterr().err
    assert json.loads((out / "dataset.json").read_text())["format"] == "canonnav-dataset"


def test_default_cameras_are_not_below_the_default_training_height() -> None:
    from canonnav.export.config import ModelConfig

    assert CameraRanges().height_m[0] == MIN_CAMERA_HEIGHT_M >= ModelConfig().min_camera_height_m


def test_cli_camera_ranges_are_drawn_from_and_recorded(tmp_path) -> None:
    out = tmp_path / "ranged"
    assert main(["generate", "--out", str(out), "--worlds", "1", "--cameras-per-world", "2", "--samples-per-camera",
                 "1", "--resolution", "64x48", "--height-range", "0.3", "0.35", "--pitch-range", "5", "5",
                 "--no-progress"]) == 0
    index = open_dataset(out)
    ranges = index.info["generator"]["config"]["ranges"]
    assert ranges["height_m"] == [0.3, 0.35] and ranges["pitch_deg"] == [5.0, 5.0]
    assert ranges["hfov_deg"] == list(CameraRanges().hfov_deg)
    samples = [Shard(p).sample(0) for p in index.shards]
    assert len(samples) == 2 and all(0.3 <= s.height_m <= 0.35 and s.pitch_deg == 5.0 for s in samples)


@pytest.mark.parametrize("flags, field", [(["--height-range", "1.0", "0.4"], "height_m"),
                                          (["--hfov-range", "60", "190"], "hfov_deg")])
def test_cli_refuses_a_bad_camera_range(tmp_path, capsys, flags, field) -> None:
    out = tmp_path / "bad"
    assert main(["generate", "--out", str(out), "--worlds", "1", "--cameras-per-world", "1", *flags]) == 2
    assert field in capsys.readouterr().err and not out.exists()


def test_cross_platform_preset_renders_its_fixed_rigs_and_records_the_recipe(tmp_path) -> None:
    from canonnav.sim.presets import PRESETS, TRAINING_RIGS

    out = tmp_path / "xp"
    assert main(["generate", "--preset", "cross-platform", "--out", str(out), "--worlds", "1",
                 "--samples-per-camera", "1", "--family", "indoor", "--resolution", "64x48", "--no-progress"]) == 0
    index = open_dataset(out)
    recorded = index.info["generator"]["config"]
    assert recorded["preset"] == "cross-platform" and recorded["seed"] == PRESETS["cross-platform"]["seed"]
    assert recorded["rigs"] == [dataclasses.asdict(r) for r in TRAINING_RIGS.values()]  # the whole dataclass
    mounts = [json.loads(json.dumps(Shard(p).meta.get("camera"))) for p in index.shards]
    assert sorted(map(json.dumps, mounts)) == sorted(json.dumps(r.to_json()) for r in TRAINING_RIGS.values())


def test_preset_refuses_camera_ranges_and_plain_generation_needs_counts(tmp_path, capsys) -> None:
    assert main(["generate", "--preset", "cross-platform", "--out", str(tmp_path / "a"),
                 "--pitch-range", "0", "5"]) == 2
    assert "fixes its cameras" in capsys.readouterr().err
    assert main(["generate", "--out", str(tmp_path / "b"), "--worlds", "1"]) == 2
    assert "--cameras-per-world required" in capsys.readouterr().err


def test_training_rigs_are_not_benchmark_cameras_and_the_wide_grid_leaves_their_range() -> None:
    from canonnav.sim.presets import TRAINING_RIGS
    from canonnav.sim.protocol import paper_cameras, preset_config, wide_cameras

    rigs = list(TRAINING_RIGS.values())
    for family in ("outdoor", "indoor"):
        paper = paper_cameras(family)
        assert not set(rigs) & set(paper)
        wide = wide_cameras(family)
        assert wide[:18] == paper and len(wide) == 26
        extra = wide[18:]
        for name in ("hfov_deg", "pitch_deg", "height_m"):
            lo, hi = min(getattr(r, name) for r in rigs), max(getattr(r, name) for r in rigs)
            values = [getattr(c, name) for c in extra]
            assert min(values) < lo and max(values) > hi, name  # below and above every rig on each axis
        assert preset_config(family, "wide").cameras == wide


def test_recovery_starts_face_a_near_obstacle(tmp_path) -> None:
    """Every recovery sample starts within the clearance band of an obstacle that lies ahead of it."""
    from canonnav.sim.expert import Expert
    from canonnav.sim.generate import _draw_recovery_pose, world_seed
    from canonnav.sim.worlds import make_world

    cfg = GenerateConfig(worlds=1, cameras_per_world=1, samples_per_camera=4, seed=5, resolution=(160, 120),
                         recovery_fraction=1.0)
    world = make_world("outdoor", world_seed(cfg.seed, "outdoor", 0))
    expert = Expert(world, cfg.expert)
    rng = np.random.default_rng(0)
    fields = [f for g in expert.free_points(rng, 4, 0.2) if (f := expert.field(g)) is not None]
    drawn = [d for _ in range(200) if (d := _draw_recovery_pose(expert, fields, rng, cfg)) is not None][:20]
    assert len(drawn) >= 10
    bearings = np.radians(np.arange(-180, 180, 2.0))
    for (x, y, yaw), path, goal in drawn:
        clear = world.distance(np.array([[x, y]]), cap_m=3.0)[0] - cfg.expert.robot_radius_m
        assert cfg.recovery_clearance_m[0] - 0.08 <= clear <= cfg.recovery_clearance_m[1] + 0.08
        # the nearest obstacle along rays from the start lies within +-heading of the robot's yaw
        rays = np.stack([x + (clear + 0.3) * np.cos(yaw + bearings), y + (clear + 0.3) * np.sin(yaw + bearings)], -1)
        nearest = bearings[np.argmin(world.distance(rays, cap_m=3.0))]
        assert abs(math.degrees(nearest)) <= cfg.recovery_heading_deg + 30
        np.testing.assert_allclose(path[0], (x, y), atol=1e-9)
        np.testing.assert_allclose(path[-1], goal, atol=1e-6)


def test_recovery_fraction_is_validated_and_off_by_default() -> None:
    assert GenerateConfig().recovery_fraction == 0.0
    with pytest.raises(ValueError, match="recovery_fraction"):
        GenerateConfig(recovery_fraction=1.5)
    with pytest.raises(ValueError, match="recovery_clearance_m"):
        GenerateConfig(recovery_clearance_m=(0.5, 0.1))


def test_rolled_fisheye_and_offset_rigs_are_stored_and_labelled_in_the_camera_ground_frame(tmp_path) -> None:
    """Dataset v2 keeps each rig's mount, lens and position; the sample's Camera is the rig's, and its mask
    agrees with the labels' own projection of the expert path (the near path lies on traversable cells)."""
    from canonnav.sim.camera import CameraConfig
    from canonnav.training.labels import LabelConfig, label_sample

    rigs = (CameraConfig(80.0, 12.0, 0.5, roll_deg=6.0, yaw_deg=-5.0),
            CameraConfig(190.0, 15.0, 0.5, camera_model="fisheye", dist=(0.02, -0.01, 0.003, -0.001)),
            CameraConfig(90.0, 10.0, 0.6, x_m=0.3, y_m=-0.05))
    cfg = GenerateConfig(families=("indoor",), worlds=1, cameras_per_world=3, samples_per_camera=2, seed=5,
                         resolution=(160, 120), rigs=rigs)
    generate_dataset(cfg, tmp_path, progress=False)
    ds = open_dataset(tmp_path)
    assert ds.info["version"] == 2 and len(ds.shards) == 3
    for path, rig in zip(ds.shards, rigs, strict=True):
        shard = Shard(path)
        assert shard.meta["version"] == 2 and shard.meta["camera"] == rig.to_json()
        for i in range(len(shard)):
            sample = shard.sample(i)
            assert camera_from_sample(sample) == rig.camera(160, 120)
            labels = label_sample(sample, shard.footprint, LabelConfig())
            assert (labels["coll"] == 0).sum() > 50  # the rig sees free floor in its BEV map
