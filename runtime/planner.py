"""The planner: canonicalize -> encoder -> SoR head -> unrolled DDPM sampler -> traversability -> selection.

Everything numeric (canonical camera, N, B, schedule, normalization, selection constants) comes from the
model manifest. No torch: numpy, onnxruntime and OpenCV only.
"""

from __future__ import annotations

import logging
import time
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import onnxruntime as ort

from .camera import Camera
from .canonicalize import prepare_input
from .checks import finite_array
from .errors import InputError
from .geometry import from_camera_ground, goal_to_canonical, to_camera_ground
from .lens import fold_in_image
from .manifest import Manifest, ModelError, load_manifest
from .sampler import SCHEDULERS, DiffusionSampler
from .selection import select_path
from .view import ViewWarning, check_min_view_fraction, goal_in_view, refusal_message, view_fraction, view_warning

__all__ = ["CameraRangeWarning", "Plan", "Planner", "UntrainedModelWarning", "SIGMOID_ROUNDING", "head_probability",
           "make_sampler"]

log = logging.getLogger(__name__)

SIGMOID_ROUNDING = 4.0 * float(np.finfo(np.float32).eps)
"""How far past [0, 1] the traversability graph's probabilities may land from float rounding alone:
onnxruntime's CPU Sigmoid (MLAS, 1.32) returns 1 + 2^-23 for a few inputs near 17.9 (measured)."""


def head_probability(q: np.ndarray) -> np.ndarray:
    """The traversability graph's q (B, N) as probabilities in [0, 1]: values past a bound by at most
    ``SIGMOID_ROUNDING`` are that bound (the kernel's rounding, not the model's answer); anything further off,
    or not finite, is a ModelError (a broken graph, which selection must not see)."""
    q = np.asarray(q)
    bad = ~np.isfinite(q) | (q < -SIGMOID_ROUNDING) | (q > 1.0 + SIGMOID_ROUNDING)
    if bad.any():
        raise ModelError(f"traversability graph output must be a probability in [0, 1], got {q[bad][0]!r}")
    return np.clip(q, 0.0, 1.0).astype(q.dtype, copy=False)


class UntrainedModelWarning(UserWarning):
    """The loaded model's manifest says ``trained: false``: its plans are not meaningful."""


class ProviderFallbackWarning(UserWarning):
    """Some requested execution providers are not available here; the planner runs on the rest (not strict)."""


class CameraRangeWarning(UserWarning):
    """The camera is mounted lower than the model's ``min_camera_height_m``: its trajectories are shortened."""


@dataclass(frozen=True, eq=False)
class Plan:
    """One planning result; metric arrays are in the robot frame (x forward, y left, metres)."""

    path: np.ndarray  # (N, 2) the selected candidate
    selected: int
    candidates: np.ndarray  # (B, N, 2)
    traversability: np.ndarray  # (B, N) q per waypoint
    reach_points: np.ndarray  # (B, 2) expected reach point per candidate
    reach_length: np.ndarray  # (B,) expected reachable length, metres
    scores: np.ndarray  # (B,) combined selection score
    s_goal: np.ndarray  # (B,)
    s_disp: np.ndarray  # (B,)
    s_temp: np.ndarray  # (B,)
    sor_mean: np.ndarray  # (2,) Scope-of-Reach mean, metres
    sor_std: np.ndarray  # (2,) Scope-of-Reach std, metres
    goal: np.ndarray  # (2,) the goal it planned for
    canonical_image: np.ndarray  # (H~, W~, 3) uint8
    canonical_valid: np.ndarray  # (H~, W~) bool, pixels the source camera saw
    goal_beyond_horizon: bool = False  # |goal| > rho_goal: the goal score saturates; the plan is a step toward it
    num_tied: int = 1  # candidates tied at the best score (> 1: chosen by the S1.1 tie-break)
    view_fraction: float = 1.0  # the fraction of the canonical view the camera saw (``view``)
    goal_in_view: bool = True  # the goal's bearing falls where the camera saw
    view_warning: str | None = None  # why the view is too little to trust, or None (``view.view_warning``)
    timings_ms: dict[str, float] = field(default_factory=dict)

    def to_dict(self, include_candidates: bool = True) -> dict[str, Any]:
        """JSON-ready dict (lists of floats); images are left out."""
        out: dict[str, Any] = {
            "path": self.path.tolist(), "selected": self.selected,
            "reach_point": self.reach_points[self.selected].tolist(),
            "scope_of_reach": {"mean": self.sor_mean.tolist(), "std": self.sor_std.tolist()},
            "score": float(self.scores[self.selected]),
            "goal_beyond_horizon": self.goal_beyond_horizon, "num_tied": self.num_tied,
            "view_fraction": round(self.view_fraction, 4), "goal_in_view": self.goal_in_view,
            "view_warning": self.view_warning,
            "timings_ms": {k: round(v, 3) for k, v in self.timings_ms.items()},
        }
        if include_candidates:
            out.update({
                "candidates": self.candidates.tolist(), "traversability": self.traversability.tolist(),
                "reach_points": self.reach_points.tolist(),
                "scores": {"total": self.scores.tolist(), "goal": self.s_goal.tolist(),
                           "disp": self.s_disp.tolist(), "temp": self.s_temp.tolist()},
            })
        return out


