"""CanonNav network parts: canonical projection (torch vs numpy runtime), traversability sampling, SoR head,
encoder outputs, and ModelConfig validation."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import torch

from canonnav.export.config import BackboneConfig, ModelConfig, get_config
from canonnav.export.network import Encoder, ScopeOfReachHead, TraversabilityHead, project_canonical
from canonnav.runtime import geometry
from canonnav.runtime.canonicalize import CanonicalCamera

TINY = get_config("tiny")
HP, WP = TINY.feature_grid  # 16, 21


def _camera(cfg: ModelConfig = TINY) -> CanonicalCamera:
    return CanonicalCamera(
        fx=cfg.canonical_fx, fy=cfg.canonical_fy, cx=cfg.canonical_cx, cy=cfg.canonical_cy,
        width=cfg.canonical_width, height=cfg.canonical_height,
    )


def _waypoints_at(uv: np.ndarray, cfg: ModelConfig = TINY) -> np.ndarray:
    """Inverse of Eq. 5 for ground points: pixel (u, v), v > c~y -> (x~, y~)."""
    x = cfg.canonical_fy / (uv[..., 1] - cfg.canonical_cy)
    y = (cfg.canonical_cx - uv[..., 0]) * x / cfg.canonical_fx
    return np.stack([x, y], axis=-1)


# --- (a), (b) projection ------------------------------------------------------------------------------


def test_projection_matches_runtime_geometry():
    rng = np.random.default_rng(0)
    pts = np.stack([rng.uniform(-2.0, 30.0, 4000), rng.uniform(-25.0, 25.0, 4000)], axis=-1)
    pts[:10, 0] = [0.0, -1e-9, 1e-7, 1e-4, 1e-3, 1.3, 1.3125, 1.32, 2.0, 50.0]
    uv_np, front_np = geometry.project_canonical(pts, _camera())
    view_np = geometry.in_view(uv_np, _camera())

    uv64, view64 = project_canonical(torch.from_numpy(pts), TINY)
    np.testing.assert_array_equal(view64.numpy(), view_np)
    both_front = front_np & (pts[:, 0] > TINY.trav_min_depth)
    np.testing.assert_allclose(uv64.numpy()[both_front], uv_np[both_front], rtol=1e-12, atol=1e-9)
    assert 500 < view_np.sum() < 3500  # plenty of points on each side of the view boundary

    uv32, view32 = project_canonical(torch.from_numpy(pts).float(), TINY)
    assert uv32.dtype == torch.float32
    np.testing.assert_allclose(uv32.numpy()[both_front], uv_np[both_front], rtol=1e-5, atol=1e-3)
    assert (view32.numpy() == view_np).mean() > 0.999


def test_projection_hand_case():
    """(x~, y~) = (2, 0): u~ = c~x = 168, v~ = c~y + f~y / 2 = 128 + 84; y~ > 0 (left) moves u~ left."""
    uv, in_view = project_canonical(torch.tensor([[[2.0, 0.0], [2.0, 1.0]]]), TINY)
    torch.testing.assert_close(uv, torch.tensor([[[168.0, 212.0], [84.0, 212.0]]]))
    assert in_view.tolist() == [[True, True]]


# --- (c) traversability head --------------------------------------------------------------------------

IN_VIEW = [(2.0, 0.0), (3.0, 1.0), (5.0, -2.0), (10.0, 0.5), (1.4, 0.0), (20.0, 5.0), (1.33, 0.2), (8, -7.5)]
BEHIND = [(0.0, 0.0), (-1.0, 0.0), (-0.5, 2.0), (1e-4, 0.0)]
FAR_SIDE = [(2.0, 3.0), (2.0, -3.0)]  # |y~/x~| > c~x / f~x = 1
TOO_CLOSE = [(1.0, 0.0), (1.3, 0.1)]  # x~ < f~y / (H~ - c~y) = 1.3125: below the bottom edge


def _mixed_waypoints() -> tuple[torch.Tensor, torch.Tensor]:
    """(2, 16, 2) waypoints, in-view and out-of-view interleaved, and the expected in-view mask (2, 16)."""
    out = BEHIND + FAR_SIDE + TOO_CLOSE
    row = [p for pair in zip(IN_VIEW, out, strict=True) for p in pair]
    rows = [row, row[::-1]]
    mask = [[p in IN_VIEW for p in r] for r in rows]
    return torch.tensor(rows), torch.tensor(mask)


def _trav_head(seed: int = 0) -> tuple[TraversabilityHead, torch.Tensor]:
    torch.manual_seed(seed)
    return TraversabilityHead(TINY), torch.randn(1, TINY.image_channels, HP, WP)


def test_out_of_view_waypoints_get_exactly_the_unknown_value():
    head, f_image = _trav_head()
    waypoints, expected_view = _mixed_waypoints()
    assert waypoints.shape == (2, TINY.num_waypoints, 2)
    _, in_view = project_canonical(waypoints, TINY)
    assert torch.equal(in_view, expected_view)

    with torch.no_grad():
        q = head(waypoints, f_image)
    assert q.shape == (2, TINY.num_waypoints)
    assert torch.all(q[~in_view] == TINY.trav_out_of_view)
    assert TINY.trav_out_of_view == 0.5
    inside = q[in_view]
    assert torch.all((inside > 0) & (inside < 1))
    assert torch.all(inside != 0.5)


def test_traversability_gradients_are_finite_and_reach_the_head():
    head, f_image = _trav_head()
    waypoints, _ = _mixed_waypoints()
    waypoints.requires_grad_(True)
    f_image.requires_grad_(True)
    q = head(waypoints, f_image)
    (q * torch.linspace(-1, 1, q.shape[1])).sum().backward()
    for name, p in head.named_parameters():
        assert p.grad is not None, name
        assert torch.isfinite(p.grad).all(), name
    assert head.conv[-1].weight.grad.abs().sum() > 0
    assert head.mlp[0].weight.grad.abs().sum() > 0
    assert torch.isfinite(waypoints.grad).all()  # no NaN leaks from the points behind the camera
    assert f_image.grad.abs().sum() > 0


def test_traversability_depends_on_the_sampled_features():
    head, f_image = _trav_head()
    waypoints, in_view = _mixed_waypoints()
    with torch.no_grad():
        q1 = head(waypoints, f_image)
        q2 = head(waypoints, -f_image)
    assert (q1 - q2)[in_view].abs().max() > 1e-4
    assert torch.equal(q1[~in_view], q2[~in_view])


# --- (d) bilinear sampling ----------------------------------------------------------------------------


def _ramp_features() -> torch.Tensor:
    """(1, C_I, 16, 21): channel 0 = column index, 1 = row index, 2 = column index squared."""
    rows, cols = torch.meshgrid(torch.arange(HP, dtype=torch.float32), torch.arange(WP, dtype=torch.float32),
                                indexing="ij")
    f = torch.zeros(1, TINY.image_channels, HP, WP)
    f[0, 0], f[0, 1], f[0, 2] = cols, rows, cols**2
    return f


def _bilinear_1d(values, coord: np.ndarray) -> np.ndarray:
    lo = np.floor(coord)
    frac = coord - lo
    return (1 - frac) * values(lo) + frac * values(lo + 1)


def test_sampling_is_bilinear_at_the_projection():
    """align_corners=False: pixel u~ lies at grid column u~/16 - 0.5 (patch centres at 8, 24, ...)."""
    head, _ = _trav_head()
    rng = np.random.default_rng(1)
    uv = np.stack([rng.uniform(8.0, 328.0, 16), rng.uniform(136.0, 248.0, 16)], axis=-1)  # interior cells
    waypoints = torch.from_numpy(_waypoints_at(uv)).float()[None]  # (1, 16, 2)
    feats, in_view = head.sample_features(waypoints, _ramp_features())
    assert feats.shape == (1, 16, TINY.image_channels)
    assert in_view.all()

    col, row = uv[:, 0] / 16 - 0.5, uv[:, 1] / 16 - 0.5
    np.testing.assert_allclose(feats[0, :, 0].numpy(), col, atol=1e-4)
    np.testing.assert_allclose(feats[0, :, 1].numpy(), row, atol=1e-4)
    np.testing.assert_allclose(feats[0, :, 2].numpy(), _bilinear_1d(np.square, col), atol=1e-3)
    assert np.abs(_bilinear_1d(np.square, col) - col**2).max() > 0.05  # bilinear, not an exact quadratic
    assert torch.all(feats[0, :, 3:] == 0)


def test_sampling_hand_case_and_zero_feature_out_of_view():
    """(2, 0) -> (u~, v~) = (168, 212) -> grid (column 10.0, row 12.75)."""
    head, _ = _trav_head()
    waypoints = torch.tensor([[[2.0, 0.0], [-1.0, 0.0], [1.0, 0.0], [2.0, 3.0]]])
    feats, in_view = head.sample_features(waypoints, _ramp_features())
    assert in_view.tolist() == [[True, False, False, False]]
    torch.testing.assert_close(feats[0, 0, :3], torch.tensor([10.0, 12.75, 100.0]))
    assert torch.all(feats[0, 1:] == 0)


# --- (e) Scope-of-Reach head --------------------------------------------------------------------------


def test_scope_of_reach_std_strictly_positive():
    torch.manual_seed(0)
    head = ScopeOfReachHead(TINY)
    with torch.no_grad():
        head.std.weight.zero_()
        head.std.bias.fill_(-1e6)
        head.mean.weight.zero_()
        head.mean.bias.copy_(torch.tensor([1.0, -2.0]))
        mean, std = head(torch.randn(3, TINY.cond_dim) * 100)
    assert mean.shape == std.shape == (3, 2)
    assert torch.all(std > 0)
    torch.testing.assert_close(std, torch.full((3, 2), TINY.trajectory_scale * TINY.sor_min_std))
    torch.testing.assert_close(mean, TINY.trajectory_scale * torch.tensor([[1.0, -2.0]]).expand(3, 2))


def test_scope_of_reach_std_positive_for_random_inputs():
    torch.manual_seed(1)
    head = ScopeOfReachHead(TINY)
    with torch.no_grad():
        _, std = head(torch.randn(64, TINY.cond_dim) * 1e3)
    assert torch.all(std >= TINY.trajectory_scale * TINY.sor_min_std)


# --- (f) encoder --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def encoder_run():
    torch.manual_seed(0)
    enc = Encoder(TINY).eval()
    gen = torch.Generator().manual_seed(2)
    image = torch.randint(0, 256, (2, TINY.canonical_height, TINY.canonical_width, 3), dtype=torch.uint8,
                          generator=gen)
    goal = torch.tensor([[12.0, 0.3], [40.0, -2.5]])
    with torch.no_grad():
        f_image, f_cond = enc(image, goal)
    return enc, image, goal, f_image, f_cond


def test_encoder_output_shapes(encoder_run):
    _, _, _, f_image, f_cond = encoder_run
    c_i, c_g = TINY.image_channels, TINY.goal_channels
    assert f_image.shape == (2, c_i, 16, 21)
    assert f_cond.shape == (2, c_i + 2 * c_g) == (2, TINY.cond_dim)
    assert torch.isfinite(f_cond).all()


def test_f_cond_is_pool_goal_attention(encoder_run):
    """Eq. 1: f_cond = [avgpool(f_I), f_G, f_A]; the MLP takes g~ = (r/h, theta) / (scale, pi)."""
    enc, _, goal, f_image, f_cond = encoder_run
    c_i, c_g = TINY.image_channels, TINY.goal_channels
    torch.testing.assert_close(f_cond[:, :c_i], f_image.mean(dim=(2, 3)), atol=1e-6, rtol=0)
    with torch.no_grad():
        f_goal = enc.goal_mlp(goal / torch.tensor([TINY.trajectory_scale, math.pi]))
    torch.testing.assert_close(f_cond[:, c_i : c_i + c_g], f_goal, atol=1e-6, rtol=1e-5)
    assert (f_cond[0, c_i + c_g :] - f_cond[1, c_i + c_g :]).abs().max() > 1e-4


def test_encoder_normalizes_rgb_with_imagenet_statistics(encoder_run):
    enc, image, _, f_image, _ = encoder_run
    x = image.permute(0, 3, 1, 2).float() / 255.0
    x = (x - torch.tensor(TINY.image_mean).view(1, 3, 1, 1)) / torch.tensor(TINY.image_std).view(1, 3, 1, 1)
    with torch.no_grad():
        feats = enc.backbone(x)
        want = enc.fuse(torch.cat([proj(f) for proj, f in zip(enc.layer_proj, feats, strict=True)], dim=1))
    torch.testing.assert_close(f_image, want, atol=1e-5, rtol=0)


# --- (g) configuration --------------------------------------------------------------------------------


def test_config_rejects_a_feature_layer_outside_the_vit():
    with pytest.raises(ValueError, match=r"\(2, 5\)"):
        dataclasses.replace(TINY.backbone, feature_layers=(2, 5))
    with pytest.raises(ValueError, match=r"\(0,\)"):
        BackboneConfig(feature_layers=(0,))


def test_config_rejects_waypoints_not_divisible_by_unet_stride():
    with pytest.raises(ValueError, match=r"num_waypoints 10 .*stride 4"):
        get_config("tiny", num_waypoints=10)


@pytest.mark.parametrize("spacing", [0.0, -0.33])
def test_config_rejects_non_positive_spacing(spacing):
    with pytest.raises(ValueError, match=rf"waypoint_spacing_m.*{spacing!r}"):
        get_config("tiny", waypoint_spacing_m=spacing)


def test_unknown_config_name_is_quoted():
    with pytest.raises(ValueError, match="'huge'"):
        get_config("huge")


@pytest.mark.parametrize("name", ["tiny", "paper"])
def test_config_dict_round_trip(name):
    cfg = get_config(name, waypoint_spacing_m=0.25)
    assert ModelConfig.from_dict(cfg.to_dict()) == cfg
    assert ModelConfig.from_dict(json.loads(json.dumps(cfg.to_dict()))) == cfg  # lists back to tuples


def test_trajectory_scale():
    assert TINY.trajectory_scale == pytest.approx(16 * 0.33 / 0.4)
    assert get_config("tiny", canonicalize=False).trajectory_scale == pytest.approx(16 * 0.33)  # metric
    cfg = get_config("tiny", num_waypoints=8, waypoint_spacing_m=0.5, min_camera_height_m=0.25)
    assert cfg.trajectory_scale == pytest.approx(8 * 0.5 / 0.25)


def test_paper_config_matches_table_s1():
    cfg = get_config("paper")
    assert cfg.feature_grid == (16, 21)
    assert (cfg.canonical_height, cfg.canonical_width) == (256, 336)
    assert cfg.cond_dim == 768 and cfg.image_channels == 256 and cfg.layer_channels == 96
    assert cfg.unet_channels == (128, 256, 512)
    assert cfg.num_diffusion_steps == 10 and cfg.lora_rank == 3


def test_ring_features_are_the_point_features_of_the_offset_points():
    """trav_ring: each waypoint's feature holds f_I at itself, then at r (cos, sin)(2 pi k / K) around it,
    then the ring points' in-view flags; without rings the head is the paper's (feature = f_I)."""
    cfg = dataclasses.replace(TINY, trav_ring=(0.3, 0.6), trav_ring_points=4)
    torch.manual_seed(0)
    ringed, plain = TraversabilityHead(cfg), TraversabilityHead(TINY)
    assert ringed.feature_dim == TINY.image_channels * 9 + 8 and plain.feature_dim == TINY.image_channels
    assert list(ringed.state_dict()) == list(plain.state_dict())  # the ring offsets are not weights
    waypoints = torch.tensor([[[2.0, 0.0], [3.0, 0.5], [1.4, 0.0], [-1.0, 0.0]]])
    f = _ramp_features()
    feats, in_view = ringed.sample_features(waypoints, f)
    centre, centre_in = plain.sample_features(waypoints, f)
    c = TINY.image_channels
    torch.testing.assert_close(feats[..., :c], centre)
    assert in_view.tolist() == centre_in.tolist() == [[True, True, True, False]]
    for j, (r, k) in enumerate([(r, k) for r in (0.3, 0.6) for k in range(4)]):
        a = 2 * np.pi * k / 4
        offset = torch.tensor([r * np.cos(a), r * np.sin(a)], dtype=torch.float32)
        at, at_in = plain.sample_features(waypoints + offset, f)
        torch.testing.assert_close(feats[..., c * (1 + j): c * (2 + j)], at)
        assert feats[0, :, 9 * c + j].tolist() == at_in[0].float().tolist()
    # (1.4, 0) is in view; 0.6 behind it, (0.8, 0) projects below the image: that ring point is out of view
    assert feats[0, 2, 9 * c + 6] == 0.0 and torch.all(feats[0, 2, c * 7: c * 8] == 0)
    q = ringed(waypoints, f)
    assert q.shape == (1, 4) and q[0, 3] == TINY.trav_out_of_view
    with pytest.raises(ValueError, match="trav_ring radii"):
        dataclasses.replace(TINY, trav_ring=(0.3, -1.0))
