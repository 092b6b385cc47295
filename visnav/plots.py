"""The figure vocabulary the experiments share: mask overlays, image grids, paths against
the truth, start / end marks, view maps, particle-cloud spread, panel grids."""

from __future__ import annotations

from typing import Sequence

import matplotlib.pyplot as plt
import numpy as np

__all__ = [
    "cloud_spread",
    "ground_axes",
    "image_grid",
    "log_axis",
    "outline",
    "overlay_mask",
    "panel_grid",
    "show_image",
    "show_l2",
    "start_end",
    "trajectories",
    "view_map",
]

#: Font sizes (points) of the shared figures: a panel's title, a grid cell's title, a
#: legend. A report page shows a figure at most about 1,150 px wide, so a figure drawn
#: wider (most grids of panels) is shown smaller: below these sizes its text is hard to read.
TITLE_SIZE = 10
PANEL_TITLE_SIZE = 9
LEGEND_SIZE = 8


def overlay_mask(rgb: np.ndarray, mask: np.ndarray, alpha: float = 0.45,
                 inside=(0, 90, 255), outside=(255, 40, 40), valid: np.ndarray | None = None) -> np.ndarray:
    """Tint ``rgb`` blue where ``mask`` is True and red elsewhere (thesis Fig 3 colours).

    Parameters
    ----------
    rgb : (H, W, 3) uint8
    mask : (H, W) bool
    alpha : float
        Tint strength in [0, 1].
    valid : (H, W) bool, optional
        Pixels to tint; the others are left as they are.

    Returns
    -------
    (H, W, 3) uint8
    """
    base = rgb.astype(np.float32)
    tint = np.where(mask[..., None], np.array(inside, np.float32), np.array(outside, np.float32))
    out = (1 - alpha) * base + alpha * tint
    if valid is not None:
        out = np.where(valid[..., None], out, base)
    return np.clip(out, 0, 255).astype(np.uint8)


def show_l2(l2: np.ndarray) -> np.ndarray:
    """An L2-normalised image (unit-norm pixels) scaled to uint8 for display."""
    return np.clip(l2 / max(float(l2.max()), 1e-6) * 255.0, 0, 255).astype(np.uint8)


def outline(ax, mask: np.ndarray, color: str, *, lw: float = 0.7, ls: str | None = None,
            x_offset: float = 0.0) -> None:
    """Draw the boundary of a (H, W) mask on ``ax`` (its 0.5 contour), shifted right by
    ``x_offset`` pixels (a mask of the right-hand image of a side-by-side pair)."""
    z = np.asarray(mask).astype(float)
    xy = (np.arange(z.shape[1]) + x_offset, np.arange(z.shape[0])) if x_offset else ()
    ax.contour(*xy, z, levels=[0.5], colors=color, linewidths=lw, linestyles=ls)


def show_image(ax, img: np.ndarray, title: str = "", *, cmap: str = "gray", vmin: float | None = None,
               vmax: float | None = None, fontsize: float | None = TITLE_SIZE, interpolation: str | None = None):
    """One image on ``ax`` with its title and no axes; returns the ``AxesImage``.

    ``img`` is (H, W, 3) RGB (``cmap`` unused) or (H, W) shown through ``cmap`` between
    ``vmin`` and ``vmax``; ``fontsize`` None is matplotlib's title size.
    """
    im = ax.imshow(img, cmap=None if img.ndim == 3 else cmap, vmin=vmin, vmax=vmax, interpolation=interpolation)
    if title:
        ax.set_title(title, **({} if fontsize is None else {"fontsize": fontsize}))
    ax.axis("off")
    return im


def start_end(ax, start_xy, end_xy, *, ms: float = 8, start_color: str = "green", end_color: str = "red",
              labels: tuple[str, str] | None = None, end_marker: str = "o", end_ms: float | None = None,
              edge: str | None = None) -> None:
    """Mark a drive's start (green dot) and end (red dot, or ``end_marker`` of size
    ``end_ms``, e.g. a goal star) on ``ax``, the thesis's colours; ``edge`` outlines both."""
    s_lab, e_lab = labels if labels is not None else (None, None)
    ax.plot(*np.asarray(start_xy, float)[:2], "o", color=start_color, ms=ms, mec=edge, label=s_lab)
    ax.plot(*np.asarray(end_xy, float)[:2], end_marker, color=end_color, ms=ms if end_ms is None else end_ms,
            mec=edge, label=e_lab)


def ground_axes(ax, xlabel: str = "x (m)", ylabel: str = "y (m)", adjustable: str = "datalim") -> None:
    """Equal scales on both axes, in metres: a top-down view of the ground (``adjustable``
    "box" keeps the data limits and shapes the axes instead)."""
    ax.set_aspect("equal", adjustable=adjustable)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)


def trajectories(ax, truth: np.ndarray | None, estimates: Sequence[tuple[str, np.ndarray, dict]] = (), *,
                 truth_style: dict | None = None) -> None:
    """Estimated paths over the true one on a top-down ``ax``.

    Parameters
    ----------
    ax : matplotlib Axes
    truth : (T, 2+) array or None
        True poses (only ``x, y`` are drawn), or None for no truth.
    estimates : sequence of (label, (T, 2+) array, style dict)
        Each estimate with its matplotlib line style (e.g. ``{"color": "r", "lw": 1.2}``).
    truth_style : dict, optional
        Line style of the truth (default a black dotted line).
    """
    if truth is not None:
        style = {"color": "k", "ls": ":", "lw": 1.0} if truth_style is None else dict(truth_style)
        ax.plot(truth[:, 0], truth[:, 1], label=style.pop("label", "truth"), **style)
    for label, poses, style in estimates:
        ax.plot(poses[:, 0], poses[:, 1], label=label, **style)


