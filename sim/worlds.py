"""Procedural worlds: two seeded families (outdoor, indoor) described in 2D plus heights and looks.

World frame: x east, y north, z up, metres; the ground is the plane z = 0. Every obstacle stands on the
ground and is a vertical prism (an oriented box or a cylinder), so its 2D footprint decides collisions and
the true occupancy exactly. Ground patches (walkways, rugs) are drawn on the ground and are traversable.
A world is pure data: ``make_world(family, seed)`` gives the same world for the same seed, and
``scene.build_mjcf`` turns it into a MuJoCo model.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from .layouts import indoor_layout, outdoor_layout

__all__ = ["FAMILIES", "Obstacle", "Patch", "Material", "Light", "World", "make_world"]

FAMILIES = ("outdoor", "indoor")


@dataclass(frozen=True)
class Material:
    """A MuJoCo builtin texture and its material; colours are RGB in [0, 1]."""

    name: str
    builtin: str  # "checker" | "gradient" | "flat"
    rgb1: tuple[float, float, float]
    rgb2: tuple[float, float, float]
    mark: str = "none"  # "none" | "edge" | "cross" | "random"
    markrgb: tuple[float, float, float] = (0.0, 0.0, 0.0)
    random: float = 0.0  # fraction of random-mark pixels
    repeat_m: float = 1.0  # texture tile size on the ground, metres (texuniform)
    specular: float = 0.1
    shininess: float = 0.1


@dataclass(frozen=True)
class Obstacle:
    """A vertical prism standing on the ground: ``box`` (half sizes sx, sy, rotated by yaw) or ``cylinder``
    (radius sx = sy)."""

    kind: str  # "box" | "cylinder"
    x: float
    y: float
    yaw: float  # radians, counter-clockwise from +x
    sx: float  # box half size along its local x, or cylinder radius
    sy: float  # box half size along its local y (= sx for a cylinder)
    height: float  # full height, metres
    material: str  # Material.name
    label: str = "box"  # bench, bollard, wall, bed, ... (for people reading a world, not for the physics)
    rgba: tuple[float, float, float, float] = (1.0, 1.0, 1.0, 1.0)  # tint multiplied with the texture

    def __post_init__(self) -> None:
        if self.kind not in ("box", "cylinder"):
            raise ValueError(f"obstacle kind must be 'box' or 'cylinder', got {self.kind!r}")
        if not (self.sx > 0 and self.sy > 0 and self.height > 0):
            raise ValueError(f"obstacle sizes must be > 0, got sx={self.sx!r} sy={self.sy!r} h={self.height!r}")

    @property
    def bounding_radius(self) -> float:
        return math.hypot(self.sx, self.sy) if self.kind == "box" else self.sx


@dataclass(frozen=True)
class Patch:
    """A traversable rectangle drawn on the ground (walkway, plaza, rug): centre, yaw, half sizes."""

    x: float
    y: float
    yaw: float
    sx: float
    sy: float
    material: str


@dataclass(frozen=True)
class Light:
    """A directional light."""

    direction: tuple[float, float, float]
    diffuse: tuple[float, float, float]
    specular: float = 0.1


@dataclass(frozen=True)
class World:
    """One world: bounds, obstacles, ground patches and its looks. Frozen and comparable."""

    family: str
    seed: int
    bounds: tuple[float, float, float, float]  # x_min, x_max, y_min, y_max of the navigable area
    obstacles: tuple[Obstacle, ...]
    patches: tuple[Patch, ...] = ()
    materials: tuple[Material, ...] = ()
    ground_material: str = "ground"
    lights: tuple[Light, ...] = (Light((0.3, 0.2, -1.0), (0.7, 0.7, 0.7)),)
    ambient: tuple[float, float, float] = (0.35, 0.35, 0.35)
    sky: tuple[tuple[float, float, float], tuple[float, float, float]] = ((0.55, 0.7, 0.9), (0.9, 0.93, 1.0))
    ceiling_m: float | None = None  # indoor: a ceiling at this height
    markers: tuple[tuple[float, float, float], ...] = field(default=())  # (x, y, radius) ground discs, tests

    def __post_init__(self) -> None:
        if self.family not in FAMILIES:
            raise ValueError(f"family must be one of {FAMILIES}, got {self.family!r}")
        x0, x1, y0, y1 = self.bounds
        if not (x1 > x0 and y1 > y0):
            raise ValueError(f"bounds must be (x_min < x_max, y_min < y_max), got {self.bounds!r}")
        names = {m.name for m in self.materials}
        used = {o.material for o in self.obstacles} | {p.material for p in self.patches} | {self.ground_material}
        missing = sorted(used - names) if self.materials else []  # no materials: scene.py's defaults
        if missing:
            raise ValueError(f"world uses undefined materials {missing}")

    # ------------------------------------------------------------------ 2D geometry

    def obstacle_arrays(self) -> dict[str, np.ndarray]:
        """Obstacle parameters as arrays (K,): x, y, cos, sin, sx, sy, is_box (bool), bounding radius r."""
        obs = self.obstacles
        return {
            "x": np.array([o.x for o in obs], np.float64), "y": np.array([o.y for o in obs], np.float64),
            "cos": np.array([math.cos(o.yaw) for o in obs]), "sin": np.array([math.sin(o.yaw) for o in obs]),
            "sx": np.array([o.sx for o in obs]), "sy": np.array([o.sy for o in obs]),
            "is_box": np.array([o.kind == "box" for o in obs], bool),
            "r": np.array([o.bounding_radius for o in obs], np.float64),
        }

    def distance(self, points: np.ndarray, cap_m: float | None = None) -> np.ndarray:
        """Signed distance (m) from ground points (..., 2) to the nearest obstacle footprint (< 0 inside).

        +inf where there are no obstacles. With ``cap_m`` the result is min(distance, cap_m), and
        obstacles farther than that from the points' bounding box are skipped (much faster).
        """
        pts = np.asarray(points, np.float64)
        flat = pts.reshape(-1, 2)
        a = self._arrays()
        keep = np.arange(len(self.obstacles))
        best = np.full(len(flat), np.inf if cap_m is None else float(cap_m))
        if cap_m is not None and len(flat) and len(keep):
            lo, hi = flat.min(0) - cap_m - a["r"][:, None], flat.max(0) + cap_m + a["r"][:, None]
            keep = np.flatnonzero((a["x"] >= lo[:, 0]) & (a["x"] <= hi[:, 0]) & (a["y"] >= lo[:, 1])
                                  & (a["y"] <= hi[:, 1]))
        chunk = max(1, (1 << 18) // max(1, len(flat)))  # obstacles per pass: bounded (P, k) temporaries
        for k in range(0, len(keep), chunk):
            s = keep[k:k + chunk]
            dx = flat[:, :1] - a["x"][None, s]  # (P, k)
            dy = flat[:, 1:] - a["y"][None, s]
            lx = np.abs(a["cos"][s] * dx + a["sin"][s] * dy) - a["sx"][s]  # box: local |q| - half size
            ly = np.abs(-a["sin"][s] * dx + a["cos"][s] * dy) - a["sy"][s]
            box = np.hypot(np.maximum(lx, 0.0), np.maximum(ly, 0.0)) + np.minimum(np.maximum(lx, ly), 0.0)
            disc = np.hypot(dx, dy) - a["sx"][s]
            best = np.minimum(best, np.where(a["is_box"][s], box, disc).min(axis=1))
        return best.reshape(pts.shape[:-1])

    def _arrays(self) -> dict[str, np.ndarray]:
        cached = self.__dict__.get("_obstacle_arrays")
        if cached is None:
            cached = self.obstacle_arrays()
            object.__setattr__(self, "_obstacle_arrays", cached)  # frozen: a private cache, not a field
        return cached

    def distance_grid(self, origin: np.ndarray, resolution_m: float, shape: tuple[int, int],
                      cap_m: float) -> np.ndarray:
        """``distance`` at the centres of a grid (rows x, columns y; cell (i, j) centred at
        origin + (i + 0.5, j + 0.5) res), exact up to ``cap_m`` and ``cap_m`` beyond: (nx, ny).

        Each obstacle only touches the cells within ``cap_m`` of its bounding circle, which makes a
        big world's grid ~20x cheaper than ``distance`` on every cell."""
        out = np.full(shape, float(cap_m))
        for o in self.obstacles:
            reach = o.bounding_radius + cap_m
            lo = np.floor((np.array([o.x, o.y]) - reach - origin) / resolution_m).astype(int)
            hi = np.ceil((np.array([o.x, o.y]) + reach - origin) / resolution_m).astype(int)
            (i0, j0), (i1, j1) = np.maximum(lo, 0), np.minimum(hi, shape)
            if i0 >= i1 or j0 >= j1:
                continue
            ii, jj = np.meshgrid(np.arange(i0, i1), np.arange(j0, j1), indexing="ij")
            pts = origin + (np.stack([ii, jj], -1) + 0.5) * resolution_m
            d = World(self.family, self.seed, self.bounds, (o,)).distance(pts)
            out[i0:i1, j0:j1] = np.minimum(out[i0:i1, j0:j1], d)
        return out

    def collides(self, points: np.ndarray, radius_m: float) -> np.ndarray:
        """True where a disc of ``radius_m`` centred at the points (..., 2) overlaps an obstacle."""
        return self.distance(points) < radius_m

    def inside(self, points: np.ndarray, margin_m: float = 0.0) -> np.ndarray:
        """True where the points (..., 2) lie within the bounds shrunk by ``margin_m``."""
        pts = np.asarray(points, np.float64)
        x0, x1, y0, y1 = self.bounds
        return ((pts[..., 0] >= x0 + margin_m) & (pts[..., 0] <= x1 - margin_m)
                & (pts[..., 1] >= y0 + margin_m) & (pts[..., 1] <= y1 - margin_m))

    def to_json(self) -> dict[str, Any]:
        """Plain JSON-ready description (used to compare worlds and to record provenance)."""
        return asdict(self)


