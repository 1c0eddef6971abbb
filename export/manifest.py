"""The model manifest: everything the runtime needs to know about an exported model directory.

The runtime reads every number it uses from here (canonical camera, N, B, trajectory normalization,
the diffusion schedule and the per-step sampler coefficients, selection constants) and checks each
graph's sha256 and size before loading it.
"""

from __future__ import annotations

import datetime as _dt
import json
import platform
import subprocess
from importlib import metadata
from pathlib import Path

import onnx

from canonnav.runtime.manifest import sha256_file

from .config import ModelConfig
from .onnx_export import OPSET, GraphSpec
from .schedule import ddpm_schedule, sampler_coefficients

__all__ = ["SCHEMA_VERSION", "build_manifest", "write_manifest"]

SCHEMA_VERSION = 1
_ONNX_DTYPES = {1: "float32", 2: "uint8", 3: "int8", 6: "int32", 7: "int64", 9: "bool", 10: "float16"}
_PACKAGES = ("canonnav-edge", "torch", "transformers", "peft", "onnx", "onnxscript", "onnxruntime", "numpy")


def _io(values) -> list[dict]:
    out = []
    for v in values:
        t = v.type.tensor_type
        shape = [d.dim_param if d.dim_param else d.dim_value for d in t.shape.dim]
        out.append({"name": v.name, "shape": shape, "dtype": _ONNX_DTYPES.get(t.elem_type, str(t.elem_type))})
    return out


def _graph_entry(path: Path) -> dict:
    model = onnx.load(str(path), load_external_data=False)
    return {
        "file": path.name,
        "sha256": sha256_file(path),
        "size_bytes": path.stat().st_size,
        "inputs": _io(model.graph.input),
        "outputs": _io(model.graph.output),
    }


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


def _diffusion(cfg: ModelConfig) -> dict:
    sched = ddpm_schedule(cfg.num_diffusion_steps, cfg.beta_schedule)
    return {
        "num_train_timesteps": cfg.num_diffusion_steps,
        "beta_schedule": cfg.beta_schedule,
        "prediction_type": "epsilon",
        "variance_type": "fixed_small",
        "clip_sample": True,
        "clip_sample_range": cfg.clip_sample_range,
        "betas": sched["betas"].tolist(),
        "alphas_cumprod": sched["alphas_cumprod"].tolist(),
        "sampler": sampler_coefficients(sched),
    }


def build_manifest(cfg: ModelConfig, specs: list[GraphSpec], out_dir: Path, *, name: str, trained: bool,
                   provenance: dict | None = None, quantization: dict | None = None) -> dict:
    """The manifest dict for graphs already written to ``out_dir``."""
    scale = cfg.trajectory_scale
    return {
        "schema_version": SCHEMA_VERSION,
        "name": name,
        "config": cfg.name,
        "trained": trained,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "canonical_camera": {"fx": cfg.canonical_fx, "fy": cfg.canonical_fy, "cx": cfg.canonical_cx,
                             "cy": cfg.canonical_cy, "width": cfg.canonical_width, "height": cfg.canonical_height},
        "input": {"canonicalize": cfg.canonicalize, "height_normalize": cfg.canonicalize,
                  "description": "true: Eq. 3 warp and Eq. 4 height normalization; false: resize, metric"},
        "image_input": {"layout": "NHWC", "dtype": "uint8", "color": "RGB",
                        "normalization_in_graph": {"mean": list(cfg.image_mean), "std": list(cfg.image_std)}},
        "goal_input": {"components": ["r / height_m", "atan2(y, x) rad"]},
        "num_waypoints": cfg.num_waypoints,
        "num_candidates": cfg.num_candidates,
        "waypoint_spacing_m": cfg.waypoint_spacing_m,
        "trajectory_normalization": {
            "description": "z = (tau_tilde - center) / scale, tau_tilde = waypoints_m / height_m (Eq. 4)",
            "center": [0.0, 0.0], "scale": [scale, scale], "min_camera_height_m": cfg.min_camera_height_m,
        },
        "diffusion": _diffusion(cfg),
        "traversability": {"out_of_view_value": cfg.trav_out_of_view, "min_depth": cfg.trav_min_depth},
        "selection": {"rho_goal_m": cfg.rho_goal_m, "rho_disp_m": cfg.rho_disp_m, "phi_temp_rad": cfg.phi_temp_rad,
                      "lambda_goal": cfg.lambda_goal, "lambda_disp": cfg.lambda_disp, "lambda_temp": cfg.lambda_temp},
        "opset": OPSET,
        "quantization": quantization or {},
        "graphs": {spec.name: _graph_entry(out_dir / spec.file) for spec in specs},
        "export": {"commit": _git_commit(), "versions": _versions()},
        "network": cfg.to_dict(),
        "provenance": provenance or {},
    }


def write_manifest(manifest: dict, out_dir: Path) -> Path:
    path = out_dir / "manifest.json"
    path.write_text(json.dumps(manifest, indent=2) + "\n")
    return path
