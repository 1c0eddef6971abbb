"""Robot-centric BEV label maps: grid geometry, differentiable sampling, and the augmentation inverse.

Map convention (shared with the pseudo-label writer): a map is a tensor (B, Hx, Wy) whose rows index x
(forward) and columns index y (left); cell (i, j) has its centre at

    x = x_min + (i + 0.5) * res,    y = y_min + (j + 0.5) * res.

Collision maps are int8 (1 occupied, 0 free, -1 unknown); SDF maps are float metres (positive in free
space, negative inside obstacles, unknown counted as free).

Label maps stay in the robot frame of the recording. Augmented waypoints (yaw, flip) are mapped back
with ``inverse_augment`` before they are looked up, instead of rotating the maps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F

__all__ = ["BevGrid", "sample_map", "cell_value", "in_grid", "augment", "inverse_augment"]


@dataclass(frozen=True)
class BevGrid:
    """Geometry of a BEV map: lower corner, square cell size and size in cells."""

    x_min: float  # metres, lower edge of row 0
    y_min: float  # metres, lower (right-most) edge of column 0
    resolution_m: float  # cell side, metres
    rows: int  # Hx, along x (forward)
    cols: int  # Wy, along y (left)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.resolution_m) and self.resolution_m > 0):
            raise ValueError(f"resolution_m must be positive, got {self.resolution_m!r}")
        if not (math.isfinite(self.x_min) and math.isfinite(self.y_min)):
            raise ValueError(f"x_min, y_min must be finite, got {self.x_min!r}, {self.y_min!r}")
        if self.rows < 1 or self.cols < 1:
            raise ValueError(f"rows and cols must be >= 1, got {self.rows!r} x {self.cols!r}")

    @classmethod
    def from_meta(cls, meta: dict) -> BevGrid:
        """From label metadata with keys x_min, x_max, y_min, y_max, resolution_m (extents a whole number of cells)."""
        res = float(meta["resolution_m"])
        x_min, y_min = float(meta["x_min"]), float(meta["y_min"])
        rows, cols = (float(meta["x_max"]) - x_min) / res, (float(meta["y_max"]) - y_min) / res
        for name, n in (("x", rows), ("y", cols)):
            if abs(n - round(n)) > 1e-6:
                raise ValueError(f"{name} extent is not a whole number of {res} m cells: {n!r}")
        return cls(x_min, y_min, res, int(round(rows)), int(round(cols)))

    @property
    def x_max(self) -> float:
        return self.x_min + self.rows * self.resolution_m

    @property
    def y_max(self) -> float:
        return self.y_min + self.cols * self.resolution_m

    def row_edges(self, dtype: torch.dtype = torch.float32, device: torch.device | None = None) -> torch.Tensor:
        """x of the rows' edges, (Hx + 1,): row i spans [edges[i], edges[i + 1]]."""
        return self.x_min + self.resolution_m * torch.arange(self.rows + 1, dtype=dtype, device=device)

    def col_edges(self, dtype: torch.dtype = torch.float32, device: torch.device | None = None) -> torch.Tensor:
        """y of the columns' edges, (Wy + 1,)."""
        return self.y_min + self.resolution_m * torch.arange(self.cols + 1, dtype=dtype, device=device)


def _check(grid: BevGrid, maps: torch.Tensor, points_m: torch.Tensor) -> None:
    if maps.ndim != 3 or tuple(maps.shape[1:]) != (grid.rows, grid.cols):
        raise ValueError(f"maps must be (B, {grid.rows}, {grid.cols}), got {tuple(maps.shape)}")
    if points_m.ndim != 3 or points_m.shape[-1] != 2 or points_m.shape[0] != maps.shape[0]:
        raise ValueError(f"points must be (B={maps.shape[0]}, N, 2), got {tuple(points_m.shape)}")


