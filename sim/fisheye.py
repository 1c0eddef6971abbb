"""Fisheye images in the simulator: five 90-degree pinhole faces of a cube around the camera, resampled through
OpenCV's fisheye model.

MuJoCo renders pinholes only. For a fisheye ``Camera`` (``camera_model == "fisheye"``) each output pixel's ray in
the camera frame is found by inverting theta_d (bisection below the fold), the ray picks the cube face
it points into (front, left, right, up, down: the camera's front hemisphere, all a fisheye model of OpenCV's
can see), and the face is sampled there (``cv2.remap``; nearest for the mask and geom ids). Pixels whose
distorted radius lies beyond the lens's fold (``runtime.fisheye.fold_angle``) see nothing: black RGB,
not traversable, geom -1. Faces are ``2 f`` pixels square (capped), so their focal length matches the
fisheye's at the image centre.
"""

from __future__ import annotations

import functools
import math

import cv2
import numpy as np

from canonnav.runtime import Camera
from canonnav.runtime.fisheye import lens_limit, theta_distorted, theta_from_distorted

__all__ = ["FACES", "MAX_FACE_PX", "FaceMaps", "face_maps", "face_size"]

FACES = {  # rows: the face camera's OpenCV axes (X right, Y down, Z forward) in the source camera's frame
    "front": np.eye(3),
    "right": np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]),
    "left": np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]]),
    "up": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),
    "down": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
}
MAX_FACE_PX = 1024
"""Largest cube face rendered (pixels per side)."""


def face_size(camera: Camera) -> int:
    """Pixels per side of a 90-degree face whose focal length (size / 2) matches the fisheye's, even, capped."""
    return min(MAX_FACE_PX, 2 * math.ceil(max(camera.fx, camera.fy)))


class FaceMaps:
    """For one fisheye camera: per face, the (H, W) float32 maps into the face image (-1 off the face), and the
    (H, W) bool of pixels the lens sees."""

    def __init__(self, camera: Camera) -> None:
        if not camera.fisheye or camera.image_size is None:
            raise ValueError(f"FaceMaps needs a fisheye camera with image_size, got {camera!r}")
        width, height = camera.image_size
        self.size = face_size(camera)
        u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
        k = camera.dist_array()
        radius = np.hypot((u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy)  # theta_d of each pixel
        self.seen = radius < theta_distorted(np.array(lens_limit(k)), k)  # theta_d grows up to the limit
        theta = theta_from_distorted(np.where(self.seen, radius, 0.0), k)  # (H, W) angle off the axis
        xd, yd = (u - camera.cx) / camera.fx, (v - camera.cy) / camera.fy
        scale = np.where(radius > 0, np.sin(theta) / np.where(radius > 0, radius, 1.0), 0.0)
        rays = np.stack([xd * scale, yd * scale, np.cos(theta)], -1)  # unit rays
        depth = np.stack([rays @ r[2] for r in FACES.values()])  # (5, H, W) z in each face
        owner = np.argmax(depth, axis=0)
        f, c = self.size / 2.0, (self.size - 1) / 2.0  # a 90-degree face (Camera.from_hfov): edges at +-45 deg
        self.maps: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        for i, (name, r) in enumerate(FACES.items()):
            p = rays @ r.T
            mine = (owner == i) & self.seen
            safe = np.where(mine, p[..., 2], 1.0)
            mx = np.where(mine, f * p[..., 0] / safe + c, -1.0).astype(np.float32)
            my = np.where(mine, f * p[..., 1] / safe + c, -1.0).astype(np.float32)
            self.maps[name] = (mx, my)

    def face_camera(self, camera: Camera) -> Camera:
        """The 90-degree pinhole of a face (pitch and height as the camera's; the renderer sets its axes)."""
        return Camera.from_hfov(self.size, self.size, 90.0, camera.pitch_deg, camera.height_m)

    def assemble(self, faces: dict[str, np.ndarray], nearest: bool, fill: int = 0) -> np.ndarray:
        """Face images (size, size[, C]) -> the fisheye image (H, W[, C]); ``fill`` where the lens sees nothing."""
        out = None
        for name, (mx, my) in self.maps.items():
            img = faces[name]
            # a face's own pixels only: a ray on a face's edge lands within half a pixel of its border,
            # which is replicated (a constant border would draw the cube's seams)
            part = cv2.remap(img, np.clip(mx, 0, self.size - 1), np.clip(my, 0, self.size - 1),
                             cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            mine = mx >= 0
            if out is None:
                out = np.full(part.shape, fill, dtype=part.dtype)
            out[mine] = part[mine]
        return out


@functools.lru_cache(maxsize=8)
def face_maps(camera: Camera) -> FaceMaps:
    """Cached :class:`FaceMaps` of a fisheye camera."""
    return FaceMaps(camera)
