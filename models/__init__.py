"""Model directories shipped with CanonNav Edge (``models/default``: the embedded default model)."""

from __future__ import annotations

from pathlib import Path

__all__ = ["default_model_dir"]


def default_model_dir() -> Path:
    """Directory of the embedded default model (``manifest.json`` plus its ONNX graphs)."""
    return Path(__file__).resolve().parent / "default"
