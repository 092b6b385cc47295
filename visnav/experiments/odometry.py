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

Beside the thesis's top-down family (``block``: our own SE(2) block matcher on the
top-down view, written after the thesis's description of the RoboRealm module it used;
``phase``; ``flow``; ``sift``) runs ``epipolar``, the ground-camera odometry of
:mod:`visnav.motion` that estimates the camera's pitch from the frames, and the textbook
OpenCV pipeline (SIFT, ``findEssentialMat``, ``recoverPose``), which has no scale and is
therefore given the true step lengths (labelled so in every table).

Data splits (:data:`ODOMETRY_SPLIT`): the settings of the epipolar method were checked on
the synthetic drives of :data:`TRAINING_SEEDS` (:func:`compare_trackers` re-derives the
tracker choice there) and on the development drive, KITTI 06 frames 0-50, which shaped
the method (the dense ground fit, the corridor, the speed check, the aims); the
notebooks' synthetic drive (seed 0) and KITTI 00 frames 100-119 are held out, the latter
scored only with every setting frozen (:func:`heldout_table`). On KITTI the top-down
methods, which need a pitch, get the one the epipolar method estimated from the frames.
The SIFT contrast threshold of notebooks 05 and 06 is re-derived on the training drives by
``python -m visnav.experiments.odometry sift-contrast`` (:func:`sift_contrast_sweep`).
"""

from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, replace
from typing import Iterable, Sequence

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from visnav import motion, plots
from visnav.experiments._report import figure
from visnav.geometry import Camera
from visnav.mapping import ViewMap
from visnav.metrics.trajectory import map_iou, trajectory_errors

__all__ = [
    "THESIS_NOTE",
    "KITTI_HEIGHT_M",
    "Drive",
    "detect_masks",
    "synthetic_sequence",
    "kitti_sequence",
    "Run",
    "run_method",
    "truth_map",
    "run_all",
    "score_table",
    "figure_paths",
    "figure_maps",
    "figure_frames",
    "cost_view_map",
    "figure_cost_map",
    "key_figures",
    "kitti_truth_pitch_deg",
    "ODOMETRY_SPLIT",
    "DRIVE_LABELS",
    "kitti_drive",
    "essential_baseline",
    "reading_synthetic",
    "reading_sift_kitti",
    "reading_kitti",
    "reading",
    "kitti_camera_line",
    "kitti_comparison",
    "figure_perspective",
    "figure_accumulation",
    "pitch_table",
    "compare_trackers",
    "HELDOUT_DRIFT_AIM_PCT",
    "HELDOUT_HEADING_AIM_DEG",
    "heldout_runs",
    "heldout_table",
    "step_length_table",
    "step_length_summary",
    "figure_step_lengths",
    "heldout_figures",
    "reading_heldout",
    "SIFT_CONTRAST_CANDIDATES",
    "sift_contrast_sweep",
    "choose_sift_contrast",
    "keypoints_in_path",
    "LOWE_CONTRAST_THRESHOLD",
    "keypoint_figures",
    "reading_keypoints",
]

THESIS_NOTE = ("the thesis shows this only as a picture (Figs 12-16) compared by eye with "
               "Google Earth, and gives no number")

#: KITTI's left camera stands about 1.65 m above the road (KITTI setup description).
KITTI_HEIGHT_M = 1.65

#: What the epipolar method was built for (the aims the reading paragraphs compare with):
#: end-point drift on the synthetic drive, pitch error there, and drift and final heading
#: error on KITTI.
DRIFT_AIM_PCT = 1.0
PITCH_TOLERANCE_DEG = 0.2
KITTI_DRIFT_AIM_PCT = 2.0
KITTI_HEADING_AIM_DEG = 1.0

#: Synthetic drives (seeds) the epipolar method's settings were checked on: the training
#: split. Seed 0 (the notebooks' drive) is held out.
TRAINING_SEEDS = (100, 101)

#: Which real drives may shape the odometry and which are only scored (names of
#: :data:`visnav.datasets.KITTI_DRIVES`). The development drive, KITTI 06 frames 0-50, shaped
#: the epipolar method: the dense ground fit (a sparse one read its steps short there), the
#: corridor, the aims below and the step-length tests were all looked at on it. The held-out
#: drive is scored only with every setting frozen, and never used to choose one.
ODOMETRY_SPLIT: dict[str, tuple[str, ...]] = {
    "development": ("kitti_odom_seq06_f000-050",),
    "held_out": ("kitti_odom_seq00_f100-119",),
}

#: Short names of the KITTI drives in tables and prose.
DRIVE_LABELS = {"kitti_odom_seq06_f000-050": "KITTI 06 frames 0-50",
                "kitti_odom_seq00_f100-119": "KITTI 00 frames 100-119"}

#: Aims on the held-out drives: end-point drift and final heading error, with the
#: intrinsics and the camera height as the only inputs.
HELDOUT_DRIFT_AIM_PCT = 1.5
HELDOUT_HEADING_AIM_DEG = 1.0

#: SIFT contrast thresholds the re-derivation compares (Lowe's default is 0.04).
SIFT_CONTRAST_CANDIDATES = (0.005, 0.01, 0.02, 0.04)

#: Name of the OpenCV essential-matrix baseline in the tables (it is given the true scale).
ESSENTIAL_BASELINE = "opencv-essential (true step lengths)"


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
        Masks from the project's recommended detector, ``best`` (RGB sequences only).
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
    """Path masks from ``visnav.segment.detect(frame, "best")``, the project's recommended
    detector (empty where none is found)."""
    from visnav.segment import detect

    out = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no path found" frames simply add nothing
        for f in frames:
            out.append(np.asarray(detect(f, "best").mask, bool))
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
    return Drive(name=f"KITTI 06 (pitch {pitch_deg:.2f} deg)", frames=[s.image for s in ds][:n],
                 truth=np.asarray(ds.poses)[:n], camera=cam)


def kitti_drive(name: str, pitch_deg: float = 1.0, height_m: float = KITTI_HEIGHT_M,
                n_frames: int | None = None) -> Drive:
    """One bundled KITTI drive (a name of :data:`ODOMETRY_SPLIT`) as a :class:`Drive`.

    Parameters
    ----------
    name : str
        ``"kitti_odom_seq06_f000-050"`` (development) or ``"kitti_odom_seq00_f100-119"``
        (held out).
    pitch_deg, height_m : float
        The ground camera made from the drive's intrinsics (the epipolar method estimates
        the pitch itself and uses only the height).
    n_frames : int, optional
        Keep only the first frames.
    """
    from visnav import datasets

    split = [k for k, names in ODOMETRY_SPLIT.items() if name in names]
    if not split:
        valid = [n for names in ODOMETRY_SPLIT.values() for n in names]
        raise ValueError(f"unknown drive {name!r}; valid names are {', '.join(valid)}")
    ds = datasets.load_kitti_drive(name)
    cam = ds.camera.to_camera(height_m, pitch_deg)
    n = len(ds) if n_frames is None else min(int(n_frames), len(ds))
    return Drive(name=f"{DRIVE_LABELS[name]} ({split[0].replace('_', '-')})", frames=[s.image for s in ds][:n],
                 truth=np.asarray(ds.poses)[:n], camera=cam)


def kitti_truth_pitch_deg(n_frames: int | None = None) -> float:
    """The camera's pitch below the true direction of travel, from KITTI's 3-D poses.

    On a flat road a car moves parallel to it, so the mean angle between the optical axis
    and each true step (``atan2(-ty, tz)`` of the step in the camera frame) is the
    camera's pitch against the road: the truth the estimated pitch is compared with.
    """
    from visnav import datasets

    ds = datasets.load("kitti_odometry")
    P = np.asarray(ds.meta["poses_3x4"])
    n = len(P) if n_frames is None else min(int(n_frames), len(P))
    T = np.tile(np.eye(4), (n, 1, 1))
    T[:, :3, :] = P[:n]
    steps = np.array([np.linalg.solve(T[i], T[i + 1])[:3, 3] for i in range(n - 1)])
    return float(np.degrees(np.mean(np.arctan2(-steps[:, 1], steps[:, 2]))))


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
    SIFT, 4.2); the view map is built from the detected masks when there are any. The
    ``epipolar`` method starts from a level camera (pitch 0) and estimates the pitch
    (pass ``estimate_pitch=False`` to hold the drive camera's).
    """
    masks = seq.detected_masks if use_masks else None
    camera = seq.camera
    if method == "epipolar" and options.get("estimate_pitch", True):
        camera = replace(seq.camera, pitch_deg=0.0)
    t0 = time.perf_counter()
    if method == ESSENTIAL_BASELINE:
        traj = essential_baseline(seq.frames, seq.camera, seq.truth, space)
    else:
        traj = motion.estimate_trajectory(seq.frames, camera, method, space, masks=masks, **options)
    ms = (time.perf_counter() - t0) * 1e3 / len(seq.frames)
    vm = None
    if seq.detected_masks is not None:
        vm = ViewMap(seq.camera, m_per_cell=m_per_cell)
        vm.add_sequence(seq.detected_masks, traj.poses)
    return Run(seq.name, method, space, traj, ms, vm)


