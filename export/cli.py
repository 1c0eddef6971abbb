"""``canonnav-export`` (also ``canonnav export``): build or load a CanonNav network and export a model dir."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from .config import CONFIG_NAMES, get_config

__all__ = ["main", "build_parser"]


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    p = parser or argparse.ArgumentParser(prog="canonnav-export", description=__doc__, allow_abbrev=False)
    p.add_argument("--config", choices=CONFIG_NAMES, default="tiny", help="network configuration")
    p.add_argument("--out", type=Path, required=True, help="model directory to write")
    p.add_argument("--name", default=None, help="model name in the manifest (default canonnav-<config>)")
    p.add_argument("--backbone-weights", type=Path, default=None,
                   help="official DINOv3 checkpoint: original .pth, .safetensors or a Hugging Face dir")
    p.add_argument("--checkpoint", type=Path, default=None,
                   help="trained weights: a training run dir (exports its latest EMA), a checkpoint dir, "
                        "or a CanonNav state dict (.safetensors/.pt)")
    p.add_argument("--seed", type=int, default=0, help="seed of the random initialisation")
    p.add_argument("--provenance", type=Path, default=None,
                   help="JSON file merged into the manifest's provenance (e.g. evaluation results)")
    p.add_argument("--quantize-encoder", action="store_true",
                   help="dynamic INT8 quantization of the encoder's MatMuls (about 2x faster backbone on CPU)")
    p.add_argument("--fused", action="store_true",
                   help="also write planner.onnx, the whole plan in one graph (canonnav fuse; docs/onnx-contract.md)")
    p.add_argument("--waypoint-spacing", type=float, default=None, help="metres between waypoints (default 0.33)")
    return p


def run(args: argparse.Namespace) -> int:
    from .model_dir import build_network, export_model_dir, resolve_checkpoint

    overrides = {} if args.waypoint_spacing is None else {"waypoint_spacing_m": args.waypoint_spacing}
    cfg = get_config(args.config, **overrides)
    checkpoint, provenance = None, {"seed": args.seed}
    if args.checkpoint is not None:
        checkpoint, run_cfg, provenance = resolve_checkpoint(args.checkpoint)
        cfg = run_cfg if run_cfg is not None else cfg  # a training run knows its own network config
    net = build_network(cfg, seed=args.seed, backbone_weights=args.backbone_weights, checkpoint=checkpoint)
    trained = checkpoint is not None
    provenance["backbone_weights"] = str(args.backbone_weights) if args.backbone_weights else None
    if args.provenance is not None:
        provenance.update(json.loads(args.provenance.read_text()))
    path = export_model_dir(net, args.out, name=args.name or f"canonnav-{cfg.name}", trained=trained,
                            provenance=provenance, quantize=("encoder",) if args.quantize_encoder else ())
    if args.fused:
        from .fused import fuse_model_dir

        fuse_model_dir(args.out)
    print(path)
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if argv[:1] == ["bench"]:
        from .bench import main as bench_main

        return bench_main(argv[1:])
    args = build_parser().parse_args(argv)
    try:
        return run(args)
    except (FileNotFoundError, ValueError) as exc:
        print(f"canonnav-export: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
