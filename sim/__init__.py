"""CanonNav simulator (MuJoCo): procedural worlds, cameras, expert demonstrations and the closed-loop benchmark.

Names load on first use (PEP 562), so ``canonnav.sim.cli.build_parser`` can be mounted in the main CLI
without importing MuJoCo; everything else needs the ``sim`` extra.
"""

import importlib
import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless; must precede the first `import mujoco`

_EXPORTS = {
    "World": "worlds", "make_world": "worlds",
    "CameraConfig": "camera", "WorldRenderer": "render",
    "Expert": "expert", "ExpertConfig": "expert",
    "Robot": "robot", "RobotConfig": "robot",
    "GenerateConfig": "generate", "generate_dataset": "generate",
    "BenchConfig": "protocol", "preset_config": "protocol", "run_benchmark": "bench", "summarize": "results",
    "make_planner": "planners",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    if name in _EXPORTS:
        return getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