def essential_baseline(frames: Sequence[np.ndarray], camera: Camera, truth: np.ndarray,
                       space: str = "gray", ratio: float = 0.8) -> motion.Trajectory:
    """The textbook OpenCV pipeline, given the true step lengths.

    SIFT on the whole frame, Lowe's ratio test, ``cv2.findEssentialMat`` (RANSAC, 1 px)
    and ``cv2.recoverPose`` for each frame pair; each unit translation is scaled to the
    true step length (the pipeline has no scale) and levelled with the camera's pitch.
    A pair with fewer than 8 matches, or no essential matrix, holds the pose.
    """
    import cv2

    sift = cv2.SIFT_create()
    p = math.radians(camera.pitch_deg)
    # Robot (x forward, y left, z up) from camera (x right, y down, z forward) axes.
    Rrc = np.array([[0.0, -math.sin(p), math.cos(p)], [-1.0, 0.0, 0.0], [0.0, -math.cos(p), -math.sin(p)]])
    feats = []
    for f in frames:
        g = (np.clip(motion.prepare_image(f, space) * 255 + 0.5, 0, 255)).astype(np.uint8)
        feats.append(sift.detectAndCompute(g, None))
    K = camera.K
    steps = np.hypot(*np.diff(np.asarray(truth)[:, :2], axis=0).T)
    ests = []
    matcher = cv2.BFMatcher(cv2.NORM_L2)
    for i in range(len(frames) - 1):
        (k1, d1), (k2, d2) = feats[i], feats[i + 1]
        good = []
        if d1 is not None and d2 is not None and len(k1) >= 2 and len(k2) >= 2:
            good = [m for m, n in (pr for pr in matcher.knnMatch(d1, d2, k=2) if len(pr) == 2)
                    if m.distance < ratio * n.distance]
        if len(good) < 8:
            ests.append(motion.MotionEstimate.failed(f"only {len(good)} SIFT matches"))
            continue
        a = np.float64([k1[m.queryIdx].pt for m in good])
        b = np.float64([k2[m.trainIdx].pt for m in good])
        E, mask = cv2.findEssentialMat(a, b, K, cv2.RANSAC, 0.999, 1.0)
        if E is None or E.shape != (3, 3):
            ests.append(motion.MotionEstimate.failed("no essential matrix"))
            continue
        n_in, R, t, _ = cv2.recoverPose(E, a, b, K, mask=mask)
        c = Rrc @ (-R.T @ t.ravel()) * steps[i]
        M = Rrc @ R.T @ Rrc.T
        ests.append(motion.MotionEstimate(float(c[0]), float(c[1]), math.atan2(M[1, 0], M[0, 0]),
                                          ok=True, inliers=int(n_in)))
    poses = motion.integrate_increments(np.array([e.increment for e in ests]).reshape(-1, 3))
    return motion.Trajectory(poses=poses, estimates=tuple(ests), method=ESSENTIAL_BASELINE, space=space)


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


