"""The benchmark protocol (paper Sec. 4.1): the subgoal intervals, the camera grids and the benchmark config.

Per family, reference paths are split into subgoals at fixed intervals (``INTERVALS_M``), driven by every camera
of a grid: ``paper_cameras`` (the paper's 18), ``wide_cameras`` (those and 8 outside every training rig),
``envelope_cameras`` (the corners and edges of a realistic camera envelope) or ``quick_cameras`` (2, a CI test);
``camera_coverage`` says how much of a model's canonical view each camera sees. ``BenchConfig`` holds one
family's world, paths, cameras and protocol constants;
``preset_config`` builds the named presets.
"""

from __future__ import annotations

import dataclasses
import itertools
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from .camera import CameraConfig
from .expert import ExpertConfig
from .robot import RobotConfig

__all__ = ["INTERVALS_M", "HEIGHTS_M", "CAMERA_DEFAULTS", "ENVELOPE", "BenchConfig", "camera_coverage",
           "comparable_settings", "envelope_cameras", "paper_cameras", "quick_cameras", "wide_cameras",
           "preset_config"]

INTERVALS_M = {"outdoor": (6.0, 12.0, 20.0), "indoor": (6.0, 9.0, 12.0)}
HEIGHTS_M = {"outdoor": (0.55, 0.75), "indoor": (0.45, 0.65)}
PAPER_HFOV_DEG, PAPER_PITCH_DEG = (70.0, 80.0, 90.0), (0.0, 10.0, 20.0)


def paper_cameras(family: str) -> tuple[CameraConfig, ...]:
    """The paper's 18 configurations: hFoV 70 / 80 / 90 x pitch 0 / 10 / 20 x the family's two heights."""
    return tuple(CameraConfig(f, p, h) for f, p, h in itertools.product(PAPER_HFOV_DEG, PAPER_PITCH_DEG,
                                                                         HEIGHTS_M[family]))


def wide_cameras(family: str) -> tuple[CameraConfig, ...]:
    """The paper's 18 plus 8 cameras outside every training rig of the cross-platform split
    (``sim.generate.TRAINING_RIGS``: hFoV 62-105 deg, pitch 4-22 deg, height 0.42-0.95 m): narrower (55) and
    wider (110) lenses, level-up (-5) and steeper (30) pitch, lower (0.4 m) and taller (1.2 m) mounts, and
    two corners that combine them."""
    mid = round(sum(HEIGHTS_M[family]) / 2, 3)
    extra = ((55.0, 10.0, mid), (110.0, 10.0, mid), (80.0, -5.0, mid), (80.0, 30.0, mid), (80.0, 10.0, 0.4),
             (80.0, 10.0, 1.2), (55.0, 30.0, 0.4), (110.0, -5.0, 1.2))
    return paper_cameras(family) + tuple(CameraConfig(*c) for c in extra)


ENVELOPE = {"hfov_deg": (45.0, 120.0), "pitch_deg": (-5.0, 35.0), "height_m": (0.3, 1.5)}
"""The realistic camera envelope of issue 35: a lens from 45 to 120 deg across, pitched -5 (up) to 35 deg down,
mounted 0.3 to 1.5 m high."""


def envelope_cameras(family: str) -> tuple[CameraConfig, ...]:
    """The corners and edges of ``ENVELOPE`` (the same for both families): its 8 corners, the 6 centres of its
    faces (one setting at an extreme, the others mid-range: 82.5 deg, 15 deg, 0.9 m), its centre, and the mounts
    the runtime supports beyond a level pinhole at the centre's pitch: a 190-deg fisheye at 0.6 m and a
    pinhole rolled 10 deg (17 cameras)."""
    lo, hi = ENVELOPE["hfov_deg"], ENVELOPE["pitch_deg"]
    hfov_mid, pitch_mid = sum(lo) / 2, sum(hi) / 2
    height_mid = round(sum(ENVELOPE["height_m"]) / 2, 3)
    corners = [CameraConfig(f, p, h) for f, p, h in itertools.product(lo, hi, ENVELOPE["height_m"])]
    mid = (hfov_mid, pitch_mid, height_mid)
    faces = [CameraConfig(*(v if i == k else mid[i] for i in range(3))) for k, key in enumerate(ENVELOPE)
             for v in ENVELOPE[key]]
    extra = [CameraConfig(*mid), CameraConfig(190.0, pitch_mid, 0.6, camera_model="fisheye"),
             CameraConfig(hfov_mid, pitch_mid, 0.6, roll_deg=10.0)]
    return tuple(corners + faces + extra)


def quick_cameras(family: str) -> tuple[CameraConfig, ...]:
    lo, hi = HEIGHTS_M[family]
    return CameraConfig(70.0, 0.0, lo), CameraConfig(90.0, 20.0, hi)


