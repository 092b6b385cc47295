"""Experiments 04 and 05: visual odometry and view maps (thesis 4.3, 4.5.2, 5.3, 5.4).

The thesis estimated a walk's path from global optical-flow motion (RoboRealm's block
matcher, Fig 12) and from SIFT matches (Fig 15), built view maps by warping each frame's
path mask to the ground and OR-ing it in at the estimated pose (Figs 13 and 16), and
compared both with the walk on Google Earth (Fig 14) by eye. It reports no numbers.

Here the same pipeline runs where the truth is known:

* a synthetic drive along a path with cast shadows (``visnav.synth.render_sequence``),
  where every frame has its true pose and true path mask, so the trajectory is scored
  by ATE / RPE / end-point drift (:mod:`visnav.metrics.trajectory`) and the view map by
  its IoU with the map built from the true masks at the true poses;
* the bundled KITTI odometry frames (sequence 06, 51 gray frames), trajectory only.

Each method runs on the grayscale and on the invariant image of the same frames.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass
from typing import Iterable, Sequence

import numpy as np
import pandas as pd

from visnav import motion
from visnav.experiments._report import figure
from visnav.geometry import Camera
from visnav.mapping import ViewMap
from visnav.metrics.trajectory import map_iou, trajectory_errors

THESIS_NOTE = ("the thesis shows this only as a picture (Figs 12-16) compared by eye with "
               "Google Earth, and gives no number")

#: KITTI's left camera stands about 1.65 m above the road (KITTI setup description).
KITTI_HEIGHT_M = 1.65


@dataclass(frozen=True, eq=False)
class Drive:
    """Frames with their truth, ready for the estimators.

    Attributes
    ----------
    name : str
    frames : list of (H, W, 3) uint8 RGB or (H, W) uint8 gray
    truth : (T, 3) float
        True poses in the frame of the first one.
    camera : visnav.geometry.Camera
    true_masks : list of (H, W) bool, or None
        True path masks (synthetic only).
    detected_masks : list of (H, W) bool, or None
        Masks from the thesis's colour-invariant detector (RGB sequences only).
    shadow_fraction : float
        Mean share of ground pixels in cast shadow (NaN when unknown).
    """

    name: str
    frames: list
    truth: np.ndarray
    camera: Camera
    true_masks: list | None = None
    detected_masks: list | None = None
    shadow_fraction: float = float("nan")


def detect_masks(frames: Iterable[np.ndarray]) -> list[np.ndarray]:
    """Path masks from :func:`visnav.segment.detect_path` (empty where none is found)."""
    from visnav.segment import detect_path

    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no path found" frames simply add nothing
        for f in frames:
            out.append(np.asarray(detect_path(f).mask, bool))
    return out


def synthetic_sequence(n_frames: int = 200, seed: int = 0, step_m: float = 0.1,
                       time_of_day: float = 10.0, weather: str = "clear") -> Drive:
    """A drive along a curved path with cast shadows (default camera, 240x320).

    Parameters
    ----------
    n_frames : int
        Frames (>= 2).
    seed : int
        World, wobble and sensor-noise seed.
    step_m : float
        Distance between frames, metres.
    time_of_day, weather :
        Passed to :meth:`visnav.synth.Lighting.at`; a low sun casts long shadows.
    """
    from visnav import synth

    seq = synth.render_sequence(n_frames=n_frames, step_m=step_m, seed=seed,
                                lighting=synth.Lighting.at(time_of_day, weather))
    frames = [f.rgb for f in seq.frames]
    ground = [f.ground_mask for f in seq.frames]
    shadow = float(np.mean([f.shadow_mask[g].mean() if g.any() else 0.0
                            for f, g in zip(seq.frames, ground)]))
    return Drive(
        name=f"synthetic (seed {seed})", frames=frames, truth=seq.relative_poses,
        camera=seq.camera, true_masks=[f.path_mask for f in seq.frames],
        detected_masks=detect_masks(frames), shadow_fraction=shadow,
    )


def kitti_sequence(pitch_deg: float = 1.0, height_m: float = KITTI_HEIGHT_M,
                   n_frames: int | None = None) -> Drive:
    """The bundled KITTI odometry frames with a ground camera made from their intrinsics.

    Parameters
    ----------
    pitch_deg : float
        Downward tilt of the camera (KITTI's is close to 0).
    height_m : float
        Camera height above the road.
    n_frames : int, optional
        Keep only the first frames.
    """
    from visnav import datasets

    ds = datasets.load("kitti_odometry")
    cam = ds.camera.to_camera(height_m, pitch_deg)
    n = len(ds) if n_frames is None else min(int(n_frames), len(ds))
    return Drive(name=f"KITTI 06 (pitch {pitch_deg:g} deg)", frames=[s.image for s in ds][:n],
                    truth=np.asarray(ds.poses)[:n], camera=cam)


@dataclass(frozen=True, eq=False)
class Run:
    """One method on one sequence in one image space."""

    sequence: str
    method: str
    space: str
    trajectory: motion.Trajectory
    ms_per_frame: float
    view_map: ViewMap | None = None


def run_method(seq: Drive, method: str, space: str = "gray", *, use_masks: bool = False,
               m_per_cell: float = 0.05, **options) -> Run:
    """Estimate the trajectory (and, with masks, the view map) of one method.

    ``use_masks`` restricts the estimator to the detected path (as the thesis does for
    SIFT, 4.2); the view map is built from the detected masks when there are any.
    """
    masks = seq.detected_masks if use_masks else None
    t0 = time.perf_counter()
    traj = motion.estimate_trajectory(seq.frames, seq.camera, method, space, masks=masks, **options)
    ms = (time.perf_counter() - t0) * 1e3 / len(seq.frames)
    vm = None
    if seq.detected_masks is not None:
        vm = ViewMap(seq.camera, m_per_cell=m_per_cell)
        vm.add_sequence(seq.detected_masks, traj.poses)
    return Run(seq.name, method, space, traj, ms, vm)


def truth_map(seq: Drive, m_per_cell: float = 0.05) -> ViewMap | None:
    """The view map of the true masks at the true poses (the map to score against)."""
    if seq.true_masks is None:
        return None
    return ViewMap(seq.camera, m_per_cell=m_per_cell).add_sequence(seq.true_masks, seq.truth)


def run_all(seq: Drive, methods: Sequence[str], spaces: Sequence[str] = ("gray", "invariant"),
            *, m_per_cell: float = 0.05, options: dict | None = None,
            use_masks: Sequence[str] = ()) -> list[Run]:
    """Every method in every space on one sequence (spaces a gray sequence cannot do are skipped)."""
    gray_only = np.asarray(seq.frames[0]).ndim == 2
    runs = []
    for method in methods:
        for space in spaces:
            if gray_only and space != "gray":
                continue
            opts = (options or {}).get(method, {})
            runs.append(run_method(seq, method, space, use_masks=method in use_masks,
                                   m_per_cell=m_per_cell, **opts))
    return runs


def score_table(seq: Drive, runs: list[Run], truth: ViewMap | None = None) -> pd.DataFrame:
    """ATE, RPE, drift, share of held steps, time per frame and map IoU of each run."""
    rows = []
    oracle = None
    if truth is not None and seq.detected_masks is not None:
        # The detected masks at the true poses: the best IoU any odometry could give.
        oracle = ViewMap(seq.camera, m_per_cell=truth.m_per_cell).add_sequence(seq.detected_masks, seq.truth)
    for r in runs:
        e = trajectory_errors(r.trajectory.poses, seq.truth)
        row = {
            "sequence": seq.name, "method": r.method, "space": r.space,
            "ate_m": e.ate_m, "rpe_m": e.rpe_m, "rpe_deg": e.rpe_deg,
            "rpe_per_m_pct": 100 * e.rpe_per_m, "drift_pct": e.drift_pct,
            "end_error_m": e.end_error_m, "length_m": e.length_m,
            "held_steps": int(sum(not s.ok for s in r.trajectory.estimates)),
            "ms_per_frame": r.ms_per_frame,
        }
        if truth is not None and r.view_map is not None:
            row["map_iou"] = map_iou(r.view_map, truth)
            row["map_iou_true_poses"] = map_iou(oracle, truth) if oracle is not None else np.nan
        rows.append(row)
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------- figures


def figure_paths(seq: Drive, runs: list[Run], title: str = ""):
    """Estimated paths against the truth, start (green) and end (red) marked (Figs 12, 15)."""
    import matplotlib.pyplot as plt

    spaces = sorted({r.space for r in runs}, key=["gray", "invariant"].index)
    fig, axes = plt.subplots(1, len(spaces), figsize=(5.5 * len(spaces), 4.6), squeeze=False)
    for ax, space in zip(axes[0], spaces):
        t = seq.truth
        ax.plot(t[:, 0], t[:, 1], "k-", lw=2.5, alpha=0.6, label="truth")
        for r in runs:
            if r.space == space:
                p = r.trajectory.poses
                ax.plot(p[:, 0], p[:, 1], lw=1.4, label=r.method)
        ax.plot(*t[0, :2], "o", color="green", ms=9, label="start")
        ax.plot(*t[-1, :2], "o", color="red", ms=9, label="end (truth)")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_xlabel("x (m, forward at start)")
        ax.set_ylabel("y (m, left at start)")
        ax.set_title(f"{title or seq.name}: {space}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def _crop(ax, vm: ViewMap, poses: np.ndarray, margin_m: float = 1.0) -> None:
    """Limit the axes to the observed cells and the poses (the map itself grows in chunks)."""
    rc = np.argwhere(vm.observed)
    pts = poses[:, :2]
    if len(rc):
        pts = np.vstack([pts, vm.cell_to_world(rc[[rc[:, 0].argmin(), rc[:, 0].argmax(),
                                                   rc[:, 1].argmin(), rc[:, 1].argmax()]])])
    lo, hi = pts.min(axis=0) - margin_m, pts.max(axis=0) + margin_m
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])


def _show_map(ax, vm: ViewMap, poses: np.ndarray, title: str) -> None:
    x0, x1, y0, y1 = vm.bounds_m
    ax.set_facecolor("black")  # beyond the map's cells nothing was seen either
    ax.imshow(vm.grid, cmap="gray", extent=(x0, x1, y0, y1), interpolation="nearest")
    ax.plot(poses[:, 0], poses[:, 1], "-", color="tab:orange", lw=1)
    ax.plot(*poses[0, :2], "o", color="limegreen", ms=8)
    ax.plot(*poses[-1, :2], "o", color="red", ms=8)
    ax.set_title(title, fontsize=10)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    _crop(ax, vm, poses)


def figure_maps(seq: Drive, runs: list[Run], truth: ViewMap | None):
    """View maps of each run beside the true map; green = start, red = end (Figs 13, 16)."""
    import matplotlib.pyplot as plt

    panels = [(truth, seq.truth, "true masks at true poses")] if truth is not None else []
    panels += [(r.view_map, r.trajectory.poses, f"{r.method} ({r.space})") for r in runs
               if r.view_map is not None]
    n = len(panels)
    cols = min(n, 4)
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 4.0 * rows), squeeze=False)
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    for ax, (vm, poses, title) in zip(axes.ravel(), panels):
        _show_map(ax, vm, poses, title)
    fig.tight_layout()
    return fig


def figure_frames(seq: Drive, n: int = 4):
    """A few frames of the sequence with their detected path outlined."""
    import matplotlib.pyplot as plt

    idx = np.linspace(0, len(seq.frames) - 1, n).round().astype(int)
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n, 2.6))
    for ax, i in zip(np.atleast_1d(axes), idx):
        f = seq.frames[i]
        ax.imshow(f, cmap="gray" if f.ndim == 2 else None)
        if seq.detected_masks is not None:
            ax.contour(seq.detected_masks[i], levels=[0.5], colors="yellow", linewidths=0.8)
        ax.set_title(f"frame {i}", fontsize=9)
        ax.axis("off")
    fig.tight_layout()
    return fig


def cost_view_map(seq: Drive, poses: np.ndarray, m_per_cell: float = 0.05,
                  sigma_px: float = 6.0) -> ViewMap:
    """The cost-map variant of 4.5.2: each frame's pixel-density cost map (4.1.3) placed at
    its pose, added and divided by the observations of each cell."""
    from visnav.segment import cost_map

    if seq.detected_masks is None:
        raise ValueError(f"sequence {seq.name!r} has no path masks to make cost maps from")
    vm = ViewMap(seq.camera, m_per_cell=m_per_cell, kind="cost")
    return vm.add_sequence((cost_map(m, sigma_px) for m in seq.detected_masks), poses)


def figure_cost_map(binary: ViewMap, cost: ViewMap, poses: np.ndarray, title: str = ""):
    """Binary view map beside the cost view map of the same run (0 = surely path)."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    _show_map(axes[0], binary, poses, f"binary (OR) {title}")
    x0, x1, y0, y1 = cost.bounds_m
    shown = np.where(cost.observed, cost.grid, np.nan)
    im = axes[1].imshow(shown, cmap="viridis", extent=(x0, x1, y0, y1), vmin=0, vmax=1,
                        interpolation="nearest")
    axes[1].plot(*poses[0, :2], "o", color="limegreen", ms=8)
    axes[1].plot(*poses[-1, :2], "o", color="red", ms=8)
    _crop(axes[1], cost, poses)
    axes[1].set_title(f"cost (mean of observations) {title}", fontsize=10)
    axes[1].set_xlabel("x (m)")
    fig.colorbar(im, ax=axes[1], fraction=0.04, label="cost")
    fig.tight_layout()
    return fig


# --------------------------------------------------------------------------- key figures


def _best(table: pd.DataFrame) -> pd.Series:
    return table.sort_values("ate_m").iloc[0]


def _pick(table: pd.DataFrame, method: str, space: str, col: str) -> float | None:
    sel = table[(table.method == method) & (table.space == space)]
    return None if sel.empty else float(sel[col].iloc[0])


def key_figures(synth_table: pd.DataFrame, kitti_table: pd.DataFrame | None,
                methods: Sequence[str]) -> dict:
    """Key figures: the best method's ATE / drift / map IoU and each method's ATE per space."""
    best = _best(synth_table)
    figs = {
        "best_method": figure(f"{best.method} ({best.space})", "",
                              note="lowest ATE on the synthetic sequence; " + THESIS_NOTE),
        "ate_best_m": figure(round(float(best.ate_m), 4), "m", note="ATE after SE(2) alignment"),
        "drift_best_pct": figure(round(float(best.drift_pct), 3), "%",
                                 note="end-point error over distance travelled"),
        "length_m": figure(round(float(best.length_m), 2), "m", note="synthetic path length"),
    }
    if "map_iou" in synth_table:
        figs["map_iou_best"] = figure(round(float(best.map_iou), 4), "",
                                      note="IoU of its view map with the true-mask map")
        figs["map_iou_true_poses"] = figure(round(float(best.map_iou_true_poses), 4), "",
                                            note="same masks at the true poses (detector-limited ceiling)")
    for m in methods:
        for space in ("gray", "invariant"):
            v = _pick(synth_table, m, space, "ate_m")
            if v is not None:
                figs[f"ate_{m}_{space}_m"] = figure(round(v, 4), "m", note=f"synthetic, {m} on {space}")
        v = _pick(synth_table, m, "gray", "ms_per_frame")
        if v is not None:
            figs[f"ms_per_frame_{m}"] = figure(round(v, 2), "ms",
                                               note="whole pipeline in this run; see visnav bench motion")
    if kitti_table is not None and not kitti_table.empty:
        kb = _best(kitti_table)
        figs["kitti_best_method"] = figure(f"{kb.method} ({kb.sequence})", "", note="lowest ATE on KITTI 06")
        figs["kitti_ate_best_m"] = figure(round(float(kb.ate_m), 4), "m", note="KITTI 06 frames 0-50")
        figs["kitti_drift_best_pct"] = figure(round(float(kb.drift_pct), 3), "%", note="KITTI 06 frames 0-50")
    return figs
