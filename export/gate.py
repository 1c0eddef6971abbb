"""The accuracy gate of a fast mode, version 2: judged by what it plans, not by per-sample identity.

A DDPM sampler with posterior noise preserves the *distribution* of trajectories, not each sample: a coherent
eps error of a few per cent moves a path end by centimetres, and the argmax over 30 candidates flips
near-ties. So the fast mode and the fp32 reference plan the same scenes under the same injected noise, for
``seeds`` noise draws per scene, and the gate asks (tier 1, open loop):

- **Set distance, against a new seed's.** The distance between the fast and the fp32 candidate sets (the
  matched-index mean ADE, and the symmetric Chamfer distance with ADE between trajectories), each divided by
  the same distance between two fp32 sets drawn with different noise: the mode must move the candidates far
  less than a new seed does (ratio <= ``max_set_ratio``, 0.2).
- **Non-inferiority to fp32, paired.** Per scene (averaged over its seeds): the min-ADE of the candidates to
  the expert's waypoints, the selected path's ADE to them (scenes with an expert), and the fraction of the
  selected path's waypoints the traversability head judges untraversable (q < 0.5). The 95 % interval of the
  mean fast - fp32 difference (a bootstrap over scenes, ``scipy.stats.bootstrap``) must lie below
  ``ade_margin_m`` (2 cm) and ``untraversable_margin`` (2 pp).
- **The same candidate where the choice is clear.** The same-candidate rate is reported over every plan, and
  required (>= ``min_same_candidate``, 95 %) only where fp32's top-two score gap exceeds ``tie_margin`` (0.02
  of the score, whose components lie in [-inf, 1] and whose weights sum to about 1): below that the two
  candidates are a near-tie by the model's own measure and either is a correct choice.

A sampler with fewer steps (DDIM, ``Planner(scheduler="ddim")``) is fed the same x_T and the first of the same
step noises, but its noise path is not fp32's (DDPM adds fresh noise at each of its ten steps), so no sample of
it can stay at a fifth of a seed's distance from its fp32 twin, however good the sampler: for such a mode
(``noise_paired`` false) the gate asks instead that its candidate set be no further from fp32's than another
fp32 draw is (Chamfer ratio <= ``max_resampled_ratio``, 1.1); the matched ratio and the same-candidate rate
(its candidate i is not fp32's candidate i) are reported only, and the expert and untraversable tests carry the
judgement.

Tier 2 (closed loop, for a mode to ship) is the benchmark's paired subgoal bootstrap (``canonnav.sim.stats``).
Random weights hide quantization error (a random ViT is near identity), so an untrained model's figures are
recorded, not enforced.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from canonnav.dataset import Shard, camera_from_sample, open_dataset, resample_waypoints
from canonnav.runtime import Camera, InputError, Plan, Planner
from canonnav.runtime.camera_file import load_camera_file
from canonnav.runtime.imagefile import read_frame

__all__ = ["GateThresholds", "Scene", "compare_planners", "example_scenes", "examples_dir", "format_gate",
           "gate_scenes", "paired_interval", "passes", "scene_row", "set_distances", "summarize"]

log = logging.getLogger(__name__)


def examples_dir() -> Path | None:
    """The repository's ``examples/``: beside the package (an editable install) or under the working directory
    (a wheel run from a clone); None when neither has one (a wheel elsewhere: the gate then needs ``--gate``)."""
    for root in (Path(__file__).resolve().parents[1], Path.cwd()):
        if (root / "examples" / "outdoor_path.json").is_file():
            return root / "examples"
    return None


@dataclass(frozen=True)
class Scene:
    """One planning input: image (H, W, 3) uint8 RGB, its camera, a goal (m, robot frame) and, where recorded,
    the expert's trajectory (M, 2) metres in the robot frame (None for the examples)."""

    name: str
    image: np.ndarray
    camera: Camera
    goal: tuple[float, float]
    trajectory: np.ndarray | None = None