def sample_map(grid: BevGrid, maps: torch.Tensor, points_m: torch.Tensor) -> torch.Tensor:
    """Bilinear map value at metric robot-frame points, differentiable in the points.

    maps (B, Hx, Wy) float, points_m (B, N, 2) metres (x, y) -> (B, N) in the points' dtype.
    Exact at cell centres, bilinear between them; beyond the outermost centres the edge value holds
    (``padding_mode='border'``, zero gradient there). The map is cast to the points' dtype.
    """
    _check(grid, maps, points_m)
    res = grid.resolution_m
    gx = 2.0 * (points_m[..., 0] - grid.x_min) / (grid.rows * res) - 1.0  # (B, N), rows = H axis
    gy = 2.0 * (points_m[..., 1] - grid.y_min) / (grid.cols * res) - 1.0  # (B, N), cols = W axis
    sample_grid = torch.stack([gy, gx], dim=-1)[:, :, None, :]  # (B, N, 1, 2); [..., 0] is W, [..., 1] is H
    image = maps.to(points_m.dtype)[:, None]  # (B, 1, Hx, Wy)
    out = F.grid_sample(image, sample_grid, mode="bilinear", padding_mode="border", align_corners=False)
    return out[:, 0, :, 0]  # (B, N)


def _cell_index(grid: BevGrid, points_m: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Row i and column j (B, N) int64 of the cell holding each point (may lie outside the grid)."""
    p = points_m.detach()
    i = torch.floor((p[..., 0] - grid.x_min) / grid.resolution_m).long()
    j = torch.floor((p[..., 1] - grid.y_min) / grid.resolution_m).long()
    return i, j


def in_grid(grid: BevGrid, points_m: torch.Tensor) -> torch.Tensor:
    """(B, N, 2) metres -> (B, N) bool, True where the point falls in a cell of the grid."""
    i, j = _cell_index(grid, points_m)
    return (i >= 0) & (i < grid.rows) & (j >= 0) & (j < grid.cols)


def cell_value(grid: BevGrid, maps: torch.Tensor, points_m: torch.Tensor, fill: float = -1) -> torch.Tensor:
    """Nearest-cell (containing-cell) lookup, not differentiable; for labels such as unknown / occupied.

    maps (B, Hx, Wy) any dtype, points_m (B, N, 2) metres -> (B, N) in the maps' dtype. Points outside
    the grid get ``fill`` (default -1, "unknown" in the collision-map convention).
    """
    _check(grid, maps, points_m)
    i, j = _cell_index(grid, points_m)
    inside = (i >= 0) & (i < grid.rows) & (j >= 0) & (j < grid.cols)  # (B, N)
    flat = i.clamp(0, grid.rows - 1) * grid.cols + j.clamp(0, grid.cols - 1)  # (B, N)
    values = torch.gather(maps.reshape(maps.shape[0], -1), 1, flat)  # (B, N)
    return torch.where(inside, values, torch.full_like(values, fill))


def _rotate(points: torch.Tensor, angle_rad: torch.Tensor) -> torch.Tensor:
    """R(angle) p, counter-clockwise seen from above, per batch element. (B, N, 2), (B,) -> (B, N, 2)."""
    c, s = torch.cos(angle_rad)[:, None], torch.sin(angle_rad)[:, None]  # (B, 1)
    x, y = points[..., 0], points[..., 1]
    return torch.stack([c * x - s * y, s * x + c * y], dim=-1)


def _flip(points: torch.Tensor, flip: torch.Tensor) -> torch.Tensor:
    """F p = (x, -y) where flip (B,) is True. (B, N, 2) -> (B, N, 2)."""
    sign = torch.where(flip.to(torch.bool), -1.0, 1.0).to(points.dtype)[:, None]  # (B, 1)
    return torch.stack([points[..., 0], sign * points[..., 1]], dim=-1)


def augment(points: torch.Tensor, yaw_rad: torch.Tensor, flip: torch.Tensor) -> torch.Tensor:
    """Robot frame -> augmented view: p_aug = F(R(-yaw) p).

    A canonical view yawed by +yaw (left) sees the robot-frame point rotated by -yaw about z
    (``runtime.geometry.to_yawed_view``); the horizontal image flip then mirrors y.
    points (B, N, 2), yaw_rad (B,), flip (B,) bool -> (B, N, 2). Works in metres or height-normalized.
    """
    return _flip(_rotate(points, -yaw_rad.to(points.dtype)), flip)


def inverse_augment(points: torch.Tensor, yaw_rad: torch.Tensor, flip: torch.Tensor) -> torch.Tensor:
    """Augmented view -> robot frame of the labels: p = R(yaw) F(p_aug), the inverse of ``augment``.

    points (B, N, 2), yaw_rad (B,), flip (B,) bool -> (B, N, 2). Differentiable in the points.
    """
    return _rotate(_flip(points, flip), yaw_rad.to(points.dtype))
