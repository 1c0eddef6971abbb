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

Only the traversability graph changes; a model directory with derived graphs (fused sampler, planner.onnx,
quantized graphs) is refused: refit the plain model, then optimize / fuse again.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import math
import shutil
import sys
import time
import warnings
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from canonnav.export.config import ModelConfig
from canonnav.export.network import TraversabilityHead
from canonnav.runtime import Planner
from canonnav.runtime.manifest import sha256_file
from canonnav.runtime.planner import UntrainedModelWarning

from . import losses as L
from .bev import BevGrid, sample_map
from .data import DataConfig, TrainingDataset
from .evaluate import path_length
from .objective import traversability_labels
from .trainer import label_grid

__all__ = ["RefitConfig", "HeadData", "probe_arcs", "collect", "cache_key", "fit_head", "head_metrics", "refit", "main"]

GRAPHS = ("encoder", "sor_head", "denoiser", "traversability")


@dataclass(frozen=True)
class RefitConfig:
    probes: int = 32  # random arcs per sample, besides the B candidates and the expert
    steps: int = 3000
    images_per_step: int = 32
    paths_per_image: int = 32
    lr: float = 1e-3
    holdout: float = 0.1  # share of the shards kept for the before / after check
    max_fan_deg: float = 75.0  # probe headings uniform in +-max_fan_deg
    max_turn_deg: float = 90.0  # total heading change along a probe, uniform in +-max_turn_deg
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("probes", "steps", "images_per_step", "paths_per_image"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= (0 if name == "probes" else 1)):
                raise ValueError(f"{name} must be an integer >= {0 if name == 'probes' else 1}, got {v!r}")
        if not (self.lr > 0 and math.isfinite(self.lr)):
            raise ValueError(f"lr must be > 0, got {self.lr!r}")
        if not 0.0 <= self.holdout < 1.0:
            raise ValueError(f"holdout must be in [0, 1), got {self.holdout!r}")


@dataclass
class HeadData:
    """The head's training set: per sample its f_I, and per path the waypoints, targets and image index."""

    f_image: np.ndarray  # (S, C, Hf, Wf) float16
    paths: np.ndarray  # (P, N, 2) float32, height-normalized camera-ground frame (the head's input)
    targets: np.ndarray  # (P, N) float32 q* (0, 1 or the out-of-view value)
    image: np.ndarray  # (P,) int64 sample of each path
    kind: np.ndarray  # (P,) int8: 0 candidate, 1 expert, 2 probe
    holdout: np.ndarray  # (S,) bool: sample in a held-out shard
    sdf: np.ndarray  # (P, N) float32 the label SDF at each waypoint, m (the margin the targets threshold)

    def select(self, held_out: bool) -> np.ndarray:
        """Indices (P',) of the paths whose sample is (not) held out."""
        return np.flatnonzero(self.holdout[self.image] == held_out)

    def save(self, path: Path, key: dict[str, Any]) -> None:
        """Write every array and ``key`` (what the data was collected from, :func:`cache_key`) to one .npz."""
        path.parent.mkdir(parents=True, exist_ok=True)
        tmp = path.with_name(path.name + ".part.npz")
        np.savez(tmp, key=np.array(json.dumps(key, sort_keys=True)),
                 **{f: getattr(self, f) for f in self.__dataclass_fields__})
        tmp.replace(path)

    @classmethod
    def load(cls, path: Path, key: dict[str, Any]) -> HeadData:
        """Read a :meth:`save`d file; ValueError naming the fields where its key differs from ``key``."""
        with np.load(path) as z:
            stored = json.loads(str(z["key"]))
            diff = sorted(k for k in set(stored) | set(key) if stored.get(k) != key.get(k))
            if diff:
                raise ValueError(f"--cache {path}: collected from another model, data or collection setting "
                                 f"({', '.join(f'{k}: {stored.get(k)!r} != {key.get(k)!r}' for k in diff)}); "
                                 "delete it or choose another --cache")
            return cls(**{f: z[f] for f in cls.__dataclass_fields__})