@dataclass(frozen=True)
class GateThresholds:
    """Tier 1 of gate v2 (see the module docstring). seeds: noise draws per scene; max_set_ratio: fast-vs-fp32
    set distance over fp32's seed-to-seed one; max_resampled_ratio: the Chamfer one for a sampler whose noise path
    differs from fp32's (DDIM); ade_margin_m, untraversable_margin: non-inferiority margins of
    the paired interval (metres, fraction); tie_margin: fp32 top-two score gap above which the same candidate is
    required; min_same_candidate: that rate; confidence: of the bootstrap interval."""

    seeds: int = 4
    max_set_ratio: float = 0.2
    max_resampled_ratio: float = 1.1
    ade_margin_m: float = 0.02
    untraversable_margin: float = 0.02
    tie_margin: float = 0.02
    min_same_candidate: float = 0.95
    confidence: float = 0.95
    bootstrap_resamples: int = 4000


def example_scenes() -> list[Scene]:
    """The shipped examples (``examples/*.png`` with their ``.json`` camera and goal; every field of the
    camera file, lens model and mount included)."""
    out: list[Scene] = []
    folder = examples_dir()
    if folder is None:
        log.warning("no examples/ beside the package or under %s: the gate plans the --gate frames only", Path.cwd())
        return out
    for cam_path in sorted(folder.glob("*.json")):
        image_path = cam_path.with_suffix(".png")
        if not image_path.is_file():
            continue
        image = read_frame(image_path)
        camera, goal = load_camera_file(cam_path, frame_size=(image.shape[1], image.shape[0]))
        if goal is None:
            raise InputError("goal", f"{cam_path}: an example needs a goal")
        out.append(Scene(image_path.stem, image, camera, goal))
    return out


def gate_scenes(data: str | Path | None, limit: int | None = None, examples: bool = True) -> list[Scene]:
    """The examples (unless ``examples=False``) plus every sample of the canonnav dataset ``data`` with its
    recorded goal and expert trajectory, up to ``limit`` scenes."""
    scenes = example_scenes() if examples else []
    if data is not None:
        for shard_path in open_dataset(data).shards:
            shard = Shard(shard_path)
            for i in range(len(shard)):
                s = shard.sample(i)
                scenes.append(Scene(f"{shard_path.stem}/{i}", s.image, camera_from_sample(s),
                                    (float(s.goal[0]), float(s.goal[1])), np.asarray(s.trajectory, np.float64)))
    return scenes[:limit] if limit is not None else scenes


