"""Build the typed model manifest (``canonnav.runtime.manifest.Manifest``) of an exported model directory.

The runtime reads every number it uses from it (canonical camera, N, B, trajectory normalization, the
diffusion schedule and the per-step sampler coefficients, selection constants) and checks each graph's
sha256 and size before loading it. The JSON is written and read by the Manifest class alone.
"""

from __future__ import annotations

import datetime as _dt
import platform
import subprocess
from importlib import metadata
from pathlib import Path

import onnx

from canonnav.runtime.canonicalize import CanonicalCamera
from canonnav.runtime.manifest import GraphEntry, ImageInput, Manifest, TensorSpec, sha256_file
from canonnav.runtime.selection import SelectionParams

from .config import ModelConfig
from .onnx_export import OPSET, GraphSpec
from .schedule import diffusion_schedule

__all__ = ["build_manifest", "graph_entry"]

_ONNX_DTYPES = {1: "float32", 2: "uint8", 3: "int8", 6: "int32", 7: "int64", 9: "bool", 10: "float16"}
_PACKAGES = ("canonnav-edge", "torch", "transformers", "peft", "onnx", "onnxscript", "onnxruntime", "numpy")


def _io(values) -> tuple[TensorSpec, ...]:
    out = []
    for v in values:
        t = v.type.tensor_type
        shape = tuple(d.dim_param if d.dim_param else d.dim_value for d in t.shape.dim)
        out.append(TensorSpec(v.name, shape, _ONNX_DTYPES.get(t.elem_type, str(t.elem_type))))
    return tuple(out)


def graph_entry(path: Path) -> GraphEntry:
    """The manifest entry of one ONNX file: name, sha256, size and its I/O contract read from the graph."""
    model = onnx.load(str(path), load_external_data=False)
    return GraphEntry(file=path.name, sha256=sha256_file(path), size_bytes=path.stat().st_size,
                      inputs=_io(model.graph.input), outputs=_io(model.graph.output))


def _git_commit() -> str:
    here = Path(__file__).resolve().parent
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=here, capture_output=True, text=True, check=True)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=here,
                               capture_output=True, text=True, check=True).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return sha.stdout.strip() + ("-dirty" if dirty else "")


def _versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in _PACKAGES:
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            continue
    return out


VIEW_WARN_BELOW_FRACTION = 0.25
"""A plan whose camera saw less than a quarter of the canonical view warns (``runtime.view``): a level 45 deg
camera (0.17 of the default's canonical view) or a 45 deg one pitched 35 deg down (0.14) plans from too little;
a 60 deg camera (0.36) does not warn."""


def build_manifest(cfg: ModelConfig, specs: list[GraphSpec], out_dir: Path, *, name: str, trained: bool,
                   provenance: dict | None = None, quantization: dict | None = None) -> Manifest:
    """The typed manifest for graphs already written to ``out_dir``."""
    return Manifest(
        name=name, config=cfg.name, trained=trained,
        created=_dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        canonical_camera=CanonicalCamera(cfg.canonical_fx, cfg.canonical_fy, cfg.canonical_cx, cfg.canonical_cy,
                                         cfg.canonical_width, cfg.canonical_height),
        canonicalize=cfg.canonicalize,
        image_input=ImageInput("NHWC", "uint8", "RGB", tuple(cfg.image_mean), tuple(cfg.image_std)),
        goal_components=("r / height_m", "atan2(y, x) rad"),
        num_waypoints=cfg.num_waypoints, num_candidates=cfg.num_candidates,
        waypoint_spacing_m=cfg.waypoint_spacing_m, waypoint_spacing_per_height=cfg.waypoint_spacing_per_height,
        trajectory_normalization=cfg.normalization(),
        diffusion=diffusion_schedule(cfg.num_diffusion_steps, cfg.beta_schedule, cfg.clip_sample_range),
        traversability={"out_of_view_value": cfg.trav_out_of_view, "min_depth": cfg.trav_min_depth},
        selection=SelectionParams(cfg.rho_goal_m, cfg.rho_disp_m, cfg.phi_temp_rad, cfg.lambda_goal,
                                  cfg.lambda_disp, cfg.lambda_temp),
        opset=OPSET, quantization=quantization or {},
        graphs={spec.name: graph_entry(out_dir / spec.file) for spec in specs},
        export={"commit": _git_commit(), "versions": _versions()}, network=cfg.to_dict(),
        provenance=provenance or {}, view={"warn_below_fraction": VIEW_WARN_BELOW_FRACTION},
    )
