"""CanonNav simulator (MuJoCo): procedural worlds, cameras, expert demonstrations and the closed-loop benchmark."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless; must precede the first `import mujoco`