def make_session(path: Path, providers: list[str], threads: int | None,
                 provider_options: list[dict[str, Any]] | None = None, spinning: bool = False
                 ) -> ort.InferenceSession:
    """The runtime's onnxruntime session of one graph: all graph optimizations, one inter-op thread, no
    spinning unless asked (the fused planner's single session asks)."""
    opts = ort.SessionOptions()
    opts.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    opts.inter_op_num_threads = 1
    # Four sessions run one after another; a spinning idle pool of one steals the cores of the next
    # (measured here: the encoder 2x and the first denoise steps 2x slower with spinning on).
    opts.add_session_config_entry("session.intra_op.allow_spinning", "1" if spinning else "0")
    if threads is not None:
        opts.intra_op_num_threads = threads
    return ort.InferenceSession(str(path), sess_options=opts, providers=providers, provider_options=provider_options)


SAMPLER_MODES = ("auto", "graph", "loop")
"""``graph``: the manifest's unrolled ``sampler`` graph, one call per plan; ``loop``: the per-step ``denoiser``
graph called T times from numpy; ``auto``: the graph when the model has one."""


def check_session_io(sessions: dict[str, ort.InferenceSession], manifest: Manifest) -> None:
    """Each session's input and output names must be the manifest's, in order (ModelError otherwise)."""
    for name, sess in sessions.items():
        entry = manifest.graphs[name]
        got = ([i.name for i in sess.get_inputs()], [o.name for o in sess.get_outputs()])
        want = ([t.name for t in entry.inputs], [t.name for t in entry.outputs])
        if got != want:
            raise ModelError(f"{entry.file}: graph inputs/outputs {got} differ from the manifest {want}")


def _check_providers(providers: list[str] | None, strict: bool = True) -> tuple[list[str], list[str]]:
    """(providers to use, requested ones unavailable here). Strict: any unavailable one is an InputError.
    Not strict: they are dropped (the caller warns), and the CPU provider is used when none remains."""
    if providers is None:
        return ["CPUExecutionProvider"], []
    available = ort.get_available_providers()
    if isinstance(providers, str) or not providers or not all(isinstance(p, str) for p in providers):
        raise InputError("providers", f"providers must be a non-empty list of provider names, got {providers!r}")
    unknown = [p for p in providers if p not in available]
    if unknown and strict:
        raise InputError("providers", f"providers {providers!r}: not available here {unknown} (available: {available})")
    usable = [p for p in providers if p in available]
    return (usable or ["CPUExecutionProvider"]), unknown


def _check_provider_options(options: object, requested: list[str] | None, providers: list[str]
                            ) -> list[dict[str, Any]] | None:
    """One dict of onnxruntime provider options per requested provider (e.g. OpenVINO's ``load_config``,
    TensorRT's ``trt_engine_cache_path``), or None; returned for the providers in use, in their order."""
    if options is None:
        return None
    names = requested if requested is not None else providers
    if not isinstance(options, list | tuple) or len(options) != len(names) or not all(
            isinstance(o, dict) for o in options):
        raise InputError("provider_options", f"provider_options must be a list of {len(names)} dict(s), one per "
                                             f"provider {names}, got {options!r}")
    by_name = {name: {str(k): str(v) for k, v in o.items()} for name, o in zip(names, options, strict=True)}
    return [by_name.get(p, {}) for p in providers]