def _ade(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Mean waypoint distance of every trajectory of a (A, N, 2) to every one of b (B, N, 2): (A, B) metres."""
    return np.linalg.norm(a[:, None] - b[None], axis=-1).mean(axis=-1)


def set_distances(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """Two candidate sets (B, N, 2) -> (matched-index mean ADE, symmetric Chamfer distance), metres.

    Matched: mean over i of ADE(a_i, b_i) (the same noise index). Chamfer: the mean of the two directed means
    of each trajectory's ADE to its nearest in the other set."""
    d = _ade(np.asarray(a, np.float64), np.asarray(b, np.float64))
    return float(np.mean(np.diag(d))), float(0.5 * (d.min(axis=1).mean() + d.min(axis=0).mean()))


def _top_two_gap(scores: np.ndarray) -> float:
    top = np.sort(np.asarray(scores, np.float64))[::-1]
    return float(top[0] - top[1]) if len(top) > 1 else float("inf")


def scene_row(reference: Plan, fast: Plan, other_seed: Plan, expert: np.ndarray | None) -> dict[str, float]:
    """The figures of one (scene, seed): the fast and fp32 plans under the same noise, and fp32 under another
    noise draw; ``expert`` (N, 2) the expert's waypoints or None."""
    matched, chamfer = set_distances(fast.candidates, reference.candidates)
    seed_matched, seed_chamfer = set_distances(other_seed.candidates, reference.candidates)
    row = {"matched": matched, "chamfer": chamfer, "seed_matched": seed_matched, "seed_chamfer": seed_chamfer,
           "same": float(fast.selected == reference.selected), "gap": _top_two_gap(reference.scores)}
    for key, plan in (("fp32", reference), ("fast", fast)):
        row[f"untraversable_{key}"] = float(np.mean(plan.traversability[plan.selected] < 0.5))
        if expert is not None:
            row[f"min_ade_{key}"] = float(_ade(plan.candidates, expert[None])[:, 0].min())
            row[f"selected_ade_{key}"] = float(_ade(plan.path[None], expert[None])[0, 0])
    return row


def paired_interval(fast: np.ndarray, fp32: np.ndarray, confidence: float = 0.95, resamples: int = 4000,
                    seed: int = 0) -> tuple[float, float, float]:
    """Mean of fast - fp32 (per-scene values, (S,) each) and its bootstrap interval (``scipy.stats.bootstrap``,
    percentile): (mean, low, high). Identical values give a zero-width interval."""
    from scipy.stats import bootstrap

    diff = np.asarray(fast, np.float64) - np.asarray(fp32, np.float64)
    mean = float(diff.mean())
    if len(diff) < 2 or np.ptp(diff) == 0.0:
        return mean, mean, mean
    ci = bootstrap((diff,), np.mean, confidence_level=confidence, n_resamples=resamples, method="percentile",
                   random_state=np.random.default_rng(seed)).confidence_interval
    return mean, float(ci.low), float(ci.high)


def summarize(rows: list[dict[str, Any]], thresholds: GateThresholds = GateThresholds(),
              noise_paired: bool = True) -> dict[str, Any]:
    """Gate v2's tier-1 figures from ``scene_row`` rows, each with its ``scene`` key (seeds of one scene are
    averaged before the bootstrap, which resamples scenes); ``noise_paired``: the mode samples with fp32's own
    noise path (a precision mode), not another sampler's."""
    if not rows:
        raise ValueError("the gate needs at least one scene")
    by_scene: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        by_scene.setdefault(r["scene"], []).append(r)
    scenes = sorted(by_scene)

    def per_scene(key: str) -> np.ndarray:  # the scene's mean over its seeds, for the scenes that have ``key``
        return np.array([np.mean([r[key] for r in by_scene[s]]) for s in scenes if key in by_scene[s][0]])

    seed_matched, seed_chamfer = np.mean([r["seed_matched"] for r in rows]), np.mean([r["seed_chamfer"] for r in rows])
    matched, chamfer = np.mean([r["matched"] for r in rows]), np.mean([r["chamfer"] for r in rows])
    clear = [r for r in rows if r["gap"] > thresholds.tie_margin]
    out: dict[str, Any] = {
        "scenes": len(scenes), "plans": len(rows), "noise_paired": noise_paired,
        "set_distance_m": {"matched": float(matched), "chamfer": float(chamfer)},
        "seed_set_distance_m": {"matched": float(seed_matched), "chamfer": float(seed_chamfer)},
        "set_ratio": {"matched": float(matched / seed_matched) if seed_matched > 0 else 0.0,
                      "chamfer": float(chamfer / seed_chamfer) if seed_chamfer > 0 else 0.0},
        "same_candidate": {"all": float(np.mean([r["same"] for r in rows])),
                           "clear": float(np.mean([r["same"] for r in clear])) if clear else 1.0,
                           "clear_plans": len(clear), "tie_margin": thresholds.tie_margin},
        "paired": {},
    }
    for key in ("min_ade", "selected_ade", "untraversable"):
        fast, fp32 = per_scene(f"{key}_fast"), per_scene(f"{key}_fp32")
        if len(fast) == 0:
            continue
        mean, low, high = paired_interval(fast, fp32, thresholds.confidence, thresholds.bootstrap_resamples)
        out["paired"][key] = {"scenes": len(fast), "fp32": float(fp32.mean()), "fast": float(fast.mean()),
                              "diff": mean, "low": low, "high": high}
    return out


def passes(figures: dict[str, Any], thresholds: GateThresholds = GateThresholds()) -> tuple[bool, list[str]]:
    """Whether ``summarize`` figures pass tier 1; the reasons when they do not."""
    why = []
    if figures.get("noise_paired", True):
        for kind, ratio in figures["set_ratio"].items():
            if ratio > thresholds.max_set_ratio:
                why.append(f"{kind} set distance {ratio:.2f} of a new seed's > {thresholds.max_set_ratio}")
    elif (ratio := figures["set_ratio"]["chamfer"]) > thresholds.max_resampled_ratio:
        why.append(f"chamfer set distance {ratio:.2f} of a new seed's > {thresholds.max_resampled_ratio} (another "
                   "sampler: no further from fp32 than a new fp32 draw)")
    for key, p in figures["paired"].items():
        margin = thresholds.untraversable_margin if key == "untraversable" else thresholds.ade_margin_m
        if p["high"] > margin:
            unit = "" if key == "untraversable" else " m"
            why.append(f"{key}: fast - fp32 up to {p['high']:.3f}{unit} ({thresholds.confidence:.0%} interval) > "
                       f"{margin}{unit}")
    same = figures["same_candidate"]
    if figures.get("noise_paired", True) and same["clear"] < thresholds.min_same_candidate:  # another sampler's
        # candidate i is not fp32's candidate i: which index it picks says nothing (the expert figures judge it)
        why.append(f"same candidate in {same['clear']:.1%} of the {same['clear_plans']} plans with a top-two gap > "
                   f"{thresholds.tie_margin} < {thresholds.min_same_candidate:.0%}")
    return not why, why


def compare_planners(reference: Planner, candidate: Planner, scenes: list[Scene],
                     thresholds: GateThresholds = GateThresholds(), seed: int = 0,
                     cache: dict[tuple[int, int], tuple[Plan, Plan]] | None = None) -> dict[str, Any]:
    """Tier-1 figures of ``candidate`` against ``reference`` on ``scenes`` x ``thresholds.seeds`` noise draws.
    ``cache``: the reference's plans per (scene, seed), kept between calls that gate several modes against the
    same reference on the same scenes (two of every three plans are the reference's)."""
    m = reference.manifest
    cache = {} if cache is None else cache
    rows = []
    for k, scene in enumerate(scenes):
        expert = None
        if scene.trajectory is not None and len(scene.trajectory):
            expert = resample_waypoints(scene.trajectory, m.num_waypoints, m.waypoint_spacing(scene.camera.height_m))
        for j in range(thresholds.seeds):
            same_noise, other_noise = (
                reference.sampler.draw_noise(np.random.default_rng((seed, k, j, offset)), reference.num_candidates,
                                             reference.num_waypoints) for offset in (0, 1))
            if (k, j) not in cache:
                cache[k, j] = (reference.plan(scene.image, scene.camera, scene.goal, noise=same_noise, warn=False),
                               reference.plan(scene.image, scene.camera, scene.goal, noise=other_noise, warn=False))
            a, c = cache[k, j]
            # a sampler with fewer steps (DDIM) takes the same x_T and the first of the same z's
            b = candidate.plan(scene.image, scene.camera, scene.goal, noise=same_noise[: candidate.sampler.num_steps],
                               warn=False)
            rows.append({"scene": scene.name, **scene_row(a, b, c, expert)})
    paired = (candidate.sampler.num_steps == reference.sampler.num_steps
              and np.array_equal(candidate.sampler.coefficients, reference.sampler.coefficients))
    return summarize(rows, thresholds, noise_paired=paired)


def format_gate(gate: dict[str, Any]) -> str:
    """One line of a manifest's ``accuracy_gate`` (version 2): the verdict and its tier-1 figures."""
    t = gate["tier1"]
    paired = ", ".join(f"{k} {p['diff']:+.3f} [{p['low']:+.3f}, {p['high']:+.3f}]" for k, p in t["paired"].items())
    verdict = "passes" if gate["passed"] else "fails" + ("" if gate["gated"] else " (untrained: not enforced)")
    if gate["reasons"]:
        verdict += f" ({'; '.join(gate['reasons'])})"
    return (f"gate v2 {verdict} on {t['scenes']} scenes x {t['plans'] // max(t['scenes'], 1)} seeds: set ratio "
            f"{t['set_ratio']['matched']:.3f} matched / {t['set_ratio']['chamfer']:.3f} chamfer, same candidate "
            f"{t['same_candidate']['clear']:.1%} where clear ({t['same_candidate']['all']:.1%} of all); fast - fp32: "
            f"{paired or 'no expert'}")
