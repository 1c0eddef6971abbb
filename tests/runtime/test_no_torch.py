"""The lean runtime imports and plans in a process where importing torch fails."""

from __future__ import annotations

import subprocess
import sys
import textwrap


def test_runtime_plans_without_torch():
    script = textwrap.dedent(
        """
        import sys, importlib.abc, warnings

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
        import numpy as np
        warnings.simplefilter("ignore")
        from canonnav.runtime import Camera, Planner
        planner = Planner.load(threads=1)
        image = np.full((240, 320, 3), 127, np.uint8)
        plan = planner.plan(image, Camera(250.0, 250.0, 160.0, 120.0, 10.0, 0.5), (3.0, 0.5), seed=0)
        assert plan.path.shape == (planner.num_waypoints, 2)
        heavy = [m for m in ("torch", "transformers", "peft", "onnx") if m in sys.modules]
        assert not heavy, heavy
        print("OK", plan.selected)
        """
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("OK")
