"""The CanonNav network (Sec. 3, Table S1): encoder, Scope-of-Reach head, denoiser, traversability head.

Each of the four parts has exactly the signature of its exported ONNX graph:

    Encoder:             image (B, H~, W~, 3) uint8 RGB, goal (B, 2) = g~ = (r/h, theta)
                         -> f_image (B, C_I, H_p, W_p), f_cond (B, C_I + 2 C_G)
    ScopeOfReachHead:    f_cond (B, D) -> sor_mean (B, 2), sor_std (B, 2)       (height-normalized)
    ConditionalUnet1D:   sample (B, N, 2), step (B,) int64, f_cond (B, D) -> epsilon (B, N, 2)
    TraversabilityHead:  waypoints (B, N, 2) height-normalized, f_image (1, C_I, H_p, W_p) -> q (B, N)
"""

from __future__ import annotations

import math
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import nn

from .backbone import Backbone
from .config import ModelConfig
from .unet import ConditionalUnet1D

__all__ = ["CanonNav", "Encoder", "ScopeOfReachHead", "TraversabilityHead", "from_diffusion", "project_canonical",
           "to_diffusion"]


def to_diffusion(tau: torch.Tensor, cfg: ModelConfig) -> torch.Tensor:
    """Height-normalized waypoints (B, N, 2) -> diffusion space (B, N, 2), unclipped (the manifest's
    ``trajectory_normalization``; numpy twin: ``runtime.sampler.TrajectoryNormalization``)."""
    norm = cfg.normalization()
    if norm.representation == "increments":
        tau = torch.diff(tau, dim=-2, prepend=torch.zeros_like(tau[..., :1, :]))
    center = torch.tensor(norm.center, dtype=tau.dtype, device=tau.device)
    return (tau - center) / torch.tensor(norm.scale, dtype=tau.dtype, device=tau.device)


def from_diffusion(z: torch.Tensor, cfg: ModelConfig) -> torch.Tensor:
    """Diffusion space (B, N, 2) -> height-normalized waypoints (B, N, 2): the inverse of ``to_diffusion``."""
    norm = cfg.normalization()
    v = z * torch.tensor(norm.scale, dtype=z.dtype, device=z.device) + torch.tensor(norm.center, dtype=z.dtype,
                                                                                    device=z.device)
    return torch.cumsum(v, dim=-2) if norm.representation == "increments" else v


