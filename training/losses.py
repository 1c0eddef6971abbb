"""The seven training objectives of Sec. 3.3 and their weights (Supplementary Table S2).

    L = l_diff L_diff + (l_coll L_coll + l_trav L_trav) + (l_pred L_pred + l_neg L_neg + l_cons L_cons)
        + l_smooth L_smooth

Spaces. The denoiser works in diffusion space z (the manifest's ``trajectory_normalization``: per-waypoint
positions or increments, centred and scaled; ``export.network.to_diffusion`` / ``from_diffusion``);
``denoised_estimate`` returns z0_hat and the caller maps it to the height-normalized tau0_hat that L_cons
and the traversability head read. L_smooth reads tau0_hat / ``cfg.trajectory_scale`` (a choice the paper
leaves open: on tau~, up to ~35 units, it outweighed L_diff 12:1 at initialization). tau0_hat times the
camera height h (and ``bev.inverse_augment``) gives the metric label-frame
points that L_coll samples the SDF at. The SoR head predicts height-normalized (mu~, sigma~); L_pred uses
them directly, L_neg wants h mu~, h sigma~.

Every loss returns a scalar: the mean over the batch of a per-sample value.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import torch
import torch.nn.functional as F

from canonnav.training.bev import BevGrid

__all__ = [
    "LossWeights", "EmbodimentParams", "Sharpness", "diffusion_loss", "denoised_estimate", "collision_loss",
    "traversability_targets", "traversability_loss", "sor_prediction_loss", "sor_negative_loss",
    "sor_consistency_loss", "smoothness_loss", "total_loss",
]


def _nonnegative(obj: object) -> None:
    for f in fields(obj):  # type: ignore[arg-type]
        value = getattr(obj, f.name)
        if not (math.isfinite(value) and value >= 0):
            raise ValueError(f"{f.name} must be finite and >= 0, got {value!r}")


@dataclass(frozen=True)
class LossWeights:
    """lambda_* of Table S2; a term switched off (ablation) is simply left out of ``total_loss``."""

    diff: float = 25.0  # L_diff, DDPM epsilon MSE
    coll: float = 0.3  # L_coll, safety: trajectory-level clearance
    trav: float = 5.0  # L_trav, safety: waypoint traversability head
    pred: float = 2.0  # L_pred, progress: SoR fit to s*
    neg: float = 8.0  # L_neg, progress: SoR mass on collision cells
    cons: float = 0.25  # L_cons, progress: trajectory / SoR consistency
    smooth: float = 0.05  # L_smooth, second differences

    def __post_init__(self) -> None:
        _nonnegative(self)

    def as_dict(self) -> dict[str, float]:
        return asdict(self)


@dataclass(frozen=True)
class EmbodimentParams:
    """Per-platform distances (Supplementary S2.3, "Embodiment-Specific Planning Parameters"), metres."""

    d_robot: float = 0.25  # robot radius: L_trav target is 0 where M_sdf <= d_robot
    d_safe: float = 0.75  # safety margin of L_coll, extra clearance beyond the body

    def __post_init__(self) -> None:
        _nonnegative(self)
        if self.d_robot <= 0 or self.d_safe < self.d_robot:
            raise ValueError(f"need 0 < d_robot <= d_safe, got d_robot={self.d_robot!r}, d_safe={self.d_safe!r}")


@dataclass(frozen=True)
class Sharpness:
    """Sharpness of the soft penalties (Table S2)."""

    eta: float = 0.1  # L_coll softplus temperature, metres
    gamma: float = 2.0  # L_coll log-sum-exp (soft-max over waypoints)
    rho: float = 0.5  # L_cons soft-min temperature

    def __post_init__(self) -> None:
        _nonnegative(self)
        if min(self.eta, self.gamma, self.rho) <= 0:
            raise ValueError(f"eta, gamma, rho must be positive, got {self!r}")


def diffusion_loss(eps_pred: torch.Tensor, eps: torch.Tensor) -> torch.Tensor:
    """L_diff: mean squared error between predicted and sampled noise, both (B, N, 2)."""
    return F.mse_loss(eps_pred, eps)


def denoised_estimate(
    x_k: torch.Tensor, eps_pred: torch.Tensor, alphas_cumprod: torch.Tensor, k: torch.Tensor
) -> torch.Tensor:
    """Eq. 6: x0_hat = (x_k - sqrt(1 - abar_k) eps) / sqrt(abar_k), in diffusion space, not clipped.

    x_k, eps_pred (B, N, 2); alphas_cumprod (T,) (``ddpm_schedule(...)["alphas_cumprod"]``); k (B,) int.
    The runtime sampler clips x0 to [-1, 1]; training does not, so the supervision keeps its gradient.
    """
    abar = torch.as_tensor(alphas_cumprod, dtype=x_k.dtype, device=x_k.device)[k][:, None, None]  # (B, 1, 1)
    return (x_k - torch.sqrt(1.0 - abar) * eps_pred) / torch.sqrt(abar)


def collision_loss(sdf_at_waypoints: torch.Tensor, d_safe: float, eta: float, gamma: float) -> torch.Tensor:
    """L_coll: c_i = softplus((d_safe - M_sdf(h p_i)) / eta), L = (1/gamma) log sum_i exp(gamma c_i).

    sdf_at_waypoints (B, N) metres, from ``bev.sample_map`` at the metric label-frame waypoints, so the
    gradient reaches the waypoints through the bilinear sample.
    """
    c = F.softplus((d_safe - sdf_at_waypoints) / eta)  # (B, N)
    return (torch.logsumexp(gamma * c, dim=-1) / gamma).mean()


def traversability_targets(
    sdf: torch.Tensor, unknown: torch.Tensor, in_view: torch.Tensor, d_robot: float, out_of_view: float = 0.5
) -> torch.Tensor:
    """q*: 1 where in view, known and M_sdf > d_robot; 0 where in view, known and M_sdf <= d_robot; else 0.5.

    sdf (B, N) metres, unknown (B, N) bool (collision-map cell -1 or off the map), in_view (B, N) bool
    (the canonical projection of the augmented waypoint is in the image) -> (B, N) in sdf's dtype.
    """
    clear = (sdf > d_robot).to(sdf.dtype)
    return torch.where(in_view & ~unknown, clear, torch.full_like(sdf, out_of_view))


def traversability_loss(q_pred: torch.Tensor, targets: torch.Tensor) -> torch.Tensor:
    """L_trav: mean BCE(q_pred, q*) over batch and waypoints; q_pred, targets (B, N) in [0, 1].

    Stop-gradient (Sec. 3.3): L_trav must update only the traversability network. The caller therefore
    feeds the head detached inputs,
        feats, in_view = head.sample_features(tau0_hat.detach(), f_image.detach())
        q_pred = head.head(feats, tau0_hat.detach(), in_view)
    Out-of-view waypoints get q = 0.5 from the head (a constant), so they add ln 2 and no gradient.
    """
    return F.binary_cross_entropy(q_pred, targets.to(q_pred.dtype))


def sor_prediction_loss(mu: torch.Tensor, sigma: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """L_pred: -log N(s~*; mu~, diag sigma~^2) + SmoothL1(mu~, s~*), each summed over (x, y).

    mu, sigma (B, 2) height-normalized, sigma > 0; target (B, 2) height-normalized s*/h. SmoothL1 has
    torch's default beta = 1.
    """
    z = (target - mu) / sigma  # (B, 2)
    nll = (0.5 * z**2 + torch.log(sigma) + 0.5 * math.log(2.0 * math.pi)).sum(dim=-1)  # (B,)
    l1 = F.smooth_l1_loss(mu, target, reduction="none").sum(dim=-1)  # (B,)
    return (nll + l1).mean()


def _ndtr(z: torch.Tensor) -> torch.Tensor:
    """Standard normal CDF Phi(z) = erfc(-z / sqrt 2) / 2, accurate in the lower tail.

    torch.special.ndtr (torch 2.13, CPU) goes through 1 + erf and loses the tail: 4 % off at z = -5 in
    float32, exactly 0 at z = -10 even in float64.
    """
    return 0.5 * torch.special.erfc(-z / math.sqrt(2.0))


def _interval_mass(lo: torch.Tensor, hi: torch.Tensor, mu: torch.Tensor, sigma: torch.Tensor) -> torch.Tensor:
    """P(lo <= X < hi) for X ~ N(mu, sigma^2). lo, hi (K,); mu, sigma (B,) -> (B, K).

    Uses the upper tail Phi(-a) - Phi(-b) where both edges lie above the mean, so far cells keep their
    (tiny) mass instead of cancelling 1 - 1.
    """
    a = (lo[None, :] - mu[:, None]) / sigma[:, None]  # (B, K)
    b = (hi[None, :] - mu[:, None]) / sigma[:, None]
    return torch.where(a > 0, _ndtr(-a) - _ndtr(-b), _ndtr(b) - _ndtr(a))


def sor_negative_loss(mu_m: torch.Tensor, sigma_m: torch.Tensor, coll: torch.Tensor, grid: BevGrid) -> torch.Tensor:
    """L_neg: SoR probability mass on occupied cells, exact per cell from the Gaussian CDF.

    mass_ij = [Phi((x_i+1 - mu_x)/s_x) - Phi((x_i - mu_x)/s_x)] [same in y] is separable, so
    L = sum_ij occ_ij mx_i my_j. mu_m, sigma_m (B, 2) metric (h mu~, h sigma~, in the label frame);
    coll (B, Hx, Wy) collision map (only cells equal to 1 count; unknown -1 and mass off the map do not).
    """
    if coll.ndim != 3 or tuple(coll.shape[1:]) != (grid.rows, grid.cols):
        raise ValueError(f"coll must be (B, {grid.rows}, {grid.cols}), got {tuple(coll.shape)}")
    xe = grid.row_edges(dtype=mu_m.dtype, device=mu_m.device)  # (Hx + 1,)
    ye = grid.col_edges(dtype=mu_m.dtype, device=mu_m.device)  # (Wy + 1,)
    mx = _interval_mass(xe[:-1], xe[1:], mu_m[:, 0], sigma_m[:, 0])  # (B, Hx)
    my = _interval_mass(ye[:-1], ye[1:], mu_m[:, 1], sigma_m[:, 1])  # (B, Wy)
    occ = (coll == 1).to(mu_m.dtype)  # (B, Hx, Wy)
    return torch.einsum("bi,bij,bj->b", mx, occ, my).mean()


def sor_consistency_loss(
    waypoints: torch.Tensor, mu: torch.Tensor, sigma: torch.Tensor, rho: float, detach_sor: bool = False
) -> torch.Tensor:
    """L_cons: d_i = (p_i - mu~)^T diag(sigma~^2)^-1 (p_i - mu~), L = -rho log sum_i exp(-d_i / rho).

    waypoints (B, N, 2) height-normalized tau0_hat; mu, sigma (B, 2) height-normalized. The soft-min lies
    in [min_i d_i - rho log N, min_i d_i]. By default the gradient reaches both the trajectory and the
    SoR (the paper's "consistency between" the two); ``detach_sor=True`` makes the SoR a fixed target.
    Alone, this term would be lowered by inflating sigma~; L_pred's log sigma~ and L_neg hold it.
    """
    if detach_sor:
        mu, sigma = mu.detach(), sigma.detach()
    d = (((waypoints - mu[:, None, :]) / sigma[:, None, :]) ** 2).sum(dim=-1)  # (B, N)
    return (-rho * torch.logsumexp(-d / rho, dim=-1)).mean()


def smoothness_loss(waypoints: torch.Tensor, origin: torch.Tensor | None = None) -> torch.Tensor:
    """L_smooth: mean over batch and i of ||p_{i+1} - 2 p_i + p_{i-1}||^2, with p_0 = the robot.

    waypoints (B, N, 2) in any units; origin (B, 2) the robot in the same units (default 0: a camera at the
    base frame's origin; a camera elsewhere sees the robot at -camera_xy in its ground frame). ``Objective``
    passes tau0_hat / trajectory_scale (see the module docstring). Zero for a straight constant-speed path
    from the robot.
    """
    start = torch.zeros_like(waypoints[:, :1]) if origin is None else origin[:, None, :]
    p = torch.cat([start, waypoints], dim=1)  # (B, N + 1, 2)
    second = p[:, 2:] - 2.0 * p[:, 1:-1] + p[:, :-2]  # (B, N - 1, 2)
    return (second**2).sum(dim=-1).mean()


def total_loss(terms: dict[str, torch.Tensor], weights: LossWeights) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """sum_k lambda_k L_k over the terms present, and the weighted terms (detached) for logging.

    terms maps names of ``LossWeights`` fields ("diff", "coll", ...) to scalar losses; ablations leave
    terms out. An unknown name or an empty dict is an error.
    """
    lam = weights.as_dict()
    unknown = sorted(set(terms) - set(lam))
    if unknown or not terms:
        raise ValueError(f"terms must be a non-empty subset of {sorted(lam)}, got {sorted(terms)}")
    weighted = {name: lam[name] * value for name, value in terms.items()}
    total = torch.stack(list(weighted.values())).sum()
    return total, {name: value.detach() for name, value in weighted.items()}
