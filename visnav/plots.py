"""Matplotlib helpers shared by the experiments: image grids, mask overlays, trajectories."""

from __future__ import annotations

from typing import Sequence

import matplotlib.pyplot as plt
import numpy as np

__all__ = ["image_grid", "overlay_mask", "show_l2"]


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
            img = row[j]
            ax.imshow(img, cmap=None if img.ndim == 3 else cmap, interpolation="nearest")
            if titles is not None and titles[i][j]:
                ax.set_title(titles[i][j], fontsize=8)
            elif i == 0 and col_titles is not None and j < len(col_titles):
                ax.set_title(col_titles[j], fontsize=9)
    fig.tight_layout()
    return fig