def _pitch_source(r: Run) -> str:
    if r.method == "epipolar":
        obs = r.trajectory.observations
        return "held" if obs and all(o.held_normal for o in obs) else "estimated from the frames"
    if r.method == ESSENTIAL_BASELINE:
        return "given (levels the camera)"
    return "given"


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
            "kitti_t_pct": e.kitti_t_pct, "kitti_r_deg_per_m": e.kitti_r_deg_per_m,
            "heading_error_deg": float(np.degrees(
                (r.trajectory.poses[-1, 2] - seq.truth[-1, 2] + np.pi) % (2 * np.pi) - np.pi)),
            "heading_deg_per_m": e.heading_deg_per_m,
            "pitch_deg": (r.trajectory.pitch_deg if np.isfinite(r.trajectory.pitch_deg)
                          else float(seq.camera.pitch_deg)),
            "pitch_source": _pitch_source(r),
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
    spaces = sorted({r.space for r in runs}, key=["gray", "invariant"].index)
    fig, axes = plt.subplots(1, len(spaces), figsize=(5.5 * len(spaces), 4.6), squeeze=False)
    for ax, space in zip(axes[0], spaces):
        t = seq.truth
        plots.trajectories(ax, t, [(r.method, r.trajectory.poses, {"lw": 1.4}) for r in runs if r.space == space],
                           truth_style={"color": "k", "lw": 2.5, "alpha": 0.6})
        plots.start_end(ax, t[0], t[-1], ms=9, labels=("start", "end (truth)"))
        plots.ground_axes(ax, "x (m, forward at start)", "y (m, left at start)")
        ax.set_title(f"{title or seq.name}: {space}")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def figure_maps(seq: Drive, runs: list[Run], truth: ViewMap | None):
    """View maps of each run beside the true map; green = start, red = end (Figs 13, 16)."""
    panels = [(truth, seq.truth, "true masks at true poses")] if truth is not None else []
    panels += [(r.view_map, r.trajectory.poses, f"{r.method} ({r.space})") for r in runs
               if r.view_map is not None]
    fig, axes = plots.panel_grid(len(panels), 4, (4.2, 4.0))
    for ax, (vm, poses, title) in zip(axes, panels):
        plots.view_map(ax, vm, poses, title)
    fig.tight_layout()
    return fig


def figure_frames(seq: Drive, n: int = 4):
    """A few frames of the sequence with their detected path outlined."""
    idx = np.linspace(0, len(seq.frames) - 1, n).round().astype(int)
    fig, axes = plt.subplots(1, n, figsize=(3.2 * n, 2.6))
    for ax, i in zip(np.atleast_1d(axes), idx):
        plots.show_image(ax, seq.frames[i], f"frame {i}")
        if seq.detected_masks is not None:
            plots.outline(ax, seq.detected_masks[i], "yellow", lw=0.8)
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
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.2))
    plots.view_map(axes[0], binary, poses, f"binary (OR) {title}")
    im = plots.view_map(axes[1], cost, poses, f"cost (mean of observations) {title}",
                        image=np.where(cost.observed, cost.grid, np.nan), cmap="viridis", vmin=0, vmax=1,
                        track=False, background=None)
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
                methods: Sequence[str], *, synth_pitch_true_deg: float | None = None,
                kitti_pitch_truth_deg: float | None = None) -> dict:
    """Key figures: the best method's ATE / drift / map IoU, each method's ATE per space,
    and, where the runs hold them, the epipolar method's pitch and the KITTI comparison."""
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
    names = list(dict.fromkeys(list(methods) + list(synth_table.method)))
    for m in names:
        key = _key(m)
        for space in ("gray", "invariant"):
            v = _pick(synth_table, m, space, "ate_m")
            if v is not None:
                figs[f"ate_{key}_{space}_m"] = figure(round(v, 4), "m", note=f"synthetic, {m} on {space}")
                figs[f"drift_{key}_{space}_pct"] = figure(
                    round(_pick(synth_table, m, space, "drift_pct"), 3), "%", note=f"synthetic, {m} on {space}")
                figs[f"held_{key}_{space}"] = figure(
                    int(_pick(synth_table, m, space, "held_steps")), "steps", note=f"synthetic, {m} on {space}")
        v = _pick(synth_table, m, "gray", "ms_per_frame")
        if v is not None:
            figs[f"ms_per_frame_{key}"] = figure(round(v, 2), "ms",
                                                 note="whole pipeline in this run; see visnav bench motion")
    inv = [m for m in names if _pick(synth_table, m, "invariant", "ate_m") is not None
           and _pick(synth_table, m, "gray", "ate_m") is not None]
    if inv:
        figs["invariant_worse_count"] = figure(
            sum(_pick(synth_table, m, "invariant", "ate_m") > _pick(synth_table, m, "gray", "ate_m") for m in inv),
            "methods", note="estimators with a higher ATE on the invariant image than on gray")
        figs["invariant_compared_count"] = figure(len(inv), "methods", note="estimators run on both images")
    figs["drift_aim_pct"] = figure(DRIFT_AIM_PCT, "%", note="the epipolar method's aim on the synthetic drive")
    _pitch_figures(figs, "synth", synth_table, synth_pitch_true_deg,
                   "epipolar, from a level start", "the synthetic camera's pitch")
    if "synth_pitch_truth_deg" in figs:
        figs["synth_pitch_error_deg"] = figure(
            round(abs(figs["synth_pitch_estimated_deg"]["value"] - figs["synth_pitch_truth_deg"]["value"]), 3),
            "deg", note="estimated minus true pitch, magnitude")
        figs["pitch_tolerance_deg"] = figure(PITCH_TOLERANCE_DEG, "deg", note="the pitch error aimed for")
    if kitti_table is not None and not kitti_table.empty:
        kb = _best(kitti_table[kitti_table.method != ESSENTIAL_BASELINE])
        figs["kitti_best_method"] = figure(f"{kb.method}", "", note="lowest ATE on KITTI 06, the development "
                                           "drive (without the baseline)")
        figs["kitti_ate_best_m"] = figure(round(float(kb.ate_m), 4), "m", note="KITTI 06 frames 0-50")
        figs["kitti_drift_best_pct"] = figure(round(float(kb.drift_pct), 3), "%", note="KITTI 06 frames 0-50")
        figs["kitti_length_m"] = figure(round(float(kb.length_m), 2), "m", note="KITTI 06 true path length")
        for m in kitti_table.method.unique():
            key = _key(m)
            for col, name, unit, what in (("drift_pct", "drift_pct", "%", "end-point drift"),
                                          ("ate_m", "ate_m", "m", "ATE"),
                                          ("heading_error_deg", "heading_error_deg", "deg", "final heading error"),
                                          ("kitti_t_pct", "rel_t_pct", "%", "KITTI relative translation error"),
                                          ("ms_per_frame", "ms_per_frame", "ms", "wall time per frame in this run")):
                figs[f"kitti_{name}_{key}"] = figure(round(_pick(kitti_table, m, "gray", col), 4), unit,
                                                    note=f"KITTI 06, {m}: {what}")
        _pitch_figures(figs, "kitti", kitti_table, kitti_pitch_truth_deg,
                       f"epipolar, from calib.txt and {KITTI_HEIGHT_M:g} m",
                       "optical axis below the true direction of travel")
        figs["kitti_camera_height_m"] = figure(KITTI_HEIGHT_M, "m", note="KITTI setup: the only metric input")
        figs["kitti_drift_aim_pct"] = figure(KITTI_DRIFT_AIM_PCT, "%", note="the epipolar method's aim on KITTI")
        figs["kitti_heading_aim_deg"] = figure(KITTI_HEADING_AIM_DEG, "deg",
                                               note="the final heading error aimed for on KITTI")
        if "kitti_ms_per_frame_sift" in figs and figs["kitti_ms_per_frame_epipolar"]["value"] > 0:
            figs["kitti_sift_time_ratio"] = figure(
                round(figs["kitti_ms_per_frame_sift"]["value"] / figs["kitti_ms_per_frame_epipolar"]["value"], 2),
                "", note="SIFT's wall time per frame over the epipolar method's, this run")
    return figs


