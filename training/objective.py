"""One training step's losses (Sec. 3.3): diffusion, safety (collision, traversability), local progress
(SoR prediction, negative mass, consistency) and smoothness, on a batch from ``TrainingDataset``."""

from __future__ import annotations

from dataclasses import dataclass, field

import torch
from torch import nn

from canonnav.export.network import CanonNav, from_diffusion, project_canonical, to_diffusion
from canonnav.export.schedule import ddpm_schedule

from . import losses as L
from .bev import BevGrid, cell_value, inverse_augment, sample_map

__all__ = ["Objective", "ObjectiveConfig", "traversability_labels"]


@dataclass(frozen=True)
class ObjectiveConfig:
    """Loss weights (Table S2), embodiment (d_robot, d_safe) and the Table 2 ablation switches."""

    weights: L.LossWeights = field(default_factory=L.LossWeights)
    embodiment: L.EmbodimentParams = field(default_factory=L.EmbodimentParams)
    sharpness: L.Sharpness = field(default_factory=L.Sharpness)
    safety: bool = True  # S: L_coll + L_trav
    progress: bool = True  # P: L_pred + L_neg + L_cons
    min_abar: float = 0.01  # estimate-based terms (coll, trav, cons, smooth) skip steps with abar_k below this
    # Diffusion draws per image: each image's f_cond is denoised at R independent (k, eps) draws. The
    # encoder's forward + backward is ~90 % of a tiny-config step on CPU and the denoiser ~6 %, so R = 8 gives
    # the denoiser 8x the training signal for ~20 % more step time. R = 1 is the plain objective.
    diffusion_draws: int = 1

    def __post_init__(self) -> None:
        if not (isinstance(self.diffusion_draws, int) and self.diffusion_draws >= 1):
            raise ValueError(f"diffusion_draws must be an integer >= 1, got {self.diffusion_draws!r}")

    def effective_weights(self) -> L.LossWeights:
        w = self.weights
        zero_s = {} if self.safety else {"coll": 0.0, "trav": 0.0}
        zero_p = {} if self.progress else {"pred": 0.0, "neg": 0.0, "cons": 0.0}
        return L.LossWeights(**{**w.__dict__, **zero_s, **zero_p})


def in_valid_pixels(uv: torch.Tensor, in_view: torch.Tensor, valid: torch.Tensor) -> torch.Tensor:
    """in_view (B, N) and the canonical validity mask (B, H, W) at the nearest pixel of uv (B, N, 2)."""
    b, h, w = valid.shape
    u = uv[..., 0].floor().long().clamp(0, w - 1)
    v = uv[..., 1].floor().long().clamp(0, h - 1)
    seen = valid[torch.arange(b)[:, None], v, u]
    return in_view & seen


def traversability_labels(p: torch.Tensor, metric: torch.Tensor, sdf_wp: torch.Tensor, coll: torch.Tensor,
                          valid: torch.Tensor, grid: BevGrid, cfg, d_robot: float) -> torch.Tensor:
    """L_trav's targets q* (B, N) of waypoints p (B, N, 2) in the head's units, ``metric`` (B, N, 2) the same
    points on the label maps, ``sdf_wp`` (B, N) the SDF there; coll (B, Hx, Wy), valid (B, H~, W~)."""
    uv, in_view = project_canonical(p, cfg)
    in_view = in_valid_pixels(uv, in_view, valid)
    unknown = cell_value(grid, coll, metric) < 0
    return L.traversability_targets(sdf_wp, unknown, in_view, d_robot, cfg.trav_out_of_view)