def probe_arcs(rng: np.random.Generator, n: int, count: int, length: float, max_fan_deg: float,
               max_turn_deg: float) -> np.ndarray:
    """``count`` constant-curvature arcs of n waypoints from the origin: (count, n, 2).

    Each starts along a heading uniform in +-max_fan_deg (0 = straight ahead, +x), turns by a total uniform
    in +-max_turn_deg, and has arc length ``length`` times a factor uniform in [0.5, 1.25]; the waypoints
    sit at equal arc-length steps, p_n at the end.
    """
    heading = np.radians(rng.uniform(-max_fan_deg, max_fan_deg, count))[:, None]  # (count, 1)
    turn = np.radians(rng.uniform(-max_turn_deg, max_turn_deg, count))[:, None]
    arc = length * rng.uniform(0.5, 1.25, count)[:, None]
    s = np.arange(1, n + 1)[None] / n  # (1, n) arc fraction
    # heading along the arc: heading + turn * s; integrate the unit tangent with the midpoint rule at fine steps
    fine = np.linspace(0.0, 1.0, 8 * n + 1)[None]  # (1, 8n+1)
    theta = heading + turn * (fine[:, :-1] + fine[:, 1:]) / 2  # (count, 8n)
    step = arc / (8 * n)
    xy = np.cumsum(np.stack([np.cos(theta), np.sin(theta)], -1) * step[..., None], axis=1)  # (count, 8n, 2)
    idx = (s[0] * 8 * n).round().astype(int) - 1
    return xy[:, idx].astype(np.float32)


def _labels_for(paths: torch.Tensor, item: dict[str, torch.Tensor], grid: BevGrid, cfg: ModelConfig,
                d_robot: float) -> tuple[torch.Tensor, torch.Tensor]:
    """q* (P, N) of height-normalized paths (P, N, 2) of one un-augmented dataset item, as L_trav labels them,
    and the label SDF at the waypoints (P, N), m."""
    p = paths.double()
    metric = p * item["scale"].double()  # no augmentation: the label maps' frame
    maps = {k: item[k][None].expand(len(p), -1, -1) for k in ("sdf", "coll", "valid")}
    sdf_wp = sample_map(grid, maps["sdf"], metric)
    q = traversability_labels(p, metric, sdf_wp, maps["coll"], maps["valid"], grid, cfg, d_robot)
    return q.float(), sdf_wp.float()


def cache_key(planner: Planner, data: Path, rc: RefitConfig, d_robot: float) -> dict[str, Any]:
    """What :func:`collect`'s output depends on: the graphs that make the candidates and f_I, the dataset
    index, and the collection settings (the fit settings and the head's shape are free to change)."""
    m = planner.manifest.to_dict()
    index = sha256_file(Path(data) / "dataset.json")
    # everything the candidates depend on: the three graphs, the sampler's schedule and normalization, the network
    planning = {k: v for k, v in m.items() if k not in ("name", "graphs", "provenance", "traversability", "export")}
    planning["network"] = {k: v for k, v in m["network"].items() if not k.startswith("trav_")}
    return {"graphs": {g: m["graphs"][g]["sha256"] for g in ("encoder", "sor_head", "denoiser")},
            "planning_sha256": hashlib.sha256(json.dumps(planning, sort_keys=True, default=str).encode()).hexdigest(),
            "data": str(Path(data).resolve()), "dataset_index_sha256": index, "d_robot": d_robot,
            **{k: getattr(rc, k) for k in ("probes", "holdout", "max_fan_deg", "max_turn_deg", "seed")}}