def _sampler_mode(mode: object, manifest: Manifest, scheduler: str = "ddpm") -> str:
    if mode not in SAMPLER_MODES:
        raise InputError("sampler", f"sampler must be one of {SAMPLER_MODES}, got {mode!r}")
    if mode == "graph" and scheduler != "ddpm":
        raise InputError("sampler", f"the sampler graph unrolls the model's DDPM steps; scheduler {scheduler!r} "
                                    "runs the per-step loop (sampler 'loop' or 'auto')")
    has_graph = "sampler" in manifest.graphs
    if mode == "graph" and not has_graph:
        raise ModelError(f"model {manifest.name!r} has no sampler graph (add one with canonnav optimize)")
    return "graph" if has_graph and mode != "loop" and scheduler == "ddpm" else "loop"


def make_sampler(manifest: Manifest, scheduler: object = "ddpm", steps: object = None,
                 eta: object = 0.0) -> DiffusionSampler:
    """The reverse sampler of the plans: the manifest's DDPM steps (``ddpm``, the paper's, ``steps`` None or their
    count), or DDIM over ``steps`` of its timesteps with ``eta`` (``ddim``; ``DiffusionSampler.ddim``).
    InputError naming ``scheduler``, ``steps`` or ``eta``."""
    if scheduler not in SCHEDULERS:
        raise InputError("scheduler", f"scheduler must be one of {SCHEDULERS}, got {scheduler!r}")
    ddpm = DiffusionSampler.from_schedule(manifest.diffusion)
    if scheduler == "ddpm":
        if steps is not None and steps != ddpm.num_steps:
            raise InputError("steps", f"the ddpm scheduler runs the model's {ddpm.num_steps} steps, got steps "
                                      f"{steps!r}: fewer steps need scheduler 'ddim'")
        return ddpm
    count = len(manifest.diffusion.alphas_cumprod)
    if isinstance(steps, bool) or not isinstance(steps, int) or not 1 <= steps <= count:
        raise InputError("steps", f"scheduler 'ddim' needs steps, an integer in [1, {count}], got {steps!r}")
    if isinstance(eta, bool) or not isinstance(eta, int | float) or not 0.0 <= float(eta) <= 1.0:
        raise InputError("eta", f"eta must be a number in [0, 1], got {eta!r}")
    return DiffusionSampler.ddim(manifest.diffusion, steps, float(eta))