def _pitch_figures(figs: dict, prefix: str, table: pd.DataFrame, truth_deg: float | None,
                   note: str, truth_note: str) -> None:
    """Add ``<prefix>_pitch_estimated_deg`` (the epipolar run's) and ``<prefix>_pitch_truth_deg``."""
    v = _pick(table, "epipolar", "gray", "pitch_deg")
    if v is not None:
        figs[f"{prefix}_pitch_estimated_deg"] = figure(round(v, 3), "deg", note=note)
    if v is not None and truth_deg is not None:
        figs[f"{prefix}_pitch_truth_deg"] = figure(round(float(truth_deg), 3), "deg", note=truth_note)


def _key(method: str) -> str:
    return "essential_baseline" if method == ESSENTIAL_BASELINE else method


def _v(figs: dict, key: str) -> float | None:
    f = figs.get(key)
    return None if f is None else f["value"]


def kitti_camera_line(pitch_deg: float | None) -> str:
    """One line for the KITTI section: the camera height used and the pitch estimated."""
    pitch = "not estimated" if pitch_deg is None else f"{pitch_deg:.2f} deg, estimated by the epipolar method"
    return (f"KITTI camera: {KITTI_HEIGHT_M:g} m above the road (the KITTI setup; the only metric input), "
            f"pitch {pitch}")


def _synthetic_template(figs: dict, methods: Sequence[str]) -> tuple[list[str], dict]:
    lines: list[str] = []
    words: dict[str, str] = {}
    de, db = _v(figs, "drift_epipolar_gray_pct"), _v(figs, "drift_block_gray_pct")
    if de is not None:
        words["drift_verdict"] = "at or under" if de <= _v(figs, "drift_aim_pct") else "above"
        lines.append(
            "On the held-out synthetic drive ({length_m} m) the epipolar method drifted "
            "**{drift_epipolar_gray_pct} %** ({drift_verdict} the {drift_aim_pct} % aimed for)"
            + (", the block matcher {drift_block_gray_pct} % (ATE {ate_epipolar_gray_m} m against "
               "{ate_block_gray_m} m)" if db is not None else "") + ".")
        if "synth_pitch_error_deg" in figs:
            words["pitch_verdict"] = ("within" if _v(figs, "synth_pitch_error_deg") <= _v(figs, "pitch_tolerance_deg")
                                      else "outside")
            lines.append("Starting from a level guess it estimated the camera's pitch at "
                         "**{synth_pitch_estimated_deg}°** (true {synth_pitch_truth_deg}°, "
                         "{synth_pitch_error_deg}° off: {pitch_verdict} {pitch_tolerance_deg}°).")
    ranked = sorted(((m, _v(figs, f"ate_{_key(m)}_gray_m")) for m in methods), key=lambda x: (x[1] is None, x[1]))
    ranked = [m for m, a in ranked if a is not None]
    if ranked:
        lines.append("By ATE on gray: " + ", ".join(f"{m} {{ate_{_key(m)}_gray_m}} m" for m in ranked)
                     + (" (the OpenCV baseline is given the true scale)"
                        if ESSENTIAL_BASELINE in ranked else "") + ".")
    inv = [m for m in methods if f"ate_{_key(m)}_invariant_m" in figs and f"ate_{_key(m)}_gray_m" in figs]
    if inv and "invariant_worse_count" in figs:
        worse, n = _v(figs, "invariant_worse_count"), _v(figs, "invariant_compared_count")
        words["inv_word"] = "every" if worse == n else "no" if worse == 0 else ""
        head = "{inv_word}" if words["inv_word"] else "{invariant_worse_count} of {invariant_compared_count}"
        lines.append(
            "On the **invariant** image " + head + " estimator did worse than on gray ("
            + "; ".join(f"{m} {{ate_{_key(m)}_invariant_m}} m ATE, {{held_{_key(m)}_invariant}} held steps"
                        for m in inv)
            + ")" + (": the invariant image removes the cast shadows *and* the intensity texture the motion is "
                     "measured on." if words["inv_word"] == "every" else "."))
    return lines, words


def _kitti_template(figs: dict, methods: Sequence[str]) -> tuple[list[str], dict]:
    if _v(figs, "kitti_drift_pct_epipolar") is None:
        return ["KITTI was skipped in this run."], {}
    de, he = _v(figs, "kitti_drift_pct_epipolar"), _v(figs, "kitti_heading_error_deg_epipolar")
    words = {"aim_verdict": ("within" if de <= _v(figs, "kitti_drift_aim_pct")
                             and abs(he) <= _v(figs, "kitti_heading_aim_deg") else "outside")}
    out = ["On the KITTI 06 frames ({kitti_length_m} m; the development drive, which shaped the epipolar "
           "method, so this is not a held-out score), given only `calib.txt` and a "
           "{kitti_camera_height_m} m mounting height, the epipolar method estimated the pitch at "
           "**{kitti_pitch_estimated_deg}°**"
           + (" (the true direction of travel gives {kitti_pitch_truth_deg}°)" if "kitti_pitch_truth_deg" in figs else "")
           + ", drifted **{kitti_drift_pct_epipolar} %** and ended **{kitti_heading_error_deg_epipolar:abs}°** off "
           "the true heading: {aim_verdict} the {kitti_drift_aim_pct} % / {kitti_heading_aim_deg}° it was built for."]
    rows = [f"{m} {{kitti_drift_pct_{m}}} % ({{kitti_heading_error_deg_{m}:abs}}°)" for m in methods
            if m != "epipolar" and f"kitti_drift_pct_{m}" in figs]
    if rows:
        out.append("With that estimated pitch the thesis's top-down methods drift " + ", ".join(rows) + ".")
    db = _v(figs, "kitti_drift_pct_essential_baseline")
    if db is not None:
        words["baseline_cmp"] = "closer to the truth than" if de < db else "farther from the truth than"
        out.append("The textbook OpenCV pipeline (SIFT, `findEssentialMat`, `recoverPose`), **given the true "
                   "step lengths** because it has no scale of its own, drifts {kitti_drift_pct_essential_baseline} % "
                   "({kitti_heading_error_deg_essential_baseline:abs}° heading): the epipolar method, which finds "
                   "its scale and pitch itself, ends {baseline_cmp} it.")
    return out, words


