"""Trajectory and map scores: ATE, RPE per metre, end-point drift and map IoU.

Poses are (T, 3) arrays of ``(x, y, theta)`` in metres and radians, x forward and y left
at the start pose. The estimate and the truth are compared frame by frame (row ``i`` of
one is the same instant as row ``i`` of the other).

Conventions
-----------
* **ATE** (absolute trajectory error) is the RMS position error after the rigid 2-D
  alignment (rotation + translation, no scale) that minimises it: Umeyama's closed form
  [1]_ restricted to SE(2). It measures the shape of the path, not where it starts.
* **RPE** (relative pose error) compares the motion over ``delta`` frames: the estimate's
  relative pose ``inv(P_i) P_{i+delta}`` against the truth's, and reports the RMS
  translation error, the RMS rotation error and the translation error per metre travelled
  (total relative translation error over total true distance of those segments).
* **Heading error** is the final heading of the estimate minus the truth's, both in
  their start frames; per metre, its magnitude over the true path length.
* **Drift** is the end-point position error over the distance travelled, with both
  trajectories expressed in their own start frame (no alignment), as a percentage.
* **KITTI relative error** (:func:`kitti_relative_error`) is the KITTI odometry
  benchmark's measure: over sub-sequences of 100, 200, ..., 800 m (shorter paths: fifths
  of their length), the mean translation error in percent and rotation error in degrees
  per metre.
* **Map IoU** compares two occupancy maps on the world frame of the start pose: both are
  placed on the union of their extents (a cell outside a map's extent is "not path") and
  the IoU of the path cells is taken. No alignment is done, so drift shows in the score.

References
----------
.. [1] S. Umeyama, "Least-squares estimation of transformation parameters between two
   point patterns", IEEE TPAMI 13(4), 1991.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

# Trajectory files (TUM, KITTI, CSV) are read here too, so scores start from a file.
from visnav.io import TimedPoses, associate, read_trajectory
from visnav.se2 import relative_unchecked, wrap_angle

__all__ = [
    "TimedPoses",
    "TrajectoryErrors",
    "align_se2",
    "absolute_trajectory_error",
    "relative_pose_error",
    "end_point_drift",
    "path_length",
    "trajectory_errors",
    "final_heading_error",
    "relative_pose_errors",
    "step_lengths",
    "KITTI_LENGTHS_M",
    "KittiRelativeError",
    "kitti_relative_error",
    "map_iou",
    "associate",
    "read_trajectory",
]


def _check_poses(poses: Any, name: str) -> np.ndarray:
    arr = np.asarray(poses, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise ValueError(f"{name} must be a (T, 3) array of (x, y, theta), got shape {arr.shape}")
    if arr.shape[0] < 1:
        raise ValueError(f"{name} must hold at least one pose, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must hold finite values, got a NaN or inf")
    return arr


def _check_pair(est: Any, truth: Any) -> tuple[np.ndarray, np.ndarray]:
    e = _check_poses(est, "est")
    t = _check_poses(truth, "truth")
    if e.shape != t.shape:
        raise ValueError(f"est and truth must have the same shape, got {e.shape} and {t.shape}")
    return e, t


@dataclass(frozen=True)
class TrajectoryErrors:
    """All trajectory scores of one estimate against the truth.

    Attributes
    ----------
    ate_m : float
        RMS position error after SE(2) alignment, metres.
    rpe_m : float
        RMS relative translation error over ``delta`` frames, metres.
    rpe_deg : float
        RMS relative rotation error over ``delta`` frames, degrees.
    rpe_per_m : float
        Relative translation error per metre travelled (dimensionless; x100 for %).
    drift_pct : float
        End-point position error over the true path length, percent.
    end_error_m : float
        End-point position error in the start frame, metres.
    length_m : float
        True path length, metres.
    kitti_t_pct, kitti_r_deg_per_m : float
        KITTI-style relative translation (percent) and rotation (degrees per metre)
        error, :func:`kitti_relative_error` with its default lengths.
    heading_error_deg : float
        Final heading error, estimate minus truth in their start frames, degrees in
        (-180, 180] (:func:`final_heading_error`).
    heading_deg_per_m : float
        Its magnitude over the true path length, degrees per metre (0 when the truth
        does not move).
    """

    ate_m: float
    rpe_m: float
    rpe_deg: float
    rpe_per_m: float
    drift_pct: float
    end_error_m: float
    length_m: float
    kitti_t_pct: float = float("nan")
    kitti_r_deg_per_m: float = float("nan")
    heading_error_deg: float = float("nan")
    heading_deg_per_m: float = float("nan")


def path_length(poses: Any) -> float:
    """Length of the polyline through the poses' positions, metres."""
    p = _check_poses(poses, "poses")
    return float(np.sum(np.hypot(*np.diff(p[:, :2], axis=0).T))) if len(p) > 1 else 0.0


