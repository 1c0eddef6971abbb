"""The simulator and the dataset format import and generate data in a process where importing torch fails."""

from __future__ import annotations

import json

SIM_MODULES = ("bench", "camera", "cli", "control", "drive", "expert", "generate", "layouts", "planners", "protocol",
               "render", "report", "results", "robot", "route_run", "routes", "scene", "worlds")


def test_sim_and_dataset_modules_import_without_torch(run_without_torch, tmp_path) -> None:
    result = run_without_torch(f"""
        import importlib
        for name in {SIM_MODULES!r}:
            importlib.import_module("canonnav.sim." + name)
        import canonnav.dataset, canonnav.dataset.format
        heavy = [m for m in ("torch", "transformers", "peft", "onnx", "safetensors") if m in sys.modules]
        assert not heavy, heavy
        print("OK")
        """, tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.strip() == "OK"


def test_sim_generate_writes_a_valid_dataset_without_torch(run_without_torch, tmp_path) -> None:
    """``canonnav sim generate`` through the front door, then the torch-free ``validate`` reads it back."""
    out = tmp_path / "data"
    result = run_without_torch(f"""
        from canonnav.cli import main
        rc = main(["sim", "generate", "--out", {str(out)!r}, "--worlds", "1", "--cameras-per-world", "1",
                   "--samples-per-camera", "2", "--resolution", "64x48", "--no-progress"])
        assert rc == 0, rc
        from canonnav.dataset import Shard, open_dataset
        from canonnav.training.validate import validate_dataset
        assert validate_dataset({str(out)!r}) == []
        index = open_dataset({str(out)!r})
        assert sum(len(Shard(p)) for p in index.shards) == 2
        assert "torch" not in sys.modules
        print("OK")
        """, tmp_path)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.strip().endswith("OK")
    summary = json.loads(result.stdout.strip().splitlines()[0])  # generate's one-line JSON summary
    assert summary["samples"] == 2 and summary["shards"] == 1
