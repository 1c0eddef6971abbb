"""Dataset format v2 round trip: images, masks, cameras (mount, lens model), NaN-padded trajectories, footprints,
versions; v1 shards still read."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from canonnav.dataset import (
    FORMAT_NAME,
    FORMAT_VERSION,
    Footprint,
    Sample,
    Shard,
    camera_from_sample,
    open_dataset,
    write_index,
    write_shard,
)


def make_sample(rng: np.random.Generator, width: int, height: int, n: int, dist=()) -> Sample:
    k = np.array([[0.8 * width, 0, width / 2], [0, 0.8 * width, height / 2], [0, 0, 1]], float)
    traj = np.cumsum(rng.uniform(0.0, 0.2, (n, 2)), axis=0).astype(np.float32).astype(np.float64)
    image = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
    return Sample(image=image, mask=rng.random((height, width)) > 0.4, K=k, pitch_deg=float(rng.uniform(0, 30)),
                  height_m=float(rng.uniform(0.3, 1.5)), trajectory=traj,
                  goal=np.array([3.5, -1.25]), dist=np.asarray(dist, float))


@pytest.fixture
def samples() -> list[Sample]:
    rng = np.random.default_rng(0)
    return [make_sample(rng, 32, 24, 7), make_sample(rng, 40, 30, 3, dist=(-0.1, 0.01, 0.0, 0.0, 0.001)),
            make_sample(rng, 32, 24, 12)]


BOX = ((-0.2, -0.3), (0.5, -0.3), (0.5, 0.3), (-0.2, 0.3))


@pytest.mark.parametrize("footprint", [Footprint("disc", radius_m=0.35), Footprint("polygon", points=BOX)])
def test_round_trip_is_exact(tmp_path, samples, footprint):
    path = write_shard(tmp_path / "shards" / "ep0.npz", samples, footprint, platform="go2", episode=7)
    shard = Shard(path)
    assert len(shard) == 3 and shard.footprint == footprint
    assert shard.meta["platform"] == "go2" and shard.meta["episode"] == 7
    assert (shard.meta["format"], shard.meta["version"]) == (FORMAT_NAME, FORMAT_VERSION)
    for i, want in enumerate(samples):
        got = shard.sample(i)
        np.testing.assert_array_equal(got.image, want.image)
        np.testing.assert_array_equal(got.mask, want.mask)
        np.testing.assert_array_equal(got.K, want.K)
        np.testing.assert_array_equal(got.trajectory, want.trajectory)
        np.testing.assert_array_equal(got.goal, want.goal)
        np.testing.assert_array_equal(got.dist, want.dist)
        assert (got.pitch_deg, got.height_m) == (want.pitch_deg, want.height_m)
        assert got.image.dtype == np.uint8 and got.mask.dtype == bool
    raw = np.load(path)
    assert raw["traj"].shape == (3, 12, 2)
    assert np.all(np.isnan(raw["traj"][0, 7:])) and np.all(np.isnan(raw["traj"][1, 3:]))
    assert raw["image_size"].tolist() == [[32, 24], [40, 30], [32, 24]] and raw["dist"].shape == (3, 5)
    assert not any(raw[k].dtype == object for k in raw.files)


def test_index_lists_shards_sorted(tmp_path, samples):
    for name in ("b", "a"):
        write_shard(tmp_path / "shards" / f"{name}.npz", samples[:1], Footprint("disc", radius_m=0.2))
    write_index(tmp_path, "two episodes", source="test")
    index = open_dataset(tmp_path)
    assert [p.name for p in index.shards] == ["a.npz", "b.npz"] and index.info["source"] == "test"
    assert index.label_path(index.shards[0]) == tmp_path / "labels" / "a.npz"


@pytest.mark.parametrize("kwargs", [dict(kind="disc", radius_m=0.0), dict(kind="disc", radius_m=-1.0),
                                    dict(kind="disc", radius_m=float("nan")), dict(kind="disc"),
                                    dict(kind="polygon", points=((0, 0), (1, 0))),
                                    dict(kind="polygon", points=((0, 0), (1, 0), (1, float("nan")))),
                                    dict(kind="square", radius_m=1.0)])
def test_bad_footprints_are_rejected(kwargs):
    with pytest.raises(ValueError, match="footprint"):
        Footprint(**kwargs)


def test_footprint_cells():
    disc, cells = Footprint("disc", radius_m=0.35).cell_mask(0.1)
    assert len(disc) == 37 and np.all((cells**2).sum(1) <= 12)  # i^2 + j^2 <= 12.25
    square, cells = Footprint("polygon", points=((-0.2, -0.2), (0.2, -0.2), (0.2, 0.2), (-0.2, 0.2))).cell_mask(0.1)
    assert len(square) == 25 and np.abs(cells).max() == 2


def test_disc_cells_on_the_boundary_are_inside():
    disc, _ = Footprint("disc", radius_m=0.3).cell_mask(0.1)
    assert len(disc) == 29  # i^2 + j^2 <= 9, boundary included like the polygon's


def test_wrong_versions_and_missing_arrays_are_rejected(tmp_path, samples):
    path = write_shard(tmp_path / "shards" / "ep0.npz", samples[:1], Footprint("disc", radius_m=0.2))
    arrays = dict(np.load(path))
    meta = json.loads(str(arrays["meta"]))
    np.savez(tmp_path / "v3.npz", **{**arrays, "meta": np.array(json.dumps({**meta, "version": 3}))})
    with pytest.raises(ValueError, match="v3"):
        Shard(tmp_path / "v3.npz")
    np.savez(tmp_path / "v2_partial.npz", **{k: v for k, v in arrays.items() if k != "camera_xy"})
    with pytest.raises(ValueError, match="camera_xy"):
        Shard(tmp_path / "v2_partial.npz")
    for bad in (np.array([7], np.uint8), np.array([-1], np.int64), np.array([0.9])):
        np.savez(tmp_path / "v2_code.npz", **{**arrays, "camera_model": bad})
        with pytest.raises(ValueError, match="camera_model"):
            Shard(tmp_path / "v2_code.npz")
    np.savez(tmp_path / "vtrue.npz", **{**arrays, "meta": np.array(json.dumps({**meta, "version": True}))})
    with pytest.raises(ValueError, match="vTrue"):
        Shard(tmp_path / "vtrue.npz")
    with pytest.raises(ValueError, match="camera_model must be one of"):
        write_shard(tmp_path / "bad.npz", [dataclasses.replace(samples[0], camera_model="kb")],
                    Footprint("disc", radius_m=0.2))
    np.savez(tmp_path / "partial.npz", **{k: v for k, v in arrays.items() if k != "goal"})
    with pytest.raises(ValueError, match="goal"):
        Shard(tmp_path / "partial.npz")
    with pytest.raises(ValueError):
        write_shard(tmp_path / "empty.npz", [], Footprint("disc", radius_m=0.2))
    with pytest.raises(FileNotFoundError):
        open_dataset(tmp_path / "nowhere")
    write_index(tmp_path)
    (tmp_path / "dataset.json").write_text(json.dumps({"format": FORMAT_NAME, "version": 3, "shards": []}))
    with pytest.raises(ValueError, match="v3"):
        open_dataset(tmp_path)


def test_a_v1_shard_reads_as_a_level_forward_pinhole_at_the_origin(tmp_path, samples):
    """A shard written before v2 (no mount or lens arrays, version 1) still reads, with the Camera defaults."""
    path = write_shard(tmp_path / "shards" / "ep0.npz", samples, Footprint("disc", radius_m=0.2))
    arrays = dict(np.load(path))
    meta = json.loads(str(arrays.pop("meta")))
    v1 = {k: v for k, v in arrays.items() if k not in Shard.V2_ARRAYS}
    np.savez(tmp_path / "v1.npz", meta=np.array(json.dumps({**meta, "version": 1})), **v1)
    old, new = Shard(tmp_path / "v1.npz"), Shard(path)
    for i in range(len(samples)):
        a, b = old.sample(i), new.sample(i)
        assert (a.roll_deg, a.yaw_deg, a.camera_xy, a.camera_model) == (0.0, 0.0, (0.0, 0.0), "pinhole")
        assert camera_from_sample(a) == camera_from_sample(b)
        np.testing.assert_array_equal(a.trajectory, b.trajectory)
    (tmp_path / "dataset.json").write_text(json.dumps({"format": FORMAT_NAME, "version": 1,
                                                       "shards": ["v1.npz"]}))
    assert open_dataset(tmp_path).shards == [tmp_path / "v1.npz"]


def test_mount_and_fisheye_fields_round_trip_and_move_into_the_camera_ground_frame(tmp_path, samples):
    base = samples[0]
    fish = dataclasses.replace(base, dist=np.zeros(4), roll_deg=7.5, yaw_deg=-4.0, camera_xy=(0.3, -0.1),
                               camera_model="fisheye")
    pin = dataclasses.replace(base, dist=np.array([-0.05, 0.01, 0.0, 0.0, 0.0]), camera_xy=(0.2, 0.0))
    shard = Shard(write_shard(tmp_path / "shards" / "m.npz", [fish, pin], Footprint("disc", radius_m=0.2)))
    a, b = shard.sample(0), shard.sample(1)
    cam = camera_from_sample(a)
    assert (cam.camera_model, cam.dist, cam.roll_deg, cam.yaw_deg, cam.x_m, cam.y_m) == (
        "fisheye", (0.0, 0.0, 0.0, 0.0), 7.5, -4.0, 0.3, -0.1)  # an ideal equidistant lens keeps its zeros
    assert camera_from_sample(b).camera_model == "pinhole" and camera_from_sample(b).dist == (-0.05, 0.01, 0, 0, 0)
    np.testing.assert_allclose(a.to_camera_ground(a.trajectory), base.trajectory - [0.3, -0.1], rtol=1e-6)
    np.testing.assert_allclose(a.to_camera_ground(a.goal), base.goal - [0.3, -0.1], rtol=1e-6)


def test_camera_from_sample_reads_every_field_after_a_round_trip(tmp_path, samples):
    path = write_shard(tmp_path / "shards" / "cams.npz", samples, Footprint("disc", radius_m=0.3))
    shard = Shard(path)
    for i, original in enumerate(samples):
        cam = camera_from_sample(shard.sample(i))
        np.testing.assert_array_equal(cam.K(), original.K)
        assert (cam.pitch_deg, cam.height_m) == (original.pitch_deg, original.height_m)
        assert cam.image_size == (original.image.shape[1], original.image.shape[0])
        assert cam.dist == (tuple(original.dist) if len(original.dist) else None)
