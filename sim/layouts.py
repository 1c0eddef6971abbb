"""The two world families' random layouts and looks (used by ``worlds.make_world``).

outdoor: open ground under a sky, closed by a ring of buildings; walkways drawn on the ground; clusters of
clutter (boxes, bollards, benches, planters, bins, poles), barrier rows with one narrow gap, scattered
single objects. indoor: a corridor between two rows of rooms, doorways into every room and some between
rooms, furniture in the rooms, clutter along the corridor walls, a ceiling.
Every draw comes from the ``rng`` handed in, in a fixed order, so a seed gives one world.
"""

from __future__ import annotations

import colorsys
import math
from typing import Any

import numpy as np

__all__ = ["outdoor_layout", "indoor_layout", "GAP_RANGE_M"]

GAP_RANGE_M = (0.8, 1.3)
"""Width of the narrow passages (barrier gaps, doorways start at 0.9): a 0.25 m disc with margin passes."""

# label: (kind, (sx lo, hi), (sy lo, hi) or None for sy = sx, (height lo, hi))
OUTDOOR_PROPS = {
    "box": ("box", (0.25, 0.7), (0.25, 0.7), (0.4, 1.6)),
    "bollard": ("cylinder", (0.08, 0.15), None, (0.6, 1.1)),
    "bench": ("box", (0.7, 1.0), (0.22, 0.32), (0.42, 0.5)),
    "planter": ("cylinder", (0.35, 0.7), None, (0.4, 0.9)),
    "planter_box": ("box", (0.4, 0.9), (0.3, 0.6), (0.4, 0.8)),
    "bin": ("cylinder", (0.22, 0.3), None, (0.8, 1.0)),
    "pole": ("cylinder", (0.07, 0.2), None, (2.5, 4.0)),
}
INDOOR_PROPS = {
    "bed": ("box", (0.95, 1.05), (0.45, 0.5), (0.5, 0.65)),
    "table": ("box", (0.4, 0.8), (0.35, 0.6), (0.72, 0.78)),
    "round_table": ("cylinder", (0.35, 0.6), None, (0.72, 0.78)),
    "cabinet": ("box", (0.35, 0.6), (0.2, 0.3), (1.6, 2.0)),
    "chair": ("box", (0.2, 0.26), (0.2, 0.26), (0.8, 1.0)),
    "sofa": ("box", (0.8, 1.0), (0.38, 0.45), (0.75, 0.9)),
    "plant": ("cylinder", (0.2, 0.3), None, (0.9, 1.4)),
    "cart": ("box", (0.4, 0.55), (0.25, 0.32), (0.9, 1.1)),
    "bench": ("box", (0.6, 0.9), (0.2, 0.25), (0.42, 0.48)),
}


