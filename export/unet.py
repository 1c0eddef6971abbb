"""Conditional 1D U-Net denoiser epsilon_theta(tau_k, k, f_cond) (Table S1; NoMaD / Diffusion Policy layout).

Channels 2 -> c0 -> c1 -> c2 -> c1 -> c0 -> 2 (paper: 128/256/512); every residual block is FiLM-conditioned
(per-channel scale and bias) on [step embedding, f_cond].

Three layouts of the same arithmetic (same weights up to a unit kernel axis), picked by ``layout``:
- ``conv1d``: ``(B, C, N)`` with Conv1d, the textbook form;
- ``conv2d``: ``(B, C, 1, N)`` with Conv2d over a ``(1, k)`` kernel;
- ``folded``: the batch folded into the height axis, ``(1, C, B, N)`` with the same ``(1, k)`` Conv2d.
  A height-1 kernel never mixes rows, so candidates stay independent, and GroupNorm is taken per row.
  onnxruntime's CPU Conv runs one GEMM per image; folding turns B small GEMMs into one large one.
``canonnav-export bench`` times all three; the exported graph uses the fastest (``folded``).
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from .config import ModelConfig

__all__ = ["LAYOUTS", "ConditionalUnet1D", "SinusoidalStepEmbedding", "conv1d_state_to_conv2d"]


class SinusoidalStepEmbedding(nn.Module):
    """Diffusion step k (B,) -> (B, dim) sinusoidal features (as in DDPM / Diffusion Policy)."""

    def __init__(self, dim: int) -> None:
        super().__init__()
        half = dim // 2
        freqs = torch.exp(-math.log(10000.0) * torch.arange(half, dtype=torch.float32) / (half - 1))
        self.register_buffer("freqs", freqs, persistent=False)

    def forward(self, step: torch.Tensor) -> torch.Tensor:
        angles = step.to(torch.float32)[:, None] * self.freqs[None, :]  # (B, dim/2)
        return torch.cat([angles.sin(), angles.cos()], dim=-1)


LAYOUTS = ("conv1d", "conv2d", "folded")


class _FoldedGroupNorm(nn.GroupNorm):
    """GroupNorm of a batch-folded ``(1, C, B, N)`` map: statistics per (group, row), as GroupNorm per sample.

    Written as a LayerNorm over (C/G, N) of a (B, G, C/G * N) view, which exports to onnxruntime's fused
    LayerNormalization kernel instead of a chain of reductions.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        _, c, b, n = x.shape
        g = self.num_groups
        rows = x.reshape(g, c // g, b, n).permute(2, 0, 1, 3).reshape(b, g, (c // g) * n)
        rows = F.layer_norm(rows, (rows.shape[-1],), eps=self.eps)
        y = rows.reshape(b, g, c // g, n).permute(1, 2, 0, 3).reshape(1, c, b, n)
        return y * self.weight[None, :, None, None] + self.bias[None, :, None, None]


class ExpMish(nn.Module):
    """Mish, x * tanh(softplus(x)), through one Exp: tanh(log(1 + e)) = n / (n + 2) with n = e (e + 2).

    The same function to float32 rounding; the exported ONNX Mish expands to Softplus, which
    onnxruntime's CPU provider runs slowly (a fifth of the U-Net's time). exp is capped at x = 20, where
    n / (n + 2) is already 1 in float32, so nothing overflows.
    """

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        e = torch.exp(torch.clamp(x, max=20.0))
        n = e * (e + 2.0)
        return x * (n / (n + 2.0))


class _Ops:
    """Factory for the layout's layers; ``expand`` turns a (B, C) vector into a broadcastable map."""

    def __init__(self, layout: str) -> None:
        if layout not in LAYOUTS:
            raise ValueError(f"layout {layout!r} not one of {LAYOUTS}")
        self.layout = layout
        self.conv2d = layout != "conv1d"

    def norm(self, groups: int, c: int) -> nn.Module:
        return (_FoldedGroupNorm if self.layout == "folded" else nn.GroupNorm)(min(groups, c), c)

    def conv(self, cin: int, cout: int, k: int, stride: int = 1) -> nn.Module:
        if self.conv2d:
            return nn.Conv2d(cin, cout, (1, k), stride=(1, stride), padding=(0, k // 2))
        return nn.Conv1d(cin, cout, k, stride=stride, padding=k // 2)

    def up(self, c: int) -> nn.Module:
        if self.conv2d:
            return nn.ConvTranspose2d(c, c, (1, 4), stride=(1, 2), padding=(0, 1))
        return nn.ConvTranspose1d(c, c, 4, stride=2, padding=1)

    def expand(self, v: torch.Tensor) -> torch.Tensor:
        if self.layout == "folded":
            return v.transpose(0, 1)[None, :, :, None]  # (1, C, B, 1)
        return v[:, :, None, None] if self.conv2d else v[:, :, None]

    def to_layout(self, x: torch.Tensor) -> torch.Tensor:
        """(B, N, 2) -> the layout's map."""
        if self.layout == "folded":
            return x.permute(2, 0, 1)[None]  # (1, 2, B, N)
        x = x.transpose(1, 2)  # (B, 2, N)
        return x[:, :, None, :] if self.conv2d else x

    def from_layout(self, x: torch.Tensor) -> torch.Tensor:
        """The layout's map with 2 channels -> (B, N, 2)."""
        if self.layout == "folded":
            return x[0].permute(1, 2, 0)
        return (x[:, :, 0, :] if self.conv2d else x).transpose(1, 2)


class _ConvBlock(nn.Sequential):
    """Conv -> GroupNorm -> Mish."""

    def __init__(self, ops: _Ops, cin: int, cout: int, k: int, groups: int) -> None:
        super().__init__(ops.conv(cin, cout, k), ops.norm(groups, cout), ExpMish())


class _ResBlock(nn.Module):
    """Two conv blocks with FiLM (scale, bias from the condition) between them, plus a residual path."""

    def __init__(self, ops: _Ops, cin: int, cout: int, cond_dim: int, k: int, groups: int) -> None:
        super().__init__()
        self.ops = ops
        self.block1 = _ConvBlock(ops, cin, cout, k, groups)
        self.block2 = _ConvBlock(ops, cout, cout, k, groups)
        self.film = nn.Sequential(ExpMish(), nn.Linear(cond_dim, 2 * cout))
        self.residual = ops.conv(cin, cout, 1) if cin != cout else nn.Identity()

    def film_params(self, cond: torch.Tensor) -> torch.Tensor:
        """(R, cond_dim) condition rows -> (R, 2 cout) FiLM scale and bias."""
        return self.film(cond)

    def forward_with_film(self, x: torch.Tensor, film: torch.Tensor) -> torch.Tensor:
        """``film`` (B or 1, 2 cout) from :meth:`film_params`; one row broadcasts over every candidate."""
        out = self.block1(x)
        scale, bias = film.chunk(2, dim=-1)  # (B, cout) each
        out = self.ops.expand(scale) * out + self.ops.expand(bias)
        return self.block2(out) + self.residual(x)

    def forward(self, x: torch.Tensor, cond: torch.Tensor) -> torch.Tensor:
        return self.forward_with_film(x, self.film_params(cond))


class ConditionalUnet1D(nn.Module):
    """(B, N, 2) noisy sample, (B,) int step, (B, D) f_cond -> (B, N, 2) predicted noise."""

    def __init__(self, cfg: ModelConfig, layout: str = "folded") -> None:
        super().__init__()
        ops = self.ops = _Ops(layout)
        k, g, dims = cfg.unet_kernel, cfg.unet_groups, cfg.unet_channels
        e = cfg.step_embed_dim
        self.step_encoder = nn.Sequential(
            SinusoidalStepEmbedding(e), nn.Linear(e, 4 * e), ExpMish(), nn.Linear(4 * e, e)
        )
        cond_dim = e + cfg.cond_dim
        chans = (2, *dims)
        self.down = nn.ModuleList()
        for i, (cin, cout) in enumerate(zip(chans[:-1], chans[1:])):
            last = i == len(dims) - 1
            self.down.append(nn.ModuleList([
                _ResBlock(ops, cin, cout, cond_dim, k, g),
                _ResBlock(ops, cout, cout, cond_dim, k, g),
                ops.conv(cout, cout, 3, stride=2) if not last else nn.Identity(),
            ]))
        self.mid = nn.ModuleList([_ResBlock(ops, dims[-1], dims[-1], cond_dim, k, g) for _ in range(2)])
        self.up = nn.ModuleList()
        for cin, cout in reversed(list(zip(dims[:-1], dims[1:]))):
            self.up.append(nn.ModuleList([
                _ResBlock(ops, 2 * cout, cin, cond_dim, k, g),
                _ResBlock(ops, cin, cin, cond_dim, k, g),
                ops.up(cin),
            ]))
        self.final = nn.Sequential(_ConvBlock(ops, dims[0], dims[0], k, g), ops.conv(dims[0], 2, 1))

    def res_blocks(self) -> list[_ResBlock]:
        """Every FiLM-conditioned residual block in execution order."""
        return [*(b for level in self.down for b in level[:2]), *self.mid, *(b for level in self.up for b in level[:2])]

    def films(self, step: torch.Tensor, f_cond: torch.Tensor) -> list[torch.Tensor]:
        """(R,) steps and (R, D) conditions -> each residual block's FiLM parameters (R, 2 C_block).

        They depend only on (k, f_cond): a plan computes them once per step, never once per candidate.
        """
        cond = torch.cat([self.step_encoder(step), f_cond], dim=-1)  # (R, e + D)
        return [block.film_params(cond) for block in self.res_blocks()]

    def forward_with_films(self, sample: torch.Tensor, films: list[torch.Tensor]) -> torch.Tensor:
        """(B, N, 2) noisy sample and :meth:`films` rows (B or 1 each) -> (B, N, 2) predicted noise."""
        film = iter(films)
        x = self.ops.to_layout(sample)
        skips = []
        for res1, res2, downsample in self.down:
            x = res2.forward_with_film(res1.forward_with_film(x, next(film)), next(film))
            skips.append(x)
            x = downsample(x)
        for res in self.mid:
            x = res.forward_with_film(x, next(film))
        for res1, res2, upsample in self.up:
            x = torch.cat([x, skips.pop()], dim=1)
            x = upsample(res2.forward_with_film(res1.forward_with_film(x, next(film)), next(film)))
        return self.ops.from_layout(self.final(x))  # (B, N, 2)

    def forward(self, sample: torch.Tensor, step: torch.Tensor, f_cond: torch.Tensor) -> torch.Tensor:
        return self.forward_with_films(sample, self.films(step, f_cond))


def conv1d_state_to_conv2d(state: dict[str, torch.Tensor]) -> dict[str, torch.Tensor]:
    """Map a Conv1d U-Net state dict onto the Conv2d layout (3-D conv kernels gain a unit height axis)."""
    return {k: v[:, :, None, :] if v.ndim == 3 else v for k, v in state.items()}
