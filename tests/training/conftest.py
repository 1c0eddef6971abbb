"""A tiny synthetic dataset with known geometry: flat textured ground, a box obstacle ahead, two platforms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from canonnav.dataset import Footprint, Sample, write_index, write_shard
from canonnav.runtime.camera import Camera


def _ground_hits(camera: Camera, w: int, h: int) -> tuple[np.ndarray, np.ndarray]:
    """Robot-frame ground point (H, W, 2) of every pixel ray (NaN above the horizon)."""
    u, v = np.meshgrid(np.arange(w) + 0.0, np.arange(h) + 0.0)
    rays = np.stack([(u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy, np.ones_like(u)], -1)
    p = math.radians(camera.pitch_deg)
    # camera axes in the robot frame (x fwd, y left, z up): X = -y, Y = down pitched, Z = forward pitched
    x_axis = np.array([0.0, -1.0, 0.0])
    y_axis = np.array([-math.sin(p), 0.0, -math.cos(p)])
    z_axis = np.array([math.cos(p), 0.0, -math.sin(p)])
    d = rays[..., :1] * x_axis + rays[..., 1:2] * y_axis + rays[..., 2:] * z_axis
    with np.errstate(divide="ignore", invalid="ignore"):
        t = camera.height_m / -d[..., 2]
    t = np.where(t > 0, t, np.nan)
    return np.stack([t * d[..., 0], t * d[..., 1]], -1), t


def make_sample(rng: np.random.Generator, camera: Camera, w: int, h: int, box_y: float) -> Sample:
    ground, t = _ground_hits(camera, w, h)
    x, y = ground[..., 0], ground[..., 1]
    in_box = (x > 3.0) & (x < 4.0) & (np.abs(y - box_y) < 0.6)
    sky = np.isnan(t)
    tex = (np.floor(np.nan_to_num(x) * 2) + np.floor(np.nan_to_num(y) * 2)) % 2
    image = np.zeros((h, w, 3), np.uint8)
    image[...] = (90 + 40 * tex[..., None] * np.array([1, 1, 0.6])).astype(np.uint8)
    image[in_box] = (200, 60, 40)
    image[sky] = (150, 190, 230)
    image = np.clip(image + rng.integers(0, 8, image.shape), 0, 255).astype(np.uint8)
    side = -1.0 if box_y > 0 else 1.0  # go around the box on the free side
    s = np.linspace(0, 1, 40)[1:]
    traj = np.stack([6.0 * s, side * 1.2 * np.sin(np.pi * s)], -1)
    return Sample(image=image, mask=~(in_box | sky), K=camera.K(), pitch_deg=camera.pitch_deg,
                  height_m=camera.height_m, trajectory=traj, goal=np.array([6.0, 0.0]))


@pytest.fixture(scope="session")
def synthetic_dataset(tmp_path_factory):
    """Two shards (two platforms / cameras), 6 samples each; labels NOT computed."""
    root = tmp_path_factory.mktemp("dataset")
    rng = np.random.default_rng(0)
    platforms = [(Camera.from_hfov(160, 120, 80.0, 12.0, 0.55), 0.25),
                 (Camera.from_hfov(160, 120, 90.0, 5.0, 0.4), 0.2)]
    for k, (camera, radius) in enumerate(platforms):
        samples = [make_sample(rng, camera, 160, 120, box_y=rng.uniform(-0.4, 0.4)) for _ in range(6)]
        write_shard(root / "shards" / f"platform{k}.npz", samples, Footprint("disc", radius_m=radius),
                    platform=f"synthetic-{k}", episode=k)
    write_index(root, description="synthetic test set")
    return root


@pytest.fixture(scope="session")
def labelled(synthetic_dataset, tmp_path_factory):
    """``synthetic_dataset`` with its pseudo-labels (a copy; read only)."""
    import shutil

    from canonnav.training.labels_cli import main as labels_main

    root = tmp_path_factory.mktemp("labelled") / "data"
    shutil.copytree(synthetic_dataset, root)
    assert labels_main([str(root)]) == 0
    return root
