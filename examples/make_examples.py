"""Synthesize the example images and their camera files from KNOWN cameras (numpy + OpenCV only).

    python examples/make_examples.py [--out examples]

Each scene is a flat textured ground (a paved path through grass) seen by a pitched pinhole at
height h, rendered through the exact ground-plane homography H = K [r1 r2 t] (robot frame x forward,
y left, z up; the camera at (0, 0, h)), a sky with a treeline above the horizon, and box obstacles
whose corners are projected with ``cv2.projectPoints`` from the same pose. Rendering is 2x
supersampled. A scene with a distortion vector is rendered as an ideal pinhole on a padded canvas
and then distorted with OpenCV's polynomial model, so its ``dist`` is exactly what made the image.
Output is deterministic (fixed seeds).
"""

from __future__ import annotations

import argparse
import json
import math
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

SUPERSAMPLE = 2
TREELINE_M = 35.0  # ground farther than this is hidden behind the trees
FOG_M = 60.0  # distance scale of the haze
HAZE = np.array([0.80, 0.85, 0.88], np.float32)
SHADOW_RGB = np.array([0.02, 0.03, 0.06], np.float32)  # near black with a hint of the sky's blue
SUN = np.array([0.45, 0.55, 0.70]) / np.linalg.norm([0.45, 0.55, 0.70])  # robot frame, toward the sun


@dataclass(frozen=True)
class Box:
    """An obstacle on the ground: centre (x, y) m, yaw deg, size (length x, width y, height z) m, RGB."""

    x: float
    y: float
    yaw_deg: float
    size: tuple[float, float, float]
    rgb: tuple[int, int, int]


@dataclass(frozen=True)
class Scene:
    name: str
    width: int
    height: int
    hfov_deg: float
    pitch_deg: float
    height_m: float
    dist: tuple[float, ...] | None
    goal: tuple[float, float]
    boxes: tuple[Box, ...]
    path_wave: tuple[float, float, float]  # centreline y_c(x) = a sin(x / l) + b: (a, l, b)
    seed: int
    description: str

    def K(self) -> np.ndarray:
        """(3, 3) pinhole intrinsics: square pixels, hfov edge to edge, centre at ((W-1)/2, (H-1)/2)."""
        f = 0.5 * self.width / math.tan(math.radians(self.hfov_deg) / 2.0)
        cx, cy = (self.width - 1) / 2.0, (self.height - 1) / 2.0
        return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])


