"""``canonnav labels-picture``: draw a sample's pseudo-labels for a check by eye (as the paper's Fig. S2).

Left: the image with the non-traversable pixels of the mask tinted red. Right: the BEV collision map
(free light, occupied dark, unknown grey), cropped for display to 12 m on each side and 18 m forward, with
the expert path resampled at 0.7 m (orange), the SoR target (blue point), the robot (green) and the
outline of the crop the losses read (cyan). Forward is up, left is left. OpenCV only.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping
from pathlib import Path

import cv2
import numpy as np

from canonnav.dataset import DatasetIndex, Sample, Shard, camera_from_sample, open_dataset

from .labels import (
    Extent,
    LabelConfig,
    bev_collision_map,
    label_sample,
    labels_are_current,
    load_labels,
    resample_path,
)

__all__ = ["draw_labels", "build_parser", "run", "main"]

COLOURS = {-1: (150, 150, 150), 0: (240, 240, 240), 1: (40, 40, 40)}  # RGB of unknown, free, occupied
PATH_RGB, SOR_RGB, ROBOT_RGB, CROP_RGB = (255, 140, 0), (0, 60, 255), (0, 170, 0), (0, 190, 210)


def _overlay_mask(image: np.ndarray, mask: np.ndarray, alpha: float = 0.45) -> np.ndarray:
    """image (H, W, 3) uint8 with non-traversable pixels (mask False) blended towards red."""
    out = image.astype(np.float32)
    out[~mask] = (1 - alpha) * out[~mask] + alpha * np.array([255.0, 0.0, 0.0])
    return out.astype(np.uint8)


def _bev_panel(coll: np.ndarray, height_px: int) -> tuple[np.ndarray, float]:
    """coll (Hx, Wy) int8 -> RGB panel (height_px, ~Wy * s, 3), x up and +y left; and s, pixels per cell."""
    rgb = np.zeros((*coll.shape, 3), np.uint8)
    for value, colour in COLOURS.items():
        rgb[coll == value] = colour
    scale = height_px / coll.shape[0]
    size = (max(1, round(coll.shape[1] * scale)), height_px)
    return cv2.resize(rgb[::-1, ::-1], size, interpolation=cv2.INTER_NEAREST), scale


def _to_px(xy: np.ndarray, view: Extent, scale: float) -> np.ndarray:
    """Robot-frame points (N, 2) -> panel pixel (col, row) (N, 2) int32."""
    col = (view.y_max - xy[:, 1]) / view.resolution_m * scale
    row = (view.x_max - xy[:, 0]) / view.resolution_m * scale
    return np.round(np.stack([col, row], axis=-1)).astype(np.int32)


def draw_labels(sample: Sample, labels_row: Mapping[str, np.ndarray], config: LabelConfig | None = None,
                forward_m: float = 18.0, side_m: float = 12.0, path_step_m: float = 0.7) -> np.ndarray:
    """Fig. S2-style picture (H, W_img + W_bev, 3) uint8 RGB of one sample; ``labels_row`` needs
    ``sor_target`` (2,). The BEV map is recomputed on the display extent (it is wider than the crop)."""
    config = config or LabelConfig()
    view = Extent(0.0, forward_m, -side_m, side_m, config.resolution_m)
    height = sample.image.shape[0]
    panel, scale = _bev_panel(bev_collision_map(sample.mask, camera_from_sample(sample), view), height)
    crop_ext = config.crop_extent
    corners = np.array([[crop_ext.x_min, crop_ext.y_min], [crop_ext.x_max, crop_ext.y_max]])
    (c0, r0), (c1, r1) = _to_px(corners, view, scale)
    cv2.rectangle(panel, (int(c0), int(r0)), (int(c1), int(r1)), CROP_RGB, 1)
    poses, _ = resample_path(sample.trajectory, path_step_m)
    path = _to_px(sample.to_camera_ground(np.vstack([sample.trajectory[:1], poses])), view, scale)  # (K + 1, 2)
    if len(path) >= 2:
        cv2.polylines(panel, [path.reshape(-1, 1, 2)], False, PATH_RGB, 1, cv2.LINE_AA)
    for point in path[1:]:
        cv2.circle(panel, (int(point[0]), int(point[1])), 2, PATH_RGB, -1, cv2.LINE_AA)
    robot = _to_px(np.zeros((1, 2)), view, scale)[0]
    cv2.drawMarker(panel, (int(robot[0]), int(robot[1])), ROBOT_RGB, cv2.MARKER_TRIANGLE_UP, 10, 2)
    sor = _to_px(np.asarray(labels_row["sor_target"], np.float64).reshape(1, 2), view, scale)[0]
    cv2.circle(panel, (int(sor[0]), int(sor[1])), 5, SOR_RGB, -1, cv2.LINE_AA)
    return np.hstack([_overlay_mask(sample.image, sample.mask), panel])


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    p = parser or argparse.ArgumentParser(prog="canonnav labels-picture", description=__doc__, allow_abbrev=False)
    p.add_argument("dataset", type=Path, help="dataset root (holds dataset.json)")
    p.add_argument("--shard", required=True, help="shard name (file name or stem, e.g. ep000)")
    p.add_argument("--index", type=int, default=0, help="sample index in the shard")
    p.add_argument("--out", type=Path, required=True, help="PNG to write")
    return p


def _labels_row(index: DatasetIndex, shard_path: Path, shard: Shard, i: int) -> dict[str, np.ndarray]:
    """The stored labels of sample i when current, else computed now (with a note on stderr)."""
    path = index.label_path(shard_path)
    if labels_are_current(index, shard_path):
        return load_labels(path).row(i)
    print(f"note: no current labels at {path}; computing this sample's labels now", file=sys.stderr)
    return label_sample(shard.sample(i), shard.footprint, LabelConfig())


def run(args: argparse.Namespace) -> int:
    try:
        index = open_dataset(args.dataset)
        matches = [p for p in index.shards if args.shard in (p.name, p.stem)]
        if not matches:
            raise ValueError(f"no shard named {args.shard!r} in {args.dataset}")
        shard = Shard(matches[0])
        if not 0 <= args.index < len(shard):
            raise ValueError(f"--index {args.index} out of range: {matches[0].name} has {len(shard)} samples")
        sample = shard.sample(args.index)
        picture = draw_labels(sample, _labels_row(index, matches[0], shard, args.index))
    except (FileNotFoundError, ValueError, KeyError) as exc:
        print(f"canonnav labels-picture: error: {exc}", file=sys.stderr)
        return 2
    args.out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(args.out), cv2.cvtColor(picture, cv2.COLOR_RGB2BGR)):
        print(f"canonnav labels-picture: error: could not write {args.out}", file=sys.stderr)
        return 2
    print(args.out)
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(sys.argv[1:] if argv is None else argv))


if __name__ == "__main__":
    sys.exit(main())