def cloud_spread(ax, std: np.ndarray, xlabel: str = "step",
                 title: str = "particle cloud standard deviation") -> None:
    """The particle cloud's standard deviation in x and y (metres) over time."""
    t = np.arange(std.shape[0])
    ax.plot(t, std[:, 0], label="std x")
    ax.plot(t, std[:, 1], label="std y")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("m")
    ax.set_title(title, fontsize=TITLE_SIZE)
    ax.legend(fontsize=LEGEND_SIZE)


def view_map(ax, vm, poses: np.ndarray | None = None, title: str = "", *, image: np.ndarray | None = None,
             cmap: str = "gray", vmin: float | None = None, vmax: float | None = None, track: bool = True,
             background: str | None = "black", margin_m: float | None = 1.0, alpha: float | None = None,
             interpolation: str | None = "nearest"):
    """A :class:`visnav.mapping.ViewMap` in world coordinates, with the drive over it.

    The poses are drawn in orange (``track``) from a green start to a red end, and the
    axes are limited to the observed cells and the poses (the map's own extent grows in
    chunks; ``margin_m`` None keeps the axes' own limits). ``image`` replaces the map's
    grid (e.g. costs with NaN where unseen); ``background`` colours the ground no cell
    covers. Returns the ``AxesImage``.
    """
    x0, x1, y0, y1 = vm.bounds_m
    if background is not None:
        ax.set_facecolor(background)  # beyond the map's cells nothing was seen either
    im = ax.imshow(vm.grid if image is None else image, cmap=cmap, extent=(x0, x1, y0, y1),
                   vmin=vmin, vmax=vmax, interpolation=interpolation, alpha=alpha)
    pts = np.zeros((0, 2))
    if poses is not None:
        if track:
            ax.plot(poses[:, 0], poses[:, 1], "-", color="tab:orange", lw=1)
        start_end(ax, poses[0], poses[-1], start_color="limegreen")
        pts = poses[:, :2]
    ax.set_title(title, fontsize=TITLE_SIZE)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    if margin_m is None:
        return im
    rc = np.argwhere(vm.observed)
    if len(rc):
        pts = np.vstack([pts, vm.cell_to_world(rc[[rc[:, 0].argmin(), rc[:, 0].argmax(),
                                                   rc[:, 1].argmin(), rc[:, 1].argmax()]])])
    if len(pts):
        lo, hi = pts.min(axis=0) - margin_m, pts.max(axis=0) + margin_m
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
    return im


def panel_grid(n: int, cols: int, cell: tuple[float, float], *, extra_height: float = 0.0,
               layout: str | None = None):
    """A figure of ``n`` panels, ``cols`` to a row, the unused cells blank; returns (fig, axes[:n]).

    ``cell`` is one panel's (width, height) in inches; ``extra_height`` inches are added
    to the figure (room for a suptitle) and ``layout`` is matplotlib's (e.g.
    ``"constrained"``).
    """
    cols = max(1, min(n, cols))
    rows = int(np.ceil(n / cols))
    fig, axes = plt.subplots(rows, cols, figsize=(cell[0] * cols, cell[1] * rows + extra_height), squeeze=False,
                             **({} if layout is None else {"layout": layout}))
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    return fig, list(axes.ravel()[:n])


def image_grid(rows: Sequence[Sequence[np.ndarray]], titles: Sequence[Sequence[str]] | None = None,
               col_titles: Sequence[str] | None = None, cell: float = 2.6, cmap: str = "gray"):
    """A figure with one image per cell; ``rows[i][j]`` is an RGB or single-channel array."""
    n_rows = len(rows)
    n_cols = max(len(r) for r in rows) if rows else 1
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(cell * n_cols * 1.25, cell * n_rows), squeeze=False)
    for i, row in enumerate(rows):
        for j in range(n_cols):
            ax = axes[i][j]
            ax.axis("off")
            if j >= len(row) or row[j] is None:
                continue
            if titles is not None and titles[i][j]:
                title, size = titles[i][j], PANEL_TITLE_SIZE
            elif i == 0 and col_titles is not None and j < len(col_titles):
                title, size = col_titles[j], TITLE_SIZE
            else:
                title, size = "", PANEL_TITLE_SIZE
            show_image(ax, row[j], title, cmap=cmap, fontsize=size, interpolation="nearest")
    fig.tight_layout()
    return fig


def log_axis(ax, axis: str = "x", ticks: Sequence[float] | None = None) -> None:
    """Put ``axis`` of ``ax`` on a log scale with readable, non-overlapping labels.

    Major ticks at ``ticks`` (e.g. the swept values) or at powers of ten, labelled as plain
    numbers (``0.25``, ``100``), and no labels on the minor ticks.
    """
    from matplotlib.ticker import FixedLocator, FuncFormatter, NullFormatter

    if axis not in ("x", "y"):
        raise ValueError(f"axis must be 'x' or 'y', got {axis!r}")
    (ax.set_xscale if axis == "x" else ax.set_yscale)("log")
    a = ax.xaxis if axis == "x" else ax.yaxis
    if ticks is not None:
        a.set_major_locator(FixedLocator(sorted({float(t) for t in ticks})))
    a.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    a.set_minor_formatter(NullFormatter())
