"""Permanent and moving obstacles in the view map (thesis 4.5.2).

The thesis ORs each frame's top-down path mask into the global map and says that,
"because of the OR operation applied, permanent obstacles are preserved while moving
obstacles become filled". :func:`obstacle_drive` shows it on a synthetic drive: the
robot drives straight along ``x`` over ground that is path everywhere but for two flat
obstacles (discs on the ground, which the path mask leaves out): one that stays, and one
that crosses the robot's view. Each frame's mask is the exact image of that ground (no
detector), added with its true pose to a binary (OR) :class:`visnav.mapping.ViewMap` and,
as the comparison, to a ``"cost"`` map (the mean of the observations, 4.5.2's cost-map
variant).

The measure is, per obstacle, the share of its cells still marked not-path at the end:
for the permanent obstacle, the cells of its disc the map observed; for the moving one,
the cells it covered while they were in view (cells it covered out of view were never
marked). A cost-map cell counts as marked when its mean is below one half.
"""

from __future__ import annotations

from dataclasses import dataclass

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from visnav import geometry, mapping, plots
from visnav.experiments._report import figure

__all__ = [
    "HOLDS_PERMANENT",
    "HOLDS_MOVING",
    "ObstacleDrive",
    "frame_mask",
    "obstacle_drive",
    "obstacle_table",
    "obstacle_figures",
    "obstacle_paragraph",
    "figure_obstacles",
]

#: The claim holds when the permanent obstacle keeps at least this share of its cells...
HOLDS_PERMANENT = 0.9
#: ...and the moving one at most this share.
HOLDS_MOVING = 0.1


@dataclass(frozen=True)
class ObstacleDrive:
    """The maps of one drive and the cells of each obstacle.

    Attributes
    ----------
    poses : (T, 3) float64
        True poses (metres, radians).
    binary, cost : visnav.mapping.ViewMap
        The OR map and the mean (cost) map of the same masks.
    permanent_cells, moving_cells : (rows, cols) bool
        Map cells of the permanent obstacle that the map observed, and cells the moving
        obstacle covered while they were in view.
    moving_track : (T, 2) float64
        Centre of the moving obstacle at each frame.
    permanent : (3,) float64
        ``(x, y, radius)`` of the permanent obstacle, metres.
    radius_moving : float
    """

    poses: np.ndarray
    binary: mapping.ViewMap
    cost: mapping.ViewMap
    permanent_cells: np.ndarray
    moving_cells: np.ndarray
    moving_track: np.ndarray
    permanent: np.ndarray
    radius_moving: float


def frame_mask(camera: geometry.Camera, pose, discs) -> np.ndarray:
    """The path mask (H, W) bool of flat ground that is path except inside ``discs``.

    ``discs`` is (K, 3) of world ``(x, y, radius)`` in metres; pixels at or above the
    horizon are not path.
    """
    d = np.asarray(discs, dtype=np.float64).reshape(-1, 3)
    H, W = camera.shape
    v, u = np.mgrid[0:H, 0:W]
    g = geometry.image_to_ground(camera, np.column_stack([u.ravel(), v.ravel()]).astype(np.float64),
                                 above_horizon="nan")
    x, y, th = (float(a) for a in pose)
    c, s = np.cos(th), np.sin(th)
    wx, wy = x + c * g[:, 0] - s * g[:, 1], y + s * g[:, 0] + c * g[:, 1]
    path = np.isfinite(wx)
    for ox, oy, r in d:
        path &= ~(np.hypot(wx - ox, wy - oy) <= r)
    return path.reshape(H, W)


def _in_view(camera: geometry.Camera, vm: mapping.ViewMap, pose, xy: np.ndarray) -> np.ndarray:
    """Which world points ``xy`` (N, 2) lie in the mapped part of the frame seen from ``pose``."""
    x, y, th = (float(a) for a in pose)
    c, s = np.cos(th), np.sin(th)
    dx, dy = xy[:, 0] - x, xy[:, 1] - y
    rx, ry = c * dx + s * dy, -s * dx + c * dy
    x0, x1, y0, y1 = vm.extent_m
    ok = (rx >= x0) & (rx <= x1) & (ry >= y0) & (ry <= y1)
    uv = geometry.ground_to_image(camera, np.column_stack([rx, ry]), behind="nan")
    H, W = camera.shape
    return ok & np.isfinite(uv[:, 0]) & (uv[:, 0] >= 0) & (uv[:, 0] <= W - 1) & (uv[:, 1] >= 0) & (uv[:, 1] <= H - 1)


