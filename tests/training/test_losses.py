"""The seven losses of Sec. 3.3 (training/losses.py): hand-computed cases and float64 gradient checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy import integrate, stats

from canonnav.export.config import get_config
from canonnav.export.schedule import ddpm_schedule
from canonnav.training import losses as L
from canonnav.training.bev import BevGrid, inverse_augment, sample_map

D64 = torch.float64
gradcheck = torch.autograd.gradcheck


def t64(x) -> torch.Tensor:
    return torch.tensor(x, dtype=D64)


def leaf(x) -> torch.Tensor:
    return t64(x).requires_grad_(True)


# --- configuration -------------------------------------------------------------------------------------


def test_defaults_are_table_s2():
    assert L.LossWeights().as_dict() == {
        "diff": 25.0, "coll": 0.3, "trav": 5.0, "pred": 2.0, "neg": 8.0, "cons": 0.25, "smooth": 0.05}
    assert (L.EmbodimentParams().d_robot, L.EmbodimentParams().d_safe) == (0.25, 0.75)
    s = L.Sharpness()
    assert (s.eta, s.gamma, s.rho) == (0.1, 2.0, 0.5)


def test_configs_reject_bad_values():
    with pytest.raises(ValueError, match="coll"):
        L.LossWeights(coll=-1.0)
    with pytest.raises(ValueError, match="d_robot"):
        L.EmbodimentParams(d_robot=0.5, d_safe=0.3)
    with pytest.raises(ValueError, match="positive"):
        L.Sharpness(rho=0.0)


# --- L_diff and Eq. 6 ----------------------------------------------------------------------------------


def test_diffusion_loss_hand_case():
    # errors 1, 2, 3, 4 -> (1 + 4 + 9 + 16) / 4 = 7.5
    assert L.diffusion_loss(t64([[[1, 2], [3, 4]]]), torch.zeros(1, 2, 2, dtype=D64)).item() == pytest.approx(7.5)
    assert gradcheck(L.diffusion_loss, (leaf([[[1.0, -2.0]]]), t64([[[0.5, 0.25]]])))


def test_denoised_estimate_hand_case_and_inverts_forward_noising():
    # abar = 0.25: x0 = (1 - sqrt(0.75) * 1) / 0.5 = 2 - sqrt(3)
    x0 = L.denoised_estimate(t64([[[1.0, 1.0]]]), t64([[[1.0, 0.0]]]), t64([0.9, 0.25]), torch.tensor([1]))
    assert torch.allclose(x0, t64([[[2 - math.sqrt(3), 2.0]]]))
    abar = ddpm_schedule(10)["alphas_cumprod"]  # numpy (T,)
    g = torch.Generator().manual_seed(0)
    clean, eps = torch.randn(3, 16, 2, generator=g, dtype=D64), torch.randn(3, 16, 2, generator=g, dtype=D64)
    k = torch.tensor([0, 4, 9])
    a = t64(abar)[k][:, None, None]
    x_k = a.sqrt() * clean + (1 - a).sqrt() * eps  # forward process q(x_k | x_0), per-sample k
    assert torch.allclose(L.denoised_estimate(x_k, eps, abar, k), clean, atol=1e-10)
    assert gradcheck(lambda e: L.denoised_estimate(x_k, e, abar, k), (eps.clone().requires_grad_(True),))


# --- L_coll ----------------------------------------------------------------------------------------------


def test_collision_loss_hand_cases():
    d_safe, eta, gamma = 0.75, 0.1, 2.0
    # sdf = d_safe at both waypoints: c = softplus(0) = ln 2 each,
    # L = (1/gamma) log(2 exp(gamma ln 2)) = ln 2 + ln(2) / gamma.
    out = L.collision_loss(t64([[d_safe, d_safe]]), d_safe, eta, gamma)
    assert out.item() == pytest.approx(math.log(2) + math.log(2) / gamma)
    # Far from everything: c ~ 0, L ~ log(N) / gamma (the log-sum-exp floor).
    assert L.collision_loss(t64([[50.0] * 4]), d_safe, eta, gamma).item() == pytest.approx(math.log(4) / gamma)
    # One waypoint 1 m inside the margin: c1 = softplus(10), c2 = softplus(-40) ~ 0,
    # L = (1/gamma) log(exp(gamma c1) + exp(gamma c2)); mean over the batch of the two rows.
    c1, c2 = math.log1p(math.exp(10)), math.log1p(math.exp(-40))
    row = math.log(math.exp(gamma * c1) + math.exp(gamma * c2)) / gamma
    out = L.collision_loss(t64([[d_safe - 1, d_safe + 4], [d_safe, d_safe]]), d_safe, eta, gamma)
    assert out.item() == pytest.approx((row + math.log(2) + math.log(2) / gamma) / 2)


def test_collision_loss_gradcheck_and_through_sdf_sampling():
    assert gradcheck(lambda s: L.collision_loss(s, 0.75, 0.1, 2.0), (leaf([[0.2, 0.7, 1.3], [0.0, -0.4, 2.0]]),))
    # End to end: waypoints (height-normalized, augmented) -> metric label frame -> bilinear SDF -> L_coll.
    grid = BevGrid(x_min=0.0, y_min=-2.0, resolution_m=0.5, rows=8, cols=8)
    g = torch.Generator().manual_seed(3)
    sdf = 0.3 + 0.5 * torch.rand(1, 8, 8, generator=g, dtype=D64)
    h, yaw, flip = 0.5, t64([0.1]), torch.tensor([True])

    def loss(tau: torch.Tensor) -> torch.Tensor:
        points_m = inverse_augment(h * tau, yaw, flip)
        return L.collision_loss(sample_map(grid, sdf, points_m), 0.75, 0.1, 2.0)

    tau = leaf([[[1.13, 0.37], [3.41, -0.77], [5.29, 1.61]]])  # away from cell-centre kinks
    assert gradcheck(loss, (tau,))


def test_collision_gradient_pushes_away_from_obstacle():
    # SDF grows with y (obstacle on the right): descending L_coll moves the waypoint left (+y).
    grid = BevGrid(x_min=0.0, y_min=0.0, resolution_m=0.1, rows=20, cols=20)
    yc = (torch.arange(20, dtype=D64) + 0.5) * 0.1
    sdf = yc[None, :].expand(20, 20)[None]  # M_sdf = y
    p = leaf([[[1.03, 0.52]]])
    L.collision_loss(sample_map(grid, sdf, p), 0.75, 0.1, 2.0).backward()
    assert p.grad[0, 0, 1] < 0 and p.grad[0, 0, 0] == 0


# --- L_trav ----------------------------------------------------------------------------------------------


def test_traversability_targets_three_classes():
    sdf = t64([[1.0, 0.25, 0.1, 1.0, -0.5]])
    unknown = torch.tensor([[False, False, False, True, False]])
    in_view = torch.tensor([[True, True, True, True, False]])
    # clear (sdf > d_robot) -> 1; sdf == d_robot and below -> 0; unknown -> 0.5; out of view -> 0.5
    q = L.traversability_targets(sdf, unknown, in_view, d_robot=0.25)
    assert q.tolist() == [[1.0, 0.0, 0.0, 0.5, 0.5]]
    assert L.traversability_targets(sdf, unknown, in_view, 0.25, out_of_view=0.3)[0, 4].item() == 0.3


def test_traversability_loss_hand_case_and_gradcheck():
    # BCE(0.5, 1) = ln 2, BCE(0.8, 0) = -ln(0.2) = ln 5; mean = (ln 2 + ln 5) / 2 = ln(10) / 2
    assert L.traversability_loss(t64([[0.5, 0.8]]), t64([[1.0, 0.0]])).item() == pytest.approx(math.log(10) / 2)
    assert gradcheck(lambda q: L.traversability_loss(q, t64([[1.0, 0.0, 0.5]])), (leaf([[0.3, 0.6, 0.9]]),))


def test_traversability_stop_gradient_reaches_only_the_head():
    from canonnav.export.network import TraversabilityHead

    torch.manual_seed(0)
    cfg = get_config("tiny")
    head = TraversabilityHead(cfg)
    f_image = torch.randn(1, cfg.image_channels, *cfg.feature_grid, requires_grad=True)
    tau = torch.tensor([[[2.0, 0.3], [4.0, -0.5], [6.0, 0.4], [-1.0, 0.0]]], requires_grad=True)
    targets = torch.tensor([[1.0, 0.0, 1.0, 0.5]])

    feats, in_view = head.sample_features(tau.detach(), f_image.detach())  # the documented caller pattern
    L.traversability_loss(head.head(feats, tau.detach(), in_view), targets).backward()
    assert tau.grad is None and f_image.grad is None
    assert all(p.grad is not None and p.grad.abs().sum() > 0 for p in head.parameters())
    # Without the detach, the loss would reach the image features: the check above can fail.
    L.traversability_loss(head(tau, f_image), targets).backward()
    assert f_image.grad is not None and f_image.grad.abs().sum() > 0


# --- L_pred ----------------------------------------------------------------------------------------------


def test_sor_prediction_loss_hand_cases():
    # mu = target: NLL = 2 * 0.5 log(2 pi) + log sx + log sy, SmoothL1 = 0.
    sx, sy = 0.5, 2.0
    out = L.sor_prediction_loss(t64([[1.0, -1.0]]), t64([[sx, sy]]), t64([[1.0, -1.0]]))
    assert out.item() == pytest.approx(math.log(2 * math.pi) + math.log(sx) + math.log(sy))
    # mu = 0, target = (1, 3), sigma = (1, 2): z = (1, 1.5), NLL = 0.5 (1 + 2.25) + log 2 + log(2 pi);
    # SmoothL1 (beta 1): |1| -> 0.5, |3| -> 3 - 0.5 = 2.5.
    out = L.sor_prediction_loss(t64([[0.0, 0.0]]), t64([[1.0, 2.0]]), t64([[1.0, 3.0]]))
    assert out.item() == pytest.approx(1.625 + math.log(2) + math.log(2 * math.pi) + 3.0)
    nll = -stats.multivariate_normal([0, 0], np.diag([1.0, 4.0])).logpdf([1.0, 3.0])
    assert out.item() == pytest.approx(nll + 3.0)


def test_sor_prediction_loss_gradcheck():
    mu, sigma, target = leaf([[0.3, -0.2], [1.5, 0.1]]), leaf([[0.4, 1.2], [0.7, 0.3]]), t64([[0.0, 0.5], [0.2, 0.0]])
    assert gradcheck(lambda m, s: L.sor_prediction_loss(m, s, target), (mu, sigma))


# --- L_neg -----------------------------------------------------------------------------------------------

G45 = BevGrid(x_min=-0.5, y_min=-1.0, resolution_m=0.5, rows=4, cols=5)


def test_sor_negative_single_cell_matches_numerical_integration():
    mu, sigma = (0.9, 0.2), (0.6, 0.4)
    coll = torch.zeros(1, 4, 5, dtype=torch.int8)
    coll[0, 2, 3] = 1  # x in [0.5, 1.0], y in [0.5, 1.0]
    coll[0, 0, 0] = -1  # unknown cells carry no penalty
    out = L.sor_negative_loss(t64([mu]), t64([sigma]), coll, G45).item()
    pdf = lambda y, x: stats.norm.pdf(x, mu[0], sigma[0]) * stats.norm.pdf(y, mu[1], sigma[1])  # noqa: E731
    ref, _ = integrate.dblquad(pdf, 0.5, 1.0, 0.5, 1.0, epsabs=1e-12)
    assert out == pytest.approx(ref, abs=1e-6) and ref > 0.05


def test_sor_negative_all_occupied_large_map_is_total_mass():
    grid = BevGrid(x_min=-10.0, y_min=-10.0, resolution_m=0.1, rows=200, cols=200)
    coll = torch.ones(2, 200, 200, dtype=torch.int8)
    out = L.sor_negative_loss(t64([[0.3, -0.4], [-1.0, 2.0]]), t64([[0.5, 1.0], [1.5, 0.8]]), coll, grid)
    assert out.item() == pytest.approx(1.0, abs=1e-9)
    assert L.sor_negative_loss(t64([[0.0, 0.0]]), t64([[1.0, 1.0]]), coll[:1] * 0, grid).item() == 0.0


@pytest.mark.parametrize("side", [1.0, -1.0])
@pytest.mark.parametrize("dtype", [torch.float32, D64])
def test_sor_negative_far_cell_keeps_its_tail_mass(side: float, dtype: torch.dtype):
    # A cell 10 sigma ahead of (or behind) mu: Phi(11) - Phi(10) cancels to 0; the tail forms keep its mass.
    # Also 5 sigma away in float32, where torch.special.ndtr is 4 % off.
    for near in (10.0, 5.0):
        x_min = near if side > 0 else -near - 1.0
        grid = BevGrid(x_min=x_min, y_min=-0.5, resolution_m=1.0, rows=1, cols=1)
        mu, sigma = torch.zeros(1, 2, dtype=dtype), torch.ones(1, 2, dtype=dtype)
        out = L.sor_negative_loss(mu, sigma, torch.ones(1, 1, 1), grid).item()
        ref = (stats.norm.sf(near) - stats.norm.sf(near + 1)) * (stats.norm.cdf(0.5) - stats.norm.cdf(-0.5))
        assert out > 0 and out == pytest.approx(ref, rel=1e-5)


def test_sor_negative_gradient_sign_and_gradcheck():
    coll = torch.zeros(1, 4, 5, dtype=torch.int8)
    coll[0, 3, :] = 1  # obstacle row x in [1.0, 1.5]
    sigma = t64([[0.3, 0.3]])
    near = L.sor_negative_loss(t64([[0.8, 0.0]]), sigma, coll, G45)
    far = L.sor_negative_loss(t64([[0.4, 0.0]]), sigma, coll, G45)
    assert far < near  # moving mu away from the obstacle lowers L_neg
    mu = leaf([[0.8, 0.0]])
    L.sor_negative_loss(mu, sigma, coll, G45).backward()
    assert mu.grad[0, 0] > 0  # descent decreases mu_x, away from the obstacle
    coll[0, 1, 2] = 1
    assert gradcheck(lambda m, s: L.sor_negative_loss(m, s, coll, G45), (leaf([[0.6, 0.1]]), leaf([[0.4, 0.7]])))


# --- L_cons ----------------------------------------------------------------------------------------------


def test_sor_consistency_hand_case():
    # p1 = mu (d = 0), p2 = mu + 2 sigma_x (d = 4): L = -rho log(1 + exp(-4 / rho)), rho = 0.5.
    out = L.sor_consistency_loss(t64([[[1.0, 2.0], [2.0, 2.0]]]), t64([[1.0, 2.0]]), t64([[0.5, 3.0]]), 0.5)
    assert out.item() == pytest.approx(-0.5 * math.log1p(math.exp(-8.0)))


def test_sor_consistency_soft_min_approaches_min():
    g = torch.Generator().manual_seed(4)
    p, mu, sigma = torch.randn(2, 16, 2, generator=g, dtype=D64), t64([[0.5, 0.0], [1.0, 1.0]]), t64([[1.0, 0.5]] * 2)
    d = (((p - mu[:, None]) / sigma[:, None]) ** 2).sum(-1)  # (B, N)
    d_min = d.min(dim=-1).values.mean().item()
    for rho in (0.5, 0.1, 1e-3):
        soft = L.sor_consistency_loss(p, mu, sigma, rho).item()
        assert d_min - rho * math.log(16) - 1e-12 <= soft <= d_min + 1e-12
    assert L.sor_consistency_loss(p, mu, sigma, 1e-4).item() == pytest.approx(d_min, abs=1e-3)


def test_sor_consistency_gradients_and_detach_switch():
    p, mu, sigma = leaf([[[0.3, 0.1], [1.1, -0.4], [2.0, 0.2]]]), leaf([[1.0, 0.0]]), leaf([[0.6, 0.9]])
    assert gradcheck(lambda a, b, c: L.sor_consistency_loss(a, b, c, 0.5), (p, mu, sigma))
    L.sor_consistency_loss(p, mu, sigma, 0.5).backward()
    assert mu.grad.abs().sum() > 0 and sigma.grad.abs().sum() > 0 and p.grad.abs().sum() > 0
    mu.grad = sigma.grad = p.grad = None
    L.sor_consistency_loss(p, mu, sigma, 0.5, detach_sor=True).backward()
    assert mu.grad is None and sigma.grad is None and p.grad.abs().sum() > 0


# --- L_smooth and the total ------------------------------------------------------------------------------


def test_smoothness_loss_hand_cases():
    line = t64([[[0.3 * i, -0.1 * i] for i in range(1, 17)]])  # straight, constant speed, from the origin
    assert L.smoothness_loss(line).item() == pytest.approx(0.0, abs=1e-24)
    assert L.smoothness_loss(line + t64([0.05, 0.0])).item() > 0  # not starting at the robot
    # p = (0,0), (1,0), (1,1): second difference (1,1) - 2 (1,0) + (0,0) = (-1, 1), |.|^2 = 2, one term.
    assert L.smoothness_loss(t64([[[1.0, 0.0], [1.0, 1.0]]])).item() == pytest.approx(2.0)
    # The origin counts: p = (0,0), (1,0), (3,0): (3 - 2 + 0, 0) -> 1.
    assert L.smoothness_loss(t64([[[1.0, 0.0], [3.0, 0.0]]])).item() == pytest.approx(1.0)
    assert gradcheck(L.smoothness_loss, (leaf([[[0.5, 0.1], [1.2, 0.3], [1.6, 0.9]]]),))
    # A camera away from the base frame's origin sees the robot at -camera_xy: a straight path from there is
    # smooth when p_0 is the robot, and not when it is taken to be the camera's ground point.
    robot = t64([[-0.4, 0.1]])
    from_robot = robot[:, None, :] + line
    assert L.smoothness_loss(from_robot, robot).item() == pytest.approx(0.0, abs=1e-24)
    assert L.smoothness_loss(from_robot).item() > 0.01


def test_total_loss_weights_and_logging_dict():
    w = L.LossWeights()
    terms = {"diff": t64(1.0).requires_grad_(True), "coll": t64(2.0), "neg": t64(0.5), "smooth": t64(4.0)}
    total, logged = L.total_loss(terms, w)
    # 25 * 1 + 0.3 * 2 + 8 * 0.5 + 0.05 * 4 = 25 + 0.6 + 4 + 0.2 = 29.8 (ablation: trav, pred, cons left out)
    assert total.item() == pytest.approx(29.8)
    assert logged.keys() == terms.keys() and logged["coll"].item() == pytest.approx(0.6)
    assert not logged["diff"].requires_grad and total.requires_grad
    with pytest.raises(ValueError, match="subset"):
        L.total_loss({"collision": t64(1.0)}, w)
    with pytest.raises(ValueError, match="subset"):
        L.total_loss({}, w)
