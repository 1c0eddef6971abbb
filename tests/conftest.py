"""Shared fixtures: a perturbed tiny network exported once per session, the embedded default planner."""

from __future__ import annotations

import copy
import warnings
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
SHARED = {"tiny_export": "tiny-export"}
"""Session fixtures that take half a minute or more to build, and the group of the tests that use them."""


def pytest_collection_modifyitems(config, items) -> None:
    """For ``pytest -n 2 --dist loadgroup`` (pyproject's addopts): the tests of one file run on one worker, so a
    module fixture is built once; the users of an expensive session fixture share one worker, so it is built
    once; a test that names its own group (Ray's, which starts one local instance) keeps it."""
    for item in items:
        if item.get_closest_marker("xdist_group") is not None:
            continue
        group = next((g for f, g in SHARED.items() if f in item.fixturenames), None)
        item.add_marker(pytest.mark.xdist_group(group or item.nodeid.split("::")[0]))


def perturb(net, seed: int = 0) -> None:
    """Random-init traps (export-traps.md): layer scale 1e-5 makes ViT blocks near-identity and peft's LoRA
    B = 0 makes merges trivially exact. Both would hide export errors, so give them real values."""
    import torch

    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for name, p in net.named_parameters():
            if name.endswith("lambda1"):
                p.copy_(1.0 + 0.1 * torch.randn(p.shape, generator=g))
            elif "lora_B" in name:
                p.copy_(0.1 * torch.randn(p.shape, generator=g))


@pytest.fixture(scope="session")
def tiny_export(tmp_path_factory):
    """(unmerged torch network with LoRA, exported model directory) for the perturbed tiny config."""
    pytest.importorskip("torch")
    from canonnav.export.model_dir import build_network, export_model_dir

    net = build_network("tiny", seed=1)
    perturb(net)
    reference = copy.deepcopy(net)
    out = tmp_path_factory.mktemp("tiny_model")
    export_model_dir(net, out, name="test-tiny", trained=False)
    return reference, out


BLOCK_TORCH = """
import importlib.abc, sys

class BlockTorch(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "torch" or name.startswith("torch."):
            raise ImportError("torch is blocked in this test")
        return None

sys.meta_path.insert(0, BlockTorch())
try:
    import torch  # noqa: F401
    raise SystemExit("torch import was not blocked")
except ImportError:
    pass
"""


@pytest.fixture(scope="session")
def run_without_torch():
    """``run(body, cwd=None)``: the dedented script ``body`` in a fresh Python where importing torch fails."""
    import subprocess
    import sys
    import textwrap

    def run(body: str, cwd=None) -> subprocess.CompletedProcess:
        script = BLOCK_TORCH + textwrap.dedent(body)
        return subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300, cwd=cwd)

    return run


@pytest.fixture(scope="session")
def default_planner():
    from canonnav.runtime import Planner

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return Planner.load(threads=2)


def derive_model(out: Path, name: str, **changes) -> Path:
    """A copy of the embedded default at ``out`` whose manifest differs by ``changes`` (fields of ``Manifest``),
    written through ``Manifest``: the graphs are the default's, so their sha256 entries stay valid. The default's
    planner.onnx is left out (it was fused with the default's manifest: a changed manifest would not match it)."""
    import dataclasses
    import shutil

    from canonnav.models import default_model_dir
    from canonnav.runtime.manifest import load_manifest

    src = default_model_dir()
    manifest = load_manifest(src)
    graphs = {k: v for k, v in manifest.graphs.items() if k != "planner"}
    out.mkdir(parents=True, exist_ok=True)
    for entry in graphs.values():
        shutil.copy2(src / entry.file, out / entry.file)
    dataclasses.replace(manifest, name=name, graphs=graphs, fused={}, **changes).write(out)
    return out


@pytest.fixture(scope="session")
def metric_model_dir(tmp_path_factory) -> Path:
    """The default's graphs behind the manifest of a model trained before height-spaced waypoints (the first
    default's): metric waypoints 0.33 m apart, diffused as positions with a fixed scale of 13.2 height units, so
    the lowest camera it covers is 0.4 m: a model to warn below. (The default's waypoints are spaced by camera
    height, so every height holds the same normalized range.)"""
    from canonnav.runtime.sampler import TrajectoryNormalization

    norm = TrajectoryNormalization(center=(0.0, 0.0), scale=(13.2, 13.2), min_camera_height_m=0.4,
                                   representation="positions")
    return derive_model(tmp_path_factory.mktemp("metric") / "model", "test-metric", waypoint_spacing_per_height=None,
                        trajectory_normalization=norm)


@pytest.fixture(scope="session")
def twin_model_dir(tmp_path_factory) -> Path:
    """The default's graphs declared a no-canonicalization ablation (input resized, metric trajectories)."""
    return derive_model(tmp_path_factory.mktemp("twin") / "model", "test-no-canonicalization", canonicalize=False)


@pytest.fixture(scope="session")
def metric_planner(metric_model_dir):
    """A planner on ``metric_model_dir``: it warns on cameras below 0.4 m."""
    from canonnav.runtime import Planner

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return Planner.load(metric_model_dir, threads=2)


@pytest.fixture(scope="session")
def fused_default_dir():
    """The embedded default, which ships planner.onnx (``tests/export/test_fused.py`` checks that it is what
    ``canonnav fuse`` makes of this code); read-only."""
    from canonnav.models import default_model_dir

    return default_model_dir()


@pytest.fixture
def example_image() -> np.ndarray:
    rng = np.random.default_rng(0)
    return (rng.random((480, 640, 3)) * 255).astype(np.uint8)