def collect(planner: Planner, data: Path, rc: RefitConfig, d_robot: float, progress: bool = True) -> HeadData:
    """Run the planner once per sample of ``data`` and label the head's training paths (module docstring)."""
    cfg = ModelConfig.from_dict(planner.manifest.network)
    ds = TrainingDataset(data, cfg, DataConfig(augment=False))
    grid = label_grid(ds)
    shards = list(ds.index.shards)
    rng = np.random.default_rng(rc.seed)
    held = set(rng.permutation(len(shards))[: int(round(rc.holdout * len(shards)))].tolist())
    if rc.holdout > 0 and not held and len(shards) > 1:
        held = {0}
    from canonnav.dataset import Shard, camera_from_sample

    feats, paths, targets, image, kind, holdout, sdfs = [], [], [], [], [], [], []
    shard_cache: dict[Path, Shard] = {}
    for s, (shard_path, i) in enumerate(tqdm(ds.items, desc="collect", unit="sample", disable=not progress)):
        shard = shard_cache.setdefault(shard_path, Shard(shard_path))
        smp = shard.sample(i)
        rec = planner.record_inputs(smp.image, camera_from_sample(smp), smp.goal, seed=s)
        (feed,) = rec["traversability"]
        item = ds[s]
        cand = feed["waypoints"].astype(np.float32)  # (B, N, 2) the sampler's candidates, the head's frame
        length = float(np.median(path_length(cand)))
        probes = probe_arcs(rng, cfg.num_waypoints, rc.probes, max(length, 1e-3), rc.max_fan_deg, rc.max_turn_deg)
        ps = np.concatenate([cand, item["waypoints"].numpy()[None], probes]).astype(np.float32)
        q, sdf = (t.numpy() for t in _labels_for(torch.from_numpy(ps), item, grid, cfg, d_robot))
        sdfs.append(sdf)
        feats.append(feed["f_image"][0].astype(np.float16))
        paths.append(ps)
        targets.append(q)
        image.append(np.full(len(ps), s))
        kind.append(np.r_[np.zeros(len(cand)), 1, np.full(len(probes), 2)].astype(np.int8))
        holdout.append(shards.index(shard_path) in held)
    return HeadData(np.stack(feats), np.concatenate(paths), np.concatenate(targets), np.concatenate(image),
                    np.concatenate(kind), np.array(holdout), np.concatenate(sdfs))


def _per_image(hd: HeadData, idx: np.ndarray, q_of, out):
    """Fill ``out`` (len(idx), N) with ``q_of(paths (P', N, 2), f_image (1, C, Hf, Wf))`` per sample of the paths
    ``idx`` (float32 numpy inputs; the head takes one image's f_I per call, as at inference)."""
    imgs = hd.image[idx]
    for s in np.unique(imgs):
        rows = np.flatnonzero(imgs == s)
        out[rows] = q_of(hd.paths[idx[rows]], hd.f_image[s: s + 1].astype(np.float32))
    return out


def _forward(head: TraversabilityHead, hd: HeadData, idx: np.ndarray) -> torch.Tensor:
    """q (len(idx), N) of the torch head on the paths ``idx``."""
    return _per_image(hd, idx, lambda p, f: head(torch.from_numpy(p), torch.from_numpy(f)),
                      torch.empty(len(idx), hd.paths.shape[1]))


def fit_head(cfg: ModelConfig, hd: HeadData, rc: RefitConfig, max_minutes: float | None = None,
             progress: bool = True) -> tuple[TraversabilityHead, dict[str, Any]]:
    """A fresh head trained with L_trav's BCE on the paths of the non-held-out samples."""
    torch.manual_seed(rc.seed)
    head = TraversabilityHead(cfg)
    opt = torch.optim.Adam(head.parameters(), lr=rc.lr)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, rc.steps)
    rng = np.random.default_rng(rc.seed + 1)
    train = hd.select(False)
    by_image: dict[int, np.ndarray] = {}
    for j in train:
        by_image.setdefault(int(hd.image[j]), []).append(j)  # type: ignore[arg-type]
    images = np.array(sorted(by_image))
    pools = {s: np.array(v) for s, v in by_image.items()}
    t0, losses, done = time.perf_counter(), [], 0
    head.train()
    for _ in tqdm(range(rc.steps), desc="fit", unit="step", disable=not progress):
        done += 1
        pick = rng.choice(images, size=min(rc.images_per_step, len(images)), replace=False)
        idx = np.concatenate([rng.choice(pools[s], size=min(rc.paths_per_image, len(pools[s])), replace=False)
                              for s in pick])
        q = _forward(head, hd, idx)
        loss = L.traversability_loss(q, torch.from_numpy(hd.targets[idx]))
        opt.zero_grad()
        loss.backward()
        opt.step()
        sched.step()
        losses.append(float(loss.detach()))
        if max_minutes is not None and time.perf_counter() - t0 > 60 * max_minutes:
            break
    head.eval()
    return head, {"steps": done, "minutes": (time.perf_counter() - t0) / 60,
                  "final_loss": float(np.mean(losses[-50:])) if losses else None}