class Objective(nn.Module):
    """The network plus every loss term; ``forward(batch)`` -> (weighted total, unweighted terms).

    A module, so DistributedDataParallel wraps the whole step and its gradient hooks see the forward.
    """

    def __init__(self, net: CanonNav, cfg: ObjectiveConfig, grid: BevGrid) -> None:
        super().__init__()
        self.net = net
        self.cfg = cfg
        self.grid = grid
        self.weights = cfg.effective_weights()
        sched = ddpm_schedule(net.cfg.num_diffusion_steps, net.cfg.beta_schedule)
        self.register_buffer("alphas_cumprod", torch.tensor(sched["alphas_cumprod"], dtype=torch.float32),
                             persistent=False)

    def forward(self, batch: dict[str, torch.Tensor],
                generator: torch.Generator | None = None) -> tuple[torch.Tensor, dict[str, float]]:
        net = self.net
        mcfg = net.cfg
        f_image, f_cond = net.encoder(batch["image"], batch["goal"])
        n_img = f_cond.shape[0]
        rep = torch.arange(n_img, device=f_cond.device).repeat(self.cfg.diffusion_draws)  # (B R,) image of a draw
        b = len(rep)
        abar = self.alphas_cumprod
        # --- diffusion (L_diff) and the denoised estimate (Eq. 6), R draws per image ---
        x0 = to_diffusion(batch["waypoints"][rep], mcfg).clamp(-mcfg.clip_sample_range, mcfg.clip_sample_range)
        k = torch.randint(0, len(abar), (b,), generator=generator, device=x0.device)
        eps = torch.randn(x0.shape, generator=generator, device=x0.device)
        a = abar[k][:, None, None]
        x_k = a.sqrt() * x0 + (1 - a).sqrt() * eps
        eps_pred = net.denoiser(x_k, k, f_cond[rep])
        # Eq. 6, clipped to the sample range as the sampler does at inference: at k = T-1 the squared-cosine
        # schedule has abar ~ 2e-5, so the raw estimate amplifies the noise-prediction error ~200x.
        x0_hat = L.denoised_estimate(x_k, eps_pred, abar, k).clamp(-mcfg.clip_sample_range, mcfg.clip_sample_range)
        p_hat = from_diffusion(x0_hat, mcfg)  # (B, N, 2) height-normalized
        terms = {"diff": L.diffusion_loss(eps_pred, eps)}
        # The estimate-based terms skip steps where the estimate is essentially noise (abar_k < min_abar: only
        # k = T-1 of the squared-cosine schedule, abar ~ 2e-5, whose estimate amplifies errors ~200x).
        use = abar[k] >= self.cfg.min_abar
        emb, sh = self.cfg.embodiment, self.cfg.sharpness
        img_use = rep[use]  # image of each draw the estimate-based terms keep
        sub = {key: batch[key][img_use] for key in ("scale", "yaw", "flip", "sdf", "coll", "valid", "origin")}
        p_use = p_hat[use]
        if p_use.shape[0] == 0:
            zero = p_hat.sum() * 0.0
            terms.update(coll=zero, trav=zero, smooth=zero)
        else:
            # --- safety: SDF at the metric waypoints, mapped back onto the un-augmented label maps ---
            metric = inverse_augment(p_use * sub["scale"][:, None, None], sub["yaw"], sub["flip"])
            sdf_wp = sample_map(self.grid, sub["sdf"], metric)
            terms["coll"] = L.collision_loss(sdf_wp, emb.d_safe, sh.eta, sh.gamma)
            with torch.no_grad():
                targets = traversability_labels(p_use, metric, sdf_wp, sub["coll"], sub["valid"], self.grid, mcfg,
                                                emb.d_robot)
            q = net.traversability(p_use.detach(), f_image[img_use].detach())  # stop-gradient: trains the head only
            terms["trav"] = L.traversability_loss(q, targets)
            # L_smooth on tau~ / trajectory_scale, the positions' diffusion units whatever the representation
            # (the paper leaves its units open; taken on tau~, up to ~35 units, at lambda 0.05 it outweighed
            # L_diff 12:1 at init and drove L_diff up).
            terms["smooth"] = L.smoothness_loss(p_use / mcfg.trajectory_scale, sub["origin"] / mcfg.trajectory_scale)
        # --- local progress: Scope-of-Reach ---
        mu, sigma = net.sor_head(f_cond)
        terms["pred"] = L.sor_prediction_loss(mu, sigma, batch["sor_target"])
        mu_m = inverse_augment((mu * batch["scale"][:, None])[:, None, :], batch["yaw"], batch["flip"])[:, 0]
        # yaw <= 15 deg: the axis-aligned sigma is kept in the un-augmented frame (exact without yaw)
        terms["neg"] = L.sor_negative_loss(mu_m, sigma * batch["scale"][:, None], batch["coll"], self.grid)
        terms["cons"] = (L.sor_consistency_loss(p_use, mu[img_use], sigma[img_use], sh.rho) if p_use.shape[0]
                         else mu.sum() * 0.0)
        total, _ = L.total_loss(terms, self.weights)
        return total, {name: float(v.detach()) for name, v in terms.items()} | {"total": float(total.detach())}