class Planner:
    """ONNX CanonNav planner. Build with :meth:`load`, then call :meth:`plan`."""

    def __init__(self, manifest: Manifest, providers: list[str] | None = None, threads: int | None = None,
                 provider_options: list[dict[str, Any]] | None = None, sampler: str = "auto",
                 strict_providers: bool = False, min_view_fraction: float = 0.0, scheduler: str = "ddpm",
                 steps: int | None = None, eta: float = 0.0) -> None:
        self.manifest = manifest
        self.sampler = make_sampler(manifest, scheduler, steps, eta)  # refused before any session starts
        self.min_view_fraction = check_min_view_fraction(min_view_fraction)  # refuse plans below (0: never)
        self.view_warn_below = manifest.view.get("warn_below_fraction")  # warn below (manifest; None: never)
        self.providers, unavailable = _check_providers(providers, strict_providers)
        self.provider_options = _check_provider_options(provider_options, providers, self.providers)
        if unavailable:
            warnings.warn(f"execution providers {unavailable} are not available here (available: "
                          f"{ort.get_available_providers()}); planning on {self.providers}",
                          ProviderFallbackWarning, stacklevel=3)
        self.threads = threads
        self.sampler_mode = _sampler_mode(sampler, manifest, self.sampler.scheduler)
        self._recording: dict[str, list[dict[str, np.ndarray]]] | None = None
        self.canonical = manifest.canonical_camera
        self.canonicalizes = manifest.canonicalize  # False only for the Table 2 ablation models
        self.num_waypoints = manifest.num_waypoints
        self.num_candidates = manifest.num_candidates
        self.waypoint_spacing_m = manifest.waypoint_spacing_m
        self.normalization = manifest.trajectory_normalization
        self.min_camera_height_m = manifest.trajectory_normalization.min_camera_height_m
        self.selection = manifest.selection
        unused = ("denoiser" if self.sampler_mode == "graph" else "sampler", "planner")  # planner: FusedPlanner's
        self._sessions = {name: make_session(manifest.graph_path(name), self.providers, threads, self.provider_options)
                          for name in manifest.graphs if name not in unused}
        check_session_io(self._sessions, manifest)
        in_use = next(iter(self._sessions.values())).get_providers()
        if in_use != self.providers:  # onnxruntime dropped a provider it lists but could not start (no GPU, libs)
            if strict_providers:
                raise ModelError(f"onnxruntime could not start providers {self.providers}: running on {in_use}")
            warnings.warn(f"onnxruntime could not start {[p for p in self.providers if p not in in_use]}; planning "
                          f"on {in_use}", ProviderFallbackWarning, stacklevel=3)
            keep = dict(zip(self.providers, self.provider_options or [], strict=False))
            self.providers = list(in_use)
            self.provider_options = [keep.get(p, {}) for p in in_use] if self.provider_options else None
        if not manifest.trained:
            warnings.warn(f"model {manifest.name!r} is untrained (manifest trained: false): its plans are not "
                          "meaningful", UntrainedModelWarning, stacklevel=3)

    @classmethod
    def load(cls, model_dir: str | Path | None = None, providers: list[str] | None = None,
             threads: int | None = None, warmup: bool = True, provider_options: list[dict[str, Any]] | None = None,
             sampler: str = "auto", strict_providers: bool = False, min_view_fraction: float = 0.0,
             scheduler: str = "ddpm", steps: int | None = None, eta: float = 0.0) -> Planner:
        """Load and verify a model directory (``None``: the embedded default), then run one warm-up plan.

        ``providers`` in order of preference; those not available here are dropped with a
        ``ProviderFallbackWarning`` naming them (one configuration for a fleet of GPU and CPU machines;
        ``planner.providers`` says what runs), or refused (InputError) with ``strict_providers``.
        ``provider_options``: one dict per requested provider (e.g. TensorRT's ``trt_engine_cache_path``,
        ``trt_fp16_enable``). ``min_view_fraction``: refuse (InputError naming ``camera``) a plan whose camera saw
        less of the canonical view than this (``view``; 0: never refuse, the manifest's threshold only warns).
        ``scheduler``: ``ddpm`` (default, the paper's sampler: the manifest's steps) or ``ddim`` with ``steps`` of the
        model's timesteps and ``eta`` (0: deterministic from x_T), a faster mode chosen explicitly and reported in
        ``planner.sampler.describe()`` (``GET /v1/model``); it runs the per-step loop and takes (T, B, N, 2) noise
        with its own T."""
        if model_dir is None:
            from canonnav.models import default_model_dir

            model_dir = default_model_dir()
        planner = cls(load_manifest(model_dir), providers=providers, threads=threads,
                      provider_options=provider_options, sampler=sampler, strict_providers=strict_providers,
                      min_view_fraction=min_view_fraction, scheduler=scheduler, steps=steps, eta=eta)
        if warmup:
            planner.warmup()
        return planner

    @property
    def trained(self) -> bool:
        return self.manifest.trained

    @property
    def sessions(self) -> dict[str, ort.InferenceSession]:
        """The onnxruntime session of each graph (read-only view; replace them with :meth:`replace_sessions`)."""
        return dict(self._sessions)

    def replace_sessions(self, sessions: dict[str, ort.InferenceSession]) -> None:
        """Swap in new sessions of the same graphs (e.g. with profiling on); their I/O must match the manifest."""
        if set(sessions) != set(self._sessions):
            raise ModelError(f"replace_sessions: expected sessions for {sorted(self._sessions)}, "
                             f"got {sorted(sessions)}")
        check_session_io(sessions, self.manifest)
        self._sessions = dict(sessions)

    def range_warning(self, camera: Camera) -> str | None:
        """Why this camera is outside the model's range, or None.

        Height-normalized waypoints live in a fixed diffusion range (manifest ``trajectory_normalization``):
        below ``min_camera_height_m`` the farthest representable waypoint straight ahead is nearer
        than the model's N * spacing, so long trajectories come out shortened (never silently: plan() warns).
        """
        reach = self.normalization.forward_reach(self.sampler.clip, self.num_waypoints) * camera.height_m
        if not self.canonicalizes or camera.height_m >= self.min_camera_height_m or not np.isfinite(reach):
            return None
        return (f"camera height_m {camera.height_m:g} is below the model's min_camera_height_m "
                f"{self.min_camera_height_m:g}: waypoints beyond {reach:.2f} m ahead cannot be represented")

    def warmup(self) -> None:
        c = self.canonical
        camera = Camera(c.fx, c.fy, c.cx, c.cy, 0.0, 0.5, image_size=(c.width, c.height))
        self.plan(np.zeros((c.height, c.width, 3), np.uint8), camera, (3.0, 0.0), seed=0)

    def canonicalize(self, image_rgb: np.ndarray, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
        """Eq. 3 into this model's canonical camera: (H~, W~, 3) uint8 image and (H~, W~) validity mask.

        A model exported without canonicalization (ablation) gets the image resized instead
        (:func:`~canonnav.runtime.canonicalize.prepare_input`, which training calls too).
        """
        canon, valid, _ = prepare_input(image_rgb, camera, self.canonical, self.canonicalizes)
        return canon, valid

    def lens_fold(self, image_rgb: np.ndarray, camera: Camera) -> float | None:
        """The fold angle (deg) of ``camera``'s lens model when it folds back inside the (H, W, 3) image
        (``lens.fold_in_image``: those pixels are left out of the canonical view), else None; None as well for a
        model without canonicalization (its input is a resize)."""
        if not self.canonicalizes:
            return None
        return fold_in_image(camera.with_image_size(image_rgb.shape[1], image_rgb.shape[0]))

    def _denoise(self, f_cond: np.ndarray, noise: np.ndarray, lap: Any) -> np.ndarray:
        """f_cond (1, D), noise (T, B, N, 2) -> x_0 (B, N, 2) in diffusion space.

        One f_cond row and one step per call: the U-Net's FiLM parameters depend on (k, f_cond) only and
        broadcast over the B candidates, so nothing is computed B times.
        """
        if self.sampler_mode == "graph":
            (z0,) = self._run("sampler", {"f_cond": f_cond, "noise": noise})
            lap("denoise_all")
            return z0

        def denoise(x: np.ndarray, step: np.ndarray) -> np.ndarray:
            return self._run("denoiser", {"sample": x, "step": step[:1], "f_cond": f_cond})[0]

        return self.sampler.sample(denoise, noise, on_step=lambda j: lap(f"denoise_{j}"))

    def _run(self, name: str, feeds: dict[str, np.ndarray]) -> list[np.ndarray]:
        if self._recording is not None:
            self._recording.setdefault(name, []).append({k: np.array(v) for k, v in feeds.items()})
        return self._sessions[name].run(None, feeds)

    def record_inputs(self, image_rgb: np.ndarray, camera: Camera, goal_xy: Any, noise: np.ndarray | None = None,
                      seed: int | None = None) -> dict[str, list[dict[str, np.ndarray]]]:
        """The feeds every graph received during one plan, per graph in call order (the per-step denoiser
        T times in loop mode): calibration data for quantization, or inputs for a cross-implementation check."""
        self._recording = {}
        try:
            self.plan(image_rgb, camera, goal_xy, noise=noise, seed=seed, warn=False)
            return self._recording
        finally:
            self._recording = None

    def _check_inputs(self, goal_xy: object, previous_path: object, noise: object) -> tuple:
        goal = finite_array("goal_xy", goal_xy, (2,))
        prev = None if previous_path is None else finite_array(
            "previous_path", previous_path, (self.num_waypoints, 2))
        if noise is not None:
            shape = (self.sampler.num_steps, self.num_candidates, self.num_waypoints, 2)
            noise = finite_array("noise", noise, shape).astype(np.float32)
        return goal, prev, noise

    def plan(self, image_rgb: np.ndarray, camera: Camera, goal_xy: Any, previous_path: Any = None,
             seed: int | None = None, noise: np.ndarray | None = None, warn: bool = True) -> Plan:
        """Plan toward ``goal_xy`` (robot base frame, m) from one RGB image ``(H, W, 3)`` uint8.

        Goal, previous path and every metric output are in the base frame; a camera away from the origin
        (``camera.x_m``, ``camera.y_m``) sees the goal and plans in its ground frame (the points cross here and
        only here), and the candidates are selected in the base frame, from the robot (p_0 = its origin).

        ``previous_path`` (N, 2): the last selected path in the current robot frame (see
        ``geometry.path_to_current_frame``). ``noise`` (T, B, N, 2) replaces the sampler's random draws.
        ``warn=False``: no CameraRangeWarning or ViewWarning (a caller that reports :meth:`range_warning` and
        ``plan.view_warning`` itself, per request).
        """
        t_start = time.perf_counter()
        if not isinstance(camera, Camera):
            raise InputError("camera", f"camera must be a canonnav.runtime.Camera, got {type(camera).__name__}")
        goal_base, prev_base, noise = self._check_inputs(goal_xy, previous_path, noise)
        at = (camera.x_m, camera.y_m)  # the camera's ground frame: the network sees and plans there
        goal = to_camera_ground(goal_base, at)
        timings: dict[str, float] = {}
        tick = time.perf_counter()

        def lap(key: str) -> None:
            nonlocal tick
            now = time.perf_counter()
            timings[key] = (now - tick) * 1e3
            tick = now

        canon, valid, h = prepare_input(image_rgb, camera, self.canonical, self.canonicalizes)  # h: the scale
        lap("canonicalize")
        seen, in_view = view_fraction(valid), goal_in_view(goal, valid, self.canonical)
        if seen < self.min_view_fraction:
            raise InputError("camera", refusal_message(seen, self.min_view_fraction))
        view_why = view_warning(seen, in_view, self.view_warn_below, self.lens_fold(image_rgb, camera))
        if warn and (why := self.range_warning(camera)) is not None:
            warnings.warn(why, CameraRangeWarning, stacklevel=2)
        if warn and view_why is not None:
            warnings.warn(view_why, ViewWarning, stacklevel=2)
        g_tilde = goal_to_canonical(goal, h).astype(np.float32)[None]  # (1, 2), goal normalization (Sec. 3.2)
        f_image, f_cond = self._run("encoder", {"image": canon[None], "goal": g_tilde})
        lap("encoder")
        sor_mean, sor_std = self._run("sor_head", {"f_cond": f_cond})
        lap("sor_head")
        if noise is None:
            noise = self.sampler.draw_noise(np.random.default_rng(seed), self.num_candidates, self.num_waypoints)
        z0 = self._denoise(f_cond, noise, lap)
        tau = self.normalization.to_height_normalized(z0).astype(np.float32)  # (B, N, 2) height-normalized
        (q,) = self._run("traversability", {"waypoints": tau, "f_image": f_image})
        q = head_probability(q)
        lap("traversability")
        # metric (the inverse of the height normalization), then in the base frame, where S1 selects: p_0 of
        # every candidate is the robot (the base frame's origin), wherever the camera sits
        base = from_camera_ground(tau.astype(np.float64) * h, at)  # (B, N, 2)
        sel = select_path(base, q.astype(np.float64), goal_base, self.selection, previous_path=prev_base)
        lap("selection")
        timings["total"] = (time.perf_counter() - t_start) * 1e3
        return Plan(
            path=base[sel.index], selected=sel.index, candidates=base, traversability=q,
            reach_points=sel.reach_points, reach_length=sel.reach_length, scores=sel.scores,
            s_goal=sel.s_goal, s_disp=sel.s_disp, s_temp=sel.s_temp,
            sor_mean=from_camera_ground(sor_mean[0].astype(np.float64) * h, at),
            sor_std=sor_std[0].astype(np.float64) * h, goal=goal_base, canonical_image=canon, canonical_valid=valid,
            goal_beyond_horizon=sel.goal_beyond_horizon, num_tied=sel.num_tied, timings_ms=timings,
            view_fraction=seen, goal_in_view=in_view, view_warning=view_why,
        )