def _sift_kitti_template(figs: dict) -> tuple[list[str], dict]:
    ds, de = _v(figs, "kitti_drift_pct_sift"), _v(figs, "kitti_drift_pct_epipolar")
    if ds is None or de is None or "kitti_sift_time_ratio" not in figs:
        return [], {}
    return (["On KITTI, SIFT on the ground region at the estimated pitch drifts {kitti_drift_pct_sift} %, "
             "{sift_cmp} than the epipolar method's {kitti_drift_pct_epipolar} %, at {kitti_sift_time_ratio} "
             "times its wall time per frame in this run ({kitti_ms_per_frame_sift} against "
             "{kitti_ms_per_frame_epipolar} ms; `visnav bench motion` has the timing proper)."],
            {"sift_cmp": "more" if ds > de else "less"})


def _reading(parts: list[tuple[list[str], dict]], figs: dict, sep: str = " "):
    from visnav.experiments._report import paragraph

    words: dict[str, str] = {}
    for _, w in parts:
        words.update(w)
    return paragraph("\n\n".join(sep.join(lines) for lines, _ in parts if lines), figs, **words)


def reading_synthetic(figs: dict, methods: Sequence[str]):
    """What the synthetic drive shows, rendered from the key figures (numbers and verdicts)."""
    return _reading([_synthetic_template(figs, methods)], figs)


def reading_kitti(figs: dict, methods: Sequence[str]):
    """What the KITTI comparison shows, rendered from the key figures."""
    return _reading([_kitti_template(figs, methods)], figs)


def reading_sift_kitti(figs: dict):
    """SIFT on KITTI beside the epipolar method (notebook 05), rendered from the key figures."""
    return _reading([_sift_kitti_template(figs)], figs)


def reading(figs: dict, methods: Sequence[str], kitti_methods: Sequence[str] | None = None,
            sift_kitti: bool = False):
    """The "Reading the results" paragraphs of notebooks 04 and 05 in one rendered Markdown:
    the synthetic drive, KITTI (``kitti_methods``, default ``methods``) and, for 05, SIFT
    on KITTI. Every number is a key figure; every verdict word is chosen by a comparison."""
    parts = [_synthetic_template(figs, methods),
             _kitti_template(figs, list(methods if kitti_methods is None else kitti_methods))]
    if sift_kitti:
        parts.append(_sift_kitti_template(figs))
    return _reading(parts, figs)


# --------------------------------------------------------------------------- KITTI, all methods


def kitti_comparison(n_frames: int | None, methods: Sequence[str], *, max_step_m: float = 2.0,
                     options: dict | None = None) -> tuple[Drive, list[Run], pd.DataFrame, float]:
    """Every method on the same KITTI 06 frames (the development drive), with the pitch
    estimated from the frames.

    The epipolar method runs first from a level camera and estimates the pitch; the
    top-down methods then run with that pitch (clipped at 0: the camera model has no
    upward tilt), and the OpenCV essential-matrix baseline with the true step lengths.
    These frames shaped the epipolar method (:data:`ODOMETRY_SPLIT`); the held-out drive is
    :func:`heldout_table`'s.

    Returns
    -------
    (drive at the estimated pitch, runs, score table, estimated pitch in degrees)
    """
    level = kitti_sequence(0.0, n_frames=n_frames)
    epi = run_method(level, "epipolar")
    pitch = float(epi.trajectory.pitch_deg)
    if not np.isfinite(pitch):
        raise ValueError(f"the epipolar method found no pitch on {n_frames} KITTI frames; give more frames")
    seq = kitti_sequence(max(0.0, pitch), n_frames=n_frames)
    seq = replace(seq, name=f"KITTI 06 (pitch {pitch:.2f} deg, estimated)")
    epi = replace(epi, sequence=seq.name)
    opts = {"block": {"max_step_m": max_step_m}, **(options or {})}
    others = [m for m in methods if m != "epipolar"] + [ESSENTIAL_BASELINE]
    runs = [epi] + run_all(seq, others, ["gray"], options=opts)
    return seq, runs, score_table(seq, runs), pitch


# --------------------------------------------------------------------------- thesis Figs 6 and 7


def figure_perspective(seq: Drive, index: int = 0, extent_m: tuple = (0.8, 6.0, -2.6, 2.6)):
    """Thesis Fig 6: a frame's path mask before and after the perspective correction."""
    from visnav.geometry import warp_to_ground

    if seq.detected_masks is None:
        raise ValueError(f"sequence {seq.name!r} has no path masks to warp")
    frame, mask = seq.frames[index], seq.detected_masks[index]
    top = warp_to_ground(mask, seq.camera, extent_m=extent_m, m_per_cell=0.02)
    x0, x1, y0, y1 = extent_m
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6), gridspec_kw={"width_ratios": [1.3, 1.3, 1]})
    plots.show_image(axes[0], frame, f"frame {index}", fontsize=10)
    plots.show_image(axes[1], mask, "path mask, camera view (before)", fontsize=10)
    # Row 0 of the raster is the far edge, column 0 the left edge.
    axes[2].imshow(np.asarray(top.data, float), cmap="gray", extent=(y1, y0, x0, x1))
    axes[2].set_title("after perspective correction (top-down, eq 9)", fontsize=10)
    axes[2].set_xlabel("y (m, left)")
    axes[2].set_ylabel("x (m, forward)")
    fig.tight_layout()
    return fig


def figure_accumulation(seq: Drive, poses: np.ndarray, title: str = "", stages: int = 4,
                        m_per_cell: float = 0.05):
    """Thesis Fig 7: the view map as the masks of more and more frames are placed in it."""
    if seq.detected_masks is None:
        raise ValueError(f"sequence {seq.name!r} has no path masks to place")
    n = len(seq.detected_masks)
    ends = sorted({max(1, int(round(n * k / stages))) for k in range(1, stages + 1)})
    fig, axes = plt.subplots(1, len(ends), figsize=(3.8 * len(ends), 3.8), squeeze=False)
    vm = ViewMap(seq.camera, m_per_cell=m_per_cell)
    done = 0
    for ax, end in zip(axes[0], ends):
        vm.add_sequence(seq.detected_masks[done:end], poses[done:end])
        done = end
        plots.view_map(ax, vm, poses[:end], f"{title} after {end} frame{'s' if end > 1 else ''}")
    fig.tight_layout()
    return fig


