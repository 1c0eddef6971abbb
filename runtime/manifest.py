"""The model manifest (``manifest.json``): one typed object, written by the exporter and read by the runtime.

Every number the runtime uses comes from here: canonical camera, N, B, waypoint spacing, trajectory
normalization, the diffusion schedule with the sampler's per-step coefficients, and the selection constants.
:meth:`Manifest.from_dict` is the only reader of the JSON (and the only place the schema version is checked);
:meth:`Manifest.to_dict` is the only writer. :func:`load_manifest` also checks each graph's size and sha256.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .canonicalize import CanonicalCamera
from .errors import ModelError
from .sampler import DiffusionSchedule, TrajectoryNormalization
from .selection import SelectionParams

__all__ = ["GRAPH_NAMES", "OPTIONAL_GRAPHS", "PRECISIONS", "SCHEMA_VERSION", "SUPPORTED_SCHEMA_VERSIONS", "GraphEntry",
           "ImageInput", "Manifest", "TensorSpec", "load_manifest", "sha256_file"]

log = logging.getLogger(__name__)

SCHEMA_VERSION = 1
"""The version this code writes."""
SUPPORTED_SCHEMA_VERSIONS = (1,)
"""The versions this code reads."""
GRAPH_NAMES = ("encoder", "sor_head", "denoiser", "traversability")
"""Graphs every model directory has."""
OPTIONAL_GRAPHS = ("sampler", "planner")
"""Graphs a model directory may add: ``sampler``, the ten denoiser steps unrolled in one graph; ``planner``,
the whole plan in one graph for other languages (``canonnav fuse``; the Python planner does not load it)."""
PRECISIONS = ("fp32", "fp16", "int8-dynamic", "int8-qdq")
INPUT_DESCRIPTION = "true: Eq. 3 warp and height normalization; false: resize, metric"


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file, read in 1 MiB chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


@dataclass(frozen=True)
class TensorSpec:
    """One graph input or output: name, shape (ints, or names of dynamic axes) and element type."""

    name: str
    shape: tuple[int | str, ...]
    dtype: str

    @classmethod
    def from_dict(cls, d: dict) -> TensorSpec:
        return cls(str(d["name"]), tuple(d["shape"]), str(d["dtype"]))

    def to_dict(self) -> dict:
        return {"name": self.name, "shape": list(self.shape), "dtype": self.dtype}


@dataclass(frozen=True)
class GraphEntry:
    """One ONNX file of the model directory with its checksum and I/O contract."""

    file: str
    sha256: str
    size_bytes: int
    inputs: tuple[TensorSpec, ...]
    outputs: tuple[TensorSpec, ...]

    @classmethod
    def from_dict(cls, d: dict) -> GraphEntry:
        return cls(file=str(d["file"]), sha256=str(d["sha256"]), size_bytes=int(d["size_bytes"]),
                   inputs=tuple(TensorSpec.from_dict(t) for t in d["inputs"]),
                   outputs=tuple(TensorSpec.from_dict(t) for t in d["outputs"]))

    def to_dict(self) -> dict:
        return {"file": self.file, "sha256": self.sha256, "size_bytes": self.size_bytes,
                "inputs": [t.to_dict() for t in self.inputs], "outputs": [t.to_dict() for t in self.outputs]}


@dataclass(frozen=True)
class ImageInput:
    """How the encoder takes its image: layout, dtype, colour order and the normalization done in the graph."""

    layout: str
    dtype: str
    color: str
    mean: tuple[float, float, float]
    std: tuple[float, float, float]

    @classmethod
    def from_dict(cls, d: dict) -> ImageInput:
        norm = d["normalization_in_graph"]
        return cls(str(d["layout"]), str(d["dtype"]), str(d["color"]), tuple(norm["mean"]), tuple(norm["std"]))

    def to_dict(self) -> dict:
        return {"layout": self.layout, "dtype": self.dtype, "color": self.color,
                "normalization_in_graph": {"mean": list(self.mean), "std": list(self.std)}}


def _optional_positive(d: dict[str, Any], key: str) -> float | None:
    """``d[key]`` as a positive float, or None when absent (manifests written before the field)."""
    value = d.get(key)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int | float) or not value > 0:
        raise ValueError(f"{key} must be a positive number, got {value!r}")
    return float(value)


def _view(d: object) -> dict[str, float]:
    """The ``view`` section: ``warn_below_fraction`` in [0, 1] (or nothing)."""
    if not isinstance(d, dict) or set(d) - {"warn_below_fraction"}:
        raise ValueError(f"view must be {{}} or {{\"warn_below_fraction\": F}}, got {d!r}")
    value = d.get("warn_below_fraction")
    if value is None:
        return {}
    if isinstance(value, bool) or not isinstance(value, int | float) or not 0.0 <= value <= 1.0:
        raise ValueError(f"view.warn_below_fraction must be a number in [0, 1], got {value!r}")
    return {"warn_below_fraction": float(value)}


@dataclass(frozen=True)
class Manifest:
    """A model directory's description. Sections that a runtime stage uses are that stage's own typed object.

    Args:
        name, config: model name and network configuration name (``tiny``, ``paper``).
        trained: False for random-init models (their plans are not meaningful).
        created: ISO time of the export.
        canonical_camera: the virtual camera K~ and canonical image size (Eq. 3).
        canonicalize: False only for the no-canonicalization ablation (resize input, metric trajectories).
        image_input: the encoder's image contract.
        goal_components: what the goal input holds (``r / height_m``, ``atan2(y, x) rad``).
        num_waypoints, num_candidates, waypoint_spacing_m: N, B and the demonstrations' spacing.
        waypoint_spacing_per_height: when set, the trajectories' waypoints are spaced this many camera heights
            apart (``waypoint_spacing``) instead of ``waypoint_spacing_m`` metres.
        trajectory_normalization: height-normalized waypoints <-> diffusion space.
        diffusion: schedule and sampler coefficients.
        traversability: ``out_of_view_value`` (q of waypoints the camera cannot see) and ``min_depth``.
        selection: the S1 scoring constants.
        opset: ONNX opset of every graph.
        quantization: per graph, what was quantized and how (empty: fp32 everywhere).
        precision: per graph, its arithmetic (``PRECISIONS``; a graph not listed is fp32).
        accuracy_gate: the figures of the accuracy check a faster mode passed against fp32 (empty for fp32).
        graphs: the four graph files with sha256, size and I/O.
        export: commit and package versions of the export.
        network: the full network configuration (to rebuild the torch model).
        provenance: data, training and evaluation records.
        view: ``warn_below_fraction``, the fraction of the canonical view below which a plan warns
            (``runtime.view``); empty in manifests written before it (no such warning).
        fused: how ``planner.onnx`` was composed (the graphs it holds with their sha256 and precision, the length
            of its distortion input, its undistortion iterations and lens-view bins); empty without one.
        schema_version: the manifest format version.
        directory, sha256: where the manifest was loaded from and the sha256 of its bytes (not serialized).
    """

    name: str
    config: str
    trained: bool
    created: str
    canonical_camera: CanonicalCamera
    canonicalize: bool
    image_input: ImageInput
    goal_components: tuple[str, ...]
    num_waypoints: int
    num_candidates: int
    waypoint_spacing_m: float
    trajectory_normalization: TrajectoryNormalization
    diffusion: DiffusionSchedule
    traversability: dict[str, float]
    selection: SelectionParams
    opset: int
    graphs: dict[str, GraphEntry]
    export: dict[str, Any]
    network: dict[str, Any] = field(default_factory=dict)
    quantization: dict[str, Any] = field(default_factory=dict)
    precision: dict[str, str] = field(default_factory=dict)
    accuracy_gate: dict[str, Any] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)
    fused: dict[str, Any] = field(default_factory=dict)
    view: dict[str, float] = field(default_factory=dict)
    waypoint_spacing_per_height: float | None = None
    schema_version: int = SCHEMA_VERSION
    directory: Path | None = field(default=None, compare=False)
    sha256: str = field(default="", compare=False)

    @classmethod
    def from_dict(cls, data: object, *, where: str = "manifest", directory: Path | None = None,
                  sha256: str = "") -> Manifest:
        """Parse and validate the JSON object; any missing key or bad value is a ModelError naming it."""
        if not isinstance(data, dict):
            raise ModelError(f"{where}: expected a JSON object, got {type(data).__name__}")
        version = data.get("schema_version")
        if type(version) is not int or version not in SUPPORTED_SCHEMA_VERSIONS:
            raise ModelError(f"{where}: schema_version {version!r} is not supported by this runtime "
                             f"(supported: {SUPPORTED_SCHEMA_VERSIONS}); re-export the model or upgrade canonnav-edge")
        graphs = data.get("graphs", {})
        missing = [g for g in GRAPH_NAMES if g not in graphs]
        if missing:
            raise ModelError(f"{where}: manifest lists no graph for {missing}")
        unknown = [g for g in graphs if g not in GRAPH_NAMES + OPTIONAL_GRAPHS]
        if unknown:
            raise ModelError(f"{where}: unknown graph(s) {unknown}; this runtime knows {GRAPH_NAMES + OPTIONAL_GRAPHS}")
        precision = data.get("precision", {})
        bad = {g: p for g, p in precision.items() if g not in graphs or p not in PRECISIONS} if isinstance(
            precision, dict) else precision
        if bad:
            raise ModelError(f"{where}: precision {bad!r}: each entry must name a listed graph and one of {PRECISIONS}")
        try:
            return cls._parse(data, directory, sha256)
        except KeyError as exc:
            raise ModelError(f"{where}: missing key {exc}") from None
        except (TypeError, ValueError) as exc:
            raise ModelError(f"{where}: {exc}") from None

    @classmethod
    def _parse(cls, d: dict, directory: Path | None, sha256: str) -> Manifest:
        def number(key: str, kind: type) -> Any:
            value = d[key]
            if isinstance(value, bool) or not isinstance(value, int | float) or kind(value) != value:
                raise ValueError(f"{key} must be a {kind.__name__}, got {value!r}")
            return kind(value)

        if not isinstance(d["trained"], bool):
            raise ValueError(f"trained must be true or false, got {d['trained']!r}")
        return cls(
            name=str(d["name"]), config=str(d["config"]), trained=d["trained"], created=str(d.get("created", "")),
            canonical_camera=CanonicalCamera.from_manifest(d["canonical_camera"]),
            canonicalize=bool(d["input"]["canonicalize"]), image_input=ImageInput.from_dict(d["image_input"]),
            goal_components=tuple(d["goal_input"]["components"]),
            num_waypoints=number("num_waypoints", int), num_candidates=number("num_candidates", int),
            waypoint_spacing_m=number("waypoint_spacing_m", float),
            trajectory_normalization=TrajectoryNormalization.from_manifest(d["trajectory_normalization"]),
            diffusion=DiffusionSchedule.from_manifest(d["diffusion"]),
            traversability={k: float(v) for k, v in d["traversability"].items()},
            selection=SelectionParams.from_manifest(d["selection"]), opset=number("opset", int),
            graphs={k: GraphEntry.from_dict(v) for k, v in d["graphs"].items()}, export=dict(d["export"]),
            network=dict(d.get("network", {})), quantization=dict(d.get("quantization", {})),
            precision=dict(d.get("precision", {})), accuracy_gate=dict(d.get("accuracy_gate", {})),
            provenance=dict(d.get("provenance", {})), fused=dict(d.get("fused", {})), view=_view(d.get("view", {})),
            waypoint_spacing_per_height=_optional_positive(d, "waypoint_spacing_per_height"),
            schema_version=d["schema_version"],
            directory=directory, sha256=sha256,
        )

    def to_dict(self) -> dict[str, Any]:
        """The JSON object of ``manifest.json`` (schema ``schema_version``)."""
        return {
            "schema_version": self.schema_version, "name": self.name, "config": self.config, "trained": self.trained,
            "created": self.created, "canonical_camera": dataclasses.asdict(self.canonical_camera),
            "input": {"canonicalize": self.canonicalize, "height_normalize": self.canonicalize,
                      "description": INPUT_DESCRIPTION},
            "image_input": self.image_input.to_dict(), "goal_input": {"components": list(self.goal_components)},
            "num_waypoints": self.num_waypoints, "num_candidates": self.num_candidates,
            "waypoint_spacing_m": self.waypoint_spacing_m,
            **({"waypoint_spacing_per_height": self.waypoint_spacing_per_height}
               if self.waypoint_spacing_per_height is not None else {}),
            "trajectory_normalization": self.trajectory_normalization.to_manifest(),
            "diffusion": self.diffusion.to_manifest(), "traversability": dict(self.traversability),
            "selection": dataclasses.asdict(self.selection), "opset": self.opset, "quantization": self.quantization,
            "graphs": {k: v.to_dict() for k, v in self.graphs.items()}, "export": self.export,
            "network": self.network, "provenance": self.provenance,
            **({"precision": self.precision} if self.precision else {}),
            **({"accuracy_gate": self.accuracy_gate} if self.accuracy_gate else {}),
            **({"fused": self.fused} if self.fused else {}),
            **({"view": self.view} if self.view else {}),
        }

    def write(self, out_dir: str | Path) -> Path:
        """Write ``out_dir/manifest.json``; returns its path."""
        path = Path(out_dir) / "manifest.json"
        path.write_text(json.dumps(self.to_dict(), indent=2) + "\n")
        return path

    def waypoint_spacing(self, height_m: float) -> float:
        """Arc length (m) between the waypoints this model was trained to produce, for a camera ``height_m`` high."""
        if self.waypoint_spacing_per_height is None:
            return self.waypoint_spacing_m
        return self.waypoint_spacing_per_height * float(height_m)

    def graph_precision(self, name: str) -> str:
        """The arithmetic of graph ``name`` (fp32 unless the manifest says otherwise)."""
        return self.precision.get(name, "fp32")

    def graph_path(self, name: str) -> Path:
        if self.directory is None:
            raise ModelError(f"manifest of {self.name!r} was not loaded from a directory")
        return self.directory / self.graphs[name].file

    def summary(self) -> dict[str, Any]:
        """What ``canonnav info`` and ``GET /v1/model`` show."""
        return {
            "name": self.name, "config": self.config, "schema_version": self.schema_version, "trained": self.trained,
            "manifest_sha256": self.sha256, "directory": str(self.directory), "num_waypoints": self.num_waypoints,
            "num_candidates": self.num_candidates, "waypoint_spacing_m": self.waypoint_spacing_m,
            "waypoint_spacing_per_height": self.waypoint_spacing_per_height,
            "canonical_camera": dataclasses.asdict(self.canonical_camera), "canonicalize": self.canonicalize,
            "diffusion_steps": self.diffusion.num_train_timesteps, "opset": self.opset,
            "export_commit": self.export.get("commit", "unknown"), "quantization": self.quantization,
            "precision": {g: self.graph_precision(g) for g in self.graphs}, "accuracy_gate": self.accuracy_gate,
            "graphs": {k: {"size_bytes": v.size_bytes, "sha256": v.sha256} for k, v in self.graphs.items()},
        }


def _verify_graph(directory: Path, name: str, entry: GraphEntry) -> None:
    path = directory / entry.file
    if not path.is_file():
        raise ModelError(f"model graph {name!r} missing: {path}")
    size = path.stat().st_size
    if size != entry.size_bytes:
        raise ModelError(f"{path.name}: size {size} bytes, manifest says {entry.size_bytes}")
    digest = sha256_file(path)
    if digest != entry.sha256:
        raise ModelError(f"{path.name}: sha256 {digest[:16]}... does not match the manifest ({entry.sha256[:16]}...)")


def load_manifest(model_dir: str | Path) -> Manifest:
    """Parse ``model_dir/manifest.json`` (:meth:`Manifest.from_dict`) and check every graph's size and sha256."""
    directory = Path(model_dir)
    path = directory / "manifest.json"
    if not path.is_file():
        raise ModelError(f"no manifest.json in model directory {directory}")
    raw = path.read_bytes()
    try:
        data = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise ModelError(f"{path}: not valid JSON ({exc})") from exc
    manifest = Manifest.from_dict(data, where=str(path), directory=directory.resolve(),
                                  sha256=hashlib.sha256(raw).hexdigest())
    for name, entry in manifest.graphs.items():
        _verify_graph(directory, name, entry)
    log.debug("verified model %s in %s", manifest.name, directory)
    return manifest
