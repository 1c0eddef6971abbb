"""Named data recipes: the cross-platform split's training rigs and the ``canonnav sim generate --preset`` table.

Kept apart from ``generate`` (MuJoCo, tqdm) so the command line can list the names without importing them.
"""

from __future__ import annotations

from .camera import CameraConfig

__all__ = ["PRESETS", "TRAINING_RIGS"]

TRAINING_RIGS = {
    "rover-low": CameraConfig(62.0, 4.0, 0.42),
    "delivery": CameraConfig(96.0, 16.0, 0.62),
    "service-tall": CameraConfig(74.0, 8.0, 0.95),
    "wide-steep": CameraConfig(105.0, 22.0, 0.5),
}
"""The cross-platform split's training robots: four fixed rigs with distinct hFoV / pitch / height, none equal
to a benchmark camera (paper: 70/80/90 deg x 0/10/20 deg x 0.45-0.75 m), and the ``wide`` benchmark grid
(``sim.protocol.wide_cameras``) adds hFoV, pitch and height values outside every rig's."""


PRESETS = {
    "cross-platform": dict(families=("outdoor", "indoor"), worlds=12, cameras_per_world=len(TRAINING_RIGS),
                           samples_per_camera=64, seed=400, rigs=tuple(TRAINING_RIGS.values())),
    # The same robots and world counts, a quarter of the samples starting close to an obstacle and facing it
    # (the closed-loop stalls: the robot ends up against a box the plain split never showed it that close).
    "cross-platform-recovery": dict(families=("outdoor", "indoor"), worlds=12, cameras_per_world=len(TRAINING_RIGS),
                                    samples_per_camera=64, seed=401, rigs=tuple(TRAINING_RIGS.values()),
                                    recovery_fraction=0.25),
}
"""Named, reproducible recipes: ``canonnav sim generate --preset NAME --out DATA`` (flags override counts)."""