def align_se2(est: Any, truth: Any) -> tuple[np.ndarray, float, np.ndarray]:
    """Rigid 2-D alignment of the estimate's positions onto the truth's.

    Parameters
    ----------
    est, truth : (T, 3) array_like
        Poses ``(x, y, theta)``; only the positions enter the fit.

    Returns
    -------
    aligned : (T, 3) float ndarray
        The estimate moved by the best rotation and translation (headings rotated too).
    angle : float
        The rotation applied, radians.
    shift : (2,) float ndarray
        The translation applied after the rotation, metres.
    """
    e, t = _check_pair(est, truth)
    me, mt = e[:, :2].mean(axis=0), t[:, :2].mean(axis=0)
    a, b = e[:, :2] - me, t[:, :2] - mt
    # For SE(2) the Umeyama SVD reduces to one angle: atan2 of the summed cross and dot.
    cross = float(np.sum(a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]))
    dot = float(np.sum(a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1]))
    angle = float(np.arctan2(cross, dot)) if (cross or dot) else 0.0
    c, s = np.cos(angle), np.sin(angle)
    R = np.array([[c, -s], [s, c]])
    shift = mt - R @ me
    aligned = np.empty_like(e)
    aligned[:, :2] = e[:, :2] @ R.T + shift
    aligned[:, 2] = wrap_angle(e[:, 2] + angle)
    return aligned, angle, shift


def absolute_trajectory_error(est: Any, truth: Any, align: bool = True) -> float:
    """RMS position error (metres) after SE(2) alignment (``align=False``: in start frames)."""
    e, t = _check_pair(est, truth)
    if align:
        e = align_se2(e, t)[0]
    else:
        e, t = relative_unchecked(e[0], e), relative_unchecked(t[0], t)
    return float(np.sqrt(np.mean(np.sum((e[:, :2] - t[:, :2]) ** 2, axis=1))))


def relative_pose_error(est: Any, truth: Any, delta: int = 1) -> tuple[float, float, float]:
    """Relative pose error over ``delta`` frames.

    Returns
    -------
    rpe_m : float
        RMS relative translation error, metres.
    rpe_deg : float
        RMS relative rotation error, degrees.
    rpe_per_m : float
        Summed relative translation error over summed true segment length (0 when the
        truth does not move).
    """
    e, t = _check_pair(est, truth)
    if isinstance(delta, bool) or not isinstance(delta, (int, np.integer)) or delta < 1:
        raise ValueError(f"delta must be an integer >= 1, got {delta!r}")
    if len(e) <= delta:
        return 0.0, 0.0, 0.0
    re = relative_unchecked(e[:-delta], e[delta:])
    rt = relative_unchecked(t[:-delta], t[delta:])
    err = np.hypot(re[:, 0] - rt[:, 0], re[:, 1] - rt[:, 1])
    rot = np.degrees(np.abs(wrap_angle(re[:, 2] - rt[:, 2])))
    dist = float(np.sum(np.hypot(rt[:, 0], rt[:, 1])))
    per_m = float(np.sum(err) / dist) if dist > 0 else 0.0
    return float(np.sqrt(np.mean(err**2))), float(np.sqrt(np.mean(rot**2))), per_m


def end_point_drift(est: Any, truth: Any) -> tuple[float, float]:
    """End-point error (metres) and that error over the true path length (percent)."""
    e, t = _check_pair(est, truth)
    e, t = relative_unchecked(e[0], e), relative_unchecked(t[0], t)
    err = float(np.hypot(*(e[-1, :2] - t[-1, :2])))
    length = path_length(t)
    return err, (100.0 * err / length if length > 0 else 0.0)


