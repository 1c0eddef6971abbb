"""The dataset validator reports every planted problem, with its path and sample index, in one run."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from canonnav.dataset import Footprint, Sample, Shard, write_index, write_shard
from canonnav.training.validate import Problem, validate_dataset
from canonnav.training.validate import main as validate_main

DISC = Footprint("disc", radius_m=0.25)


def good_sample(width: int = 32, height: int = 24) -> Sample:
    k = np.array([[25.0, 0, width / 2], [0, 25.0, height / 2], [0, 0, 1]])
    traj = np.stack([np.linspace(0, 2, 9), np.zeros(9)], -1)
    return Sample(image=np.full((height, width, 3), 100, np.uint8), mask=np.ones((height, width), bool), K=k,
                  pitch_deg=10.0, height_m=0.5, trajectory=traj, goal=np.array([2.0, 0.0]))


def rewrite(path: Path, **changes) -> None:
    """Replace some arrays of a written shard (to plant problems write_shard would not produce)."""
    arrays = dict(np.load(path))
    arrays.update(changes)
    np.savez(path, **arrays)


def truncate_image(path: Path, i: int) -> None:
    """Cut sample i's PNG bytes in half (offsets kept consistent)."""
    a = dict(np.load(path))
    off = a["image_offsets"]
    chunks = [a["image_bytes"][off[k]: off[k + 1]] for k in range(len(off) - 1)]
    chunks[i] = chunks[i][: len(chunks[i]) // 2]
    rewrite(path, image_bytes=np.concatenate(chunks),
            image_offsets=np.cumsum([0] + [len(c) for c in chunks]).astype(np.int64))


@pytest.fixture
def planted(tmp_path) -> Path:
    shards = tmp_path / "shards"
    write_shard(shards / "a_good.npz", [good_sample(), good_sample()], DISC)
    bad = [good_sample() for _ in range(5)]
    bad[0].goal = np.array([np.nan, 1.0])
    bad[2].mask = np.ones((20, 32), bool)  # mask 32x20, image 32x24
    path = write_shard(shards / "b_bad.npz", bad, DISC)
    truncate_image(path, 1)
    a = dict(np.load(path))
    k, pitch, traj_len = a["K"].copy(), a["pitch_deg"].copy(), a["traj_len"].copy()
    k[3, 0, 0] = np.inf
    pitch[3] = 85.0
    traj_len[4] = 50
    rewrite(path, K=k, pitch_deg=pitch, traj_len=traj_len)
    camera = write_shard(shards / "c_camera.npz", [good_sample(), good_sample()], DISC)
    a = dict(np.load(camera))
    k, height = a["K"].copy(), a["height_m"].copy()
    k[0, 1, 1] = -5.0
    height[1] = 0.0
    meta = json.loads(str(a["meta"]))
    meta["footprint"] = {"kind": "disc", "radius_m": -1}
    rewrite(camera, K=k, height_m=height, meta=np.array(json.dumps(meta)))
    write_shard(shards / "d_missing.npz", [good_sample()], DISC)
    write_index(tmp_path)
    (shards / "d_missing.npz").unlink()
    return tmp_path


def by_place(problems: list[Problem]) -> dict[tuple[str, int | None], list[str]]:
    out: dict[tuple[str, int | None], list[str]] = {}
    for p in problems:
        out.setdefault((p.path.name, p.index), []).append(p.message)
    return out


def test_every_planted_problem_is_reported_with_its_place(planted):
    found = by_place(validate_dataset(planted))
    assert ("a_good.npz", 0) not in found and ("a_good.npz", 1) not in found
    assert any("goal" in m for m in found[("b_bad.npz", 0)])
    assert any("image does not decode" in m for m in found[("b_bad.npz", 1)])
    assert any("mask is 32x20 but the image is 32x24" in m for m in found[("b_bad.npz", 2)])
    assert any("non-finite" in m for m in found[("b_bad.npz", 3)])
    assert any("pitch" in m for m in found[("b_bad.npz", 3)])  # both problems of one sample
    assert any("traj_len 50" in m for m in found[("b_bad.npz", 4)])
    assert found[("d_missing.npz", None)] == ["shard file is missing"]
    assert any("footprint" in m for m in found[("c_camera.npz", None)])
    all_paths = {p.path for p in validate_dataset(planted)}
    assert planted / "shards" / "b_bad.npz" in all_paths


def test_camera_problems_once_the_header_is_fixed(planted):
    path = planted / "shards" / "c_camera.npz"
    meta = json.loads(str(np.load(path)["meta"]))
    meta["footprint"] = DISC.to_json()
    rewrite(path, meta=np.array(json.dumps(meta)))
    found = by_place(validate_dataset(planted))
    assert any("focal lengths must be > 0" in m for m in found[("c_camera.npz", 0)])
    assert any("height_m" in m for m in found[("c_camera.npz", 1)])


def test_the_planted_image_really_breaks_loading(planted):
    with pytest.raises(ValueError, match="does not decode"):
        Shard(planted / "shards" / "b_bad.npz").sample(1)


def test_cli_prints_one_line_per_problem(planted, capsys):
    assert validate_main([str(planted)]) == 1
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == len(validate_dataset(planted))
    assert any(line.startswith(str(planted / "shards" / "b_bad.npz") + "[1]: ") for line in lines)


def test_clean_dataset_and_missing_index(tmp_path, capsys):
    write_shard(tmp_path / "shards" / "ok.npz", [good_sample()], DISC)
    write_index(tmp_path)
    assert validate_dataset(tmp_path) == [] and validate_main([str(tmp_path)]) == 0
    problems = validate_dataset(tmp_path / "nowhere")
    assert len(problems) == 1 and problems[0].path.name == "dataset.json"
    (tmp_path / "shards" / "ok.npz").write_bytes(b"not a zip")
    assert "unreadable" in validate_dataset(tmp_path)[0].message


def test_a_skewed_K_is_reported_and_refused_where_samples_become_cameras(tmp_path):
    """Training reads cameras through ``camera_from_sample`` (Camera.from_matrix), which refuses a skew
    instead of dropping it; validate reports the same sample first."""
    from canonnav.dataset import camera_from_sample
    from canonnav.runtime.errors import InputError

    skewed = good_sample()
    skewed.K = skewed.K.copy()
    skewed.K[0, 1] = 0.5
    write_shard(tmp_path / "shards" / "skew.npz", [good_sample(), skewed], DISC)
    write_index(tmp_path)
    found = by_place(validate_dataset(tmp_path))
    assert list(found) == [("skew.npz", 1)] and "no skew" in found[("skew.npz", 1)][0]
    shard = Shard(tmp_path / "shards" / "skew.npz")
    assert camera_from_sample(shard.sample(0)).image_size == (32, 24)
    with pytest.raises(InputError, match="no skew") as info:
        camera_from_sample(shard.sample(1))
    assert info.value.field == "K"