def _u(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(rng.uniform(lo, hi))


def _colour(rng: np.random.Generator, sat: tuple[float, float], val: tuple[float, float]) -> tuple:
    rgb = colorsys.hsv_to_rgb(_u(rng, 0, 1), _u(rng, *sat), _u(rng, *val))
    return tuple(round(c, 4) for c in rgb)


def _material(rng: np.random.Generator, name: str, repeat: tuple[float, float] = (0.5, 3.0),
              val: tuple[float, float] = (0.2, 0.85)) -> dict[str, Any]:
    builtin = str(rng.choice(["checker", "gradient", "flat"]))
    mark = str(rng.choice(["none", "none", "edge", "random"]))
    return dict(name=name, builtin=builtin, rgb1=_colour(rng, (0.0, 0.7), val), rgb2=_colour(rng, (0.0, 0.7), val),
                mark=mark, markrgb=_colour(rng, (0.0, 0.5), (0.1, 0.9)),
                random=round(_u(rng, 0.005, 0.05), 4) if mark == "random" else 0.0,
                repeat_m=round(_u(rng, *repeat), 3), specular=round(_u(rng, 0.0, 0.4), 3),
                shininess=round(_u(rng, 0.0, 0.5), 3))


def _lights(rng: np.random.Generator, indoor: bool) -> tuple[list[dict], tuple]:
    lights = []
    for _ in range(int(rng.integers(1, 3))):
        az, el = _u(rng, 0, 2 * math.pi), math.radians(_u(rng, 55, 88) if indoor else _u(rng, 25, 80))
        direction = (-math.cos(el) * math.cos(az), -math.cos(el) * math.sin(az), -math.sin(el))
        g = _u(rng, 0.35, 0.8)
        tint = np.clip(np.array([g, g, g]) + rng.uniform(-0.08, 0.08, 3), 0, 1)
        lights.append(dict(direction=tuple(round(c, 4) for c in direction),
                           diffuse=tuple(round(float(c), 4) for c in tint), specular=round(_u(rng, 0.05, 0.3), 3)))
    a = _u(rng, 0.2, 0.5)
    return lights, (round(a, 4),) * 3


def _prop(rng: np.random.Generator, table: dict, label: str, x: float, y: float, yaw: float,
          material: str) -> dict[str, Any]:
    kind, sx, sy, h = table[label]
    a = _u(rng, *sx)
    b = a if sy is None else _u(rng, *sy)
    return dict(kind=kind, x=round(x, 4), y=round(y, 4), yaw=round(yaw, 4), sx=round(a, 4), sy=round(b, 4),
                height=round(_u(rng, *h), 4), material=material, label=label)


class _Placer:
    """Keeps placed obstacles apart: a new one is rejected when its bounding circle touches another's."""

    def __init__(self, bounds: tuple[float, float, float, float], gap: float = 0.08) -> None:
        self.bounds, self.gap = bounds, gap
        self.items: list[dict[str, Any]] = []
        self.keep_out: list[tuple[float, float, float]] = []  # (x, y, radius) discs kept free

    @staticmethod
    def radius(o: dict[str, Any]) -> float:
        return math.hypot(o["sx"], o["sy"]) if o["kind"] == "box" else o["sx"]

    def fits(self, o: dict[str, Any]) -> bool:
        r = self.radius(o)
        x0, x1, y0, y1 = self.bounds
        if not (x0 + r <= o["x"] <= x1 - r and y0 + r <= o["y"] <= y1 - r):
            return False
        discs = [(p["x"], p["y"], self.radius(p) + self.gap) for p in self.items] + self.keep_out
        return all(math.hypot(o["x"] - x, o["y"] - y) >= r + rr for x, y, rr in discs)

    def add(self, o: dict[str, Any], force: bool = False) -> bool:
        if force or self.fits(o):
            self.items.append(o)
            return True
        return False


def _box(x, y, yaw, sx, sy, h, material, label) -> dict[str, Any]:
    return dict(kind="box", x=round(x, 4), y=round(y, 4), yaw=round(yaw, 4), sx=round(sx, 4), sy=round(sy, 4),
                height=round(h, 4), material=material, label=label)


# ---------------------------------------------------------------------------------------------- outdoor


def _buildings(rng: np.random.Generator, half: float, materials: list[str]) -> list[dict[str, Any]]:
    """A closed ring of building blocks just outside the square [-half, half]^2."""
    out = []
    for side in range(4):
        yaw = side * math.pi / 2
        s = -half - 3.0
        while s < half + 3.0:
            length, depth = _u(rng, 4.0, 10.0), _u(rng, 1.0, 3.0)
            length = min(length, half + 3.0 - s) + 0.5
            along, across = s + length / 2, half + depth / 2
            c, d = math.cos(yaw), math.sin(yaw)  # side 0: east wall (+x), then counter-clockwise
            x, y = across * c - along * d, across * d + along * c
            out.append(_box(x, y, yaw, depth / 2, length / 2, _u(rng, 3.0, 9.0), str(rng.choice(materials)),
                            "building"))
            s += length - 0.5
    return out


def _barrier(rng: np.random.Generator, placer: _Placer, half: float, materials: list[str]) -> None:
    """A row of props across a line with one narrow gap (a passage the robot must thread)."""
    cx, cy, yaw = _u(rng, -half + 4, half - 4), _u(rng, -half + 4, half - 4), _u(rng, 0, math.pi)
    length, gap = _u(rng, 5.0, 9.0), _u(rng, *GAP_RANGE_M)
    gap_at = _u(rng, -length / 2 + 1.0, length / 2 - 1.0 - gap)
    label = str(rng.choice(["bollard", "planter_box", "bench", "box"]))
    material = str(rng.choice(materials))
    c, s = math.cos(yaw), math.sin(yaw)
    for lo, hi in ((-length / 2, gap_at), (gap_at + gap, length / 2)):
        t = lo
        while hi - t > 0.2:
            o = _prop(rng, OUTDOOR_PROPS, label, 0.0, 0.0, yaw, material)
            if o["kind"] == "box":
                o["sx"] = round(min(o["sx"], (hi - t) / 2), 4)  # the last unit shrinks to keep the gap exact
            elif t + 2 * o["sx"] > hi:
                break
            mid = t + o["sx"]
            o.update(x=round(cx + mid * c, 4), y=round(cy + mid * s, 4))
            placer.add(o, force=True)  # barriers go first; their units touch on purpose
            t += 2 * o["sx"] + (0.3 if label == "bollard" else 0.0)  # 0.3 m between bollards blocks a robot


def outdoor_layout(rng: np.random.Generator) -> dict[str, Any]:
    half = _u(rng, 17.0, 20.0)
    bounds = (-half, half, -half, half)
    mats = [_material(rng, "ground", repeat=(0.5, 4.0))]
    mats += [_material(rng, f"walk{i}", repeat=(0.3, 2.0)) for i in range(3)]
    mats += [_material(rng, f"obj{i}", repeat=(0.2, 1.0)) for i in range(8)]
    mats += [_material(rng, f"bldg{i}", repeat=(1.0, 4.0)) for i in range(4)]
    obj = [f"obj{i}" for i in range(8)]
    patches = []
    for i in range(int(rng.integers(2, 5))):
        vertical = bool(rng.integers(0, 2))
        yaw = (math.pi / 2 if vertical else 0.0) + _u(rng, -0.3, 0.3)
        patches.append(dict(x=round(_u(rng, -half + 3, half - 3), 4), y=round(_u(rng, -half + 3, half - 3), 4),
                            yaw=round(yaw, 4), sx=round(half * 1.3, 4), sy=round(_u(rng, 0.8, 1.8), 4),
                            material=f"walk{i % 3}"))
    placer = _Placer(bounds)
    for _ in range(int(rng.integers(3, 7))):
        _barrier(rng, placer, half, obj)
    labels = list(OUTDOOR_PROPS)
    for _ in range(int(rng.integers(8, 13))):  # clutter clusters
        cx, cy, spread = _u(rng, -half + 3, half - 3), _u(rng, -half + 3, half - 3), _u(rng, 1.5, 3.0)
        for _ in range(int(rng.integers(5, 13))):
            r, a = spread * math.sqrt(_u(rng, 0, 1)), _u(rng, 0, 2 * math.pi)
            o = _prop(rng, OUTDOOR_PROPS, str(rng.choice(labels)), cx + r * math.cos(a), cy + r * math.sin(a),
                      _u(rng, 0, math.pi), str(rng.choice(obj)))
            placer.add(o)
    for _ in range(int(rng.integers(15, 36))):  # scattered singles
        o = _prop(rng, OUTDOOR_PROPS, str(rng.choice(labels)), _u(rng, -half, half), _u(rng, -half, half),
                  _u(rng, 0, math.pi), str(rng.choice(obj)))
        placer.add(o)
    lights, ambient = _lights(rng, indoor=False)
    horizon = _colour(rng, (0.0, 0.3), (0.75, 1.0))
    zenith = _colour(rng, (0.2, 0.7), (0.5, 0.95))
    return dict(bounds=bounds, obstacles=placer.items + _buildings(rng, half, [f"bldg{i}" for i in range(4)]),
                patches=patches, materials=mats, ground_material="ground", lights=lights, ambient=ambient,
                sky=(zenith, horizon), ceiling_m=None)


# ---------------------------------------------------------------------------------------------- indoor


def _wall_with_doors(s0: float, s1: float, at: float, doors: list[tuple[float, float]], t: float, h: float,
                     material: str, vertical: bool = False) -> list[dict[str, Any]]:
    """Wall segments along x over [s0, s1] at y = at (along y at x = at when vertical), cut by doors (lo, hi)."""
    out, s = [], s0
    for lo, hi in sorted(doors) + [(s1, s1)]:
        if lo - s > 0.05:
            mid, half_len = (s + lo) / 2, (lo - s) / 2
            if vertical:
                out.append(_box(at, mid, 0.0, t / 2, half_len, h, material, "wall"))
            else:
                out.append(_box(mid, at, 0.0, half_len, t / 2, h, material, "wall"))
        s = hi
    return out


def _room_furniture(rng: np.random.Generator, placer: _Placer, room: tuple[float, float, float, float],
                    materials: list[str]) -> None:
    x0, x1, y0, y1 = room
    labels = ["bed", "table", "round_table", "cabinet", "chair", "sofa", "plant"]
    for _ in range(int(rng.integers(2, 7))):
        yaw = float(rng.choice([0.0, math.pi / 2])) + _u(rng, -0.15, 0.15)
        o = _prop(rng, INDOOR_PROPS, str(rng.choice(labels)), 0.0, 0.0, yaw, str(rng.choice(materials)))
        r = _Placer.radius(o)
        if x1 - x0 > 2 * r and y1 - y0 > 2 * r:  # the whole footprint inside the room
            o.update(x=round(_u(rng, x0 + r, x1 - r), 4), y=round(_u(rng, y0 + r, y1 - r), 4))
            placer.add(o)


def _room_row(rng: np.random.Generator, placer: _Placer, bounds: tuple, side: int, y_wall: float, t: float,
              h: float, furn: list[str]) -> tuple[list[dict], list[dict]]:
    """Rooms between the corridor wall at ``y_wall`` and the outer wall on ``side`` (+1 north, -1 south):
    a doorway (or an open lounge) into each, partitions with an occasional inner door, rugs, furniture."""
    x0, x1, y0, y1 = bounds
    y_far = y1 if side > 0 else y0
    lo_y, hi_y = min(y_wall, y_far), max(y_wall, y_far)
    cuts = [x0]
    while x1 - cuts[-1] > 8.0:
        cuts.append(cuts[-1] + _u(rng, 4.0, 7.0))
    cuts.append(x1)
    walls, patches, doors = [], [], []
    for i, (a, b) in enumerate(zip(cuts[:-1], cuts[1:])):
        if rng.random() < 0.15 or b - a < 1.5:  # an open lounge (or a sliver of a room): no wall to the corridor
            doors.append((a, b))
        else:
            w = min(_u(rng, 0.9, 1.4), b - a - 0.8)  # a short last room gets a narrower door (same draws)
            lo = _u(rng, a + 0.4, b - 0.4 - w)
            doors.append((lo, lo + w))
        door_mid = (doors[-1][0] + doors[-1][1]) / 2
        placer.keep_out += [(door_mid, y_wall + side * 1.0, 1.1), (door_mid, y_wall - side * 1.0, 1.1)]
        if i > 0:  # the partition between room i-1 and room i, sometimes with a door
            inner = []
            if rng.random() < 0.35:
                w = min(_u(rng, 0.9, 1.2), hi_y - lo_y - 0.8)
                lo = _u(rng, lo_y + 0.4, hi_y - 0.4 - w)
                inner = [(lo, lo + w)]
                placer.keep_out += [(a - 1.0, lo + w / 2, 1.0), (a + 1.0, lo + w / 2, 1.0)]
            walls += _wall_with_doors(lo_y, hi_y, a, inner, t, h, "wall_b", vertical=True)
        ry0, ry1 = sorted((y_wall + side * (t / 2 + 0.1), y_far - side * 0.1))
        if rng.random() < 0.4:
            patches.append(dict(x=round((a + b) / 2, 4), y=round((ry0 + ry1) / 2, 4), yaw=0.0,
                                sx=round(_u(rng, 0.8, 1.6), 4), sy=round(_u(rng, 0.6, 1.2), 4), material="rug"))
        _room_furniture(rng, placer, (a + 0.1, b - 0.1, ry0, ry1), furn)
    walls += _wall_with_doors(x0, x1, y_wall, doors, t, h, "wall_b")
    return walls, patches


def indoor_layout(rng: np.random.Generator) -> dict[str, Any]:
    width, depth = _u(rng, 24.0, 32.0), _u(rng, 12.0, 18.0)
    bounds = (-width / 2, width / 2, -depth / 2, depth / 2)
    wc = _u(rng, 2.0, 3.0)  # corridor width
    yc = _u(rng, -depth / 2 + 4.0 + wc / 2, depth / 2 - 4.0 - wc / 2)
    t, h = _u(rng, 0.12, 0.22), _u(rng, 2.6, 3.2)
    mats = [_material(rng, "ground", repeat=(0.3, 1.2)), _material(rng, "wall", val=(0.5, 0.95)),
            _material(rng, "wall_b", val=(0.4, 0.95)), _material(rng, "rug", repeat=(0.3, 1.5))]
    mats += [_material(rng, f"furn{i}", repeat=(0.2, 1.0)) for i in range(6)]
    furn = [f"furn{i}" for i in range(6)]
    x0, x1, y0, y1 = bounds
    walls = [_box(0.0, y1 + t / 2, 0.0, width / 2 + t, t / 2, h, "wall", "wall"),
             _box(0.0, y0 - t / 2, 0.0, width / 2 + t, t / 2, h, "wall", "wall"),
             _box(x1 + t / 2, 0.0, 0.0, t / 2, depth / 2, h, "wall", "wall"),
             _box(x0 - t / 2, 0.0, 0.0, t / 2, depth / 2, h, "wall", "wall")]
    placer, patches = _Placer(bounds), []
    for side in (+1, -1):
        row_walls, row_patches = _room_row(rng, placer, bounds, side, yc + side * wc / 2, t, h, furn)
        walls, patches = walls + row_walls, patches + row_patches
    for _ in range(int(rng.integers(3, 9))):  # corridor clutter along the walls
        side = float(rng.choice([-1.0, 1.0]))
        o = _prop(rng, INDOOR_PROPS, str(rng.choice(["bench", "cart", "plant", "chair"])), _u(rng, x0, x1), 0.0,
                  0.0, str(rng.choice(furn)))
        o["y"] = round(yc + side * (wc / 2 - t / 2 - o["sy"] - 0.05), 4)
        placer.add(o)
    lights, ambient = _lights(rng, indoor=True)
    mats.append(_material(rng, "ceiling", val=(0.6, 1.0)))
    return dict(bounds=bounds, obstacles=placer.items + walls, patches=patches, materials=mats,
                ground_material="ground", lights=lights, ambient=ambient,
                sky=((0.8, 0.8, 0.8), (0.9, 0.9, 0.9)), ceiling_m=round(h, 4))
