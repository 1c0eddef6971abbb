"""The expert: Dijkstra on the true occupancy with a clearance cost, smoothed, resampled at the waypoint spacing.

The grid covers the world's bounds (rows index x, columns y, cell (i, j) centred at
x0 + (i + 0.5) res, y0 + (j + 0.5) res). A cell is allowed when its exact distance to every obstacle
footprint exceeds the robot radius plus a margin (the grid's own discretization); inside the safety band
beyond that it costs more, so the expert keeps clear of obstacles when it can and threads narrow passages
when it must. One Dijkstra from the goal serves every start (``GoalField``); paths follow predecessors.
"""

from __future__ import annotations

import math
from collections import OrderedDict
from dataclasses import dataclass

import numpy as np
from scipy import ndimage, sparse
from scipy.sparse import csgraph

from .worlds import World

__all__ = ["ExpertConfig", "Expert", "GoalField", "resample_polyline", "polyline_length"]

NEIGHBOURS = ((1, 0), (0, 1), (1, 1), (1, -1))  # each undirected 8-neighbour edge once
SDF_CAP_M = 3.0  # the grid's obstacle distance is exact up to here (hard + safety band + sampling needs)


@dataclass(frozen=True)
class ExpertConfig:
    """Grid planner settings."""

    resolution_m: float = 0.1
    robot_radius_m: float = 0.25  # the paper's d_robot
    margin_m: float = 0.1  # hard clearance beyond the radius (covers the grid's discretization)
    safety_m: float = 0.75  # soft band beyond radius + margin (the paper's d_safe)
    clearance_weight: float = 3.0  # extra cost per metre at zero clearance inside the band
    smoothing_m: float = 0.4  # Gaussian sigma along the path, metres of arc length
    spacing_m: float = 0.33  # output resampling (the model's waypoint spacing)
    snap_m: float = 1.0  # a start or goal off the allowed cells is joined to the nearest within this

    def __post_init__(self) -> None:
        for name in ("resolution_m", "robot_radius_m", "safety_m", "spacing_m", "snap_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)!r}")
        if self.margin_m < self.resolution_m * math.sqrt(2) / 2:
            raise ValueError(f"margin_m must cover half a cell diagonal ({self.resolution_m * 0.7071:.3f} m), "
                             f"got {self.margin_m!r}")


def polyline_length(path: np.ndarray) -> float:
    return float(np.hypot(*np.diff(np.asarray(path), axis=0).T).sum()) if len(path) > 1 else 0.0


def resample_polyline(path: np.ndarray, spacing: float) -> np.ndarray:
    """Points every ``spacing`` m of arc length from the first, and the last point: (M, 2)."""
    pts = np.asarray(path, np.float64)
    seg = np.hypot(*np.diff(pts, axis=0).T)
    keep = np.concatenate([[True], seg > 1e-9])
    pts = pts[keep]
    arc = np.concatenate([[0.0], np.cumsum(seg[seg > 1e-9])])
    if arc[-1] < 1e-9:
        return pts[:1]
    s = np.arange(0.0, arc[-1], spacing)
    if arc[-1] - s[-1] > 1e-6:
        s = np.append(s, arc[-1])
    return np.stack([np.interp(s, arc, pts[:, 0]), np.interp(s, arc, pts[:, 1])], -1)


@dataclass(frozen=True)
class GoalField:
    """Dijkstra from one goal: cost-to-go and predecessor per grid node (-9999 = none)."""

    goal: np.ndarray  # (2,) world
    node: int  # the goal's (allowed) node
    cost: np.ndarray  # (nx * ny,) inf where unreachable
    pred: np.ndarray  # (nx * ny,) next node toward the goal