def head_metrics(q: np.ndarray, targets: np.ndarray, kind: np.ndarray, sdf: np.ndarray | None = None,
                 d_robot: float = 0.25) -> dict[str, Any]:
    """Figures of predicted q (P, N) against q* (P, N) over labelled (0 / 1) waypoints, per path kind too.

    bce: L_trav's BCE on them; blocked_recall / clear_recall: the share of blocked (q* = 0) / clear (q* = 1)
    waypoints on the right side of 0.5; blocked_share: the share of blocked ones. With the label SDF at the
    waypoints (P, N, m), also per band of it: ``inside`` (SDF <= 0, the waypoint on an obstacle),
    ``margin`` (0 < SDF <= d_robot: on free ground, but the robot's disc touches an obstacle), ``near_clear``
    (d_robot < SDF <= 2 d_robot) and ``far_clear``.
    """
    def figures(m: np.ndarray) -> dict[str, float]:
        t, p = targets[m], np.clip(q[m], 1e-7, 1 - 1e-7)
        lab = (t == 0) | (t == 1)
        t, p = t[lab], p[lab]
        if t.size == 0:
            return {"waypoints": 0}
        out = {"waypoints": int(t.size), "blocked_share": float((t == 0).mean()),
               "bce": float(-(t * np.log(p) + (1 - t) * np.log(1 - p)).mean())}
        if (t == 0).any():
            out["blocked_recall"] = float((p[t == 0] < 0.5).mean())
        if (t == 1).any():
            out["clear_recall"] = float((p[t == 1] >= 0.5).mean())
        return out

    rows = np.ones(len(q), bool)[:, None].repeat(q.shape[1], 1)
    res = {"all": figures(rows)}
    for name, code in (("candidates", 0), ("expert", 1), ("probes", 2)):
        res[name] = figures(rows & (kind == code)[:, None])
    if sdf is not None:
        bands = {"inside": sdf <= 0, "margin": (sdf > 0) & (sdf <= d_robot),
                 "near_clear": (sdf > d_robot) & (sdf <= 2 * d_robot), "far_clear": sdf > 2 * d_robot}
        res["sdf_bands"] = {name: figures(m) for name, m in bands.items()}
    return res


def _onnx_q(planner: Planner, hd: HeadData, idx: np.ndarray) -> np.ndarray:
    """The model's own head (its traversability.onnx) on the paths ``idx``: (len(idx), N)."""
    sess = planner.sessions["traversability"]
    return _per_image(hd, idx, lambda p, f: sess.run(None, {"waypoints": p, "f_image": f})[0],
                      np.empty((len(idx), hd.paths.shape[1]), np.float32))


def write_model(src: Path, out: Path, head: TraversabilityHead, record: dict[str, Any],
                name: str | None = None) -> Path:
    """Copy the model directory ``src`` to ``out`` with ``head`` as its traversability graph, named ``name``
    (default: the source's name + ``-trav-refit``)."""
    from canonnav.export.onnx_export import export_graph, traversability_spec

    manifest = json.loads((src / "manifest.json").read_text())
    extra = sorted(set(manifest["graphs"]) - set(GRAPHS))
    if extra or manifest.get("quantization"):
        raise ValueError(f"{src}: has derived graphs ({extra or 'quantized'}); refit the plain exported model, "
                         "then run canonnav optimize / fuse on the result")
    if out.exists():
        raise FileExistsError(f"{out} exists; choose a new --out")
    shutil.copytree(src, out)
    cfg = head.cfg
    entry = manifest["graphs"]["traversability"]
    path = out / entry["file"]
    export_graph(traversability_spec(head), path)
    data = path.read_bytes()
    entry.update(sha256=hashlib.sha256(data).hexdigest(), size_bytes=len(data))
    manifest["network"].update(trav_ring=list(cfg.trav_ring), trav_ring_points=cfg.trav_ring_points,
                               trav_hidden=cfg.trav_hidden, trav_kernel=cfg.trav_kernel,
                               trav_context=cfg.trav_context)
    manifest.setdefault("provenance", {})["traversability_refit"] = {"source": manifest["name"], **record}
    manifest["name"] = name or f"{manifest['name']}-trav-refit"
    (out / "manifest.json").write_text(json.dumps(manifest, indent=2) + "\n")
    return out


