"""The fused planner: one ``planner.onnx`` session per plan (``canonnav fuse``), the same Plan as :class:`Planner`.

What other languages run, from Python: the same feeds a C++, Rust or JavaScript caller builds
(``docs/onnx-contract.md``), so a plan here is the reference for theirs. No torch, no OpenCV in the plan.
"""

from __future__ import annotations

import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

from .camera import Camera
from .checks import check_image, finite_array
from .errors import InputError
from .manifest import Manifest, ModelError, load_manifest
from .planner import Plan, check_session_io, head_probability, make_session
from .sampler import DiffusionSampler
from .view import ViewWarning, check_min_view_fraction, goal_in_view, refusal_message, view_fraction, view_warning

__all__ = ["FusedPlanner", "fused_feeds"]


def fused_feeds(image_rgb: np.ndarray, camera: Camera, goal_xy: Any, noise: np.ndarray, previous_path: Any,
                num_coefficients: int, mount: bool = True, lens: bool = True) -> dict[str, np.ndarray]:
    """The fused graph's inputs for one plan: image (H, W, 3) uint8, intrinsics (4,), distortion
    (num_coefficients,) zero-padded, pitch_deg (), height_m (), roll_deg (), yaw_deg () and camera_xy (2,)
    (``mount``; a graph fused before they were inputs takes none, and a camera with any is refused), goal (2,),
    fisheye () bool (``lens``; an older graph takes none and refuses a fisheye camera), noise (T, B, N, 2),
    previous_path (N, 2) and has_previous ()."""
    image_rgb = check_image(image_rgb)
    camera = camera.with_image_size(image_rgb.shape[1], image_rgb.shape[0])  # the runtime's calibration check
    for name in ("roll_deg", "yaw_deg", "x_m", "y_m") if not mount else ():  # an older graph: refused, not dropped
        if getattr(camera, name) != 0.0:
            raise InputError(name, f"this planner.onnx was fused without the camera mount inputs, got {name} = "
                                   f"{getattr(camera, name)!r}: fuse it again (canonnav fuse) or plan with Planner")
    if camera.fisheye and not lens:
        raise InputError("camera_model", "this planner.onnx was fused without the fisheye input, got camera_model "
                                         "'fisheye': fuse it again (canonnav fuse) or plan with Planner")
    dist = np.zeros(num_coefficients, np.float32)
    if camera.dist is not None:
        dist[: len(camera.dist)] = camera.dist
    n = noise.shape[2]
    prev = np.zeros((n, 2), np.float32) if previous_path is None else finite_array(
        "previous_path", previous_path, (n, 2)).astype(np.float32)
    feeds = {"image": np.ascontiguousarray(image_rgb),
             "intrinsics": np.array([camera.fx, camera.fy, camera.cx, camera.cy], np.float32), "distortion": dist,
             "pitch_deg": np.array(camera.pitch_deg, np.float32), "height_m": np.array(camera.height_m, np.float32),
             "goal": finite_array("goal_xy", goal_xy, (2,)).astype(np.float32), "noise": noise,
             "previous_path": prev, "has_previous": np.array(previous_path is not None)}
    if mount:
        feeds.update(roll_deg=np.array(camera.roll_deg, np.float32), yaw_deg=np.array(camera.yaw_deg, np.float32),
                     camera_xy=np.array([camera.x_m, camera.y_m], np.float32))
    if lens:
        feeds["fisheye"] = np.array(camera.fisheye)
    return feeds


