"""Figures drawn with matplotlib (Agg backend: no display needed)."""
from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from bench.data.scene import Scene, load_scene  # noqa: E402

OBSTACLE_GRAY = 0.55


def draw_occupancy(ax, occ: np.ndarray, spec, prob: bool = False):
    """Obstacles gray, free space white (or a probability grid, NaN = unknown light gray)."""
    x0, y0, x1, y1 = spec.bounds
    if prob:
        img = 1.0 - np.where(np.isfinite(occ), occ, 0.5)
        ax.imshow(img, origin="lower", extent=(x0, x1, y0, y1), cmap="gray", vmin=0, vmax=1, interpolation="nearest")
    else:
        img = np.where(occ, OBSTACLE_GRAY, 1.0)
        ax.imshow(img, origin="lower", extent=(x0, x1, y0, y1), cmap="gray", vmin=0, vmax=1, interpolation="nearest")
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")


def plot_scene_axes(ax, scene: Scene):
    draw_occupancy(ax, scene.occ, scene.map_spec)
    gt = scene.ground_truth()
    ax.plot(gt[:, 0], gt[:, 1], "-", color="tab:blue", lw=1.5, label="route")
    ax.plot(gt[0, 0], gt[0, 1], "o", color="tab:green", ms=6, label="start")
    ax.annotate("", xy=(gt[0, 0] + np.cos(gt[0, 2]), gt[0, 1] + np.sin(gt[0, 2])), xytext=(gt[0, 0], gt[0, 1]),
                arrowprops=dict(arrowstyle="->", color="tab:green"))
    if len(scene.landmarks):
        ax.plot(scene.landmarks[:, 0], scene.landmarks[:, 1], "*", color="tab:red", ms=7, label="landmarks")
    ax.set_title(f"{scene.title}\n{scene.map_spec.width:g} m x {scene.map_spec.height:g} m, {scene.steps} steps",
                 fontsize=9)


def plot_scenes(names=("scene_1", "scene_2", "scene_3"), out="reports/figures/fig1_scenes.png") -> Path:
    """The paper's Figure 1: the scenes side by side with route and landmarks."""
    scenes = [n if isinstance(n, Scene) else load_scene(n) for n in names]
    widths = [max(s.map_spec.width / s.map_spec.height, 0.8) for s in scenes]
    fig, axes = plt.subplots(1, len(scenes), figsize=(min(4.0 * sum(widths), 20), 4.2),
                             gridspec_kw={"width_ratios": widths}, squeeze=False)
    for ax, s in zip(axes[0], scenes):
        plot_scene_axes(ax, s)
    axes[0][0].legend(loc="upper left", fontsize=7, framealpha=0.9)
    fig.suptitle("Figure 1: simulation scenes (obstacles gray, free space white)", fontsize=10)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=130)
    plt.close(fig)
    return out


def crop_map(prob, spec_arr, margin=10):
    """The observed part of a map (plus a margin), so a real log's map stays small on disk."""
    known = np.isfinite(prob) & (np.abs(prob.astype(np.float32) - 0.5) > 1e-3)
    if not known.any():
        return prob, spec_arr
    rows = np.flatnonzero(known.any(axis=1))
    cols = np.flatnonzero(known.any(axis=0))
    r0, r1 = max(rows[0] - margin, 0), min(rows[-1] + margin + 1, prob.shape[0])
    c0, c1 = max(cols[0] - margin, 0), min(cols[-1] + margin + 1, prob.shape[1])
    res, ox, oy = (float(v) for v in spec_arr)
    return prob[r0:r1, c0:c1], np.array([res, ox + c0 * res, oy + r0 * res])


def plot_run_map(path, prob, spec, traj, gt=None, odom=None, landmarks=None, title: str = "", loops=None) -> Path:
    """One run at a glance: its map (the scans laid along the estimated poses), the estimated
    trajectory, and the ground truth or, without one, the odometry; a pose graph's loop closures
    (``loops`` (K, 4): segments x0, y0, x1, y1) as thin lines. Real logs are cropped to the part of
    the map that was observed."""
    from algorithms.types import MapSpec

    fig, ax = plt.subplots(figsize=(7.0, 6.0))
    if prob is not None:  # frame what was observed, not the whole allocated grid
        prob, sp = crop_map(np.asarray(prob, np.float32), np.array([spec.resolution, *spec.origin]))
        draw_occupancy(ax, prob, MapSpec(float(sp[0]), (float(sp[1]), float(sp[2])), prob.shape), prob=True)
    else:  # a run without scans (landmarks only): the paths alone
        ax.set_aspect("equal")
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
    if gt is not None:
        ax.plot(gt[:, 0], gt[:, 1], "-", color="tab:blue", lw=1.0, label="ground truth")
    elif odom is not None:
        ax.plot(odom[:, 0], odom[:, 1], "-", color="0.45", lw=0.8, label="odometry")
    if landmarks is not None and len(landmarks):
        ax.plot(landmarks[:, 0], landmarks[:, 1], "*", color="tab:purple", ms=6, label="landmarks")
    ax.plot(traj[:, 0], traj[:, 1], "-", color="tab:red", lw=0.9, label="estimate")
    if loops is not None and len(loops):
        from matplotlib.collections import LineCollection

        seg = np.asarray(loops, float).reshape(-1, 2, 2)
        ax.add_collection(LineCollection(seg, colors="tab:orange", linewidths=0.6, alpha=0.8, zorder=3))
        ax.plot([], [], "-", color="tab:orange", lw=0.8, label=f"loop closures ({len(seg)})")
    ax.plot(traj[0, 0], traj[0, 1], "o", color="tab:green", ms=5, label="start")
    ax.legend(fontsize=8, loc="best")
    ax.set_title(title, fontsize=9)
    fig.tight_layout()
    path = Path(path)
    tmp = Path(path).with_name(f".{Path(path).stem}.tmp{Path(path).suffix}")  # moved into place whole
    fig.savefig(tmp, dpi=130)
    os.replace(tmp, path)
    plt.close(fig)
    return path