def pitch_table(synth: Drive, synth_table: pd.DataFrame, kitti_pitch_deg: float | None = None,
                kitti_truth_deg: float | None = None) -> pd.DataFrame:
    """The epipolar method's pitch estimates beside the truth (synthetic; KITTI when given)."""
    rows = [{"sequence": synth.name, "estimated_deg": _pick(synth_table, "epipolar", "gray", "pitch_deg"),
             "truth_deg": float(synth.camera.pitch_deg), "truth_from": "the synthetic camera"}]
    if kitti_pitch_deg is not None:
        rows.append({"sequence": "KITTI 06", "estimated_deg": float(kitti_pitch_deg),
                     "truth_deg": kitti_truth_deg, "truth_from": "optical axis vs true direction of travel"})
    out = pd.DataFrame(rows)
    out["error_deg"] = out.estimated_deg - out.truth_deg.astype(float)
    return out


# --------------------------------------------------------------------------- tracker choice

#: Trackers :func:`compare_trackers` measures for the epipolar method's relative pose.
TRACKERS = ("klt", "orb", "sift")


def _matches(tracker: str, vo: motion.EpipolarGroundOdometry, a: np.ndarray, b: np.ndarray):
    import cv2

    if tracker == "klt":
        return vo.tracks(a, vo.corners(a), b)
    det = cv2.ORB_create(nfeatures=vo.max_corners) if tracker == "orb" else cv2.SIFT_create(nfeatures=vo.max_corners)
    norm = cv2.NORM_HAMMING if tracker == "orb" else cv2.NORM_L2
    k1, d1 = det.detectAndCompute(a, None)
    k2, d2 = det.detectAndCompute(b, None)
    if d1 is None or d2 is None or len(k1) < 2 or len(k2) < 2:
        return np.zeros((0, 2)), np.zeros((0, 2))
    good = [m for m, n in (p for p in cv2.BFMatcher(norm).knnMatch(d1, d2, k=2) if len(p) == 2)
            if m.distance < 0.8 * n.distance]
    return (np.float64([k1[m.queryIdx].pt for m in good]).reshape(-1, 2),
            np.float64([k2[m.trainIdx].pt for m in good]).reshape(-1, 2))


def compare_trackers(drives: Sequence[Drive], trackers: Sequence[str] = TRACKERS) -> pd.DataFrame:
    """Error of the epipolar method's relative pose per frame pair, by tracker.

    Each tracker's correspondences (KLT: Shi-Tomasi corners tracked by pyramidal
    Lucas-Kanade, forward-backward checked; ORB or SIFT: detected in both frames,
    ratio-test matched) go through the same pose solver
    (:meth:`visnav.motion.EpipolarGroundOdometry.pose_from_tracks`), levelled with the
    drive camera's pitch; the errors are against the true increments. The choice in
    :mod:`visnav.motion` was made on ``[synthetic_sequence(30, seed) for seed in
    TRAINING_SEEDS]``.

    Returns
    -------
    DataFrame, one row per drive and tracker: ``rotation_error_deg`` and
    ``direction_error_deg`` (mean absolute, per pair), ``pairs_ok``, ``ms_per_pair``
    (correspondences only).
    """
    from visnav.se2 import relative as se2_relative

    rows = []
    for d in drives:
        vo = motion.EpipolarGroundOdometry(d.camera, estimate_pitch=False)
        grays = [vo.tracking_image(f) for f in d.frames]
        true = np.array([se2_relative(d.truth[i], d.truth[i + 1]) for i in range(len(d.frames) - 1)])
        for tr in trackers:
            rot, dirs, ms, ok = [], [], [], 0
            for i in range(len(grays) - 1):
                t0 = time.perf_counter()
                a, b = _matches(tr, vo, grays[i], grays[i + 1])
                ms.append((time.perf_counter() - t0) * 1e3)
                pose = vo.pose_from_tracks(a, b) if len(a) else "no correspondences"
                if isinstance(pose, str):
                    continue
                R, t = pose[0], pose[1]
                inc = vo.robot_increment(R, t)
                if inc[0] < 0:  # the sign of t is the ground fit's to settle; the car drives forward
                    inc = vo.robot_increment(R, -t)
                ok += 1
                rot.append(abs(np.degrees(inc[2] - true[i, 2])))
                dirs.append(abs(np.degrees(np.arctan2(inc[1], inc[0]) - np.arctan2(true[i, 1], true[i, 0]))))
            rows.append({"drive": d.name, "tracker": tr, "rotation_error_deg": float(np.mean(rot)) if rot else np.nan,
                         "direction_error_deg": float(np.mean(dirs)) if dirs else np.nan,
                         "pairs_ok": ok, "pairs": len(grays) - 1, "ms_per_pair": float(np.median(ms))})
    return pd.DataFrame(rows)


# --------------------------------------------------------------------------- held-out drives, scale


def heldout_runs(names: Sequence[str] | None = None) -> list[tuple[Drive, list[Run]]]:
    """The frozen epipolar method (and the OpenCV baseline given the true steps) on each
    held-out drive, with the intrinsics and :data:`KITTI_HEIGHT_M` as the only inputs.

    The method starts from a level camera and estimates the pitch, as ``visnav odometry
    FRAMES --camera calib.txt --height-m 1.65`` does. Nothing is chosen here: the drives
    are scored, never tuned on.
    """
    out = []
    for name in (ODOMETRY_SPLIT["held_out"] if names is None else names):
        d = kitti_drive(name, pitch_deg=0.0)
        out.append((d, [run_method(d, "epipolar"), run_method(d, ESSENTIAL_BASELINE)]))
    return out


def heldout_table(runs: list[tuple[Drive, list[Run]]]) -> pd.DataFrame:
    """Scores of :func:`heldout_runs`: drift, final heading error and per metre, RPE,
    KITTI relative error, estimated and true length, one row per drive and method."""
    tables = []
    for d, rs in runs:
        t = score_table(d, rs)
        t.insert(1, "frames", len(d.frames))
        t["length_est_m"] = [float(np.sum(np.hypot(*np.diff(r.trajectory.poses[:, :2], axis=0).T))) for r in rs]
        tables.append(t)
    return pd.concat(tables, ignore_index=True)


def step_length_table(drives: Sequence[Drive]) -> pd.DataFrame:
    """Scale diagnosis: each step's estimated length beside the true one, per frame.

    The epipolar method runs twice on every drive from a level start: as it is
    (``speed_check=True``: a step whose speed jumps is refitted from, or borrows, the
    recent speed) and with each step's own scale integrated raw (``speed_check=False``,
    the method before the speed check). ``error_pct`` is estimated over true minus one.
    """
    from visnav.metrics.trajectory import step_lengths

    rows = []
    for d in drives:
        cam = replace(d.camera, pitch_deg=0.0)
        for check in (False, True):
            traj = motion.estimate_trajectory(d.frames, cam, "epipolar", speed_check=check)
            est, true = step_lengths(traj.poses, d.truth)
            obs = list(traj.observations)
            for i, (e_m, t_m) in enumerate(zip(est, true)):
                o = obs[i] if i < len(obs) else None
                rows.append({"drive": d.name, "variant": "speed check" if check else "own scale (before)",
                             "frame": i + 1, "true_step_m": float(t_m), "est_step_m": float(e_m),
                             "error_pct": 100.0 * (e_m / t_m - 1.0) if t_m > 0 else np.nan,
                             "borrowed": bool(o.borrowed) if o is not None else False})
    return pd.DataFrame(rows)


