"""CanonNav lean runtime: canonicalization, ONNX inference, DDPM sampling and path selection (no torch)."""

from importlib import metadata

from .camera import Camera
from .camera_file import load_camera_file
from .canonicalize import canonicalize
from .errors import CliError, InputError, ModelError
from .fused import FusedPlanner
from .geometry import path_to_current_frame
from .planner import CameraRangeWarning, Plan, Planner, ProviderFallbackWarning, UntrainedModelWarning
from .view import ViewWarning

try:
    __version__ = metadata.version("canonnav-edge")  # the one version string: pyproject.toml
except metadata.PackageNotFoundError:  # a source tree that was never installed
    __version__ = "0+unknown"

__all__ = ["Camera", "CameraRangeWarning", "CliError", "FusedPlanner", "InputError", "ModelError", "Plan", "Planner",
           "ProviderFallbackWarning", "UntrainedModelWarning", "ViewWarning", "__version__", "canonicalize",
           "load_camera_file", "path_to_current_frame"]
