"""Pseudo-labels on scenes whose geometry is known by construction (Supplementary S1.2), the labels file and CLI.

The traversability masks are built by the inverse computation: each pixel's ray is intersected with the
ground plane (the pitch rotation written out here, not taken from the runtime), and the pixel is marked
non-traversable when its ground point lies inside the obstacle square x in [4, 5], y in [-0.5, 0.5].
"""

from __future__ import annotations

import math
import os
import time

import cv2
import numpy as np
import pytest

from canonnav.dataset import Footprint, Sample, open_dataset, write_index, write_shard
from canonnav.runtime.camera import Camera
from canonnav.training.bev_labels import Extent, bev_collision_map, crop, signed_distance
from canonnav.training.labels import LabelConfig, label_sample, labels_are_current, load_labels
from canonnav.training.labels_cli import main as labels_main
from canonnav.training.picture import draw_labels
from canonnav.training.picture import main as picture_main
from canonnav.training.sor_labels import (
    SOR_COLLISION,
    SOR_END,
    SOR_OUT_OF_VIEW,
    blind_poses,
    footprint_fraction,
    in_blind_region,
    near_field_radius,
    resample_path,
    sor_target,
)

W, H, F, PITCH, HEIGHT = 640, 480, 400.0, 15.0, 0.6
CFG = LabelConfig()
FULL = CFG.full_extent
DISC = Footprint("disc", radius_m=0.3)


def make_camera(width: int = W, height: int = H, f: float = F, pitch: float = PITCH, dist=None) -> Camera:
    return Camera(fx=f, fy=f, cx=(width - 1) / 2, cy=(height - 1) / 2, pitch_deg=pitch, height_m=HEIGHT,
                  dist=dist, image_size=(width, height))


