"""Figures of a traversability head against the labels, and the refit's before / after check."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch

from canonnav.export.network import TraversabilityHead
from canonnav.runtime import Planner

from .head_data import HeadData
from .head_fit import head_q
from .refit_config import RefitConfig

__all__ = ["head_metrics", "onnx_head_q", "check_heads"]


def _figures(q: np.ndarray, targets: np.ndarray, m: np.ndarray) -> dict[str, float]:
    """:func:`head_metrics`' figures over the labelled (0 / 1) waypoints of the mask ``m`` (P, N)."""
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


def head_metrics(q: np.ndarray, targets: np.ndarray, kind: np.ndarray, sdf: np.ndarray | None = None,
                 d_robot: float = 0.25) -> dict[str, Any]:
    """Figures of predicted q (P, N) against q* (P, N) over labelled (0 / 1) waypoints, per path kind too.

    bce: L_trav's BCE on them; blocked_recall / clear_recall: the share of blocked (q* = 0) / clear (q* = 1)
    waypoints on the right side of 0.5; blocked_share: the share of blocked ones. With the label SDF at the
    waypoints (P, N, m), also per band of it: ``inside`` (SDF <= 0, the waypoint on an obstacle),
    ``margin`` (0 < SDF <= d_robot: on free ground, but the robot's disc touches an obstacle), ``near_clear``
    (d_robot < SDF <= 2 d_robot) and ``far_clear``.
    """
    rows = np.ones(len(q), bool)[:, None].repeat(q.shape[1], 1)
    res = {"all": _figures(q, targets, rows)}
    for name, code in (("candidates", 0), ("expert", 1), ("probes", 2)):
        res[name] = _figures(q, targets, rows & (kind == code)[:, None])
    if sdf is not None:
        bands = {"inside": sdf <= 0, "margin": (sdf > 0) & (sdf <= d_robot),
                 "near_clear": (sdf > d_robot) & (sdf <= 2 * d_robot), "far_clear": sdf > 2 * d_robot}
        res["sdf_bands"] = {name: _figures(q, targets, m) for name, m in bands.items()}
    return res


def onnx_head_q(planner: Planner, hd: HeadData, idx: np.ndarray) -> np.ndarray:
    """The model's own head (its traversability.onnx) on the paths ``idx``: (len(idx), N)."""
    sess = planner.sessions["traversability"]
    return hd.per_image(idx, lambda p, f: sess.run(None, {"waypoints": p, "f_image": f})[0],
                        np.empty((len(idx), hd.paths.shape[1]), np.float32))


def _training_check(hd: HeadData, check: np.ndarray, seed: int) -> np.ndarray:
    """The paths of as many training samples as ``check`` covers (at least one), drawn with ``seed``."""
    train_imgs = np.flatnonzero(~hd.holdout)
    count = min(len(train_imgs), max(1, len(np.unique(hd.image[check]))))
    picked = np.random.default_rng(seed).choice(train_imgs, count, replace=False)
    return np.flatnonzero(np.isin(hd.image, picked))


def check_heads(planner: Planner, head: TraversabilityHead, hd: HeadData, rc: RefitConfig,
                d_robot: float) -> dict[str, Any]:
    """The model's own head ("before") and ``head`` ("after") on the held-out shards' paths (every path without
    a hold-out), and ``head`` on as many training samples' paths, to tell under- from over-fitting."""
    check = hd.select(True) if hd.holdout.any() else hd.select(False)
    train_check = _training_check(hd, check, rc.seed + 2)

    def figures(q: np.ndarray, idx: np.ndarray) -> dict[str, Any]:
        return head_metrics(q, hd.targets[idx], hd.kind[idx], hd.sdf[idx], d_robot)

    with torch.no_grad():
        q_new, q_train = head_q(head, hd, check).numpy(), head_q(head, hd, train_check).numpy()
    q_old = onnx_head_q(planner, hd, check)
    return {"on": "held-out shards" if hd.holdout.any() else "training shards (no hold-out)",
            "before": figures(q_old, check), "after": figures(q_new, check),
            "after_on_training_samples": figures(q_train, train_check)}