@dataclass(frozen=True)
class BenchConfig:
    """One family's benchmark: world, reference paths, cameras, protocol constants."""

    family: str
    cameras: tuple[CameraConfig, ...]
    intervals_m: tuple[float, ...]
    routes: int = 10  # reference paths
    route_length_m: float = 60.0
    world_seed: int = 1000  # benchmark worlds are seeded apart from the generator's (0, 1, ...)
    seeds: int = 1  # repeats of every case (planner sampling noise, start heading jitter)
    resolution: tuple[int, int] = (320, 240)
    control_hz: float = 10.0
    replan_hz: float = 2.0
    success_radius_m: float = 1.0
    timeout_base_s: float = 10.0
    timeout_factor: float = 2.5  # timeout = base + factor * interval / max speed
    lookahead_m: float = 0.8
    start_jitter_deg: float = 5.0
    robot: RobotConfig = RobotConfig()
    expert: ExpertConfig = ExpertConfig()
    preset: str = "custom"
    # Bumper recovery (off at 0): after ``recovery_after_s`` of unbroken contact in which the robot moved less
    # than ``drive.RECOVERY_MIN_MOVE_M`` (wedged, not sliding), it backs straight up ``recovery_backup_m`` at
    # ``drive.RECOVERY_SPEED_FRAC`` of its top speed (stopping early if it touches something behind), then replans.
    recovery_backup_m: float = 0.0
    recovery_after_s: float = 1.0
    # Run only these of ``intervals_m`` (empty: all). The reference paths are laid for all of ``intervals_m``
    # either way, so a run of one interval drives the same subgoals as that interval of a full run.
    only_intervals_m: tuple[float, ...] = ()

    def __post_init__(self) -> None:
        extra = [d for d in self.only_intervals_m if d not in self.intervals_m]
        if extra:
            raise ValueError(f"only_intervals_m must be among intervals_m {self.intervals_m}, got {extra[0]!r}")
        if not self.recovery_backup_m >= 0:
            raise ValueError(f"recovery_backup_m must be >= 0, got {self.recovery_backup_m!r}")
        if not self.recovery_after_s > 0:
            raise ValueError(f"recovery_after_s must be > 0, got {self.recovery_after_s!r}")

    @property
    def run_intervals_m(self) -> tuple[float, ...]:
        """The intervals this run drives."""
        return tuple(d for d in self.intervals_m if d in self.only_intervals_m) if self.only_intervals_m \
            else self.intervals_m

    def timeout_s(self, interval_m: float) -> float:
        return self.timeout_base_s + self.timeout_factor * interval_m / self.robot.max_speed

    def to_json(self) -> dict[str, Any]:
        """The config as JSON; a camera's lens and position fields appear only when set, so the settings (and
        the resume keys of ``sim eval --ray --resume``) of runs made before those fields existed stay the same;
        the recovery settings likewise appear only when the recovery is on."""
        config = dataclasses.asdict(self)
        if self.recovery_backup_m == 0:
            config = {k: v for k, v in config.items() if not k.startswith("recovery_")}
        if not self.only_intervals_m:
            del config["only_intervals_m"]
        return _without_defaults(config, ("camera_model", "dist", "x_m", "y_m"))


CAMERA_DEFAULTS = {f.name: f.default for f in dataclasses.fields(CameraConfig) if f.default is not dataclasses.MISSING}
"""The optional fields of a benchmark camera and their defaults (roll, yaw, lens, mount position)."""


def _without_defaults(config: dict[str, Any], names: Iterable[str]) -> dict[str, Any]:
    """``config`` with the camera fields ``names`` dropped from each camera where they hold their default."""
    drop = {k: CAMERA_DEFAULTS[k] for k in names}
    cams = [{k: v for k, v in cam.items() if k not in drop or v != drop[k]} for cam in config.get("cameras", [])]
    return {**config, "cameras": cams}


def comparable_settings(config: dict[str, Any]) -> dict[str, Any]:
    """A run's ``to_json`` settings with every optional camera field at its default dropped: runs written before
    a camera field existed (roll and yaw, the lens, the mount position) compare equal to runs that write it.
    A run without recovery settings ran without recovery."""
    config = {"recovery_backup_m": 0.0, **config}
    if not config["recovery_backup_m"]:
        config = {k: v for k, v in config.items() if not k.startswith("recovery_")}
    if not config.get("only_intervals_m"):
        config.pop("only_intervals_m", None)
    return _without_defaults(config, CAMERA_DEFAULTS)


def preset_config(family: str, preset: str, cameras: tuple[CameraConfig, ...] | None = None,
                  seeds: int = 1, **overrides: Any) -> BenchConfig:
    """``paper`` (18 cameras, 10 paths), ``wide`` (those and 8 unseen cameras, ``wide_cameras``), ``envelope``
    (the 17 corners and edges of the camera envelope, ``envelope_cameras``) or ``quick``
    (2 cameras, one short path: seconds, a CI test)."""
    if family not in INTERVALS_M:
        raise ValueError(f"family must be one of {tuple(INTERVALS_M)}, got {family!r}")
    if preset in ("paper", "wide", "envelope"):
        base = dict(routes=10, route_length_m=60.0 if family == "outdoor" else 48.0)
        cams = {"paper": paper_cameras, "wide": wide_cameras, "envelope": envelope_cameras}[preset](family)
    elif preset == "quick":
        base = dict(routes=1, route_length_m=20.0 if family == "outdoor" else 12.0)
        cams = quick_cameras(family)
    else:
        raise ValueError(f"configs must be 'paper', 'wide', 'envelope' or 'quick', got {preset!r}")
    base.update(overrides)
    return BenchConfig(family=family, cameras=tuple(cameras) if cameras else cams, intervals_m=INTERVALS_M[family],
                       seeds=seeds, preset=preset, **base)


def camera_coverage(cameras: Iterable[CameraConfig], canonical: Any, resolution: tuple[int, int]) -> dict[str, float]:
    """The fraction of the canonical view (``canonical``: the model's ``CanonicalCamera``) each camera sees at
    ``resolution`` (W, H): the plans' ``view_fraction``, which the planner warns below its manifest's
    ``view.warn_below_fraction``. Keyed by ``CameraConfig.label``."""
    from canonnav.runtime.canonicalize import canonical_maps
    from canonnav.runtime.view import view_fraction

    width, height = resolution
    return {c.label: view_fraction(canonical_maps(c.camera(width, height), canonical)[2]) for c in cameras}
