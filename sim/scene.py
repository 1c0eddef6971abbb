"""MJCF for a :class:`~canonnav.sim.worlds.World`: textures, materials, ground, patches, obstacles, lights.

Geom names carry the segmentation classes: ``ground`` and ``patch<i>`` are traversable, ``obs<k>``
(obstacle k of ``world.obstacles``), ``ceiling`` and ``marker<i>`` are not. The robot camera ``robot``
rides a mocap body, so placing it needs no physics. Rendering is tuned for software GL: no shadows, no
multisampling (x3 faster here), near plane at 5 cm.
"""

from __future__ import annotations

from xml.sax.saxutils import quoteattr

from .worlds import Material, World

__all__ = ["CAMERA_NAME", "DEFAULT_MATERIALS", "build_mjcf", "traversable_geom_names"]

CAMERA_NAME = "robot"
GROUND_MARGIN_M = 20.0
PATCH_STEP_M = 0.002  # patch i's top sits (i + 1) * this above the ground: no z-fighting, < 3 cm overall
DEFAULT_MATERIALS = (
    Material("ground", "checker", (0.45, 0.45, 0.42), (0.55, 0.55, 0.52), repeat_m=1.0),
    Material("obstacle", "flat", (0.7, 0.35, 0.25), (0.7, 0.35, 0.25)),
)


def _f(values) -> str:
    return " ".join(f"{float(v):.6g}" for v in values)


def _assets(world: World, materials: tuple[Material, ...]) -> list[str]:
    (zenith, horizon) = world.sky
    out = [f'<texture name="sky" type="skybox" builtin="gradient" rgb1="{_f(zenith)}" rgb2="{_f(horizon)}" '
           'width="64" height="64"/>']
    for m in materials:
        mark = f' mark="{m.mark}" markrgb="{_f(m.markrgb)}"' if m.mark != "none" else ""
        if m.mark == "random":
            mark += f' random="{m.random:.4g}"'
        rep = 1.0 / m.repeat_m
        for kind, suffix in (("2d", ""), ("cube", "_box")):
            out.append(f'<texture name="tex_{m.name}{suffix}" type="{kind}" builtin="{m.builtin}" '
                       f'rgb1="{_f(m.rgb1)}" rgb2="{_f(m.rgb2)}" width="128" height="128"{mark}/>')
            out.append(f'<material name="{m.name}{suffix}" texture="tex_{m.name}{suffix}" texuniform="true" '
                       f'texrepeat="{rep:.4g} {rep:.4g}" specular="{m.specular:.3g}" '
                       f'shininess="{m.shininess:.3g}" reflectance="0"/>')
    return out


def _bodies(world: World, materials: tuple[Material, ...]) -> list[str]:
    x0, x1, y0, y1 = world.bounds
    cx, cy = (x0 + x1) / 2, (y0 + y1) / 2
    hx, hy = (x1 - x0) / 2 + GROUND_MARGIN_M, (y1 - y0) / 2 + GROUND_MARGIN_M
    names = {m.name for m in materials}
    ground = world.ground_material if world.ground_material in names else "ground"
    out = [f'<light directional="true" castshadow="false" dir="{_f(li.direction)}" diffuse="{_f(li.diffuse)}" '
           f'specular="{_f([li.specular] * 3)}"/>' for li in world.lights]
    out.append(f'<geom name="ground" type="plane" size="{_f((hx, hy, 2.0))}" pos="{_f((cx, cy, 0))}" '
               f'material="{ground}"/>')
    for i, p in enumerate(world.patches):
        z = (i + 1) * PATCH_STEP_M / 2  # half height = centre height: the box spans 0 .. (i + 1) step
        out.append(f'<geom name="patch{i}" type="box" size="{_f((p.sx, p.sy, z))}" pos="{_f((p.x, p.y, z))}" '
                   f'euler="0 0 {p.yaw:.6g}" material="{p.material if p.material in names else ground}"/>')
    for k, o in enumerate(world.obstacles):
        mat = f"{o.material}_box" if o.material in names else "obstacle_box"
        size = (o.sx, o.sy, o.height / 2) if o.kind == "box" else (o.sx, o.height / 2)
        out.append(f'<geom name="obs{k}" type="{o.kind}" size="{_f(size)}" pos="{_f((o.x, o.y, o.height / 2))}" '
                   f'euler="0 0 {o.yaw:.6g}" material="{mat}"/>')
    for i, (mx, my, mr) in enumerate(world.markers):
        out.append(f'<geom name="marker{i}" type="cylinder" size="{_f((mr, 0.0005))}" pos="{_f((mx, my, 0.0005))}" '
                   'rgba="1 0 0 1"/>')
    if world.ceiling_m is not None:
        c = "ceiling" if "ceiling" in names else "obstacle"
        out.append(f'<geom name="ceiling" type="box" size="{_f((hx, hy, 0.05))}" '
                   f'pos="{_f((cx, cy, world.ceiling_m + 0.05))}" material="{c}"/>')
    # The sensor fields are placeholders; render.py sets them for each camera before rendering.
    out.append(f'<body name="camera_mount" mocap="true" pos="0 0 1"><camera name="{CAMERA_NAME}" '
               'resolution="320 240" sensorsize="0.0032 0.0024" focal="0.002 0.002"/></body>')
    return out


def build_mjcf(world: World, width: int = 640, height: int = 480) -> str:
    """The MJCF text of ``world``; ``width`` x ``height`` is the largest image it will be rendered at."""
    materials = world.materials or DEFAULT_MATERIALS
    amb = _f(world.ambient)
    lines = [
        f"<mujoco model={quoteattr(f'canonnav-{world.family}-{world.seed}')}>",
        '<compiler angle="radian"/>',
        '<statistic extent="10" center="0 0 0"/>',
        f'<visual><global offwidth="{int(width)}" offheight="{int(height)}"/>'
        '<quality shadowsize="0" offsamples="0"/><map znear="0.005" zfar="10"/>'
        f'<headlight ambient="{amb}" diffuse="0.05 0.05 0.05" specular="0 0 0"/></visual>',
        '<default><geom contype="0" conaffinity="0"/></default>',
        "<asset>", *_assets(world, materials), "</asset>",
        "<worldbody>", *_bodies(world, materials), "</worldbody>",
        "</mujoco>",
    ]
    return "\n".join(lines) + "\n"


def traversable_geom_names(world: World) -> list[str]:
    """Names of the geoms the robot may drive on: the ground plane and every patch."""
    return ["ground"] + [f"patch{i}" for i in range(len(world.patches))]
