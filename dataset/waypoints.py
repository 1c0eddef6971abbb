"""The expert's waypoints of a demonstration: its recorded path resampled by arc length, as training, the open-loop
evaluation and the fast-mode gate all take it."""

from __future__ import annotations

import numpy as np

__all__ = ["resample_waypoints"]


def resample_waypoints(trajectory: np.ndarray, num: int, spacing: float) -> np.ndarray:
    """Expert path (M, 2) metres -> (num, 2) waypoints every ``spacing`` m of arc length from the origin.

    The path is taken to start at the robot (the origin is prepended when the first point is not it);
    beyond the path's end the last point repeats (the expert stopped there).
    """
    pts = np.asarray(trajectory, np.float64)
    if pts.ndim != 2 or pts.shape[1] != 2 or not np.all(np.isfinite(pts)):
        raise ValueError(f"trajectory must be finite (M, 2), got shape {pts.shape}")
    if len(pts) == 0 or np.hypot(*pts[0]) > 1e-9:
        pts = np.vstack([np.zeros((1, 2)), pts])
    seg = np.hypot(*np.diff(pts, axis=0).T)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    keep = np.concatenate([[True], seg > 1e-12])  # drop repeated points so arc is strictly increasing
    arc, pts = arc[keep], pts[keep]
    targets = np.minimum(spacing * np.arange(1, num + 1), arc[-1])
    return np.stack([np.interp(targets, arc, pts[:, 0]), np.interp(targets, arc, pts[:, 1])], -1)
