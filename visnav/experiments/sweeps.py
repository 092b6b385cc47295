"""Experiment functions for ``visnav sweep``: one grid point in, a dict of key figures out.

:func:`path_detection_point` scores the thesis's path detector (4.1.3,
:func:`visnav.segment.detect_path`) at one log-chromaticity angle ``theta_deg`` and one
band half-width ``k`` on every bundled frame that has a path truth: CamVid (road, label
3), KITTI road (magenta road, scored inside the benchmark's valid area) and DIPLODOC
(the rasterised road polygons of its first frame). Frames are resized to the thesis's
240 x 320 working size (area interpolation; truth with nearest-neighbour sampling).

The frames of each set are read once per process and kept, so a worker that runs many
points of a sweep reads the data once.
"""

from __future__ import annotations

import warnings
from functools import lru_cache
from typing import Sequence

import numpy as np

from visnav import datasets
from visnav.color import THESIS_THETA_DEG
from visnav.experiments._report import figure
from visnav.image import WORKING_SIZE, resize_mask, resize_to_working
from visnav.metrics import iou
from visnav.segment import PathNotFoundWarning, detect_path

__all__ = ["PATH_SETS", "path_detection_point", "truth_frames"]

#: The bundled sets with a path (road) truth, in the order they are reported.
PATH_SETS: tuple[str, ...] = ("camvid_shadows", "kitti_road", "diplodoc")

#: Frames per set in the fast setting.
FAST_FRAMES = 3


@lru_cache(maxsize=None)
def truth_frames(name: str, size: tuple[int, int] = WORKING_SIZE) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray], ...]:
    """The frames of bundled set ``name`` that have a path truth, at ``size``.

    Returns
    -------
    tuple of (rgb, truth, valid)
        ``rgb`` (rows, cols, 3) uint8; ``truth`` and ``valid`` (rows, cols) bool, where
        ``valid`` is :func:`visnav.experiments.path_detection.truth_valid` (False on
        CamVid "Unlabelled" and KITTI's invalid border), the rule every experiment uses.
    """
    if name not in PATH_SETS:
        raise ValueError(f"set must be one of {', '.join(PATH_SETS)}, got {name!r}")
    from visnav.experiments.path_detection import truth_valid  # the one validity rule

    out = []
    for s in datasets.load(name):
        if s.truth_mask is None:
            continue
        valid = truth_valid(name, s)
        frame = (resize_to_working(s.rgb, size), resize_mask(s.truth_mask, size), resize_mask(valid, size))
        for a in frame:
            a.setflags(write=False)
        out.append(frame)
    if not out:
        raise FileNotFoundError(f"data set {name!r} has no frame with a path truth")
    return tuple(out)


def path_detection_point(
    theta_deg: float = THESIS_THETA_DEG,
    k: float = 3.0,
    k_chroma: float | None = None,
    close_holes: bool = False,
    sets: Sequence[str] = PATH_SETS,
    fast: bool = False,
) -> dict[str, dict]:
    """Mean IoU of the thesis detector against the path truth of each bundled set.

    Parameters
    ----------
    theta_deg : float
        Log-chromaticity projection angle in degrees (eq 2; the thesis's is 43.58).
    k : float
        Band half-width in seed standard deviations (L2 model, and log-chromaticity
        model unless ``k_chroma`` is given).
    k_chroma : float, optional
        Band half-width of the log-chromaticity model.
    close_holes : bool
        Fill holes of the kept blob before scoring.
    sets : sequence of str
        Which of :data:`PATH_SETS` to score.
    fast : bool
        Score only the first few frames of each set.

    Returns
    -------
    dict of str to figure record
        ``iou_<set>`` (mean IoU over the set's frames, in [0, 1]), ``iou_mean`` (the mean
        of the per-set means, so each set counts once), ``frames`` (number scored) and
        ``not_found`` (frames where the detector warned that no path was trusted).
    """
    names = [sets] if isinstance(sets, str) else list(sets)
    if not names:
        raise ValueError("sets must name at least one data set, got an empty list")
    for n in names:
        if n not in PATH_SETS:
            raise ValueError(f"sets must be drawn from {', '.join(PATH_SETS)}, got {n!r}")
    figures: dict[str, dict] = {}
    per_set, frames, not_found = [], 0, 0
    for n in names:
        scores = []
        chosen = truth_frames(n)[:FAST_FRAMES] if fast else truth_frames(n)
        for rgb, truth, valid in chosen:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", PathNotFoundWarning)
                det = detect_path(rgb, theta_deg=float(theta_deg), k=float(k),
                                  k_chroma=None if k_chroma is None else float(k_chroma),
                                  close_holes=bool(close_holes))
            not_found += any(issubclass(w.category, PathNotFoundWarning) for w in caught)
            scores.append(iou(det.mask, truth, valid))
        frames += len(scores)
        mean = float(np.mean(scores))
        per_set.append(mean)
        figures[f"iou_{n}"] = figure(mean, "IoU", note=f"mean over {len(scores)} frame(s)")
    figures["iou_mean"] = figure(float(np.mean(per_set)), "IoU", note="mean of the per-set means")
    figures["frames"] = figure(frames, "frames")
    figures["not_found"] = figure(not_found, "frames", note="detector warned: no trusted path")
    return figures