class FusedPlanner:
    """``planner.onnx`` of a model directory behind the :class:`Planner` call. Build with :meth:`load`."""

    def __init__(self, manifest: Manifest, providers: list[str] | None = None, threads: int | None = None,
                 min_view_fraction: float = 0.0) -> None:
        self.min_view_fraction = check_min_view_fraction(min_view_fraction)  # as Planner's (0: never refuse)
        if "planner" not in manifest.graphs:
            raise ModelError(f"model {manifest.name!r} has no fused planner.onnx (add one with canonnav fuse)")
        self.manifest = manifest
        self.num_coefficients = int(manifest.fused.get("distortion_coefficients", 14))
        self.sampler = DiffusionSampler.from_schedule(manifest.diffusion)
        self.num_waypoints, self.num_candidates = manifest.num_waypoints, manifest.num_candidates
        # One session runs the whole plan, so its pool may spin between the graph's ~8,000 nodes (no other
        # session waits for the cores); measured on the tiny config, 2 threads: 90 ms spinning, 110 ms not.
        self.session: ort.InferenceSession = make_session(manifest.graph_path("planner"),
                                                          providers or ["CPUExecutionProvider"], threads,
                                                          spinning=True)
        check_session_io({"planner": self.session}, manifest)
        self._outputs = [o.name for o in self.session.get_outputs()]
        inputs = {i.name for i in self.session.get_inputs()}
        self._mount, self._lens = "camera_xy" in inputs, "fisheye" in inputs

    @classmethod
    def load(cls, model_dir: str | Path, providers: list[str] | None = None, threads: int | None = None,
             min_view_fraction: float = 0.0) -> FusedPlanner:
        return cls(load_manifest(model_dir), providers=providers, threads=threads, min_view_fraction=min_view_fraction)

    def plan(self, image_rgb: np.ndarray, camera: Camera, goal_xy: Any, previous_path: Any = None,
             seed: int | None = None, noise: np.ndarray | None = None, warn: bool = True) -> Plan:
        """As :meth:`Planner.plan`: the same noise (or seed) gives the same plan, the same view figures and the
        same ViewWarning (``warn=False``: none, ``plan.view_warning`` still says it)."""
        if not isinstance(camera, Camera):
            raise InputError("camera", f"camera must be a canonnav.runtime.Camera, got {type(camera).__name__}")
        shape = (self.sampler.num_steps, self.num_candidates, self.num_waypoints, 2)
        if noise is None:
            noise = self.sampler.draw_noise(np.random.default_rng(seed), self.num_candidates, self.num_waypoints)
        noise = finite_array("noise", noise, shape).astype(np.float32)
        t0 = time.perf_counter()
        feeds = fused_feeds(image_rgb, camera, goal_xy, noise, previous_path, self.num_coefficients, self._mount,
                             self._lens)
        out = dict(zip(self._outputs, self.session.run(None, feeds), strict=True))
        total = (time.perf_counter() - t0) * 1e3
        if "inputs_ok" in out and not bool(out["inputs_ok"]):  # the graph's own guard (fused_guard): the Camera
            checks = self.manifest.fused.get("input_checks", [])  # checks above make this a disagreement of bounds
            failed = [c for i, c in enumerate(checks) if int(out["input_errors"]) >> i & 1]
            raise InputError(failed[0] if failed else "camera", f"planner.onnx refused its inputs: {failed}")
        f64 = {k: np.asarray(out[k], np.float64) for k in ("path", "candidates", "reach_points", "reach_length",
                                                           "scores", "s_goal", "s_disp", "s_temp", "sor_mean",
                                                           "sor_std")}
        valid = np.asarray(out["canonical_valid"], bool)
        seen = view_fraction(valid)
        if seen < self.min_view_fraction:
            raise InputError("camera", refusal_message(seen, self.min_view_fraction))
        in_view = goal_in_view(feeds["goal"].astype(np.float64) - [camera.x_m, camera.y_m], valid,
                               self.manifest.canonical_camera)
        fold = float(out["lens_fold_deg"]) if "lens_fold_deg" in out else 0.0  # 0: no fold inside the image
        view_why = view_warning(seen, in_view, self.manifest.view.get("warn_below_fraction"), fold or None)
        if warn and view_why is not None:
            warnings.warn(view_why, ViewWarning, stacklevel=2)
        return Plan(path=f64["path"], selected=int(out["selected"]), candidates=f64["candidates"],
                    traversability=head_probability(out["traversability"]), reach_points=f64["reach_points"],
                    reach_length=f64["reach_length"], scores=f64["scores"], s_goal=f64["s_goal"],
                    s_disp=f64["s_disp"], s_temp=f64["s_temp"], sor_mean=f64["sor_mean"], sor_std=f64["sor_std"],
                    goal=feeds["goal"].astype(np.float64), canonical_image=out["canonical_image"],
                    canonical_valid=out["canonical_valid"], goal_beyond_horizon=bool(out["goal_beyond_horizon"]),
                    num_tied=int(out["num_tied"]), timings_ms={"fused": total, "total": total},
                    view_fraction=seen, goal_in_view=in_view, view_warning=view_why)