class Expert:
    """Shortest clearance-weighted paths in one world."""

    def __init__(self, world: World, config: ExpertConfig = ExpertConfig(), cache: int = 32) -> None:
        self.world, self.config = world, config
        x0, x1, y0, y1 = world.bounds
        res = config.resolution_m
        self.origin = np.array([x0, y0])
        self.shape = (max(1, int(round((x1 - x0) / res))), max(1, int(round((y1 - y0) / res))))
        ii, jj = np.meshgrid(np.arange(self.shape[0]), np.arange(self.shape[1]), indexing="ij")
        self.centres = self.origin + (np.stack([ii, jj], -1) + 0.5) * res  # (nx, ny, 2)
        # (nx, ny) exact to SDF_CAP_M (everything the costs and the samplers look at), capped beyond
        self.sdf = world.distance_grid(self.origin, res, self.shape, SDF_CAP_M)
        hard = config.robot_radius_m + config.margin_m
        self.allowed = self.sdf > hard
        band = np.clip((hard + config.safety_m - self.sdf) / config.safety_m, 0.0, 1.0)
        self.cell_cost = 1.0 + config.clearance_weight * band**2
        self.graph = self._graph()
        self._fields: OrderedDict[int, GoalField] = OrderedDict()
        self._cache = cache

    def _graph(self) -> sparse.csr_matrix:
        nx, ny = self.shape
        index = np.arange(nx * ny).reshape(nx, ny)
        rows, cols, weights = [], [], []
        for di, dj in NEIGHBOURS:
            a = (slice(max(0, -di), nx - max(0, di)), slice(max(0, -dj), ny - max(0, dj)))
            b = (slice(max(0, di), nx - max(0, -di)), slice(max(0, dj), ny - max(0, -dj)))
            ok = self.allowed[a] & self.allowed[b]
            step = math.hypot(di, dj) * self.config.resolution_m
            w = step * 0.5 * (self.cell_cost[a] + self.cell_cost[b])
            rows += [index[a][ok], index[b][ok]]
            cols += [index[b][ok], index[a][ok]]
            weights += [w[ok], w[ok]]
        return sparse.csr_matrix((np.concatenate(weights), (np.concatenate(rows), np.concatenate(cols))),
                                 shape=(nx * ny, nx * ny))

    # ------------------------------------------------------------------ cells

    def node_of(self, xy: np.ndarray) -> int:
        i, j = np.floor((np.asarray(xy, np.float64) - self.origin) / self.config.resolution_m).astype(int)
        i, j = int(np.clip(i, 0, self.shape[0] - 1)), int(np.clip(j, 0, self.shape[1] - 1))
        return i * self.shape[1] + j

    def centre(self, node: int) -> np.ndarray:
        return self.centres.reshape(-1, 2)[node]

    def _snap(self, xy: np.ndarray, usable: np.ndarray) -> int | None:
        """The node of ``xy`` if usable, else the nearest usable node within ``snap_m``; None if none."""
        node = self.node_of(xy)
        if usable[node]:
            return node
        flat = self.centres.reshape(-1, 2)
        near = np.flatnonzero(usable & (np.hypot(*(flat - xy).T) <= self.config.snap_m))
        if len(near) == 0:
            return None
        return int(near[np.argmin(np.hypot(*(flat[near] - xy).T))])

    # ------------------------------------------------------------------ planning

    def field(self, goal_xy: np.ndarray) -> GoalField | None:
        """The Dijkstra field toward ``goal_xy`` (cached); None when the goal has no allowed cell nearby."""
        goal = np.asarray(goal_xy, np.float64)
        node = self._snap(goal, self.allowed.ravel())
        if node is None:
            return None
        key = node
        if key in self._fields:
            self._fields.move_to_end(key)
            f = self._fields[key]
            return f if np.allclose(f.goal, goal) else GoalField(goal, f.node, f.cost, f.pred)
        cost, pred = csgraph.dijkstra(self.graph, directed=True, indices=node, return_predecessors=True)
        f = GoalField(goal=goal, node=node, cost=cost, pred=pred)
        self._fields[key] = f
        if len(self._fields) > self._cache:
            self._fields.popitem(last=False)
        return f

    def raw_path(self, start_xy: np.ndarray, field: GoalField) -> np.ndarray | None:
        """Cell-centre polyline start -> goal (M, 2), exact endpoints; None when unreachable."""
        start = np.asarray(start_xy, np.float64)
        node = self._snap(start, np.isfinite(field.cost))
        if node is None:
            return None
        nodes = [node]
        while nodes[-1] != field.node:
            nodes.append(int(field.pred[nodes[-1]]))
        flat = self.centres.reshape(-1, 2)
        return np.vstack([start, flat[nodes], field.goal])

    def smooth(self, raw: np.ndarray) -> np.ndarray:
        """Gaussian-smoothed polyline, as much as the footprint's clearance allows; endpoints kept."""
        dense = resample_polyline(raw, self.config.resolution_m / 2)
        clear_raw = self.world.distance(dense, cap_m=1.0)
        need = np.minimum(clear_raw, self.config.robot_radius_m + self.config.margin_m)
        sigma = self.config.smoothing_m / (self.config.resolution_m / 2)
        while sigma >= 1.0 and len(dense) > 3:
            out = np.stack([ndimage.gaussian_filter1d(dense[:, k], sigma, mode="nearest") for k in range(2)], -1)
            out[0], out[-1] = dense[0], dense[-1]
            if np.all(self.world.distance(out, cap_m=1.0) >= need - 1e-9):
                return out
            sigma /= 2
        return dense

    def plan(self, start_xy: np.ndarray, goal_xy: np.ndarray) -> np.ndarray | None:
        """Expert path (M, 2) in the world from ``start_xy`` to ``goal_xy``, points every ``spacing_m`` m from
        the start (the goal last); None when no path exists."""
        f = self.field(goal_xy)
        raw = None if f is None else self.raw_path(start_xy, f)
        if raw is None:
            return None
        return resample_polyline(self.smooth(raw), self.config.spacing_m)

    def free_points(self, rng: np.random.Generator, n: int, clearance_m: float = 0.0,
                    max_clearance_m: float = np.inf) -> np.ndarray:
        """``n`` random cell centres (n, 2) whose clearance beyond the hard margin lies in
        [``clearance_m``, ``max_clearance_m``]."""
        extra = self.sdf - (self.config.robot_radius_m + self.config.margin_m)
        ok = np.flatnonzero(((extra > clearance_m) & (extra <= max_clearance_m)).ravel())
        if len(ok) == 0:
            raise ValueError("the world has no free cell")
        return self.centres.reshape(-1, 2)[rng.choice(ok, size=n)]