def make_world(family: str, seed: int) -> World:
    """The world of ``family`` ('outdoor' | 'indoor') for ``seed``; identical for identical arguments."""
    if family not in FAMILIES:
        raise ValueError(f"family must be one of {FAMILIES}, got {family!r}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), FAMILIES.index(family)]))
    lay = outdoor_layout(rng) if family == "outdoor" else indoor_layout(rng)
    tup = _tuples
    return World(
        family=family, seed=int(seed), bounds=tup(lay["bounds"]),
        obstacles=tuple(Obstacle(**tup(o)) for o in lay["obstacles"]),
        patches=tuple(Patch(**o) for o in lay["patches"]),
        materials=tuple(Material(**tup(m)) for m in lay["materials"]), ground_material=lay["ground_material"],
        lights=tuple(Light(**tup(light)) for light in lay["lights"]), ambient=tup(lay["ambient"]),
        sky=tup(lay["sky"]), ceiling_m=lay["ceiling_m"])


def _tuples(value: Any) -> Any:
    """Lists (and lists inside dicts) -> tuples, floats as Python floats: hashable, comparable world data."""
    if isinstance(value, dict):
        return {k: _tuples(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return tuple(_tuples(v) for v in value)
    if isinstance(value, np.floating):
        return float(value)
    return value
