"""Run directories: checkpoints as safetensors plus a JSON config, resumable.

    RUN/config.json                   model config, data / objective / training settings
    RUN/metrics.csv                   one row per logged step, every loss term
    RUN/checkpoints/step_00001234/    model.safetensors, ema.safetensors, optimizer.pt, state.json
    RUN/latest.json                   {"step": ..., "path": "checkpoints/step_..."}

``canonnav export --checkpoint RUN`` reads this layout (``canonnav.export.model_dir.resolve_checkpoint``).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from safetensors.torch import load_file, save_file

__all__ = ["save_checkpoint", "latest_checkpoint", "load_weights"]


def _state(module: torch.nn.Module) -> dict[str, torch.Tensor]:
    return {k: v.detach().contiguous().cpu() for k, v in module.state_dict().items()}


def save_checkpoint(run: Path, step: int, model: torch.nn.Module, ema: torch.nn.Module,
                    optimizer: torch.optim.Optimizer, state: dict[str, Any]) -> Path:
    """Write one checkpoint (atomically switches ``latest.json`` after every file is written)."""
    out = run / "checkpoints" / f"step_{step:08d}"
    out.mkdir(parents=True, exist_ok=True)
    save_file(_state(model), str(out / "model.safetensors"))
    save_file(_state(ema), str(out / "ema.safetensors"))
    torch.save(optimizer.state_dict(), out / "optimizer.pt")
    (out / "state.json").write_text(json.dumps({"step": step, **state}, indent=2))
    tmp = run / "latest.json.tmp"
    tmp.write_text(json.dumps({"step": step, "path": out.relative_to(run).as_posix()}))
    tmp.replace(run / "latest.json")
    return out


def latest_checkpoint(run: Path) -> Path | None:
    path = run / "latest.json"
    if not path.is_file():
        return None
    return run / json.loads(path.read_text())["path"]


def load_weights(path: Path) -> dict[str, torch.Tensor]:
    return load_file(str(path))
