"""Benchmark output: a table shaped like the paper's Table 1, the change in SR against hFoV and pitch
(Fig. 3), and an image strip of one episode with the candidates and the selected path drawn."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from canonnav.runtime import Camera

from .camera import project_points
from .robot import to_world_frame
from .worlds import World

__all__ = ["camera_table", "format_table", "markdown_table", "plot_delta_sr", "draw_episode_strip", "bev_image"]

REFERENCE = {"hfov_deg": 70.0, "pitch_deg": 0.0}  # Fig. 3's reference settings


def _columns(summaries: dict[str, dict[str, dict[str, dict[str, float]]]]) -> list[tuple[str, str]]:
    cols = []
    for fam, per_planner in summaries.items():
        intervals = sorted({k for v in per_planner.values() for k in v}, key=lambda s: float(s[:-1]))
        cols += [(fam, d) for d in intervals]
    return cols


def format_table(summaries: dict[str, dict[str, dict[str, dict[str, float]]]]) -> str:
    """family -> planner -> interval -> stats, as fixed-width text: one row per planner, SR % and Coll./100 m
    per interval, the families side by side (the paper's Table 1 layout)."""
    cols = _columns(summaries)
    planners = list(dict.fromkeys(p for per in summaries.values() for p in per))
    name_w = max([len("Method")] + [len(p) for p in planners]) + 1
    cell = 14
    fam_line, int_line, met_line = " " * name_w + "|", " " * name_w + "|", f"{'Method':<{name_w}}|"
    for fam in summaries:
        n = sum(1 for f, _ in cols if f == fam)
        fam_line += f"{fam.capitalize():^{cell * n - 1}}|"
    for _, d in cols:
        int_line += f"{d:^{cell - 1}}|"
        met_line += f"{'SR↑':>6} {'Coll.↓':>6}|"
    lines = [fam_line, int_line, met_line, "-" * len(met_line)]
    for p in planners:
        row = f"{p:<{name_w}}|"
        for fam, d in cols:
            s = summaries[fam].get(p, {}).get(d)
            row += f"{s['sr']:>6.1f} {s['coll_per_100m']:>6.2f}|" if s else f"{'-':>6} {'-':>6}|"
        lines.append(row)
    return "\n".join(lines)


def markdown_table(summaries: dict[str, dict[str, dict[str, dict[str, float]]]]) -> str:
    cols = _columns(summaries)
    planners = list(dict.fromkeys(p for per in summaries.values() for p in per))
    head = "| Method | " + " | ".join(f"{f} {d} SR ↑ | {f} {d} Coll. ↓" for f, d in cols) + " |"
    sep = "|---|" + "---:|" * (2 * len(cols))
    rows = []
    for p in planners:
        cells = []
        for f, d in cols:
            s = summaries[f].get(p, {}).get(d)
            cells += [f"{s['sr']:.1f} ± {s['sr_std']:.1f}", f"{s['coll_per_100m']:.2f}"] if s else ["-", "-"]
        rows.append(f"| {p} | " + " | ".join(cells) + " |")
    return "\n".join([head, sep, *rows])


def _sr(rows: list[dict[str, Any]]) -> float:
    return 100.0 * sum(bool(r["success"]) for r in rows) / len(rows)


def camera_table(families: dict[str, list[dict[str, Any]]]) -> str:
    """The robustness claim at a glance (markdown): family -> the per-subgoal result rows of ``sim eval``.

    One row per family and camera, one column per planner: SR % over all of that camera's subgoals (every
    interval) with successes / cases. Then per family and planner: the mean of the per-camera SRs, their
    standard deviation, and the pitch spread at the shortest interval (max - min over pitch values of the SR
    of all cameras at that pitch; the paper's <= 3.9 pp), with its case counts."""
    planners = list(dict.fromkeys(r["planner"] for rows in families.values() for r in rows))
    head = "| family | camera (hFoV / pitch / height) | " + " | ".join(planners) + " |"
    lines = [head, "|---|---|" + "---:|" * len(planners)]
    summary = []
    for family, rows in families.items():
        cams = sorted({(r["hfov_deg"], r["pitch_deg"], r["height_m"]) for r in rows})
        per_cam: dict[str, list[float]] = {p: [] for p in planners}
        for cam in cams:
            cells = []
            for p in planners:
                sel = [r for r in rows if r["planner"] == p and (r["hfov_deg"], r["pitch_deg"], r["height_m"]) == cam]
                if sel:
                    per_cam[p].append(_sr(sel))
                    cells.append(f"{per_cam[p][-1]:.1f} ({sum(bool(r['success']) for r in sel)}/{len(sel)})")
                else:
                    cells.append("-")
            lines.append(f"| {family} | {cam[0]:g}° / {cam[1]:g}° / {cam[2]:g} m | " + " | ".join(cells) + " |")
        shortest = min(r["interval_m"] for r in rows)
        for p in planners:
            if not per_cam[p]:
                continue
            short = [r for r in rows if r["planner"] == p and r["interval_m"] == shortest]
            by_pitch = {pitch: _sr([r for r in short if r["pitch_deg"] == pitch])
                        for pitch in sorted({r["pitch_deg"] for r in short})}
            spread = max(by_pitch.values()) - min(by_pitch.values())
            pitches = ", ".join(f"{k:g}°: {v:.1f}" for k, v in by_pitch.items())
            summary.append(f"| {family} | {p} | {np.mean(per_cam[p]):.1f} | {np.std(per_cam[p]):.1f} | "
                           f"{spread:.1f} ({pitches}; {len(short)} cases at {shortest:g} m) |")
    lines += ["", "| family | planner | mean SR over cameras | std over cameras | pitch spread at the shortest "
              "interval, pp |", "|---|---|---:|---:|---|", *summary]
    return "\n".join(lines)


def coverage_table(families: dict[str, list[dict[str, Any]]], coverage: dict[str, dict[str, float]]) -> str:
    """Each camera's coverage of the canonical view beside its SR (markdown), so a user can look up a camera: one
    row per family and camera (``camera`` label), its coverage (``protocol.camera_coverage``) and one column per
    planner, SR % over all of that camera's subgoals with successes / cases; lowest coverage first."""
    planners = list(dict.fromkeys(r["planner"] for rows in families.values() for r in rows))
    lines = ["| family | camera | coverage of the canonical view | " + " | ".join(planners) + " |",
             "|---|---|---:|" + "---:|" * len(planners)]
    for family, rows in families.items():
        cover = coverage.get(family, {})
        for cam in sorted({r["camera"] for r in rows}, key=lambda c: (cover.get(c, 2.0), c)):
            cells = []
            for p in planners:
                sel = [r for r in rows if r["planner"] == p and r["camera"] == cam]
                cells.append(f"{_sr(sel):.1f} ({sum(bool(r['success']) for r in sel)}/{len(sel)})" if sel else "-")
            share = f"{100 * cover[cam]:.1f} %" if cam in cover else "-"
            lines.append(f"| {family} | {cam} | {share} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def plot_delta_sr(sr_tables: dict[str, dict[str, dict[str, dict[float, float]]]], key: str, out: str | Path) -> Path:
    """ΔSR (pp) against ``key`` (hfov_deg | pitch_deg) relative to Fig. 3's reference value (or the
    smallest one present): one panel per family, one line per planner and interval."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fams = list(sr_tables)
    fig, axes = plt.subplots(1, len(fams), figsize=(5.2 * len(fams), 3.8), squeeze=False)
    styles = ["-", "--", ":", "-."]
    for ax, fam in zip(axes[0], fams):
        for pi, (planner, per_interval) in enumerate(sr_tables[fam].items()):
            for ii, (d, by_value) in enumerate(per_interval.items()):
                xs = sorted(by_value)
                ref = REFERENCE.get(key) if REFERENCE.get(key) in by_value else xs[0]
                ys = [by_value[x] - by_value[ref] for x in xs]
                ax.plot(xs, ys, styles[pi % len(styles)], marker="o", color=f"C{ii}", label=f"{planner} {d}")
        ax.axhline(0.0, color="0.6", lw=0.8)
        ax.set_title(fam)
        ax.set_xlabel({"hfov_deg": "horizontal FoV (deg)", "pitch_deg": "pitch down (deg)"}.get(key, key))
        ax.set_ylabel("ΔSR (pp)")
        ax.legend(fontsize=7)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=120)
    plt.close(fig)
    return out


def _bev_transform(points: np.ndarray, size: tuple[int, int], margin_m: float = 3.0):
    lo, hi = points.min(0) - margin_m, points.max(0) + margin_m
    scale = min(size[0] / (hi[0] - lo[0]), size[1] / (hi[1] - lo[1]))

    def to_px(xy: np.ndarray) -> np.ndarray:  # world -> pixel, north up
        p = (np.asarray(xy, np.float64) - lo) * scale
        return np.stack([p[..., 0], size[1] - p[..., 1]], -1)

    return to_px, scale


def bev_image(world: World, path: np.ndarray, trace: list, subgoals: list, poses: list,
              size: tuple[int, int] = (640, 480)) -> np.ndarray:
    """Top-down map (H, W, 3) RGB around ``path``: obstacles, reference path, subgoals, executed trace."""
    img = np.full((size[1], size[0], 3), 245, np.uint8)
    to_px, scale = _bev_transform(np.asarray(path), size)
    for o in world.obstacles:
        if o.kind == "cylinder":
            c = to_px(np.array([o.x, o.y]))
            cv2.circle(img, tuple(int(v) for v in c), max(1, int(o.sx * scale)), (90, 90, 90), -1, cv2.LINE_AA)
        else:
            corners = np.array([[1, 1], [1, -1], [-1, -1], [-1, 1]]) * (o.sx, o.sy)
            cs, sn = math.cos(o.yaw), math.sin(o.yaw)
            world_c = corners @ np.array([[cs, sn], [-sn, cs]]) + (o.x, o.y)
            cv2.fillPoly(img, [np.round(to_px(world_c)).astype(np.int32)], (90, 90, 90), cv2.LINE_AA)
    cv2.polylines(img, [np.round(to_px(path)).astype(np.int32)], False, (160, 160, 220), 2, cv2.LINE_AA)
    run: list = []
    for p in trace + [None]:
        if p is None and len(run) > 1:
            cv2.polylines(img, [np.round(to_px(np.array(run))).astype(np.int32)], False, (30, 170, 60), 2, cv2.LINE_AA)
        run = [] if p is None else run + [p]
    for g in subgoals:
        cv2.circle(img, tuple(int(v) for v in to_px(np.array(g))), 5, (220, 40, 40), -1, cv2.LINE_AA)
    for i, pose in enumerate(poses):
        c = tuple(int(v) for v in to_px(np.array(pose[:2])))
        cv2.circle(img, c, 4, (20, 20, 20), -1)
        cv2.putText(img, str(i + 1), (c[0] + 5, c[1] - 5), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (20, 20, 20), 1)
    return img


def _draw_ground_path(img: np.ndarray, pts_robot: np.ndarray, pose, camera: Camera, scale: int,
                      colour: tuple, width: int) -> None:
    pts = np.asarray(pts_robot, np.float64)
    pts = pts[pts[:, 0] > 0.05]  # behind the camera: not drawable
    if len(pts) < 2:
        return
    world = to_world_frame(pts, pose)
    pix = project_points(np.concatenate([world, np.zeros((len(world), 1))], 1), pose, camera)
    ok = np.all(np.isfinite(pix), axis=1) & (np.abs(pix) < 1e4).all(axis=1)
    if ok.sum() >= 2:
        pix = np.round(((pix[ok] + 0.5) * scale - 0.5) * 8).astype(np.int32)
        cv2.polylines(img, [pix], False, colour, width, cv2.LINE_AA, shift=3)


def draw_episode_strip(episode: dict[str, Any], world: World, camera: Camera, out: str | Path,
                       frames: int = 5, scale: int = 2) -> Path:
    """Up to ``frames`` replanning steps of the recorded episode, candidates orange, the selected path
    green, the goal red, then the top-down map; written as one PNG row."""
    recs = [f for f in episode["frames"] if f.image is not None]
    if not recs:
        raise ValueError("the recorded episode has no images")
    picks = [recs[i] for i in np.unique(np.linspace(0, len(recs) - 1, min(frames, len(recs))).round().astype(int))]
    tiles = []
    for n, f in enumerate(picks):
        h, w = f.image.shape[:2]
        img = cv2.resize(f.image, (w * scale, h * scale), interpolation=cv2.INTER_LINEAR)
        for cand in f.candidates if f.candidates is not None else []:
            _draw_ground_path(img, cand, f.pose, camera, scale, (255, 150, 30), 1)
        _draw_ground_path(img, f.path, f.pose, camera, scale, (40, 220, 60), 3)
        g = project_points(np.array([[*f.goal, 0.0]]), f.pose, camera)[0]
        if np.all(np.isfinite(g)) and 0 <= g[0] < w and 0 <= g[1] < h:
            cv2.circle(img, tuple(int(v) for v in (g + 0.5) * scale), 7, (230, 30, 30), -1, cv2.LINE_AA)
        cv2.putText(img, str(n + 1), (8, 26), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 255), 2)
        tiles.append(img)
    th, tw = tiles[0].shape[:2]
    bev = bev_image(world, np.asarray(episode["path"]), episode["trace"], episode.get("subgoals", []),
                    [f.pose for f in picks], size=(tw, th))
    strip = np.hstack(tiles + [bev])
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(out), cv2.cvtColor(strip, cv2.COLOR_RGB2BGR))
    return out