def refit(model: Path, data: Path, out: Path, rc: RefitConfig, d_robot: float = 0.25,
          max_minutes: float | None = None, threads: int | None = None, progress: bool = True,
          name: str | None = None, ring: tuple[float, ...] | None = None, ring_points: int | None = None,
          hidden: int | None = None, context: int | None = None, cache: Path | None = None) -> dict[str, Any]:
    """The whole command: collect (or read ``cache``), fit, check against the model's own head on the held-out
    shards, write. ``cache``: an .npz of the collected paths, written after collecting and read instead of
    collecting when it exists and was collected from the same model graphs, data and settings."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", UntrainedModelWarning)
        planner = Planner.load(model, threads=threads)
    if out.exists():
        raise FileExistsError(f"{out} exists; choose a new --out")
    cfg = ModelConfig.from_dict(planner.manifest.network)
    head_cfg = {"trav_ring": tuple(ring) if ring is not None else cfg.trav_ring,
                "trav_ring_points": ring_points if ring_points is not None else cfg.trav_ring_points,
                "trav_hidden": hidden if hidden is not None else cfg.trav_hidden,
                "trav_context": context if context is not None else cfg.trav_context}
    cfg = replace(cfg, **head_cfg)  # ModelConfig validates the head's shape
    t0 = time.perf_counter()
    key = cache_key(planner, data, rc, d_robot)
    if cache is not None and Path(cache).exists():
        hd, collected = HeadData.load(Path(cache), key), "cache"
    else:
        hd, collected = collect(planner, data, rc, d_robot, progress=progress), "planner"
        if cache is not None:
            hd.save(Path(cache), key)
    collect_min = (time.perf_counter() - t0) / 60
    head, fit = fit_head(cfg, hd, rc, max_minutes=max_minutes, progress=progress)
    check = hd.select(True) if hd.holdout.any() else hd.select(False)
    # the same number of training samples' paths: the fit's own figures, to tell under- from over-fitting
    train_imgs = np.flatnonzero(~hd.holdout)
    count = min(len(train_imgs), max(1, len(np.unique(hd.image[check]))))
    train_check = np.flatnonzero(np.isin(hd.image, np.random.default_rng(rc.seed + 2).choice(train_imgs, count,
                                                                                         replace=False)))

    def figures(q: np.ndarray, idx: np.ndarray) -> dict[str, Any]:
        return head_metrics(q, hd.targets[idx], hd.kind[idx], hd.sdf[idx], d_robot)

    with torch.no_grad():
        q_new, q_train = _forward(head, hd, check).numpy(), _forward(head, hd, train_check).numpy()
    q_old = _onnx_q(planner, hd, check)
    record = {
        "data": str(data), "samples": int(len(hd.f_image)), "paths": int(len(hd.paths)),
        "held_out_samples": int(hd.holdout.sum()), "d_robot": d_robot,
        "config": {k: getattr(rc, k) for k in rc.__dataclass_fields__}, "collected_by": collected,
        "collect_minutes": collect_min, **fit,
        "head": {"trav_ring": list(cfg.trav_ring), "trav_ring_points": cfg.trav_ring_points,
                 "trav_hidden": cfg.trav_hidden, "trav_kernel": cfg.trav_kernel, "trav_context": cfg.trav_context},
        "check": {"on": "held-out shards" if hd.holdout.any() else "training shards (no hold-out)",
                  "before": figures(q_old, check), "after": figures(q_new, check),
                  "after_on_training_samples": figures(q_train, train_check)},
    }
    write_model(Path(model), out, head, record, name=name)
    return record


def build_parser(parser: argparse.ArgumentParser | None = None) -> argparse.ArgumentParser:
    p = parser or argparse.ArgumentParser(prog="canonnav refit-traversability", description=__doc__,
                                          formatter_class=argparse.RawDescriptionHelpFormatter)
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