def trajectory_errors(est: Any, truth: Any, delta: int = 1) -> TrajectoryErrors:
    """Every score of :class:`TrajectoryErrors` for one estimate."""
    e, t = _check_pair(est, truth)
    rpe_m, rpe_deg, per_m = relative_pose_error(e, t, delta)
    end_m, drift = end_point_drift(e, t)
    kre = kitti_relative_error(e, t)
    heading = final_heading_error(e, t)
    length = path_length(t)
    return TrajectoryErrors(
        ate_m=absolute_trajectory_error(e, t),
        rpe_m=rpe_m,
        rpe_deg=rpe_deg,
        rpe_per_m=per_m,
        drift_pct=drift,
        end_error_m=end_m,
        length_m=length,
        kitti_t_pct=kre.translation_pct,
        kitti_r_deg_per_m=kre.rotation_deg_per_m,
        heading_error_deg=heading,
        heading_deg_per_m=abs(heading) / length if length > 0 else 0.0,
    )


def final_heading_error(est: Any, truth: Any) -> float:
    """Heading of the estimate's last pose minus the truth's, both in their start frames.

    Returns
    -------
    float
        Degrees in (-180, 180]; positive when the estimate turned further counter-clockwise.
    """
    e, t = _check_pair(est, truth)
    de = wrap_angle(e[-1, 2] - e[0, 2])
    dt = wrap_angle(t[-1, 2] - t[0, 2])
    return float(np.degrees(wrap_angle(de - dt)))


