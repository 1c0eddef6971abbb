"""The lean runtime imports and plans in a process where importing torch fails."""

from __future__ import annotations


def test_runtime_plans_without_torch(run_without_torch):
    result = run_without_torch("""
        import warnings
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
        """)
    assert result.returncode == 0, result.stderr
    assert result.stdout.startswith("OK")