def obstacle_drive(n_frames: int = 40, step_m: float = 0.2, m_per_cell: float = 0.05,
                   permanent=(5.0, 0.9, 0.35), moving_start=(6.0, -4.0), moving_step=(0.0, 0.3),
                   radius_moving: float = 0.35, camera: geometry.Camera | None = None) -> ObstacleDrive:
    """Drive straight along ``x`` past a permanent and a moving flat obstacle; map both ways.

    Parameters
    ----------
    n_frames : int
        Frames, ``>= 2``.
    step_m : float
        Metres the robot moves per frame.
    m_per_cell : float
        Map resolution.
    permanent : (3,) float
        ``(x, y, radius)`` of the obstacle that stays, metres.
    moving_start, moving_step : (2,) float
        World position of the moving obstacle at frame 0 and its motion per frame, metres.
    radius_moving : float
    camera : visnav.geometry.Camera, optional
        Default :func:`visnav.geometry.default_camera`.
    """
    if int(n_frames) < 2:
        raise ValueError(f"n_frames must be at least 2, got {n_frames!r}")
    if not (step_m > 0 and m_per_cell > 0 and radius_moving > 0):
        raise ValueError(f"step_m, m_per_cell and radius_moving must be positive, got "
                         f"{step_m!r}, {m_per_cell!r}, {radius_moving!r}")
    cam = geometry.default_camera() if camera is None else camera
    T = int(n_frames)
    poses = np.column_stack([np.arange(T) * float(step_m), np.zeros(T), np.zeros(T)])
    track = np.asarray(moving_start, float)[None] + np.arange(T)[:, None] * np.asarray(moving_step, float)[None]
    perm = np.asarray(permanent, dtype=np.float64)
    binary = mapping.ViewMap(cam, m_per_cell, kind="binary")
    cost = mapping.ViewMap(cam, m_per_cell, kind="cost")
    for t in range(T):
        mask = frame_mask(cam, poses[t], [perm, (*track[t], radius_moving)])
        binary.add(mask, poses[t])
        cost.add(mask, poses[t])
    # Both maps grow the same way from the same poses, so their cells coincide.
    rows, cols = binary.shape
    rr, cc = np.mgrid[0:rows, 0:cols]
    xy = binary.cell_to_world(np.column_stack([rr.ravel(), cc.ravel()]).astype(np.float64))
    observed = binary.observed.ravel()
    perm_cells = observed & (np.hypot(xy[:, 0] - perm[0], xy[:, 1] - perm[1]) <= perm[2])
    moving = np.zeros(xy.shape[0], dtype=bool)
    for t in range(T):
        inside = np.hypot(xy[:, 0] - track[t, 0], xy[:, 1] - track[t, 1]) <= radius_moving
        if inside.any():
            k = np.flatnonzero(inside)
            moving[k[_in_view(cam, binary, poses[t], xy[k])]] = True
    return ObstacleDrive(poses, binary, cost, perm_cells.reshape(rows, cols), moving.reshape(rows, cols),
                         track, perm, float(radius_moving))


def obstacle_table(run: ObstacleDrive) -> pd.DataFrame:
    """Per map kind and obstacle: its cells and the share still marked not-path."""
    marked = {"binary (OR)": ~run.binary.grid, "cost (mean)": run.cost.grid < 0.5}
    rows = []
    for name, m in marked.items():
        for obstacle, cells in (("permanent", run.permanent_cells), ("moving", run.moving_cells)):
            n = int(cells.sum())
            rows.append({"map": name, "obstacle": obstacle, "cells": n,
                         "marked_share": float(m[cells].mean()) if n else 0.0})
    return pd.DataFrame(rows)


def obstacle_figures(table: pd.DataFrame) -> dict:
    """Key figures: the share of each obstacle's cells left marked, per map kind."""
    figs = {}
    for r in table.itertuples(index=False):
        tag = "or" if r.map.startswith("binary") else "cost"
        figs[f"map_{tag}_{r.obstacle}_marked_share"] = figure(
            float(r.marked_share), "fraction", note=f"{r.map} map, {r.obstacle} obstacle, {r.cells} cells")
    return figs


def obstacle_paragraph(figs: dict) -> str:
    """Markdown: whether 4.5.2's claim holds, with the numbers and verdict from ``figs``.

    It holds when the OR map keeps at least :data:`HOLDS_PERMANENT` of the permanent
    obstacle's cells and at most :data:`HOLDS_MOVING` of the moving one's.
    """
    p, m = (figs[f"map_or_{k}_marked_share"]["value"] for k in ("permanent", "moving"))
    cp, cm = (figs[f"map_cost_{k}_marked_share"]["value"] for k in ("permanent", "moving"))
    pct = lambda v: f"{100 * v:.0f} %"  # noqa: E731
    ok_p, ok_m = p >= HOLDS_PERMANENT, m <= HOLDS_MOVING
    verdict = ("holds" if ok_p and ok_m else "does not hold" if not ok_p and not ok_m else
               "holds only in part: the permanent obstacle is " + ("kept" if ok_p else "lost")
               + " but the moving one is " + ("filled in" if ok_m else "left marked"))
    return (f"**Result.** In the OR map {pct(p)} of the permanent obstacle's cells are still marked "
            f"not-path at the end of the drive, against {pct(m)} of the cells the moving obstacle "
            f"covered while in view: 4.5.2's claim {verdict} (it holds when at least "
            f"{pct(HOLDS_PERMANENT)} stay and at most {pct(HOLDS_MOVING)} of the moving one's). "
            f"The cost map (the mean of the observations) keeps {pct(cp)} and {pct(cm)}: "
            + ("it too forgets the moving obstacle, as a cell seen free more often than blocked averages "
               "to path." if cm <= HOLDS_MOVING else
               "it keeps part of the moving obstacle, where a cell was seen blocked as often as free."))


def figure_obstacles(run: ObstacleDrive):
    """The OR map and the cost map with the permanent disc and the moving obstacle's track."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    for ax, vm, title in ((axes[0], run.binary, "binary map (OR of the frames)"),
                          (axes[1], run.cost, "cost map (mean of the frames)")):
        plots.view_map(ax, vm, run.poses, title)
        ax.add_patch(plt.Circle(run.permanent[:2], run.permanent[2], fill=False, color="cyan", lw=1.5,
                                label="permanent obstacle"))
        ax.plot(run.moving_track[:, 0], run.moving_track[:, 1], ".-", color="magenta", ms=3, lw=0.8,
                label="moving obstacle (centre per frame)")
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    return fig
