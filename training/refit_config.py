"""The settings of ``canonnav refit-traversability``: what is collected per sample and how the head is fit."""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["RefitConfig"]


@dataclass(frozen=True)
class RefitConfig:
    """Settings of a traversability-head refit.

    Args:
        probes: random arcs per sample, besides the B candidates and the expert.
        steps: optimizer steps of the head's fit.
        images_per_step: samples (images) drawn per optimizer step.
        paths_per_image: paths drawn per sample in a step.
        lr: Adam learning rate (cosine decay over ``steps``).
        holdout: share of the shards kept for the before / after check.
        max_fan_deg: probe headings uniform in +-max_fan_deg.
        max_turn_deg: total heading change along a probe, uniform in +-max_turn_deg.
        seed: seed of the hold-out split, the probes, the fit and the check's sample draw.
    """

    probes: int = 32
    steps: int = 3000
    images_per_step: int = 32
    paths_per_image: int = 32
    lr: float = 1e-3
    holdout: float = 0.1
    max_fan_deg: float = 75.0
    max_turn_deg: float = 90.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("probes", "steps", "images_per_step", "paths_per_image"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= (0 if name == "probes" else 1)):
                raise ValueError(f"{name} must be an integer >= {0 if name == 'probes' else 1}, got {v!r}")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            raise ValueError(f"lr must be > 0, got {self.lr!r}")
        if not 0.0 <= self.holdout < 1.0:
            raise ValueError(f"holdout must be in [0, 1), got {self.holdout!r}")