def step_length_summary(table: pd.DataFrame) -> pd.DataFrame:
    """Per drive and variant: steps, mean and standard deviation of the step-length error
    (percent), its largest magnitude, and how many steps borrowed the recent speed."""
    g = table.groupby(["drive", "variant"], sort=False)
    return pd.DataFrame({
        "steps": g.size(),
        "error_mean_pct": g.error_pct.mean(),
        "error_sd_pct": g.error_pct.std(ddof=1),
        "error_max_abs_pct": g.error_pct.apply(lambda x: float(np.nanmax(np.abs(x)))),
        "borrowed_steps": g.borrowed.sum().astype(int),
    }).reset_index()


def figure_step_lengths(table: pd.DataFrame):
    """Estimated over true step length per frame, one panel per drive, both variants."""
    drives = list(dict.fromkeys(table.drive))
    fig, axes = plt.subplots(1, len(drives), figsize=(6.2 * len(drives), 3.4), squeeze=False)
    for ax, name in zip(axes[0], drives):
        sel = table[table.drive == name]
        for variant, style in (("own scale (before)", dict(color="0.6", ls="--")),
                               ("speed check", dict(color="C0"))):
            v = sel[sel.variant == variant]
            ax.plot(v.frame, v.est_step_m / v.true_step_m, marker=".", label=variant, **style)
        ax.axhline(1.0, color="k", lw=0.8)
        ax.set_title(name, fontsize=9)
        ax.set_xlabel("frame")
        ax.set_ylabel("estimated / true step length")
        ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def heldout_figures(table: pd.DataFrame, steps: pd.DataFrame | None = None) -> dict:
    """Key figures of the held-out drives (``heldout_*``) and of the scale diagnosis."""
    figs: dict = {}
    for name in table.sequence.unique():
        sel = table[table.sequence == name]
        epi = sel[sel.method == "epipolar"].iloc[0]
        figs["heldout_drive"] = figure(str(name), "", note="scored once with every setting frozen")
        figs["heldout_drives"] = figure(int(table.sequence.nunique()), "drives", note="held-out drives scored")
        figs["heldout_frames"] = figure(int(epi.frames), "frames", note="held-out drive")
        figs["heldout_length_m"] = figure(round(float(epi.length_m), 3), "m", note="true path length")
        figs["heldout_length_est_m"] = figure(round(float(epi.length_est_m), 3), "m",
                                              note="epipolar: estimated path length")
        for col, key, unit, what in (("drift_pct", "drift_pct", "%", "end-point drift"),
                                     ("heading_error_deg", "heading_error_deg", "deg", "final heading error"),
                                     ("heading_deg_per_m", "heading_deg_per_m", "deg/m", "heading error per metre"),
                                     ("rpe_m", "rpe_m", "m", "RPE per frame, RMS translation"),
                                     ("rpe_deg", "rpe_deg", "deg", "RPE per frame, RMS rotation"),
                                     ("kitti_t_pct", "kitti_t_pct", "%", "KITTI relative translation error"),
                                     ("kitti_r_deg_per_m", "kitti_r_deg_per_m", "deg/m",
                                      "KITTI relative rotation error"),
                                     ("pitch_deg", "pitch_deg", "deg", "pitch estimated")):
            for method, mk in (("epipolar", "epipolar"), (ESSENTIAL_BASELINE, "essential_baseline")):
                row = sel[sel.method == method]
                if not row.empty and (method == "epipolar" or col in ("drift_pct", "heading_error_deg")):
                    figs[f"heldout_{key}_{mk}"] = figure(round(float(row[col].iloc[0]), 4), unit,
                                                         note=f"held-out drive, {method}: {what}")
        break  # one held-out drive in the split; more would need their own keys
    figs["heldout_drift_aim_pct"] = figure(HELDOUT_DRIFT_AIM_PCT, "%", note="aim on drives never tuned on")
    figs["heldout_heading_aim_deg"] = figure(HELDOUT_HEADING_AIM_DEG, "deg", note="aim on drives never tuned on")
    if steps is not None and not steps.empty:
        summ = step_length_summary(steps)
        for _, r in summ.iterrows():
            split = "heldout" if "held-out" in r.drive else "dev"
            v = "raw" if r.variant.startswith("own") else "checked"
            figs[f"{split}_step_error_mean_pct_{v}"] = figure(round(float(r.error_mean_pct), 3), "%",
                                                              note=f"{r.drive}, {r.variant}: mean step-length error")
            figs[f"{split}_step_error_sd_pct_{v}"] = figure(round(float(r.error_sd_pct), 3), "%",
                                                            note=f"{r.drive}, {r.variant}: sd over {int(r.steps)} steps")
            figs[f"{split}_borrowed_steps_{v}"] = figure(int(r.borrowed_steps), "steps",
                                                         note=f"{r.drive}, {r.variant}")
    return figs


def reading_heldout(figs: dict):
    """The held-out paragraph: the frozen method's scores against the aims (rendered)."""
    from visnav.experiments._report import paragraph

    if "heldout_drift_pct_epipolar" not in figs:
        return paragraph("The held-out drive was not run.", figs)
    d, h = figs["heldout_drift_pct_epipolar"]["value"], figs["heldout_heading_error_deg_epipolar"]["value"]
    words = {
        "drift_verdict": "within" if d <= figs["heldout_drift_aim_pct"]["value"] else "outside",
        "heading_verdict": "within" if abs(h) <= figs["heldout_heading_aim_deg"]["value"] else "outside",
    }
    text = ("On the held-out KITTI drive ({heldout_frames} frames, {heldout_length_m} m; n = {heldout_drives} drive), "
            "scored once with every setting frozen and given only the intrinsics and a {kitti_camera_height_m} m "
            "height, the epipolar method drifted **{heldout_drift_pct_epipolar} %** ({drift_verdict} the "
            "{heldout_drift_aim_pct} % aimed for) and ended **{heldout_heading_error_deg_epipolar:abs}°** off the "
            "true heading ({heading_verdict} {heldout_heading_aim_deg}°; {heldout_heading_deg_per_m_epipolar}°/m). "
            "It estimated {heldout_length_est_m} m for the true {heldout_length_m} m; the per-frame RPE is "
            "{heldout_rpe_m_epipolar} m and {heldout_rpe_deg_epipolar}° (RMS), the KITTI relative error over fifths "
            "of the path {heldout_kitti_t_pct_epipolar} % and {heldout_kitti_r_deg_per_m_epipolar}°/m. The OpenCV "
            "pipeline, given the true step lengths, drifted {heldout_drift_pct_essential_baseline} % "
            "({heldout_heading_error_deg_essential_baseline:abs}° heading).")
    if "kitti_camera_height_m" not in figs:
        figs = {**figs, "kitti_camera_height_m": figure(KITTI_HEIGHT_M, "m", note="KITTI setup")}
    return paragraph(text, figs, **words)


