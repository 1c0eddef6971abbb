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
