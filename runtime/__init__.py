"""CanonNav lean runtime: canonicalization, ONNX inference, DDPM sampling and path selection (no torch)."""

from .camera import Camera
from .canonicalize import canonicalize
from .geometry import path_to_current_frame
from .errors import CliError, InputError, ModelError
from .planner import CameraRangeWarning, Plan, Planner, UntrainedModelWarning

__all__ = ["Camera", "CameraRangeWarning", "CliError", "InputError", "ModelError", "Plan", "Planner", "UntrainedModelWarning", "canonicalize",
           "path_to_current_frame"]
