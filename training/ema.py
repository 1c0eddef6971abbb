"""Exponential moving average of the weights with a warm-up of the decay (Supplementary S2.2).

decay(step) = min(max_decay, 1 - (1 + step) ** -power): 0 at the first step, rising towards max_decay
(0.9999); power 0.75 reaches 0.999 after ~10k steps (the schedule Diffusion Policy / NoMaD use).
"""

from __future__ import annotations

import copy

import torch
from torch import nn

__all__ = ["EMA", "ema_decay"]


def ema_decay(step: int, max_decay: float = 0.9999, power: float = 0.75) -> float:
    if step < 0:
        raise ValueError(f"step must be >= 0, got {step}")
    return min(max_decay, 1.0 - (1.0 + step) ** -power)


class EMA:
    """Holds an eval-mode copy of ``model`` whose floating-point parameters and buffers track it."""

    def __init__(self, model: nn.Module, max_decay: float = 0.9999, power: float = 0.75) -> None:
        self.model = copy.deepcopy(model).eval()
        for p in self.model.parameters():
            p.requires_grad_(False)
        self.max_decay = max_decay
        self.power = power
        self.step = 0

    @torch.no_grad()
    def update(self, model: nn.Module) -> float:
        """One EMA step after an optimizer step; returns the decay used."""
        decay = ema_decay(self.step, self.max_decay, self.power)
        current = model.state_dict()
        for key, value in self.model.state_dict().items():
            src = current[key]
            if value.dtype.is_floating_point:
                value.mul_(decay).add_(src.detach(), alpha=1.0 - decay)
            else:
                value.copy_(src)
        self.step += 1
        return decay
