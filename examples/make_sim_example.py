"""Render the simulator example: a rolled fisheye camera in a MuJoCo world (needs the ``sim`` extra).

    MUJOCO_GL=egl python examples/make_sim_example.py [--out examples]

The robot stands at the start of a reference path of outdoor world 11 (``canonnav.sim``), facing along it; the
goal is the path's point 7 m on, in the robot frame. The camera is OpenCV's fisheye model (k1..k4 below), 190
degrees equidistant across the 640 px width, rolled 8 deg, pitched 18 deg down, 0.5 m high; the simulator
renders it through five cube faces (``canonnav.sim.fisheye``), so the camera file is exactly what made the image.
Deterministic (fixed seeds, software GL).
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path

import cv2
import numpy as np

NAME = "rolled_fisheye"
WIDTH, HEIGHT = 640, 480
RIG = {"hfov_deg": 190.0, "pitch_deg": 18.0, "height_m": 0.5, "roll_deg": 8.0, "camera_model": "fisheye",
       "dist": [0.02, -0.01, 0.003, -0.001]}
WORLD = ("outdoor", 11)
GOAL_AHEAD_M = 7.0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter,
                                     allow_abbrev=False)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent, help="output directory")
    args = parser.parse_args(argv)

    from canonnav.sim.camera import parse_cameras
    from canonnav.sim.expert import Expert
    from canonnav.sim.render import WorldRenderer
    from canonnav.sim.routes import heading_at, reference_paths
    from canonnav.sim.worlds import make_world

    world = make_world(*WORLD)
    path = reference_paths(Expert(world), 1, 24.0, seed=3)[0]
    x, y, yaw = float(path[0, 0]), float(path[0, 1]), heading_at(path, 0.0)
    arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(path, axis=0).T))])
    gx, gy = np.interp(GOAL_AHEAD_M, arc, path[:, 0]) - x, np.interp(GOAL_AHEAD_M, arc, path[:, 1]) - y
    goal = [round(float(math.cos(yaw) * gx + math.sin(yaw) * gy), 3),
            round(float(-math.sin(yaw) * gx + math.cos(yaw) * gy), 3)]
    camera = parse_cameras([RIG])[0].camera(WIDTH, HEIGHT)
    with WorldRenderer(world, WIDTH, HEIGHT) as renderer:
        rgb = renderer.render((x, y, yaw), camera, mask=False).rgb
    args.out.mkdir(parents=True, exist_ok=True)
    png = args.out / f"{NAME}.png"
    if not cv2.imwrite(str(png), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9]):
        raise OSError(f"could not write {png}")
    meta = {"fx": camera.fx, "fy": camera.fy, "cx": camera.cx, "cy": camera.cy, "pitch_deg": camera.pitch_deg,
            "height_m": camera.height_m, "roll_deg": camera.roll_deg, "camera_model": "fisheye",
            "dist": list(camera.dist), "image_size": [WIDTH, HEIGHT], "goal": goal,
            "description": f"MuJoCo {WORLD[0]} world {WORLD[1]} (canonnav.sim) seen by a fisheye (OpenCV's "
                           f"Kannala-Brandt model, {RIG['hfov_deg']:g} deg equidistant across the width) rolled "
                           f"{RIG['roll_deg']:g} deg, pitched {RIG['pitch_deg']:g} deg down, "
                           f"{RIG['height_m']:g} m above the ground; goal {GOAL_AHEAD_M:g} m along a reference path."}
    (args.out / f"{NAME}.json").write_text(json.dumps(meta, indent=2) + "\n")
    print(f"{png} ({png.stat().st_size // 1024} KiB), goal {goal}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