def relative_pose_errors(est: Any, truth: Any, delta: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Per-frame relative pose error over ``delta`` frames (the terms :func:`relative_pose_error` sums).

    Returns
    -------
    translation_m : (T - delta,) float ndarray
        Length of the difference between the estimate's and the truth's relative
        translation from frame i to frame i + delta, metres.
    rotation_deg : (T - delta,) float ndarray
        Signed difference of their relative headings, degrees (estimate minus truth).
    """
    e, t = _check_pair(est, truth)
    if isinstance(delta, bool) or not isinstance(delta, (int, np.integer)) or delta < 1:
        raise ValueError(f"delta must be an integer >= 1, got {delta!r}")
    if len(e) <= delta:
        return np.zeros(0), np.zeros(0)
    re = relative_unchecked(e[:-delta], e[delta:])
    rt = relative_unchecked(t[:-delta], t[delta:])
    return (np.hypot(re[:, 0] - rt[:, 0], re[:, 1] - rt[:, 1]),
            np.degrees(wrap_angle(re[:, 2] - rt[:, 2])))


def step_lengths(est: Any, truth: Any) -> tuple[np.ndarray, np.ndarray]:
    """Length of every step (frame i to i + 1) of the estimate and of the truth.

    Returns
    -------
    est_m, truth_m : (T - 1,) float ndarray
        Metres; the scale diagnosis compares them frame by frame.
    """
    e, t = _check_pair(est, truth)
    return np.hypot(*np.diff(e[:, :2], axis=0).T), np.hypot(*np.diff(t[:, :2], axis=0).T)


#: Sub-sequence lengths of the KITTI odometry benchmark, metres.
KITTI_LENGTHS_M = (100.0, 200.0, 300.0, 400.0, 500.0, 600.0, 700.0, 800.0)


@dataclass(frozen=True)
class KittiRelativeError:
    """KITTI-style relative error of one estimate.

    Attributes
    ----------
    translation_pct : float
        Mean translation error over the sub-sequences, percent of their length.
    rotation_deg_per_m : float
        Mean rotation error over the sub-sequences, degrees per metre.
    lengths_m : tuple of float
        The sub-sequence lengths used.
    segments : int
        How many sub-sequences were scored (NaN errors when 0).
    """

    translation_pct: float
    rotation_deg_per_m: float
    lengths_m: tuple[float, ...]
    segments: int


def kitti_relative_error(est: Any, truth: Any, lengths_m: Any = None, step: int = 10) -> KittiRelativeError:
    """Relative error over sub-sequences of fixed length, as the KITTI odometry benchmark.

    From every ``step``-th frame, for each length L, the first later frame at least L
    metres further along the true path closes a sub-sequence; its error is the relative
    pose of the estimate over the sub-sequence composed with the inverse of the truth's.
    The translation error (its length over L) and the rotation error (its angle over L)
    are averaged over all sub-sequences. This is the devkit's measure in SE(2).

    Parameters
    ----------
    est, truth : (T, 3) array_like
        Poses ``(x, y, theta)``.
    lengths_m : sequence of float, optional
        Sub-sequence lengths. By default KITTI's (:data:`KITTI_LENGTHS_M`) that fit in the
        true path; for a path shorter than 100 m, a fifth, two, three and four fifths of
        its length.
    step : int
        Frames between sub-sequence starts (KITTI: 10).

    Returns
    -------
    KittiRelativeError
    """
    e, t = _check_pair(est, truth)
    if isinstance(step, bool) or not isinstance(step, (int, np.integer)) or step < 1:
        raise ValueError(f"step must be an integer >= 1, got {step!r}")
    dist = np.r_[0.0, np.cumsum(np.hypot(*np.diff(t[:, :2], axis=0).T))] if len(t) > 1 else np.zeros(1)
    total = float(dist[-1])
    if lengths_m is None:
        fit = tuple(L for L in KITTI_LENGTHS_M if L <= total)
        lengths = fit or tuple(round(total * k / 5.0, 3) for k in (1, 2, 3, 4))
    else:
        lengths = tuple(float(L) for L in np.atleast_1d(np.asarray(lengths_m, dtype=float)))
        if not lengths or any(not (L > 0 and np.isfinite(L)) for L in lengths):
            raise ValueError(f"lengths_m must be positive finite lengths, got {lengths_m!r}")
    t_err, r_err = [], []
    for first in range(0, len(t), step):
        for L in lengths:
            if L <= 0:
                continue
            last = int(np.searchsorted(dist, dist[first] + L))
            if last >= len(t):
                continue
            re = relative_unchecked(e[first], e[last])
            rt = relative_unchecked(t[first], t[last])
            err = relative_unchecked(rt, re)  # the error pose inv(rt) re
            t_err.append(float(np.hypot(err[0], err[1])) / L)
            r_err.append(float(np.degrees(abs(wrap_angle(err[2])))) / L)
    if not t_err:
        return KittiRelativeError(float("nan"), float("nan"), lengths, 0)
    return KittiRelativeError(100.0 * float(np.mean(t_err)), float(np.mean(r_err)), lengths, len(t_err))


def _map_parts(m: Any, name: str) -> tuple[np.ndarray, np.ndarray, float]:
    """(bool grid, world xy of cell (0, 0) centre, metres per cell) of a map-like object."""
    if hasattr(m, "grid") and hasattr(m, "m_per_cell") and hasattr(m, "origin"):
        grid = np.asarray(m.grid)
        origin = np.asarray(m.origin, dtype=float)
        mpc = float(m.m_per_cell)
    else:
        raise ValueError(
            f"{name} must be a map with grid, origin and m_per_cell attributes, got {type(m).__name__}"
        )
    if grid.ndim != 2:
        raise ValueError(f"{name}.grid must be 2-D, got shape {grid.shape}")
    return grid > (0.5 if grid.dtype != bool else 0), origin, mpc


def map_iou(map: Any, truth_map: Any) -> float:
    """IoU of the path cells of two maps on the world frame of the start pose.

    Parameters
    ----------
    map, truth_map : ViewMap-like
        Objects with ``grid`` (R, C) (bool, or float thresholded at 0.5 as a probability of
        path: invert a cost map, where 0 = path, before scoring it),
        ``origin`` (world ``(x, y)`` of cell (0, 0), metres) and ``m_per_cell``, in the
        layout of :class:`visnav.mapping.ViewMap` (column = x, row = -y). Both must share
        ``m_per_cell``; their extents need not match.

    Returns
    -------
    float
        ``|A & B| / |A | B|`` over the union of both extents; 1.0 when both are empty.
    """
    a, oa, ma = _map_parts(map, "map")
    b, ob, mb = _map_parts(truth_map, "truth_map")
    if not np.isclose(ma, mb):
        raise ValueError(f"map and truth_map must share m_per_cell, got {ma} and {mb}")
    # Cell (r, c) of a map sits at world (x0 + c m, y0 - r m); find integer offsets.
    off_b = np.array([(oa[1] - ob[1]) / ma, (ob[0] - oa[0]) / ma])  # (rows, cols) of b in a
    off_b = np.round(off_b).astype(int)
    r0 = min(0, off_b[0]); c0 = min(0, off_b[1])
    r1 = max(a.shape[0], off_b[0] + b.shape[0]); c1 = max(a.shape[1], off_b[1] + b.shape[1])
    A = np.zeros((r1 - r0, c1 - c0), bool)
    B = np.zeros_like(A)
    A[-r0:-r0 + a.shape[0], -c0:-c0 + a.shape[1]] = a
    B[off_b[0] - r0:off_b[0] - r0 + b.shape[0], off_b[1] - c0:off_b[1] - c0 + b.shape[1]] = b
    union = int(np.count_nonzero(A | B))
    if union == 0:
        return 1.0
    return float(np.count_nonzero(A & B) / union)
