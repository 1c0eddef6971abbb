"""Augmentation consistency (a ground point's pixel and its trajectory point stay matched), resampling, EMA."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

torch = pytest.importorskip("torch")

from canonnav.runtime.camera import Camera  # noqa: E402
from canonnav.runtime.canonicalize import CanonicalCamera, canonicalize  # noqa: E402
from canonnav.runtime.geometry import normalize_by_height, project_canonical  # noqa: E402
from canonnav.training.augment import (  # noqa: E402
    Augmentation,
    augment_points,
    flip_canonical,
    resample_waypoints,
)
from canonnav.training.ema import EMA, ema_decay  # noqa: E402

CANON = CanonicalCamera(168.0, 168.0, 168.0, 128.0, 336, 256)


def _project_source(camera: Camera, point_xy) -> np.ndarray:
    """Pixel of a ground point in the pitched source camera (independent of the canonical code)."""
    p = math.radians(camera.pitch_deg)
    # camera axes in the robot frame: X right = -y, Y down, Z forward (pitched down by p)
    z_axis = np.array([math.cos(p), 0.0, -math.sin(p)])
    y_axis = np.array([-math.sin(p), 0.0, -math.cos(p)])
    x_axis = np.array([0.0, -1.0, 0.0])
    r = np.stack([x_axis, y_axis, z_axis])  # robot -> camera rotation
    t = -r @ np.array([0.0, 0.0, camera.height_m])
    rvec, _ = cv2.Rodrigues(r)
    pts = np.array([[point_xy[0], point_xy[1], 0.0]])
    uv, _ = cv2.projectPoints(pts, rvec, t, camera.K(), camera.dist_array())
    return uv[0, 0]


def _centroid(image: np.ndarray) -> np.ndarray:
    mask = image[..., 0] > 128
    vs, us = np.nonzero(mask)
    return np.array([us.mean(), vs.mean()])


@pytest.mark.parametrize("aug", [Augmentation(0.0, False), Augmentation(12.0, False), Augmentation(-9.0, True),
                                 Augmentation(0.0, True)])
def test_pixel_and_trajectory_point_stay_matched(aug):
    camera = Camera(420.0, 420.0, 320.0, 240.0, pitch_deg=14.0, height_m=0.55, image_size=(640, 480))
    point = np.array([2.4, 0.5])
    src = np.zeros((480, 640, 3), np.uint8)
    u, v = _project_source(camera, point)
    cv2.circle(src, (int(round(u * 8)), int(round(v * 8))), 5 * 8, (255, 255, 255), -1, cv2.LINE_AA, shift=3)
    canon, _ = canonicalize(src, camera, CANON, yaw_deg=aug.yaw_deg)
    if aug.flip:
        canon = flip_canonical(canon, CANON)
    expected, ok = project_canonical(normalize_by_height(augment_points(point, aug), camera.height_m), CANON)
    assert ok
    assert np.allclose(_centroid(canon), expected, atol=1.0)


def test_flip_is_the_mirror_of_eq5():
    img = np.zeros((256, 336), np.uint8)
    img[:, 100] = 255
    flipped = flip_canonical(img, CANON)
    assert np.nonzero(flipped[0])[0].tolist() == [236]  # 2 * 168 - 100
    assert flipped[:, 0].max() == 0  # column 0 would come from u = 336, outside


def test_resample_waypoints_by_arc_length():
    path = np.array([[1.0, 0.0], [1.0, 0.0], [2.0, 0.0], [2.0, 1.0]])  # origin prepended, repeated point
    wp = resample_waypoints(path, num=6, spacing=0.5)
    assert np.allclose(wp, [[0.5, 0], [1.0, 0], [1.5, 0], [2.0, 0], [2.0, 0.5], [2.0, 1.0]])
    assert np.allclose(resample_waypoints(path, num=8, spacing=0.5)[-2:], [[2.0, 1.0], [2.0, 1.0]])  # padded
    with pytest.raises(ValueError, match="trajectory"):
        resample_waypoints(np.array([[np.nan, 0.0]]), 4, 0.5)


def test_ema_decay_warmup_and_tracking():
    assert ema_decay(0) == 0.0
    assert ema_decay(10) == pytest.approx(1 - 11 ** -0.75)
    assert ema_decay(10**9) == 0.9999
    model = torch.nn.Linear(2, 1)
    ema = EMA(model)
    with torch.no_grad():
        model.weight.fill_(1.0)
    ema.update(model)  # decay 0: copies
    assert torch.equal(ema.model.weight, model.weight)
    with torch.no_grad():
        model.weight.fill_(3.0)
    d = ema.update(model)
    assert torch.allclose(ema.model.weight, torch.full_like(model.weight, d * 1.0 + (1 - d) * 3.0))
    assert not ema.model.weight.requires_grad


def test_crop_top_is_a_smaller_sensor_behind_the_same_lens():
    from canonnav.training.augment import crop_top, top_edge_deg

    K = np.array([[200.0, 0.0, 160.0], [0.0, 200.0, 120.0], [0.0, 0.0, 1.0]])
    image = np.random.default_rng(0).integers(0, 255, (240, 320, 3), dtype=np.uint8)
    # hand-worked: pitch 10 deg, top edge 2 deg -> c = round(120 - 200 tan 12 deg) = round(77.49) = 77
    cut, K2 = crop_top(image, K, 10.0, 2.0)
    assert cut.shape == (163, 320, 3) and np.array_equal(cut, image[77:]) and K2[1, 2] == 43.0
    assert K2[0, 2] == 160.0 and K2[0, 0] == K2[1, 1] == 200.0 and K[1, 2] == 120.0  # input untouched
    assert top_edge_deg(K, 10.0) == pytest.approx(math.degrees(math.atan(0.6)) - 10.0)
    assert abs(top_edge_deg(K2, 10.0) - 2.0) < math.degrees(math.atan(0.5 / 200))  # within half a row
    # every remaining pixel keeps its ray (OpenCV's projection, with distortion): v moves by c, u stays
    pts = np.random.default_rng(1).uniform([-2, -1, 1], [2, 0.5, 8], (40, 3))
    dist = np.array([0.05, -0.02, 0.001, 0.002, 0.0])
    uv1, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K, dist)
    uv2, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K2, dist)
    np.testing.assert_allclose(uv2[:, 0] - uv1[:, 0], [[0.0, -77.0]] * 40, atol=1e-9)
    # already below the asked edge: nothing cut; never so many rows that the runtime refuses the camera
    # (|cy - c - (239 - c) / 2| <= 0.25 (240 - c) <=> c <= 80.67: 80 rows, not the 174 that -25 deg asks for)
    same, K3 = crop_top(image, K, 10.0, 40.0)
    assert same.shape == image.shape and K3[1, 2] == 120.0
    most, K4 = crop_top(image, K, 10.0, -25.0)
    assert most.shape[0] == 160 and K4[1, 2] == 40.0
    Camera(200.0, 200.0, 160.0, 40.0, pitch_deg=10.0, height_m=0.5, image_size=(320, 160))  # accepted
    with pytest.raises(ValueError, match="top_deg"):
        crop_top(image, K, 10.0, 85.0)


def test_crop_draw_leaves_the_yaw_and_flip_sequence_of_runs_without_it():
    for seed in range(5):
        plain = Augmentation.draw(np.random.default_rng(seed), 15.0, 0.5)
        crop = Augmentation.draw(np.random.default_rng(seed), 15.0, 0.5, crop_probability=1.0)
        assert plain.top_crop is None and (crop.yaw_deg, crop.flip) == (plain.yaw_deg, plain.flip)
        assert 0.0 <= crop.top_crop <= 1.0
    assert Augmentation.draw(np.random.default_rng(0), 15.0, 0.5, crop_probability=1e-12).top_crop is None


def test_cropped_training_items_fill_the_canonical_view_only_up_to_the_drawn_edge(labelled):
    from canonnav.dataset import Shard
    from canonnav.export.config import get_config
    from canonnav.training.augment import crop_top, top_edge_deg
    from canonnav.training.data import DataConfig, TrainingDataset

    cfg = get_config("tiny")
    plain = TrainingDataset(labelled, cfg, DataConfig(max_yaw_deg=0.0, flip_probability=0.0))
    cropped = TrainingDataset(labelled, cfg, DataConfig(max_yaw_deg=0.0, flip_probability=0.0,
                                                        crop_top_probability=1.0, crop_top_min_deg=-5.0))
    col = int(cropped.canonical.cx)
    for k in (0, len(cropped) - 1):  # the two platforms: 80 deg / 12 deg and 90 deg / 5 deg
        sample = Shard(cropped.items[k][0]).sample(cropped.items[k][1])
        own = top_edge_deg(sample.K, sample.pitch_deg)
        u = cropped._augmentation(k).top_crop
        asked = -5.0 + u * (own - -5.0)
        edge = top_edge_deg(crop_top(sample.image, sample.K, sample.pitch_deg, asked)[1], sample.pitch_deg)
        assert asked - 0.5 <= edge < own  # the asked edge, or as low as the principal-point limit allows
        a, b = plain[k], cropped[k]
        top_plain = int(np.argmax(a["valid"].numpy()[:, col]))
        top_cut = int(np.argmax(b["valid"].numpy()[:, col]))
        expect = cropped.canonical.cy - cropped.canonical.fy * math.tan(math.radians(edge))
        assert abs(top_cut - expect) <= 1.5, (k, top_cut, expect)
        assert abs(top_plain - (cropped.canonical.cy - cropped.canonical.fy * math.tan(math.radians(own)))) <= 1.5
        # the crop changes the image only: the targets are those of the uncropped sample
        for key in ("waypoints", "goal", "sor_target", "scale"):
            assert torch.equal(a[key], b[key]), key
    with pytest.raises(ValueError, match="crop_top_probability"):
        DataConfig(crop_top_probability=1.5)


def test_train_cli_takes_the_crop_and_names_a_bad_value(labelled, tmp_path, capsys):
    import json

    from canonnav.training.cli import main as train_main

    run = tmp_path / "run"
    args = ["--data", str(labelled), "--out", str(run), "--config", "tiny", "--epochs", "1", "--batch-size", "6",
            "--max-steps", "1", "--crop-top", "0.5", "--crop-top-min-deg", "2"]
    assert train_main(args) == 0
    data = json.loads((run / "config.json").read_text())["train"]["data"]
    assert data["crop_top_probability"] == 0.5 and data["crop_top_min_deg"] == 2.0
    assert train_main([*args[:-4], "--crop-top", "1.5", "--out", str(tmp_path / "bad")]) == 2
    assert "crop_top_probability must be in [0, 1], got 1.5" in capsys.readouterr().err