# --------------------------------------------------------------------------- SIFT contrast threshold


def keypoints_in_path(drive: Drive, contrast_threshold: float, frames: Sequence[int] | None = None) -> np.ndarray:
    """SIFT keypoints found inside the detected path mask and the ground region, per frame
    (gray image), at ``contrast_threshold``: what the ``sift`` method matches."""
    if drive.detected_masks is None:
        raise ValueError(f"drive {drive.name!r} has no detected path masks")
    est = motion.estimator("sift", "gray", drive.camera, None, {"contrast_threshold": contrast_threshold})
    idx = range(len(drive.frames)) if frames is None else frames
    return np.array([est.prepare(drive.frames[i], drive.detected_masks[i], f"frame {i}").n for i in idx])


#: Lowe's SIFT contrast threshold (OpenCV's default).
LOWE_CONTRAST_THRESHOLD = 0.04


def keypoint_figures(at_lowe: np.ndarray, at_setting: np.ndarray, setting: float) -> dict:
    """Key figures of the keypoint counts inside the path: median, least and most per frame
    at Lowe's threshold and at the notebook's ``contrast_threshold``."""
    figs = {"sift_contrast_threshold": figure(float(setting), "", note="notebook setting"),
            "sift_contrast_lowe": figure(LOWE_CONTRAST_THRESHOLD, "", note="Lowe's default"),
            "sift_frames_counted": figure(int(len(at_setting)), "frames", note="frames whose keypoints were counted")}
    for key, kp in (("lowe", at_lowe), ("setting", at_setting)):
        kp = np.asarray(kp)
        figs[f"sift_keypoints_median_{key}"] = figure(float(np.median(kp)), "keypoints", note="inside the path, per frame")
        figs[f"sift_keypoints_min_{key}"] = figure(int(kp.min()), "keypoints", note="inside the path, per frame")
        figs[f"sift_keypoints_max_{key}"] = figure(int(kp.max()), "keypoints", note="inside the path, per frame")
    return figs


def reading_keypoints(at_lowe: np.ndarray, at_setting: np.ndarray, setting: float):
    """One rendered sentence: keypoints inside the path at Lowe's threshold and at the setting."""
    from visnav.experiments._report import paragraph

    figs = keypoint_figures(at_lowe, at_setting, setting)
    return paragraph("Inside the detected path, over {sift_frames_counted} frames of this drive, SIFT finds "
                     "{sift_keypoints_min_lowe} to {sift_keypoints_max_lowe} keypoints per frame (median "
                     "{sift_keypoints_median_lowe}) at Lowe's threshold {sift_contrast_lowe}, and "
                     "{sift_keypoints_min_setting} to {sift_keypoints_max_setting} (median "
                     "{sift_keypoints_median_setting}) at this notebook's {sift_contrast_threshold}.", figs)


def sift_contrast_sweep(thresholds: Sequence[float] = SIFT_CONTRAST_CANDIDATES,
                        seeds: Sequence[int] = TRAINING_SEEDS, n_frames: int = 30) -> pd.DataFrame:
    """The ``sift`` method (inside the detected path, gray, ratio 0.8) on the synthetic
    training drives at each contrast threshold: keypoints per frame, held steps, ATE, drift.

    Only the training split is used (:data:`TRAINING_SEEDS`); :func:`choose_sift_contrast`
    picks the default from this table.
    """
    rows = []
    for seed in seeds:
        d = synthetic_sequence(n_frames=n_frames, seed=seed)
        for th in thresholds:
            r = run_method(d, "sift", "gray", use_masks=True, contrast_threshold=float(th), ratio=0.8)
            e = trajectory_errors(r.trajectory.poses, d.truth)
            kp = keypoints_in_path(d, float(th))
            rows.append({"seed": seed, "contrast_threshold": float(th), "keypoints_median": float(np.median(kp)),
                         "keypoints_min": int(kp.min()), "keypoints_max": int(kp.max()),
                         "held_steps": int(sum(not s.ok for s in r.trajectory.estimates)),
                         "steps": len(r.trajectory.estimates), "ate_m": e.ate_m, "drift_pct": e.drift_pct})
    return pd.DataFrame(rows)


def choose_sift_contrast(table: pd.DataFrame) -> float:
    """The threshold with the lowest mean ATE over the training drives (ties: the larger)."""
    mean = table.groupby("contrast_threshold").ate_m.mean()
    best = mean.min()
    return float(max(th for th, v in mean.items() if v <= best * (1 + 1e-9)))


def _main(argv: Sequence[str] | None = None) -> int:
    import argparse
    import sys

    p = argparse.ArgumentParser(prog="python -m visnav.experiments.odometry",
                                description="Re-derive the odometry notebooks' data-chosen settings "
                                            "on the training drives.")
    sub = p.add_subparsers(dest="command", required=True)
    c = sub.add_parser("sift-contrast", help="SIFT contrast threshold of notebooks 05 and 06")
    c.add_argument("--frames", type=int, default=30, help="frames per training drive (default 30)")
    c.add_argument("--out", metavar="CSV", help="also write the table here")
    args = p.parse_args(argv)
    if args.frames < 3:
        print(f"--frames must be at least 3, got {args.frames}", file=sys.stderr)
        return 2
    table = sift_contrast_sweep(n_frames=args.frames)
    print(table.to_string(index=False))
    print(f"chosen contrast_threshold: {choose_sift_contrast(table):g} "
          f"(lowest mean ATE over training seeds {', '.join(map(str, TRAINING_SEEDS))})")
    if args.out:
        from visnav._io import atomic_path

        with atomic_path(args.out) as tmp:
            table.to_csv(tmp, index=False)
    return 0


if __name__ == "__main__":  # pragma: no cover - the re-derivation command
    raise SystemExit(_main())