def camera_pose(pitch_deg: float, height_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Robot -> camera: P_cam = R P_robot + t. Camera X right, Y down, Z forward, tilted down by pitch."""
    p = math.radians(pitch_deg)
    level = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])  # x fwd -> Z, y left -> -X
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, math.cos(p), -math.sin(p)], [0.0, math.sin(p), math.cos(p)]])
    rot = tilt @ level
    return rot, -rot @ np.array([0.0, 0.0, height_m])


def ground_homography(K: np.ndarray, rot: np.ndarray, t: np.ndarray) -> np.ndarray:
    """H = K [r1 r2 t]: ground point (x, y, 1) on z = 0 -> homogeneous pixel, (3, 3)."""
    return K @ np.column_stack([rot[:, 0], rot[:, 1], t])


def pixel_grid(width: int, height: int) -> np.ndarray:
    """Homogeneous pixel centres (3, H*W)."""
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    return np.stack([u.ravel(), v.ravel(), np.ones(u.size)])


def value_noise(x: np.ndarray, y: np.ndarray, spacing: float, seed: int) -> np.ndarray:
    """Smooth noise in [0, 1] at metric (or pixel) coordinates: a wrapping random grid sampled bilinearly."""
    grid = cv2.GaussianBlur(np.random.default_rng(seed).random((256, 256), dtype=np.float32), (0, 0), 0.8)
    grid = (grid - grid.min()) / (grid.max() - grid.min())
    mx, my = (x / spacing).astype(np.float32), (y / spacing).astype(np.float32)
    return cv2.remap(grid, np.mod(mx, 256.0), np.mod(my, 256.0), cv2.INTER_CUBIC, borderMode=cv2.BORDER_WRAP)


def fbm(x: np.ndarray, y: np.ndarray, spacings: tuple[float, ...], seed: int) -> np.ndarray:
    """Sum of value-noise octaves (coarse to fine, halving weights), in about [0, 1]."""
    weights = 0.5 ** np.arange(len(spacings))
    octaves = enumerate(zip(spacings, weights, strict=True))
    total = sum(w * value_noise(x, y, s, seed + i) for i, (s, w) in octaves)
    return total / weights.sum()


def ground_rgb(x: np.ndarray, y: np.ndarray, scene: Scene) -> np.ndarray:
    """Ground albedo at metric points (x, y), float32 RGB (..., 3): paving on the path, grass off it."""
    s = scene.seed
    fade = np.exp(-x / 9.0)  # fine detail fades with distance (it would only alias)
    a, wavelength, b = scene.path_wave
    y_c = a * np.sin(x / wavelength) + b
    half_width = 1.1 + 0.15 * (fbm(x, y, (1.5, 0.4), s) - 0.5)
    edge = np.clip((half_width - np.abs(y - y_c)) / (0.04 + 0.01 * x) + 0.5, 0.0, 1.0)[..., None]
    patches = fbm(x, y, (3.0, 1.0, 0.3), s + 10)[..., None]
    blades = (value_noise(x, y, 0.012, s + 20) - 0.5)[..., None] * fade[..., None]
    grass = np.array([0.22, 0.38, 0.12]) * (1 - patches) + np.array([0.42, 0.48, 0.20]) * patches
    grass = grass * (1.0 + 0.6 * blades)
    lx, ly = np.mod(x, 0.45) / 0.45, np.mod(y - y_c + 0.2 * np.floor(x / 0.45), 0.3) / 0.3
    joint = np.minimum(np.minimum(lx, 1 - lx) * 0.45, np.minimum(ly, 1 - ly) * 0.3) < 0.008
    row = np.floor(x / 0.45)
    stone = np.mod(np.sin(row * 12.9898 + np.floor((y - y_c + 0.2 * row) / 0.3) * 78.233) * 43758.5453, 1.0)
    stain = fbm(x, y, (2.0, 0.5, 0.05), s + 30)[..., None]
    paving = np.array([0.60, 0.57, 0.53]) * (0.7 + 0.4 * stain) * (0.88 + 0.24 * stone[..., None])
    paving = paving * (1.0 - 0.35 * (joint * fade)[..., None])
    return (edge * paving + (1 - edge) * grass).astype(np.float32)


def sky_rgb(dirs: np.ndarray, scene: Scene) -> np.ndarray:
    """Sky and a hazy treeline at TREELINE_M for robot-frame unit rays dirs (..., 3); float32 RGB (..., 3)."""
    elev = np.arcsin(np.clip(dirs[..., 2], -1.0, 1.0))
    azim = np.arctan2(dirs[..., 1], dirs[..., 0])
    k = np.clip(elev / 0.7, 0.0, 1.0)[..., None]
    sky = np.array([0.84, 0.88, 0.92]) * (1 - k) + np.array([0.42, 0.58, 0.82]) * k
    crest = 0.035 + 0.05 * fbm(azim, np.zeros_like(azim), (0.25, 0.06), scene.seed + 40)
    leaves = fbm(azim * 40.0, elev * 40.0, (0.5, 0.15), scene.seed + 50)[..., None]
    fog = 1.0 - math.exp(-TREELINE_M / FOG_M)
    trees = np.array([0.16, 0.26, 0.15]) * (0.6 + 0.8 * leaves) * (1 - fog) + HAZE * fog
    return np.where((elev < crest)[..., None], trees, sky).astype(np.float32)


def box_corners(box: Box) -> np.ndarray:
    """(8, 3) robot-frame corners: bottom four (counter-clockwise from above), then the top four."""
    c, s = math.cos(math.radians(box.yaw_deg)), math.sin(math.radians(box.yaw_deg))
    lx, ly, lz = (v / 2.0 for v in box.size)
    local = np.array([[lx, ly], [-lx, ly], [-lx, -ly], [lx, -ly]])
    xy = local @ np.array([[c, s], [-s, c]]) + np.array([box.x, box.y])
    return np.concatenate([np.c_[xy, np.zeros(4)], np.c_[xy, np.full(4, 2 * lz)]])


# Corner indices of the bottom, top and four side faces.
FACES = ((0, 1, 2, 3), (4, 5, 6, 7), (0, 3, 7, 4), (1, 0, 4, 5), (2, 1, 5, 6), (3, 2, 6, 7))


def project(points: np.ndarray, K: np.ndarray, rot: np.ndarray, t: np.ndarray) -> np.ndarray:
    """cv2.projectPoints of robot-frame points (M, 3) -> pixels (M, 2); all must be in front."""
    assert np.all((points @ rot.T + t)[:, 2] > 0.05), "a box corner is behind the camera"
    rvec, _ = cv2.Rodrigues(rot)
    uv, _ = cv2.projectPoints(points.reshape(-1, 1, 3), rvec, t.reshape(3, 1), K, None)
    return uv.reshape(-1, 2)


def _fill(image: np.ndarray, polygon: np.ndarray, rgb: np.ndarray, alpha: float = 1.0) -> None:
    """Alpha-fill a convex polygon (M, 2) pixels into a float image (H, W, 3) in place."""
    mask = np.zeros(image.shape[:2], np.uint8)
    cv2.fillConvexPoly(mask, np.round(polygon * 16).astype(np.int32), 255, cv2.LINE_AA, shift=4)
    w = (mask.astype(np.float32) / 255.0 * alpha)[..., None]
    image *= 1 - w
    image += w * rgb


def draw_boxes(image: np.ndarray, boxes: tuple[Box, ...], K: np.ndarray, rot: np.ndarray, t: np.ndarray,
               height_m: float, texture: np.ndarray) -> None:
    """Shadows, then boxes far to near: faces seen by the camera, Lambert-shaded, times texture (H, W, 1)."""
    eye = np.array([0.0, 0.0, height_m])
    for box in boxes:
        corners = box_corners(box)
        cast = corners[4:] - corners[4:, 2:3] / SUN[2] * SUN  # top corners along the sun onto z = 0
        hull = cv2.convexHull(project(np.concatenate([corners[:4], cast]), K, rot, t).astype(np.float32))
        _fill(image, hull.reshape(-1, 2), SHADOW_RGB, alpha=0.45)
    for box in sorted(boxes, key=lambda b: -math.hypot(b.x, b.y)):
        corners = box_corners(box)
        centre = corners.mean(axis=0)
        uv = project(corners, K, rot, t)
        for face in FACES:
            quad = corners[list(face)]
            normal = quad.mean(axis=0) - centre
            normal /= np.linalg.norm(normal)
            if np.dot(normal, eye - quad.mean(axis=0)) <= 0:
                continue
            shade = 0.45 + 0.55 * max(0.0, float(np.dot(normal, SUN)))
            _fill(image, uv[list(face)], np.asarray(box.rgb, np.float32) / 255.0 * shade * texture)


def render_pinhole(scene: Scene, K: np.ndarray, width: int, height: int) -> np.ndarray:
    """Ideal pinhole render (height, width, 3) float32 in [0, 1] for intrinsics K (any canvas)."""
    rot, t = camera_pose(scene.pitch_deg, scene.height_m)
    pix = pixel_grid(width, height)
    g = np.linalg.inv(ground_homography(K, rot, t)) @ pix  # (3, H*W); g[2] = 1 / Z_cam > 0 on the ground
    on_ground = g[2] > 1e-9
    w = np.where(on_ground, g[2], 1.0)
    xg, yg = (g[0] / w).reshape(height, width), (g[1] / w).reshape(height, width)
    ground_mask = on_ground.reshape(height, width)
    xg, yg = np.where(ground_mask, xg, 1e3), np.where(ground_mask, yg, 0.0)
    dirs = (rot.T @ (np.linalg.inv(K) @ pix)).T.reshape(height, width, 3)
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    distance = np.hypot(xg, yg)
    fog = (1.0 - np.exp(-distance / FOG_M))[..., None]
    near = (ground_mask & (distance < TREELINE_M))[..., None]  # trees hide the rest
    ground = ground_rgb(xg, yg, scene) * (1 - fog) + HAZE * fog
    image = np.where(near, ground, sky_rgb(dirs, scene)).astype(np.float32)
    u, v = pix[0].reshape(height, width), pix[1].reshape(height, width)
    texture = fbm(u, v, (40.0, 8.0, 2.0), scene.seed + 60)
    draw_boxes(image, scene.boxes, K, rot, t, scene.height_m, 0.9 + 0.2 * texture[..., None])
    return image


def render(scene: Scene) -> np.ndarray:
    """Final image (H, W, 3) uint8 RGB: supersampled render, optional distortion, lens and sensor effects."""
    pad = 0 if scene.dist is None else scene.width // 4
    K = scene.K().copy()
    K[:2, 2] += pad
    s = SUPERSAMPLE
    K_ss = np.diag([s, s, 1.0]) @ K
    K_ss[:2, 2] += (s - 1) / 2.0  # pixel centres: u_ss = s u + (s - 1) / 2
    big = render_pinhole(scene, K_ss, s * (scene.width + 2 * pad), s * (scene.height + 2 * pad))
    image = cv2.resize(big, (scene.width + 2 * pad, scene.height + 2 * pad), interpolation=cv2.INTER_AREA)
    if scene.dist is not None:  # distorted pixel -> ideal pixel of the padded pinhole canvas
        pts = pixel_grid(scene.width, scene.height)[:2].T.reshape(-1, 1, 2)
        ideal = cv2.undistortPoints(pts, scene.K(), np.asarray(scene.dist), P=scene.K()).reshape(-1, 2) + pad
        maps = ideal.astype(np.float32).reshape(scene.height, scene.width, 2)
        image = cv2.remap(image, maps[..., 0], maps[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REFLECT)
    image = cv2.GaussianBlur(image, (0, 0), 0.5)
    pix = pixel_grid(scene.width, scene.height)
    r2 = (((pix[0] - scene.width / 2) ** 2 + (pix[1] - scene.height / 2) ** 2) / (scene.width / 2) ** 2)
    image = image * (1.0 - 0.12 * r2.reshape(scene.height, scene.width, 1)).astype(np.float32)
    noise = np.random.default_rng(scene.seed).normal(0.0, 0.006, image.shape).astype(np.float32)
    return np.clip(np.round((image + noise) * 255.0), 0, 255).astype(np.uint8)


SCENES = (
    Scene(name="outdoor_path", width=640, height=480, hfov_deg=80.0, pitch_deg=12.0, height_m=0.6, dist=None,
          goal=(8.0, 0.5), path_wave=(0.8, 5.0, 0.0), seed=1,
          boxes=(Box(4.2, 0.2, 15.0, (0.7, 1.1, 0.55), (150, 150, 145)),  # concrete block on the path
                 Box(2.6, 1.7, -20.0, (0.5, 0.6, 0.45), (170, 125, 80)),  # cardboard box
                 Box(6.5, -1.9, 0.0, (0.55, 0.55, 1.0), (40, 90, 60))),  # green bin
          description="Synthetic paved path through grass with a concrete block on the path ahead; "
                      "640x480 pinhole, hfov 80 deg, pitched 12 deg down, camera 0.6 m above the ground."),
    Scene(name="low_wide_distorted", width=640, height=480, hfov_deg=90.0, pitch_deg=0.0, height_m=0.45,
          dist=(-0.12, 0.02, 0.0, 0.0, 0.0), goal=(6.0, -1.0), path_wave=(1.0, 4.0, -0.3), seed=2,
          boxes=(Box(3.0, -0.5, 30.0, (0.6, 0.6, 0.6), (160, 60, 50)),  # red crate
                 Box(2.0, 1.4, 0.0, (0.4, 0.9, 0.4), (120, 120, 125))),  # low wall
          description="Synthetic paved path with a crate ahead; 640x480, hfov 90 deg (of the undistorted "
                      "pinhole), level camera 0.45 m above the ground, barrel distortion "
                      "dist = (k1, k2, p1, p2, k3)."),
)


def camera_json(scene: Scene) -> dict:
    """The camera file the CLI reads with ``--camera`` (plus the goal, image size and a description)."""
    K = scene.K()
    return {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2], "pitch_deg": scene.pitch_deg,
            "height_m": scene.height_m, "dist": None if scene.dist is None else list(scene.dist),
            "image_size": [scene.width, scene.height], "goal": list(scene.goal),
            "description": scene.description}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False)
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent, help="output directory")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    for scene in SCENES:
        image = render(scene)
        png = args.out / f"{scene.name}.png"
        bgr = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
        if not cv2.imwrite(str(png), bgr, [cv2.IMWRITE_PNG_COMPRESSION, 9]):
            raise OSError(f"could not write {png}")
        (args.out / f"{scene.name}.json").write_text(json.dumps(camera_json(scene), indent=2) + "\n")
        print(f"{png} ({png.stat().st_size // 1024} KiB)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
