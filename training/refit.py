"""``canonnav refit-traversability``: retrain an exported model's traversability head on the paths it must judge.

Why. L_trav (Sec. 3.3) trains the head on the denoised estimates of the expert's own trajectories, which
almost never enter an obstacle, so the head sees few blocked waypoints, and none of the paths the sampler
proposes when the goal lies behind an obstacle. Measured in the closed-loop benchmark: a robot pressed
against a low box got q 0.95-0.97 on the waypoints inside it, while the same model's candidates scored
with the true traversability (``canonnav sim eval --planner canonnav-true-q``) reached 90-98 % of the
subgoals it failed.

What. The head reads the encoder's f_I through a stop-gradient (Sec. 3.3: L_trav updates the head only),
so it can be refit on the exported, frozen encoder without changing anything else the model computes.
For every dataset sample this runs the deployed planner (onnxruntime) once and keeps the head's inputs,
f_I and the sampler's B candidates, plus the expert's waypoints and ``--probes`` random arcs fanned over
the view (length drawn around the candidates', heading and curvature uniform), all labelled exactly as
L_trav labels (``losses.traversability_targets``: the pseudo-label SDF > d_robot, 0.5 where unknown or out
of view). A fresh head (the model's architecture) is trained on them with L_trav's BCE, checked on the
held-out shards against the model's own head, exported, and written into a copy of the model directory
with the manifest's graph hash and a ``provenance.traversability_refit`` record.

Only the traversability graph changes; a model directory with derived graphs (fused sampler, quantized graphs) is
refused: refit the plain model, then optimize again. A planner.onnx (the default ships one) is left out of the
refit model, which holds the new head: run canonnav fuse on it.
"""

# The command's entry point (``canonnav refit-traversability`` loads this module): its help text above, the parser
# and run below. The work lives in one module per stage, re-exported here:
#   refit_config (RefitConfig), probes (probe arcs, labels, collect), head_data (HeadData and its cache),
#   head_fit (the training loop), head_eval (figures, the before / after check), refit_model_dir (the output
#   directory and its manifest), refit_head (the whole run).

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from .head_data import HeadData, cache_key
from .head_eval import check_heads, head_metrics, onnx_head_q
from .head_fit import fit_head, head_q
from .probes import collect, probe_arcs
from .refit_config import RefitConfig
from .refit_head import refit
from .refit_model_dir import write_model

__all__ = ["RefitConfig", "HeadData", "probe_arcs", "collect", "cache_key", "fit_head", "head_q", "head_metrics",
           "onnx_head_q", "check_heads", "write_model", "refit", "build_parser", "run", "main"]


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    p = parser or argparse.ArgumentParser(prog="canonnav refit-traversability", description=__doc__,
                                          formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False)
    d = RefitConfig()
    p.add_argument("--model", type=Path, required=True, help="exported model directory (not optimized / fused)")
    p.add_argument("--data", type=Path, required=True, help="labelled canonnav-dataset (the model's training data)")
    p.add_argument("--out", type=Path, required=True, help="new model directory (must not exist)")
    p.add_argument("--name", default=None, help="the new model's name (default: the source's + -trav-refit)")
    p.add_argument("--probes", type=int, default=d.probes, help=f"random arcs per sample (default {d.probes})")
    p.add_argument("--steps", type=int, default=d.steps, help=f"optimizer steps (default {d.steps})")
    p.add_argument("--lr", type=float, default=d.lr, help=f"Adam learning rate, cosine decay (default {d.lr:g})")
    p.add_argument("--holdout", type=float, default=d.holdout,
                   help=f"share of shards held out for the before / after check (default {d.holdout:g})")
    p.add_argument("--ring", type=float, nargs="*", default=None, metavar="R",
                   help="radii of rings of extra feature samples around each waypoint, in the model's trajectory "
                        "units (height-normalized; metres for a no-canonicalization model); default: the model's")
    p.add_argument("--ring-points", type=int, default=None, help="samples per ring (default: the model's, 6)")
    p.add_argument("--hidden", type=int, default=None, help="the head's hidden width (default: the model's)")
    p.add_argument("--context", type=int, default=None,
                   help="residual 3x3 convolutions over f_I inside the head (default: the model's, 0)")
    p.add_argument("--cache", type=Path, default=None, metavar="NPZ",
                   help="collected paths: written after collecting, read instead of collecting when it exists "
                        "(and was collected from the same model, data and collection settings)")
    p.add_argument("--d-robot", type=float, default=0.25, help="robot radius of the labels, m (default 0.25)")
    p.add_argument("--max-minutes", type=float, default=None, help="stop fitting after this many minutes")
    p.add_argument("--seed", type=int, default=d.seed)
    p.add_argument("--threads", type=int, default=None, help="onnxruntime intra-op threads")
    p.add_argument("--no-progress", action="store_true")
    return p


def run(args: argparse.Namespace) -> int:
    try:
        if not (args.d_robot > 0):
            raise ValueError(f"--d-robot must be > 0, got {args.d_robot!r}")
        rc = RefitConfig(probes=args.probes, steps=args.steps, lr=args.lr, holdout=args.holdout, seed=args.seed)
        record = refit(args.model, args.data, args.out, rc, d_robot=args.d_robot, max_minutes=args.max_minutes,
                       threads=args.threads, progress=not args.no_progress, name=args.name,
                       ring=tuple(args.ring) if args.ring is not None else None, ring_points=args.ring_points,
                       hidden=args.hidden, context=args.context, cache=args.cache)
    except (FileNotFoundError, FileExistsError, ValueError) as exc:
        print(f"canonnav refit-traversability: error: {exc}", file=sys.stderr)
        return 2
    print(json.dumps(record, indent=2))
    return 0


def main(argv: list[str] | None = None) -> int:
    return run(build_parser().parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