def pixel_ground(camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """Ground point (H, W, 2) of every pixel's ray (NaN above the horizon) and whether it hits (H, W)."""
    width, height = camera.image_size
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    pix = np.stack([u, v], -1).reshape(-1, 1, 2)
    xn, yn = cv2.undistortPoints(pix, camera.K(), camera.dist_array()).reshape(height, width, 2).transpose(2, 0, 1)
    p = math.radians(camera.pitch_deg)
    down = math.cos(p) * yn + math.sin(p)  # level-frame Y (down) of the ray (xn, yn, 1)
    fwd = -math.sin(p) * yn + math.cos(p)  # level-frame Z (forward)
    hit = down > 1e-9
    t = np.where(hit, camera.height_m / np.where(hit, down, 1.0), np.nan)
    return np.stack([t * fwd, -t * xn], -1), hit


def obstacle_mask(camera: Camera) -> np.ndarray:
    """(H, W) bool, False exactly on the pixels whose ground point is inside the obstacle square."""
    xy, hit = pixel_ground(camera)
    with np.errstate(invalid="ignore"):
        inside = hit & (xy[..., 0] >= 4) & (xy[..., 0] <= 5) & (np.abs(xy[..., 1]) <= 0.5)
    return ~inside


def cell(coll: np.ndarray, extent: Extent, x: float, y: float):
    i, j, on = extent.cell_of(np.array([x, y]))
    assert on
    return coll[i, j]


def sample_for(camera: Camera, mask: np.ndarray, traj: np.ndarray) -> Sample:
    width, height = camera.image_size
    return Sample(image=np.full((height, width, 3), 90, np.uint8), mask=mask, K=camera.K(),
                  pitch_deg=camera.pitch_deg, height_m=camera.height_m, trajectory=np.asarray(traj, float),
                  goal=np.asarray(traj[-1], float), dist=np.asarray(camera.dist or (), float))


def polyline(*corners: tuple[float, float], step: float = 0.05) -> np.ndarray:
    """Dense (M, 2) polyline through the corners."""
    pts = [np.asarray(corners[0], float)]
    for a, b in zip(corners[:-1], corners[1:]):
        n = max(1, int(math.ceil(math.dist(a, b) / step)))
        pts += [np.asarray(a) + (np.asarray(b) - np.asarray(a)) * t for t in np.arange(1, n + 1) / n]
    return np.stack(pts)


@pytest.fixture(scope="module")
def scene():
    camera = make_camera()
    mask = obstacle_mask(camera)
    return camera, mask, bev_collision_map(mask, camera, FULL)


# --- collision map ---------------------------------------------------------------------------------------


def test_obstacle_cells_occupied_and_surroundings_free(scene):
    _, _, coll = scene
    xy = FULL.cell_centres()
    x, y = xy[..., 0], xy[..., 1]
    inner = (x > 4.1) & (x < 4.9) & (np.abs(y) < 0.4)
    assert inner.sum() == 8 * 8 and np.all(coll[inner] == 1)
    # every occupied cell lies within one cell of the square
    occ = coll == 1
    assert np.all((x[occ] > 3.9) & (x[occ] < 5.1) & (np.abs(y[occ]) < 0.6))
    ring = (np.abs(y) < 1.0) & (x > 1.3) & (x < 8) & ~((x > 3.8) & (x < 5.2) & (np.abs(y) < 0.7))
    assert np.all(coll[ring] == 0)


def test_unknown_outside_image_and_blind_region(scene):
    camera, _, coll = scene
    # near-field blind region: the bottom image edge (v = H - 0.5) meets the ground here
    vfov_low = math.atan((H - 0.5 - camera.cy) / F)
    x_blind = HEIGHT / math.tan(math.radians(PITCH) + vfov_low)
    assert 0.5 < x_blind < 0.7
    assert cell(coll, FULL, x_blind - 0.06, 0.05) == -1 and cell(coll, FULL, 0.05, 0.05) == -1
    assert cell(coll, FULL, x_blind + 0.06, 0.05) == 0
    assert cell(coll, FULL, 5.05, 6.05) == -1  # beyond the right/left image edges
    assert cell(coll, FULL, 5.05, -6.05) == -1
    assert cell(coll, FULL, 31.95, 25.05) == -1
    assert cell(coll, FULL, 31.95, 0.05) == 0  # the ground up to the far edge of the map is seen


def test_cell_looks_up_its_nearest_pixel():
    """Cells whose centres project (pinhole written out here) to a pixel fraction in (0.6, 0.9) see the pixel
    rounded up, not the one below it."""
    camera = make_camera()
    xy = FULL.cell_centres()
    x, y = xy[..., 0], xy[..., 1]
    c, s = math.cos(math.radians(PITCH)), math.sin(math.radians(PITCH))
    z = s * HEIGHT + c * x
    u, v = camera.cx - F * y / z, camera.cy + F * (c * HEIGHT - s * x) / z
    pick = (x > 1) & (x < 10) & (np.abs(u - camera.cx) < 250) & (v < H - 2)
    pick &= (u % 1 > 0.6) & (u % 1 < 0.9) & (v % 1 > 0.6) & (v % 1 < 0.9)
    assert pick.sum() > 100
    mask = np.ones((H, W), bool)
    mask[np.round(v[pick]).astype(int), np.round(u[pick]).astype(int)] = False
    assert np.all(bev_collision_map(mask, camera, FULL)[pick] == 1)


def test_behind_camera_is_unknown():
    """Pitched up 70 deg the ground is never in view, but OpenCV-style projection without the sign test
    would put ground points behind the camera into the image."""
    camera = make_camera(pitch=-70.0)
    coll = bev_collision_map(np.zeros((H, W), bool), camera, FULL)  # nothing traversable
    assert np.all(coll == -1)
    xy = np.array([[0.05, 0.05], [0.05, -0.25]])
    p = math.radians(-70.0)
    z = math.sin(p) * HEIGHT + math.cos(p) * xy[:, 0]
    y_cam = math.cos(p) * HEIGHT - math.sin(p) * xy[:, 0]
    u_naive, v_naive = camera.cx - F * xy[:, 1] / z, camera.cy + F * y_cam / z
    assert np.all(z < 0) and np.all((v_naive >= 0) & (v_naive < H)) and np.all((u_naive >= 0) & (u_naive < W))


def test_distortion_fold_back_is_unknown():
    """k1 = -0.1 folds rays about 73 deg off-axis back into the image; those cells must stay unknown."""
    dist = (-0.1, 0.0, 0.0, 0.0)
    camera = make_camera(dist=dist)
    coll = bev_collision_map(np.zeros((H, W), bool), camera, FULL)
    target = np.array([[2.05, -6.85]])
    c, s = math.cos(math.radians(PITCH)), math.sin(math.radians(PITCH))
    x, y = target[0]
    point = np.array([[-y, c * HEIGHT - s * x, s * HEIGHT + c * x]])  # camera X right, Y down, Z forward
    uv, _ = cv2.projectPoints(point, np.zeros(3), np.zeros(3), camera.K(), np.array(dist))
    u, v = uv.ravel()
    assert 0 <= u < W and 0 <= v < H, "the naive distorted projection lands in the image"
    assert cell(coll, FULL, *target[0]) == -1
    assert cell(coll, FULL, 3.05, 0.05) == 1  # the centre of the view is still seen
    mask = obstacle_mask(camera)
    coll = bev_collision_map(mask, camera, FULL)
    assert cell(coll, FULL, 4.55, 0.05) == 1 and cell(coll, FULL, 3.05, 0.05) == 0


def test_collision_map_is_fast(scene):
    camera, mask, _ = scene
    other = make_camera(f=F + 1.0)  # a camera the lookup cache has not seen
    start = time.perf_counter()
    bev_collision_map(mask, other, FULL)
    assert time.perf_counter() - start < 0.5  # 204 800 cells, uncached


# --- signed distance, crop -------------------------------------------------------------------------------


def test_signed_distance_hand_values():
    coll = np.zeros((7, 9), np.int8)
    coll[3, 4] = coll[3, 5] = 1
    coll[0, 0] = -1  # unknown counts as free
    sdf = signed_distance(coll, 0.1)
    assert sdf.dtype == np.float32
    assert sdf[3, 4] == pytest.approx(-0.1) and sdf[3, 5] == pytest.approx(-0.1)
    assert sdf[3, 3] == pytest.approx(0.1) and sdf[0, 4] == pytest.approx(0.3)
    assert sdf[0, 0] == pytest.approx(math.hypot(0.3, 0.4))
    assert np.all(signed_distance(np.zeros((4, 4), np.int8), 0.1) == 100.0)
    assert np.all(signed_distance(np.ones((4, 4), np.int8), 0.1, 50.0) == -50.0)


def test_signed_distance_matches_a_brute_force_reference():
    rng = np.random.default_rng(3)
    coll = np.zeros((30, 40), np.int8)
    coll[5:9, 30:34] = 1
    coll[20:27, 3:6] = 1
    coll[rng.random(coll.shape) < 0.03] = 1
    coll[0, 0] = coll[29, 39] = -1
    occ = np.argwhere(coll == 1) * 0.1
    free = np.argwhere(coll != 1) * 0.1
    grid = np.argwhere(np.ones_like(coll, bool)).reshape(30, 40, 2) * 0.1
    to_occ = np.linalg.norm(grid[:, :, None] - occ, axis=-1).min(-1)
    to_free = np.linalg.norm(grid[:, :, None] - free, axis=-1).min(-1)
    want = np.where(coll == 1, -to_free, to_occ)
    np.testing.assert_allclose(signed_distance(coll, 0.1), want, atol=1e-6)


def test_scene_sdf_values_and_float16(scene):
    _, mask, _ = scene
    row = label_sample(sample_for(make_camera(), mask, polyline((0, 0), (3, 0))), DISC, CFG)
    crop_ext = CFG.crop_extent
    assert 0.9 <= float(cell(row["sdf"], crop_ext, 3.05, 0.05)) <= 1.0
    assert float(cell(row["sdf"], crop_ext, 4.45, 0.05)) == pytest.approx(-0.5, abs=0.11)
    assert float(cell(row["sdf"], crop_ext, 4.45, 3.05)) == pytest.approx(2.55, abs=0.11)
    # float16 against float32 on the same map: < 1 mm where |sdf| < 2 m, relative < 2^-11 everywhere
    work = FULL.union(crop_ext)
    exact = crop(signed_distance(crop(bev_collision_map(mask, make_camera(), FULL), FULL, work, -1), 0.1),
                 work, crop_ext, 0.0)
    err = np.abs(row["sdf"].astype(np.float32) - exact)
    near = np.abs(exact) < 2.0
    assert near.sum() > 1000 and err[near].max() < 1e-3
    assert np.all(err <= np.abs(exact) * 2.0**-11 + 1e-7)


def test_crop_pads_unknown_and_sdf_sees_obstacles_outside_the_crop():
    coll = np.zeros(FULL.shape, np.int8)
    i, j, _ = FULL.cell_of(np.array([20.05, 0.05]))
    coll[i, j] = 1  # beyond the crop's far edge (x = 14)
    work = FULL.union(CFG.crop_extent)
    padded = crop(coll, FULL, work, -1)
    assert padded.shape == (340, 640) and np.all(padded[:20] == -1)
    sdf = crop(signed_distance(padded, 0.1), work, CFG.crop_extent, 0.0)
    assert sdf.shape == (160, 160)
    assert float(cell(sdf, CFG.crop_extent, 13.95, 0.05)) == pytest.approx(6.1, abs=1e-5)
    assert np.all(crop(padded, work, CFG.crop_extent, 9)[:20] == -1)  # x < 0: unknown, from the padding


# --- Scope of Reach --------------------------------------------------------------------------------------


def test_resample_path_spacing_and_headings():
    traj = np.vstack([polyline((0, 0), (1, 0), (1, 1)), [[np.nan, np.nan]]])
    poses, headings = resample_path(traj, 0.33)
    assert len(poses) == 6  # length 2 m: s = 0.33 .. 1.98
    np.testing.assert_allclose(poses[:3], [[0.33, 0], [0.66, 0], [0.99, 0]], atol=1e-9)
    np.testing.assert_allclose(poses[3], [1.0, 0.32], atol=1e-9)
    np.testing.assert_allclose(headings, [0, 0, 0, math.pi / 2, math.pi / 2, math.pi / 2], atol=1e-9)
    assert resample_path(np.zeros((1, 2)), 0.33)[0].shape == (0, 2)


def _sor(mask_scene, traj):
    camera, mask, _ = mask_scene
    row = label_sample(sample_for(camera, mask, traj), DISC, CFG)
    return row["sor_target"], int(row["sor_index"]), int(row["sor_reason"])


def test_sor_stops_before_the_obstacle(scene):
    target, index, reason = _sor(scene, polyline((0, 0), (10, 0)))
    assert reason == SOR_COLLISION
    assert 3.0 < target[0] < 4.0 - 0.3 and abs(target[1]) < 1e-6
    assert index == round(target[0] / 0.33) - 1


def test_sor_path_turning_away_reaches_its_end(scene):
    traj = polyline((0, 0), (2, 0), (4, 1.5), (6, 2.5))
    target, index, reason = _sor(scene, traj)
    poses, _ = resample_path(traj, 0.33)
    assert reason == SOR_END and index == len(poses) - 1
    np.testing.assert_allclose(target, poses[-1], atol=1e-6)


def test_sor_path_leaving_the_view_sideways(scene):
    camera, _, coll = scene
    traj = polyline((0, 0), (1.5, 0), (1.5, 5))
    target, index, reason = _sor(scene, traj)
    assert reason == SOR_OUT_OF_VIEW
    poses, _ = resample_path(traj, 0.33)
    assert 0 < target[1] < 2.0 and np.allclose(target, poses[index])
    assert cell(coll, FULL, *target) == 0 and cell(coll, FULL, *poses[index + 1]) == -1


def test_sor_blind_region_poses_are_excluded_but_a_first_failure_gives_the_origin(scene):
    camera, _, coll = scene
    poses, headings = resample_path(polyline((0, 0), (3, 0)), 0.33)
    assert in_blind_region(poses[:1], camera)[0] and not in_blind_region(poses[1:], camera).any()
    assert sor_target(poses, headings, coll, FULL, DISC, 0.3, in_blind_region(poses, camera)).reason == SOR_END
    assert sor_target(poses, headings, coll, FULL, DISC).reason == SOR_OUT_OF_VIEW  # without the exclusion
    sideways = resample_path(polyline((0, 0), (0, 3)), 0.33)  # straight left: out of view at once, but its
    # first pose (0.33 m) is within the near field (the bottom edge meets the ground 0.58 m out): driven blind
    sor = sor_target(*sideways, coll, FULL, DISC, 0.3, in_blind_region(sideways[0], camera))
    assert sor.reason == SOR_OUT_OF_VIEW and sor.index == 0 and np.allclose(sor.target, [0.0, 0.33])
    sor = sor_target(*sideways, coll, FULL, DISC, 0.3, None, origin=np.array([-0.2, 0.1]))
    assert sor.index == -1 and np.all(sor.target == [-0.2, 0.1])  # a first failure gives the robot
    blocked = np.zeros_like(coll)
    blocked[:10] = 1  # x < 1 m occupied: the first pose collides
    sor = sor_target(poses, headings, blocked, FULL, DISC)
    assert sor.reason == SOR_COLLISION and sor.index == -1 and np.all(sor.target == 0)


def test_near_field_radius_hand_worked_and_for_an_offset_camera(scene):
    """The bottom-centre ray meets the ground at h / tan(pitch + atan((H - 0.5 - cy) / f)) = 0.580 m; an offset
    camera's robot (behind it, outside the image) drives blind through that disc before its path is seen."""
    import dataclasses

    camera, mask, _ = scene
    want = HEIGHT / math.tan(math.radians(PITCH) + math.atan((H - 0.5 - camera.cy) / F))
    assert near_field_radius(camera) == pytest.approx(want, abs=1e-9)
    assert near_field_radius(make_camera(pitch=-60.0)) == 0.0  # the bottom edge looks above the horizon
    path = polyline((0.0, 0.0), (3.0, 0.0), (3.0, 2.0))
    offset = dataclasses.replace(sample_for(camera, mask, path), camera_xy=(0.4, 0.0))
    labels = label_sample(offset, DISC, CFG)
    assert labels["sor_reason"] == SOR_END and labels["sor_target"] == pytest.approx([2.6, 2.0], abs=0.2)


def test_sor_blind_and_view_tests_judge_the_same_point(scene):
    """Regression: a first pose just past the image's bottom edge whose BEV cell centre lies just before it.

    Bottom edge on the ground (hand-worked): v = H - 0.5 is atan((H - 0.5 - cy) / f) below the optical axis,
    so x_edge = h / tan(pitch + that angle) = 0.6 / tan(15 deg + 30.96 deg) = 0.580 m."""
    camera, _, coll = scene
    x_edge = HEIGHT / math.tan(math.radians(PITCH) + math.atan((H - 0.5 - camera.cy) / F))
    assert x_edge == pytest.approx(0.5803, abs=1e-3)
    x_pose = x_edge + 0.004
    centre = FULL.centre_of(np.array([[x_pose, 0.0]]))[0]
    assert centre[0] < x_edge < x_pose  # the point is seen, its cell (seen through its centre) is not
    poses, headings = resample_path(polyline((x_pose - 0.33, 0.0), (3.0, 0.0)), 0.33)
    assert poses[0, 0] == pytest.approx(x_pose) and cell(coll, FULL, *poses[0]) == -1
    old = sor_target(poses, headings, coll, FULL, DISC, 0.3, in_blind_region(poses, camera))
    assert old.reason == SOR_OUT_OF_VIEW and old.index == -1  # the bug: the target collapsed onto the robot
    assert blind_poses(poses, camera, FULL)[0] and not blind_poses(poses[3:], camera, FULL).any()
    sor = sor_target(poses, headings, coll, FULL, DISC, 0.3, blind_poses(poses, camera, FULL))
    assert sor.reason == SOR_END and sor.index == len(poses) - 1


def test_extent_centre_of_cells():
    ext = Extent(0.0, 1.0, -0.5, 0.5, 0.1)
    np.testing.assert_allclose(ext.centre_of(np.array([[0.0, -0.5], [0.199, 0.04], [-0.01, 0.71]])),
                               [[0.05, -0.45], [0.15, 0.05], [-0.05, 0.75]], atol=1e-12)


SQUARE100 = Footprint("polygon", points=((-0.05, -0.45), (0.95, -0.45), (0.95, 0.55), (-0.05, 0.55)))


@pytest.mark.parametrize("occupied,collides", [(29, False), (30, True), (31, True)])
def test_thirty_percent_footprint_rule(occupied, collides):
    offsets, _ = SQUARE100.cell_mask(0.1)
    assert len(offsets) == 100
    extent = Extent(0.0, 4.0, -2.0, 2.0, 0.1)
    pose = np.array([[1.05, 0.05]])
    coll = np.zeros(extent.shape, np.int8)
    i, j, _ = extent.cell_of(pose + offsets[:occupied])
    coll[i, j] = 1
    coll[extent.cell_of(pose + offsets[-20:])[:2]] = -1  # unknown is not occupied (the far two rows)
    assert footprint_fraction(pose, np.zeros(1), coll, extent, SQUARE100)[0] == pytest.approx(occupied / 100)
    sor = sor_target(np.vstack([[0.05, 0.05], pose[0]]), np.zeros(2), coll, extent, SQUARE100)
    assert (sor.reason == SOR_COLLISION) == collides and sor.index == (0 if collides else 1)


def test_footprint_cells_off_the_map_count_in_the_denominator():
    """At the map's left edge half of the footprint is off the map: 25 occupied of the 50 on it is 25 %."""
    extent = Extent(0.0, 4.0, -2.0, 0.0, 0.1)
    offsets, _ = SQUARE100.cell_mask(0.1)
    pose = np.array([[1.05, -0.05]])  # footprint columns y = -0.45 .. -0.05 on the map, 0.05 .. 0.45 off it
    on = extent.cell_of(pose + offsets)[2]
    assert on.sum() == 50
    coll = np.zeros(extent.shape, np.int8)
    i, j, _ = extent.cell_of((pose + offsets)[on][:25])
    coll[i, j] = 1
    assert footprint_fraction(pose, np.zeros(1), coll, extent, SQUARE100)[0] == pytest.approx(0.25)
    rotated = footprint_fraction(pose, np.array([math.pi / 2]), coll, extent, SQUARE100)[0]
    assert 0.0 <= rotated <= 0.5


# --- labels file, CLI, picture ---------------------------------------------------------------------------


def make_dataset(root, shards: int = 4, per_shard: int = 2):
    """A small dataset: 160x120 images, f = 100, the obstacle scene, straight and turning paths."""
    camera = make_camera(160, 120, 100.0)
    mask = obstacle_mask(camera)
    paths = [polyline((0, 0), (8, 0)), polyline((0, 0), (2, 0), (4, 1.5), (6, 2.5))]
    for k in range(shards):
        samples = [sample_for(camera, mask, paths[(k + i) % 2]) for i in range(per_shard)]
        write_shard(root / "shards" / f"ep{k:03d}.npz", samples, DISC, platform="test", episode=k)
    write_index(root, "test scenes")
    return open_dataset(root)


def test_labels_file_format(tmp_path):
    index = make_dataset(tmp_path, shards=1, per_shard=2)
    assert labels_main([str(tmp_path)]) == 0
    path = index.label_path(index.shards[0])
    with np.load(path, allow_pickle=False) as z:
        assert sorted(z.files) == ["coll", "meta", "sdf", "sor_index", "sor_reason", "sor_target"]
        dtypes = {k: z[k].dtype for k in z.files if k != "meta"}
    assert dtypes == {"coll": np.int8, "sdf": np.float16, "sor_target": np.float32, "sor_index": np.int32,
                      "sor_reason": np.int8}
    labels = load_labels(path)
    assert labels.coll.shape == labels.sdf.shape == (2, 160, 160) and labels.sor_target.shape == (2, 2)
    m = labels.meta
    assert (m["version"], m["resolution_m"], m["x_min"], m["x_max"], m["y_min"], m["y_max"]) == (
        1, 0.1, -2.0, 14.0, -8.0, 8.0)
    assert m["full_extent"] == {"x_min": 0.0, "x_max": 32.0, "y_min": -32.0, "y_max": 32.0}
    assert (m["sdf_no_obstacle_m"], m["collision_fraction"], m["resample_m"], m["shard"]) == (
        100.0, 0.3, 0.33, "ep000.npz")
    assert len(m["shard_sha256"]) == 64 and labels.extent.shape == (160, 160)
    assert list(labels.sor_reason) == [SOR_COLLISION, SOR_END]
    assert not list(tmp_path.glob("labels/.*"))  # no tmp file left behind


def test_cli_resumable_stale_and_force(tmp_path, capsys):
    index = make_dataset(tmp_path, shards=3)
    assert labels_main([str(tmp_path)]) == 0
    assert all(labels_are_current(index, s, CFG) for s in index.shards)
    mtimes = {s: index.label_path(s).stat().st_mtime_ns for s in index.shards}
    capsys.readouterr()
    assert labels_main([str(tmp_path)]) == 0
    assert "3 current, 0 to label" in capsys.readouterr().err
    assert {s: index.label_path(s).stat().st_mtime_ns for s in index.shards} == mtimes
    touched, changed = index.shards[0], index.shards[1]
    os.utime(touched, ns=(time.time_ns(), time.time_ns() + 10**9))  # same bytes: still current
    camera = make_camera(160, 120, 100.0)
    write_shard(changed, [sample_for(camera, obstacle_mask(camera), polyline((0, 0), (1.5, 0), (1.5, 5)))],
                DISC)
    assert labels_are_current(index, touched, CFG) and not labels_are_current(index, changed, CFG)
    assert not labels_are_current(index, touched, LabelConfig(resample_m=0.5))
    assert labels_main([str(tmp_path)]) == 0
    assert "2 current, 1 to label" in capsys.readouterr().err
    assert list(load_labels(index.label_path(changed)).sor_reason) == [SOR_OUT_OF_VIEW]
    assert index.label_path(index.shards[2]).stat().st_mtime_ns == mtimes[index.shards[2]]
    assert labels_main([str(tmp_path), "--force"]) == 0
    assert "3 to label" in capsys.readouterr().err
    index.label_path(changed).write_bytes(b"PK garbage")  # a damaged labels file is not current
    assert not labels_are_current(index, changed)


def test_cli_shard_partition_and_workers(tmp_path):
    index = make_dataset(tmp_path, shards=4)
    assert labels_main([str(tmp_path), "--shard", "1/2", "--workers", "2"]) == 0
    done = {s.name for s in index.shards if index.label_path(s).is_file()}
    assert done == {"ep001.npz", "ep003.npz"}
    assert labels_main([str(tmp_path), "--shard", "0/2"]) == 0
    assert all(labels_are_current(index, s, CFG) for s in index.shards)
    single = load_labels(index.label_path(index.shards[0]))
    pooled = load_labels(index.label_path(index.shards[1]))
    assert single.coll.shape == pooled.coll.shape and single.meta["resample_m"] == pooled.meta["resample_m"]


def test_cli_bad_dataset_exits_2(tmp_path, capsys):
    assert labels_main([str(tmp_path / "nowhere")]) == 2
    assert "no dataset.json" in capsys.readouterr().err
    index = make_dataset(tmp_path, shards=2)
    index.shards[1].unlink()
    assert labels_main([str(tmp_path)]) == 2
    assert "missing" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        labels_main([str(tmp_path), "--shard", "2/2"])


def test_picture_tool(tmp_path):
    index = make_dataset(tmp_path, shards=1)
    shard = index.shards[0]
    from canonnav.dataset import Shard

    sample = Shard(shard).sample(0)
    row = label_sample(sample, DISC, CFG)
    picture = draw_labels(sample, row)
    assert picture.dtype == np.uint8 and picture.shape == (120, 160 + 160, 3)  # 18 m x 24 m at 120 px high
    assert np.any(np.all(picture[:, 160:] == (0, 60, 255), axis=-1))  # the SoR point is drawn in blue
    out = tmp_path / "pic.png"
    assert labels_main([str(tmp_path)]) == 0
    assert picture_main([str(tmp_path), "--shard", "ep000", "--index", "1", "--out", str(out)]) == 0
    assert cv2.imread(str(out)).shape == (120, 320, 3)
    assert picture_main([str(tmp_path), "--shard", "nope", "--out", str(out)]) == 2


# --- fisheye cameras and cameras ahead of the base frame's origin ---------------------------------------------


def fisheye_camera(dist=(0.02, -0.01, 0.003, -0.001), f: float = 200.0) -> Camera:
    return Camera(fx=f, fy=f, cx=(W - 1) / 2, cy=(H - 1) / 2, pitch_deg=PITCH, height_m=HEIGHT, dist=dist,
                  image_size=(W, H), camera_model="fisheye")


def fisheye_obstacle_mask(camera: Camera) -> np.ndarray:
    """As ``obstacle_mask``, each pixel's ray from cv2.fisheye.undistortPoints (rays beyond the fold: free)."""
    u, v = np.meshgrid(np.arange(W, dtype=np.float64), np.arange(H, dtype=np.float64))
    pix = np.stack([u, v], -1).reshape(-1, 1, 2)
    xn, yn = cv2.fisheye.undistortPoints(pix, camera.K(), camera.dist_array()).reshape(H, W, 2).transpose(2, 0, 1)
    p = math.radians(camera.pitch_deg)
    down, fwd = math.cos(p) * yn + math.sin(p), -math.sin(p) * yn + math.cos(p)
    hit = down > 1e-9
    t = np.where(hit, camera.height_m / np.where(hit, down, 1.0), np.nan)
    x, y = t * fwd, -t * xn
    with np.errstate(invalid="ignore"):
        return ~(hit & (x >= 4) & (x <= 5) & (np.abs(y) <= 0.5))


def test_fisheye_collision_map_sees_the_obstacle_and_the_wide_field():
    camera = fisheye_camera()
    coll = bev_collision_map(fisheye_obstacle_mask(camera), camera, FULL)
    assert cell(coll, FULL, 4.55, 0.05) == 1 and cell(coll, FULL, 3.05, 0.05) == 0
    assert cell(coll, FULL, 2.05, 3.55) == 0  # 60 deg to the side: beyond any 640 px pinhole at f = 200
    pinhole = bev_collision_map(np.ones((H, W), bool), make_camera(f=200.0), FULL)
    assert (coll != -1).sum() > 1.3 * (pinhole != -1).sum()  # measured 1.47 (the map ends at 32 m x +-32 m)


def test_fisheye_rays_beyond_the_fold_are_unknown():
    """k1 = -0.3 folds at 60.4 deg off the axis: ground seen further off it stays unknown though the fold
    images it inside the frame."""
    camera = fisheye_camera(dist=(-0.3, 0.0, 0.0, 0.0), f=150.0)
    coll = bev_collision_map(np.ones((H, W), bool), camera, FULL)
    xy = FULL.cell_centres().reshape(-1, 2)
    p = math.radians(PITCH)
    rays = np.stack([-xy[:, 1], math.cos(p) * HEIGHT - math.sin(p) * xy[:, 0],
                     math.sin(p) * HEIGHT + math.cos(p) * xy[:, 0]], -1)
    off_axis = np.degrees(np.arctan2(np.hypot(rays[:, 0], rays[:, 1]), rays[:, 2])).reshape(coll.shape)
    assert np.all(coll[off_axis > 60.5] == -1)
    assert (coll[off_axis < 60.3] == 0).sum() > 1000


def test_labels_of_an_offset_camera_are_the_origin_camera_labels_of_the_moved_path(scene):
    """The maps live in the camera's ground frame: a camera 0.4 m ahead, 0.1 m left of the base frame's origin
    with a base-frame path labels as a camera at the origin with that path moved by -(0.4, 0.1)."""
    import dataclasses

    camera, mask, _ = scene
    path = polyline((0.0, 0.0), (3.0, 0.0), (3.0, 2.0))
    offset = dataclasses.replace(sample_for(camera, mask, path), camera_xy=(0.4, 0.1))
    moved = sample_for(camera, mask, path - [0.4, 0.1])
    a, b = label_sample(offset, DISC, CFG), label_sample(moved, DISC, CFG)
    np.testing.assert_array_equal(a["coll"], b["coll"])
    np.testing.assert_allclose(a["sor_target"], b["sor_target"], atol=1e-6)
    assert a["sor_reason"] == b["sor_reason"]


def test_fisheye_blind_region_is_the_ground_below_the_bottom_edge():
    """Forward-projected through cv2.fisheye: beyond the near-field disc, blind = in the lens's view and imaged
    below v = H - 0.5 within the image's width (the corners of a circular image lie beyond the fold)."""
    camera = fisheye_camera(dist=(0.02, -0.01, 0.003, -0.001), f=300.0)  # 46 deg below the axis at the edge
    xs, ys = np.meshgrid(np.linspace(-3.0, 3.0, 61), np.linspace(-3.0, 3.0, 61))
    pts = np.c_[xs.ravel(), ys.ravel()]
    blind = in_blind_region(pts, camera)
    p = math.radians(PITCH)
    rays = np.stack([-pts[:, 1], math.cos(p) * HEIGHT - math.sin(p) * pts[:, 0],
                     math.sin(p) * HEIGHT + math.cos(p) * pts[:, 0]], -1)
    off_axis = np.degrees(np.arctan2(np.hypot(rays[:, 0], rays[:, 1]), rays[:, 2]))
    far = np.hypot(pts[:, 0], pts[:, 1]) >= near_field_radius(camera)
    assert blind.any() and np.all(off_axis[blind & far] < 90.0)  # beyond the near field: rays the lens sees
    assert blind[np.hypot(pts[:, 0], pts[:, 1]) < 0.05].all()  # the ground under the camera
    assert not blind[np.abs(pts[:, 1]) > 2.5].any()  # far to the side the ground is imaged inside the frame
    uv, _ = cv2.fisheye.projectPoints(rays[blind & far].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), camera.K(),
                                      camera.dist_array())
    assert np.all(uv.reshape(-1, 2)[:, 1] > H - 0.5)  # beyond the near field, blind = imaged below the frame
