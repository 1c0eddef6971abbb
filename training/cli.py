"""``canonnav train --data DIR --config tiny|paper --out RUN``; then ``canonnav export --checkpoint RUN``.

Multi-GPU / multi-machine: ``torchrun --nproc_per_node K -m canonnav.training.cli --data ... --out ...``.
"""

from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path

from canonnav.export.config import CONFIG_NAMES, get_config

__all__ = ["ABLATIONS", "build_parser", "run", "main"]

# The components of the paper's Table 2 (C, S, P) that ``--ablate`` switches off, and what each removes.
ABLATIONS = {
    "canonicalization": "C: resize images instead of the Eq. 3 warp, metric goals and trajectories",
    "safety": "S: drop L_coll and L_trav",
    "progress": "P: drop L_pred, L_neg and L_cons (local-progress supervision)",
}


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    p = parser or argparse.ArgumentParser(prog="canonnav train", description=__doc__, allow_abbrev=False)
    p.add_argument("--data", type=Path, required=True, help="canonnav-dataset root (labels computed)")
    p.add_argument("--out", type=Path, required=True, help="run directory (resumes if it has checkpoints)")
    p.add_argument("--config", choices=CONFIG_NAMES, default="tiny")
    p.add_argument("--epochs", type=int, default=70)
    p.add_argument("--batch-size", type=int, default=256, help="total over all processes")
    p.add_argument("--max-steps", type=int, default=None)
    p.add_argument("--max-minutes", type=float, default=None, help="wall-clock budget; checkpoints when reached")
    p.add_argument("--lr", type=float, default=5e-3, help="learning rate of everything but LoRA")
    p.add_argument("--lr-lora", type=float, default=1e-4)
    p.add_argument("--workers", type=int, default=0, help="DataLoader worker processes")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--checkpoint-every", type=int, default=0, help="steps (0: every epoch)")
    p.add_argument("--log-every", type=int, default=10)
    p.add_argument("--waypoint-spacing", type=float, default=None, help="metres (default 0.33)")
    p.add_argument("--waypoint-spacing-per-height", type=float, default=None, metavar="K",
                   help="space the targets' waypoints K camera heights apart instead (e.g. 0.55: 0.33 m at a 0.6 m "
                        "camera), so the demonstrations are height-invariant in Eq. 4's units")
    p.add_argument("--min-camera-height", type=float, default=None,
                   help="lowest camera height the diffusion range covers (sets the trajectory scale; default 0.4 m); "
                        "a dataset with lower cameras is refused unless --allow-low-cameras")
    p.add_argument("--allow-low-cameras", action="store_true",
                   help="train although some cameras sit below --min-camera-height (their far waypoints are clipped; "
                        "the counts are logged and kept in RUN/config.json)")
    p.add_argument("--trajectory-representation", choices=("increments", "positions"), default="increments",
                   help="what the diffusion space holds per waypoint: its step from the previous one (default; "
                        "clean candidates) or the waypoint itself (models before 0.3)")
    p.add_argument("--fixed-diffusion-scale", action="store_true",
                   help="keep the config's fixed normalization instead of fitting center/scale to the data")
    p.add_argument("--diffusion-draws", type=int, default=1, metavar="R",
                   help="(k, noise) draws per image for the denoiser terms (default 1; 8 trains the denoiser "
                        "~8x faster per step on CPU, where the encoder dominates the step time)")
    g = p.add_argument_group("backbone")
    g.add_argument("--backbone", choices=("lora", "scratch"), default="lora",
                   help="lora: DINOv3 frozen + LoRA (pretrained with --backbone-weights); scratch: train it all")
    g.add_argument("--backbone-weights", type=Path, default=None, help="official DINOv3 checkpoint (local)")
    a = p.add_argument_group("ablations (paper Table 2) and embodiment")
    a.add_argument("--ablate", nargs="+", choices=tuple(ABLATIONS), default=[], metavar="PART",
                   help="switch off Table 2 components: " + "; ".join(f"{k} ({v})" for k, v in ABLATIONS.items()))
    a.add_argument("--no-augment", action="store_true", help="no yaw / flip / crop augmentation")
    a.add_argument("--crop-top", type=float, default=0.0, metavar="P",
                   help="view-coverage augmentation: with probability P a sample's image loses top rows (the same "
                        "lens on a smaller sensor), its top edge drawn between --crop-top-min-deg and its own "
                        "(default 0: off)")
    a.add_argument("--crop-top-min-deg", type=float, default=0.0, metavar="DEG",
                   help="lowest top edge the crop draws, degrees above the horizon (default 0)")
    a.add_argument("--d-robot", type=float, default=0.25, help="robot radius for L_trav targets (m)")
    a.add_argument("--d-safe", type=float, default=0.75, help="safety margin of L_coll (m)")
    return p


def run(args: argparse.Namespace) -> int:
    from .data import DataConfig  # torch from here on; the parser above needs none
    from .losses import EmbodimentParams
    from .objective import ObjectiveConfig
    from .trainer import TrainConfig, train

    ablate = set(args.ablate)
    overrides: dict = {"canonicalize": "canonicalization" not in ablate}
    if args.waypoint_spacing is not None:
        overrides["waypoint_spacing_m"] = args.waypoint_spacing
    if args.waypoint_spacing_per_height is not None:
        overrides["waypoint_spacing_per_height"] = args.waypoint_spacing_per_height
    overrides["trajectory_representation"] = args.trajectory_representation
    if args.min_camera_height is not None:
        overrides["min_camera_height_m"] = args.min_camera_height
    cfg = get_config(args.config, **overrides)
    objective = ObjectiveConfig(embodiment=EmbodimentParams(d_robot=args.d_robot, d_safe=args.d_safe),
                                safety="safety" not in ablate, progress="progress" not in ablate,
                                diffusion_draws=args.diffusion_draws)
    tc = TrainConfig(
        epochs=args.epochs, batch_size=args.batch_size, lr=args.lr, lr_lora=args.lr_lora,
        backbone=args.backbone, backbone_weights=str(args.backbone_weights) if args.backbone_weights else None,
        num_workers=args.workers, seed=args.seed, max_steps=args.max_steps, max_minutes=args.max_minutes,
        log_every=args.log_every, allow_low_cameras=args.allow_low_cameras,
        fit_normalization=not args.fixed_diffusion_scale,
        checkpoint_every=args.checkpoint_every, objective=objective,
        data=DataConfig(augment=not args.no_augment, crop_top_probability=args.crop_top,
                        crop_top_min_deg=args.crop_top_min_deg),
    )
    last = train(args.data, args.out, cfg, tc)
    print(last)
    return 0


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    args = build_parser().parse_args(argv)
    try:
        return run(args)
    except (FileNotFoundError, ValueError) as exc:
        print(f"canonnav train: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
