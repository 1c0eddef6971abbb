"""Read and verify a model directory's ``manifest.json`` (schema version, files, sha256, sizes)."""

from __future__ import annotations

import hashlib
import json
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from .errors import ModelError

__all__ = ["SUPPORTED_SCHEMA_VERSIONS", "Manifest", "ModelError", "load_manifest", "sha256_file"]

log = logging.getLogger(__name__)

SUPPORTED_SCHEMA_VERSIONS = (1,)
GRAPH_NAMES = ("encoder", "sor_head", "denoiser", "traversability")


@dataclass(frozen=True)
class Manifest:
    """A verified manifest; ``data`` is the parsed JSON, ``directory`` where its graphs live."""

    directory: Path
    data: dict[str, Any]
    sha256: str

    def __getitem__(self, key: str) -> Any:
        return self.data[key]

    @property
    def name(self) -> str:
        return str(self.data["name"])

    @property
    def schema_version(self) -> int:
        return int(self.data["schema_version"])

    @property
    def trained(self) -> bool:
        return bool(self.data["trained"])

    def graph_path(self, name: str) -> Path:
        return self.directory / self.data["graphs"][name]["file"]

    def summary(self) -> dict[str, Any]:
        d = self.data
        return {
            "name": d["name"], "config": d["config"], "schema_version": d["schema_version"],
            "trained": d["trained"], "manifest_sha256": self.sha256, "directory": str(self.directory),
            "num_waypoints": d["num_waypoints"], "num_candidates": d["num_candidates"],
            "waypoint_spacing_m": d["waypoint_spacing_m"], "canonical_camera": d["canonical_camera"],
            "diffusion_steps": d["diffusion"]["num_train_timesteps"], "opset": d["opset"],
            "export_commit": d["export"]["commit"], "quantization": d.get("quantization", {}),
            "graphs": {k: {"size_bytes": v["size_bytes"], "sha256": v["sha256"]} for k, v in d["graphs"].items()},
        }


def sha256_file(path: Path) -> str:
    """Hex sha256 of a file, read in 1 MiB chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _verify_graph(directory: Path, name: str, entry: dict[str, Any]) -> None:
    path = directory / entry["file"]
    if not path.is_file():
        raise ModelError(f"model graph {name!r} missing: {path}")
    size = path.stat().st_size
    if size != entry["size_bytes"]:
        raise ModelError(f"{path.name}: size {size} bytes, manifest says {entry['size_bytes']}")
    digest = sha256_file(path)
    if digest != entry["sha256"]:
        raise ModelError(
            f"{path.name}: sha256 {digest[:16]}... does not match the manifest ({entry['sha256'][:16]}...)"
        )


def load_manifest(model_dir: str | Path) -> Manifest:
    """Parse ``model_dir/manifest.json`` and check its schema version and every graph's size and sha256."""
    directory = Path(model_dir)
    path = directory / "manifest.json"
    if not path.is_file():
        raise ModelError(f"no manifest.json in model directory {directory}")
    raw = path.read_bytes()
    try:
        data = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise ModelError(f"{path}: not valid JSON ({exc})") from exc
    version = data.get("schema_version") if isinstance(data, dict) else None
    if version not in SUPPORTED_SCHEMA_VERSIONS:
        raise ModelError(
            f"{path}: schema_version {version!r} is not supported by this runtime "
            f"(supported: {SUPPORTED_SCHEMA_VERSIONS}); re-export the model or upgrade canonnav-edge"
        )
    graphs = data.get("graphs", {})
    missing = [g for g in GRAPH_NAMES if g not in graphs]
    if missing:
        raise ModelError(f"{path}: manifest lists no graph for {missing}")
    for name in GRAPH_NAMES:
        _verify_graph(directory, name, graphs[name])
    log.debug("verified model %s in %s", data.get("name"), directory)
    return Manifest(directory=directory.resolve(), data=data, sha256=hashlib.sha256(raw).hexdigest())
