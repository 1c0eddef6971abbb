"""Headless rendering of a world from the robot camera: RGB and the traversability mask.

The mask comes from MuJoCo's segmentation render: a pixel is traversable when the geom it sees is the
ground or a ground patch (``scene.traversable_geom_names``); obstacles, the ceiling and the sky are not.
``MUJOCO_GL`` defaults to ``egl`` (set before mujoco is imported anywhere in this package).
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import dataclasses  # noqa: E402
from dataclasses import dataclass  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402

from canonnav.runtime import Camera  # noqa: E402

from .camera import (  # noqa: E402
    camera_axes,
    camera_position,
    mujoco_intrinsics,
    mujoco_quat,
    mujoco_quat_from_axes,
)
from .fisheye import FACES, face_maps  # noqa: E402
from .scene import CAMERA_NAME, build_mjcf, traversable_geom_names  # noqa: E402
from .worlds import World  # noqa: E402

__all__ = ["Frame", "WorldRenderer"]


@dataclass(frozen=True)
class Frame:
    """One rendered view: RGB (H, W, 3) uint8, traversable mask (H, W) bool, geom id per pixel (H, W)."""

    rgb: np.ndarray | None
    mask: np.ndarray | None
    geom: np.ndarray | None  # -1 where no geom (sky)


class WorldRenderer:
    """Renders one world at one image size. Use as a context manager (it owns a GL context).

    A fisheye camera renders through five cube faces (``fisheye``) on a second renderer of the face size,
    made on its first use."""

    def __init__(self, world: World, width: int, height: int) -> None:
        self.world, self.width, self.height = world, int(width), int(height)
        self.model = mujoco.MjModel.from_xml_string(build_mjcf(world, self.width, self.height))
        self.data = mujoco.MjData(self.model)
        self.camera_id = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_CAMERA, CAMERA_NAME)
        self.mocap_id = int(self.model.body_mocapid[self.model.cam_bodyid[self.camera_id]])
        names = traversable_geom_names(world)
        self.traversable_ids = np.array([mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in names])
        self._lut = np.zeros(self.model.ngeom + 1, bool)  # index geom id + 1: -1 (nothing) -> False
        self._lut[self.traversable_ids + 1] = True
        self.renderer = mujoco.Renderer(self.model, self.height, self.width)
        self._segmenting = False
        self._faces: dict[int, WorldRenderer] = {}  # face size -> renderer

    def geom_id(self, name: str) -> int:
        return int(mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_GEOM, name))

    def _place(self, pose: tuple[float, float, float], camera: Camera, axes: np.ndarray | None = None) -> None:
        if camera.image_size != (self.width, self.height):
            raise ValueError(f"camera image_size {camera.image_size!r} differs from the renderer's "
                             f"{(self.width, self.height)!r}")
        res, sensor, intrinsic = mujoco_intrinsics(camera)
        c = self.camera_id
        self.model.cam_resolution[c], self.model.cam_sensorsize[c], self.model.cam_intrinsic[c] = res, sensor, intrinsic
        self.data.mocap_pos[self.mocap_id] = camera_position(pose, camera)
        self.data.mocap_quat[self.mocap_id] = (mujoco_quat(pose[2], camera.pitch_deg, camera.roll_deg, camera.yaw_deg)
                                               if axes is None else mujoco_quat_from_axes(axes))
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_camlight(self.model, self.data)

    def _render(self, segmentation: bool) -> np.ndarray:
        if segmentation != self._segmenting:
            if segmentation:
                self.renderer.enable_segmentation_rendering()
            else:
                self.renderer.disable_segmentation_rendering()
            self._segmenting = segmentation
        self.renderer.update_scene(self.data, camera=self.camera_id)
        return self.renderer.render().copy()

    def render(self, pose: tuple[float, float, float], camera: Camera, rgb: bool = True,
               mask: bool = True) -> Frame:
        """Render from a robot at ``pose`` = (x, y, yaw) (world, m, rad) with the robot camera ``camera``."""
        if camera.fisheye:
            return self._render_fisheye(pose, camera, rgb, mask)
        self._place(pose, camera)
        image, geom = self._render_pair(rgb, mask)
        return Frame(rgb=image, mask=None if geom is None else self._lut[geom + 1], geom=geom)

    def _render_fisheye(self, pose: tuple[float, float, float], camera: Camera, rgb: bool, mask: bool) -> Frame:
        if camera.image_size != (self.width, self.height):
            raise ValueError(f"camera image_size {camera.image_size!r} differs from the renderer's "
                             f"{(self.width, self.height)!r}")
        maps = face_maps(camera)
        if maps.size not in self._faces:
            self._faces[maps.size] = WorldRenderer(self.world, maps.size, maps.size)
        face_renderer = self._faces[maps.size]
        face_cam = dataclasses.replace(maps.face_camera(camera), x_m=camera.x_m, y_m=camera.y_m)
        source = camera_axes(pose[2], camera.pitch_deg, camera.roll_deg, camera.yaw_deg)  # rows in the world
        faces = {}
        for name, r in FACES.items():
            face_renderer._place(pose, face_cam, axes=r @ source)
            faces[name] = face_renderer._render_pair(rgb, mask)
        image = maps.assemble({n: f[0] for n, f in faces.items()}, nearest=False) if rgb else None
        geom = traversable = None
        if mask:
            ids = maps.assemble({n: f[1].astype(np.float32) for n, f in faces.items()}, nearest=True, fill=-1)
            geom = ids.astype(np.int32)
            traversable = self._lut[geom + 1]
        return Frame(rgb=image, mask=traversable, geom=geom)

    def _render_pair(self, rgb: bool, mask: bool) -> tuple[np.ndarray | None, np.ndarray | None]:
        """RGB and geom ids (-1: nothing) of the camera as placed."""
        image = self._render(False) if rgb else None
        geom = None
        if mask:
            seg = self._render(True)
            geom = np.where(seg[..., 1] == int(mujoco.mjtObj.mjOBJ_GEOM), seg[..., 0], -1)
        return image, geom

    def close(self) -> None:
        for face in self._faces.values():
            face.close()
        self.renderer.close()

    def __enter__(self) -> WorldRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