class Encoder(nn.Module):
    """Canonical image + normalized goal -> (f_I, f_cond) (Eq. 1, Table S1)."""

    def __init__(self, cfg: ModelConfig, backbone_weights: str | Path | None = None, lora: bool = True) -> None:
        super().__init__()
        self.backbone = Backbone(cfg, backbone_weights, lora=lora)
        hidden = cfg.backbone.hidden_size
        layers = len(cfg.backbone.feature_layers)
        self.register_buffer("mean", torch.tensor(cfg.image_mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(cfg.image_std).view(1, 3, 1, 1), persistent=False)
        self.layer_proj = nn.ModuleList([nn.Conv2d(hidden, cfg.layer_channels, 1) for _ in range(layers)])
        self.fuse = nn.Conv2d(cfg.layer_channels * layers, cfg.image_channels, 1)
        c_g = cfg.goal_channels
        self.goal_mlp = nn.Sequential(nn.Linear(2, c_g), nn.SiLU(), nn.Linear(c_g, c_g))
        # g~ = (r/h, theta) is brought to O(1) before the MLP: r/h by the trajectory scale, theta by pi.
        goal_scale = torch.tensor([1.0 / cfg.trajectory_scale, 1.0 / math.pi])
        self.register_buffer("goal_scale", goal_scale, persistent=False)
        self.cross_attention = nn.MultiheadAttention(
            c_g, cfg.attention_heads, kdim=cfg.image_channels, vdim=cfg.image_channels, batch_first=True
        )

    def image_features(self, image: torch.Tensor) -> torch.Tensor:
        """(B, H, W, 3) uint8 RGB -> f_I (B, C_I, H_p, W_p)."""
        x = image.permute(0, 3, 1, 2).to(torch.float32) / 255.0
        x = (x - self.mean) / self.std
        feats = self.backbone(x)
        return self.fuse(torch.cat([proj(f) for proj, f in zip(self.layer_proj, feats)], dim=1))

    def forward(self, image: torch.Tensor, goal: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        f_image = self.image_features(image)  # (B, C_I, H_p, W_p)
        f_goal = self.goal_mlp(goal * self.goal_scale)  # (B, C_G)
        tokens = f_image.flatten(2).transpose(1, 2)  # (B, H_p W_p, C_I)
        f_att, _ = self.cross_attention(f_goal[:, None, :], tokens, tokens, need_weights=False)
        f_cond = torch.cat([f_image.mean(dim=(2, 3)), f_goal, f_att[:, 0, :]], dim=-1)
        return f_image, f_cond


class ScopeOfReachHead(nn.Module):
    """f_cond -> height-normalized SoR Gaussian (mu~, sigma~), sigma~ strictly positive."""

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        h = cfg.sor_hidden
        self.shared = nn.Sequential(nn.Linear(cfg.cond_dim, h), nn.ReLU(), nn.Linear(h, h), nn.ReLU())
        self.mean = nn.Linear(h, 2)
        self.std = nn.Linear(h, 2)
        self.scale = cfg.trajectory_scale
        self.min_std = cfg.sor_min_std

    def forward(self, f_cond: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        z = self.shared(f_cond)
        return self.scale * self.mean(z), self.scale * (F.softplus(self.std(z)) + self.min_std)


def project_canonical(waypoints: torch.Tensor, cfg: ModelConfig) -> tuple[torch.Tensor, torch.Tensor]:
    """Eq. 5 in image coordinates (v down): u~ = c~x - f~x y~/x~, v~ = c~y + f~y / x~.

    The paper prints v~ = c~y - f~y/x~ with the v axis pointing up; with OpenCV's v axis (down), which the
    warped image has, ground points lie below the horizon, hence the + sign. The torch twin of
    ``canonnav.runtime.geometry.project_canonical``: "in front" is x~ > ``cfg.trav_min_depth``, by default the
    runtime's ``IN_FRONT_EPS`` (the manifest's ``traversability.min_depth``).
    waypoints (B, N, 2) -> uv (B, N, 2), in_view (B, N) bool (in front of the camera and inside the image).
    """
    x, y = waypoints[..., 0], waypoints[..., 1]
    in_front = x > cfg.trav_min_depth
    safe_x = torch.where(in_front, x, torch.ones_like(x))
    u = cfg.canonical_cx - cfg.canonical_fx * y / safe_x
    v = cfg.canonical_cy + cfg.canonical_fy / safe_x
    inside = (u >= 0) & (u < cfg.canonical_width) & (v >= 0) & (v < cfg.canonical_height)
    return torch.stack([u, v], dim=-1), in_front & inside


class TraversabilityHead(nn.Module):
    """Per-waypoint traversability q in (0, 1) from f_I sampled at each waypoint's canonical projection.

    Waypoints behind the camera or outside the canonical view get q = ``cfg.trav_out_of_view`` (0.5,
    "unknown", the value L_trav trains towards for out-of-view points); their feature is zero. With
    ``cfg.trav_ring`` the feature also holds f_I at ``trav_ring_points`` points on each ring around the
    waypoint (zero where a ring point is out of view) and the ring points' in-view flags.
    With ``cfg.trav_context`` > 0, f_I first passes that many residual 3x3 convolutions (the head's own
    image context; f_I itself is the encoder's and stays as it is).
    """

    def __init__(self, cfg: ModelConfig) -> None:
        super().__init__()
        self.cfg = cfg
        h, k = cfg.trav_hidden, cfg.trav_kernel
        angles = 2 * math.pi * torch.arange(cfg.trav_ring_points, dtype=torch.float32) / cfg.trav_ring_points
        ring = [r * torch.stack([torch.cos(angles), torch.sin(angles)], -1) for r in cfg.trav_ring]
        # (M, 2) offsets of the ring points; not a parameter, so checkpoints keep their keys
        self.register_buffer("ring", torch.cat(ring) if ring else torch.zeros(0, 2), persistent=False)
        m = len(self.ring)
        self.feature_dim = cfg.image_channels * (1 + m) + m
        self.mlp = nn.Sequential(nn.Linear(self.feature_dim + 3, h), nn.ReLU(), nn.Linear(h, h), nn.ReLU())
        self.conv = nn.Sequential(nn.Conv1d(h, h, k, padding=k // 2), nn.ReLU(), nn.Conv1d(h, 1, 1))
        c = cfg.image_channels
        # cfg.trav_context residual 3x3 blocks over f_I (absent, so no keys, when 0: the paper's head)
        self.context = nn.ModuleList(
            nn.Sequential(nn.ReLU(), nn.Conv2d(c, c, 3, padding=1)) for _ in range(cfg.trav_context))

    def sample_features(self, waypoints: torch.Tensor, f_image: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Bilinear f_I at the projections: (B, N, feature_dim) (zero out of view) and the in-view mask (B, N).

        feature_dim = C_I without rings; with M ring points, [f_I at the waypoint, at each ring point (M C_I),
        the ring points' in-view flags (M)]."""
        cfg = self.cfg
        b, n = waypoints.shape[:2]
        m = len(self.ring)
        pts = waypoints
        if m:
            pts = torch.cat([waypoints[:, :, None], waypoints[:, :, None] + self.ring.to(waypoints.dtype)], 2)
            pts = pts.reshape(b, n * (1 + m), 2)
        uv, in_view = project_canonical(pts, cfg)
        size = torch.tensor([cfg.canonical_width, cfg.canonical_height], dtype=uv.dtype)
        grid = torch.where(in_view[..., None], 2.0 * uv / size - 1.0, torch.zeros_like(uv))  # (B, P, 2)
        for block in self.context:  # on the one image's map, before it is shared by the B paths
            f_image = f_image + block(f_image)
        fmap = f_image.expand(b, -1, -1, -1)
        sampled = F.grid_sample(fmap, grid[:, :, None, :], mode="bilinear", align_corners=False)  # (B, C, P, 1)
        feats = sampled[..., 0].transpose(1, 2) * in_view[..., None].to(sampled.dtype)  # (B, P, C)
        if not m:
            return feats, in_view
        flags = in_view.reshape(b, n, 1 + m)
        feats = torch.cat([feats.reshape(b, n, (1 + m) * feats.shape[-1]), flags[..., 1:].to(feats.dtype)], -1)
        return feats, flags[..., 0]

    def forward(self, waypoints: torch.Tensor, f_image: torch.Tensor) -> torch.Tensor:
        feats, in_view = self.sample_features(waypoints, f_image)
        return self.head(feats, waypoints, in_view)

    def head(self, feats: torch.Tensor, waypoints: torch.Tensor, in_view: torch.Tensor) -> torch.Tensor:
        """MLP + Conv1D on [feature, waypoint, in-view flag] -> q (B, N)."""
        flag = in_view.to(feats.dtype)[..., None]
        z = self.mlp(torch.cat([feats, waypoints / self.cfg.trajectory_scale, flag], dim=-1))  # (B, N, h)
        logits = self.conv(z.transpose(1, 2))[:, 0, :]  # (B, N)
        return torch.where(in_view, torch.sigmoid(logits), torch.full_like(logits, self.cfg.trav_out_of_view))


class CanonNav(nn.Module):
    """The whole network; ``cfg`` selects ``paper`` or ``tiny``."""

    def __init__(
        self, cfg: ModelConfig, backbone_weights: str | Path | None = None, lora: bool = True, layout: str = "folded"
    ) -> None:
        super().__init__()
        self.cfg = cfg
        self.encoder = Encoder(cfg, backbone_weights, lora=lora)
        self.sor_head = ScopeOfReachHead(cfg)
        self.denoiser = ConditionalUnet1D(cfg, layout=layout)
        self.traversability = TraversabilityHead(cfg)

    def merge_lora(self) -> None:
        self.encoder.backbone.merge_lora()
