"""The dataset commands (validate, labels, labels-picture, evaluate) and ``train --help`` need no torch."""

from __future__ import annotations

import subprocess
import sys
import textwrap

BLOCK_TORCH = """
import importlib.abc, sys

class BlockTorch(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name == "torch" or name.startswith("torch."):
            raise ImportError("torch is blocked in this test")
        return None

sys.meta_path.insert(0, BlockTorch())
"""


def test_dataset_commands_run_without_torch(synthetic_dataset, tmp_path) -> None:
    data = tmp_path / "data"
    script = BLOCK_TORCH + textwrap.dedent(f"""
        import shutil
        shutil.copytree({str(synthetic_dataset)!r}, {str(data)!r})
        from canonnav.training import evaluate, labels, labels_cli, picture, validate
        assert validate.main([{str(data)!r}]) == 0
        assert labels_cli.main([{str(data)!r}]) == 0
        assert picture.main([{str(data)!r}, "--shard", "platform0", "--index", "0",
                             "--out", {str(tmp_path / "labels.png")!r}]) == 0
        assert evaluate.main(["--data", {str(data)!r}, "--samples", "2", "--no-progress"]) == 0
        from canonnav.training.cli import build_parser  # the train parser; torch only once it runs
        args = build_parser().parse_args(["--data", "D", "--out", "R", "--ablate", "progress"])
        assert args.ablate == ["progress"]
        heavy = [m for m in ("torch", "transformers", "peft", "onnx", "safetensors") if m in sys.modules]
        assert not heavy, heavy
        print("OK")
        """)
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stderr[-3000:]
    assert result.stdout.strip().endswith("OK")
    assert (tmp_path / "labels.png").is_file()
