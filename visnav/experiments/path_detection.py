"""Experiment 02: path detection and Table 1 (thesis 4.1.3 and 5.1; Figs 3, 4 and 8).

The thesis scored its colour-invariant path detector against hand-tuned k-means
segmentations of ten private photos with the sum of absolute differences (SAD, eq 8), with
and without colour invariance (Table 1). Its photos are not public, so this experiment:

1. rebuilds Table 1 on ten public images (CamVid, KITTI road, DIPLODOC, shadowed ground
   photos): k-means with per-image settings from ``data/kmeans_settings.json``, and the
   SAD of the thesis detector ("invariant"), the same procedure on RGB ("color") and our
   detector ("likelihood") against it, next to the thesis's numbers row by row (the rows
   are different images: only the pattern can be compared);
2. makes the table the thesis could not: IoU, F1 and quality Q of every method against
   true path masks, per data set, on real frames and on synthetic scenes with cast
   shadows (rendered by :mod:`visnav.synth`, with exact truth);
3. draws Figs 3 (overlay, blue = path, red = non-path), 4 (cost map) and 8 (method grid),
   and times each method per 240 x 320 frame.

Splits. Our detector's defaults were tuned on a TRAIN split: the synthetic scenes of
seed 0 and CamVid sequence 0016E5 (daylight, hard shadows). Everything else is held out:
synthetic scenes of ``synth_seed`` (1 by default), CamVid 0001TP (dusk), KITTI road and
DIPLODOC. The thesis detector and the colour baseline have their own defaults (``k = 3``),
chosen on the same TRAIN split.
"""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd

from visnav import datasets, segment
from visnav.bench import time_call
from visnav.experiments._report import figure
from visnav.image import WORKING_SIZE, resize_mask, resize_to_working
from visnav.metrics import mask_scores, sad

__all__ = [
    "THESIS_TABLE1",
    "THESIS_COLOR_STAGE_S",
    "Item",
    "METHODS",
    "load_kmeans_settings",
    "table1_items",
    "real_items",
    "synth_items",
    "run_methods",
    "table1",
    "score_table",
    "summary_table",
    "margin_table",
    "timing_table",
    "figure3",
    "figure4",
    "figure8",
    "key_figures",
]

#: Thesis Table 1: E_SAD against k-means, with and without colour invariance; in row 10
#: the invariant detector "outperformed k-means" (no number given).
THESIS_TABLE1 = pd.DataFrame(
    {
        "thesis_sad_invariant": [1764, 6716, 8775, 415, 5403, 1208, 4518, 4925, 11775, None],
        "thesis_sad_color": [19341, 15637, 19218, 8129, 10165, 11746, 18027, 17318, 24049, None],
    },
    index=pd.RangeIndex(1, 11, name="row"),
)

#: Thesis 3.2: seconds per 240 x 320 frame for the colour-invariance stage (MATLAB).
THESIS_COLOR_STAGE_S = 0.0156

#: Methods compared against truth (k-means is scored separately: it is tuned per image).
METHODS: dict[str, Callable[[np.ndarray], segment.PathDetection]] = {
    "invariant": lambda rgb: segment.detect_path(rgb),
    "color": lambda rgb: segment.detect_path_color(rgb),
    "likelihood": lambda rgb: segment.detect_path_likelihood(rgb),
}


@dataclass(frozen=True, eq=False)
class Item:
    """One frame at the working size, with its truth when there is one.

    Attributes
    ----------
    set : str
        Data set (and split) label, e.g. ``"camvid_0001TP"``, ``"synth"``.
    name : str
        Frame name within the set.
    rgb : (240, 320, 3) uint8
    truth : (240, 320) bool or None
    valid : (240, 320) bool or None
        Pixels with a defined truth (KITTI's black border is not).
    split : str
        ``"train"`` (used to tune our detector) or ``"test"``.
    """

    set: str
    name: str
    rgb: np.ndarray
    truth: np.ndarray | None
    valid: np.ndarray | None
    split: str


def _item(set_name: str, sample: datasets.Sample, split: str,
          size: tuple[int, int] = WORKING_SIZE) -> Item:
    truth = None if sample.truth_mask is None else resize_mask(sample.truth_mask, size)
    valid = sample.meta.get("valid_mask")
    valid = None if valid is None else resize_mask(valid, size)
    return Item(set_name, sample.name, resize_to_working(sample.rgb, size), truth, valid, split)


# ----------------------------------------------------------------------------- data


def load_kmeans_settings(path: str | Path | None = None) -> dict[str, Any]:
    """The hand-tuned k-means settings of the Table 1 images (``data/kmeans_settings.json``).

    Returns
    -------
    dict
        ``{"description": str, "images": [{"row", "dataset", "name", "k", "features",
        "weights", "note"}, ...]}`` in Table 1 row order.
    """
    p = Path(path) if path else datasets.data_dir() / "kmeans_settings.json"
    if not p.exists():
        raise FileNotFoundError(f"k-means settings file {p} does not exist")
    data = json.loads(p.read_text(encoding="utf-8"))
    if "images" not in data or not isinstance(data["images"], list):
        raise ValueError(f"k-means settings file {p} must hold an 'images' list")
    return data


def table1_items(settings: dict[str, Any], fast: bool = False) -> list[tuple[dict, Item]]:
    """The Table 1 images with their k-means settings, in row order (fast: the first 3)."""
    rows = settings["images"][:3] if fast else settings["images"]
    cache: dict[str, datasets.Dataset] = {}
    out = []
    for row in rows:
        ds = cache.setdefault(row["dataset"], datasets.load(row["dataset"]))
        out.append((row, _item(row["dataset"], ds[row["name"]], "table1")))
    return out


def real_items(fast: bool = False) -> list[Item]:
    """Real frames with a true path mask: CamVid (0016E5 = train, 0001TP = test), KITTI road
    and DIPLODOC (test). Fast: two frames of each."""
    items: list[Item] = []
    cam = datasets.load("camvid_shadows")
    train = [s for s in cam if s.name.startswith("0016E5")]
    test = [s for s in cam if s.name.startswith("0001TP")]
    if fast:
        train, test = train[:2], test[:2]
    items += [_item("camvid_0016E5", s, "train") for s in train]
    items += [_item("camvid_0001TP", s, "test") for s in test]
    items += [_item("kitti_road", s, "test") for s in datasets.load("kitti_road")]
    items += [_item("diplodoc", s, "test") for s in datasets.load("diplodoc") if s.truth_mask is not None]
    return items


def synth_items(n: int, seed: int, split: str = "test") -> list[Item]:
    """``n`` synthetic scenes (independent worlds, times of day and weather, cast shadows)
    from :func:`visnav.synth.render_scenes` with ``seed``; truth = the rendered path mask."""
    from visnav import synth

    frames = synth.render_scenes(n, seed=seed)
    label = "synth" if split == "test" else "synth_train"
    return [Item(label, f"seed{seed}_{i:02d}", f.rgb, f.path_mask, None, split) for i, f in enumerate(frames)]


# ----------------------------------------------------------------------------- running


def _quiet(fn: Callable[[np.ndarray], segment.PathDetection], rgb: np.ndarray) -> segment.PathDetection:
    # A frame where no path is found is a result here (an empty or fallback mask), not an error.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", segment.PathNotFoundWarning)
        return fn(rgb)


def run_methods(items: list[Item], methods: dict[str, Callable] | None = None) -> dict[tuple[str, str], np.ndarray]:
    """Masks of every method on every item: ``{(item.name, method): mask}``."""
    methods = METHODS if methods is None else methods
    return {(it.name, m): _quiet(fn, it.rgb).mask for it in items for m, fn in methods.items()}


def kmeans_mask(row: dict, rgb: np.ndarray) -> np.ndarray:
    """The k-means mask of one Table 1 image with its stored settings."""
    return _quiet(lambda x: segment.detect_path_kmeans(
        x, k=int(row["k"]), features=tuple(row["features"]), weights=tuple(row["weights"]),
        seed=int(row.get("seed", 0))), rgb).mask


def table1(rows: list[tuple[dict, Item]], masks: dict | None = None) -> tuple[pd.DataFrame, dict]:
    """Table 1 on our images: SAD of each method against hand-tuned k-means, beside the thesis.

    Returns
    -------
    table : DataFrame indexed by row (1..10)
        ``image``, ``k-means setting``, ``sad_invariant``, ``sad_color``, ``sad_likelihood``,
        the thesis's two columns, and ``iou_kmeans`` against truth where the image has one.
    masks : dict
        ``{(name, method): mask}`` including ``"kmeans"``, for Fig 8.
    """
    masks = {} if masks is None else dict(masks)
    out = []
    for row, it in rows:
        km = kmeans_mask(row, it.rgb)
        masks[(it.name, "kmeans")] = km
        rec = {"row": int(row["row"]), "image": f"{it.set}/{it.name}",
               "kmeans": f"k={row['k']} {'+'.join(row['features'])} w={row['weights']}"}
        for m, fn in METHODS.items():
            if (it.name, m) not in masks:
                masks[(it.name, m)] = _quiet(fn, it.rgb).mask
            rec[f"sad_{m}"] = sad(km, masks[(it.name, m)])
        rec["iou_kmeans_vs_truth"] = (mask_scores(km, it.truth, it.valid)["iou"]
                                      if it.truth is not None else None)
        out.append(rec)
    t = pd.DataFrame(out).set_index("row")
    t = t.join(THESIS_TABLE1, how="left")
    return t, masks


def score_table(items: list[Item], masks: dict) -> pd.DataFrame:
    """Per frame and method: IoU, precision, recall, F1, Q and SAD (pixels) against the true path."""
    recs = []
    methods = sorted({m for (_, m) in masks}, key=lambda m: list(METHODS).index(m) if m in METHODS else 99)
    for it in items:
        if it.truth is None:
            continue
        for m in methods:
            if (it.name, m) not in masks:
                continue
            s = mask_scores(masks[(it.name, m)], it.truth, it.valid)
            recs.append({"set": it.set, "split": it.split, "frame": it.name, "method": m,
                         **{k: s[k] for k in ("iou", "precision", "recall", "f1", "quality", "sad")}})
    return pd.DataFrame(recs)


def summary_table(scores: pd.DataFrame) -> pd.DataFrame:
    """Mean IoU, F1, Q and SAD against truth per data set (rows) and method (column groups),
    with frame counts."""
    g = scores.groupby(["set", "split", "method"])[["iou", "f1", "quality", "sad"]].mean()
    wide = g.unstack("method")
    wide.columns = [f"{metric}_{method}" for metric, method in wide.columns]
    wide["frames"] = scores.groupby(["set", "split"])["frame"].nunique()
    return wide


def margin_table(scores: pd.DataFrame) -> pd.DataFrame:
    """Per data set: mean IoU of each method, invariant - color and likelihood - invariant,
    and on how many frames the difference is positive."""
    piv = scores.pivot_table(index=["set", "frame"], columns="method", values="iou")
    recs = []
    for s, grp in piv.groupby(level="set"):
        d1 = grp["invariant"] - grp["color"]
        d2 = grp["likelihood"] - grp["invariant"]
        recs.append({"set": s, "frames": len(grp),
                     "iou_invariant": grp["invariant"].mean(), "iou_color": grp["color"].mean(),
                     "iou_likelihood": grp["likelihood"].mean(),
                     "invariant_minus_color": d1.mean(), "frames_invariant_better": int((d1 > 0).sum()),
                     "likelihood_minus_invariant": d2.mean(),
                     "frames_likelihood_better": int((d2 > 0).sum())})
    return pd.DataFrame(recs).set_index("set")


def timing_table(rgb: np.ndarray, repeats: int = 15, include_kmeans: bool = True) -> pd.DataFrame:
    """Median ms per 240 x 320 frame of each method on one core, beside the thesis's 15.6 ms
    colour stage (the thesis gives no per-method time beyond that). ``cost_map`` is the
    cost map alone, from a ready mask."""
    from visnav.bench import single_thread

    single_thread()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", segment.PathNotFoundWarning)
        mask = segment.detect_path(rgb).mask
    fns = {"invariant": lambda: segment.detect_path(rgb), "color": lambda: segment.detect_path_color(rgb),
           "likelihood": lambda: segment.detect_path_likelihood(rgb),
           "cost_map": lambda: segment.cost_map(mask)}
    if include_kmeans:
        fns["kmeans (k=4, rgb)"] = lambda: segment.detect_path_kmeans(rgb, k=4)
    recs = []
    for name, fn in fns.items():
        reps = 3 if name.startswith("kmeans") else repeats
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", segment.PathNotFoundWarning)
            ms = time_call(fn, repeats=reps, number=1 if name.startswith("kmeans") else None)
        recs.append({"method": name, "ms_per_frame": ms, "fps": 1000.0 / ms,
                     "thesis_ms": THESIS_COLOR_STAGE_S * 1e3 if name == "invariant" else None})
    return pd.DataFrame(recs).set_index("method")


# ----------------------------------------------------------------------------- figures


def figure3(item: Item, method: str = "invariant"):
    """Fig 3: the detected path over the frame, blue = path, red = non-path."""
    import matplotlib.pyplot as plt

    from visnav.plots import overlay_mask

    det = _quiet(METHODS[method], item.rgb)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    axes[0].imshow(item.rgb)
    axes[0].set_title(f"{item.set}/{item.name}", fontsize=9)
    axes[1].imshow(overlay_mask(item.rgb, det.mask))
    r0, r1, c0, c1 = det.seed_box
    axes[1].add_patch(plt.Rectangle((c0 - 0.5, r0 - 0.5), c1 - c0, r1 - r0, fill=False, ec="yellow", lw=1))
    axes[1].set_title(f"{method} detector (seed region in yellow)", fontsize=9)
    for ax in axes:
        ax.axis("off")
    fig.tight_layout()
    return fig


def figure4(item: Item, method: str = "invariant", sigma: float = 6.0):
    """Fig 4: the pixel-density cost map ``1 - GaussianBlur(mask)``, blue = low, red = high."""
    import matplotlib.pyplot as plt

    det = _quiet(METHODS[method], item.rgb)
    cost = segment.cost_map(det.mask, sigma=sigma)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    axes[0].imshow(det.mask, cmap="gray")
    axes[0].set_title("path mask", fontsize=9)
    im = axes[1].imshow(cost, cmap="jet", vmin=0, vmax=1)
    axes[1].set_title(f"cost map (sigma = {sigma:g} px)", fontsize=9)
    for ax in axes:
        ax.axis("off")
    fig.colorbar(im, ax=axes[1], fraction=0.035)
    fig.tight_layout()
    return fig


def figure8(rows: list[tuple[dict, Item]], masks: dict):
    """Fig 8: per Table 1 image, k-means | invariant | color | likelihood (ours) | truth."""
    from visnav.plots import image_grid, overlay_mask

    grid, titles = [], []
    for row, it in rows:
        cells, tt = [], []
        for m in ("kmeans", "invariant", "color", "likelihood"):
            cells.append(overlay_mask(it.rgb, masks[(it.name, m)]))
            tt.append(f"{row['row']}: {m}" + ("" if m == "kmeans" else
                                               f" (SAD {sad(masks[(it.name, 'kmeans')], masks[(it.name, m)])})"))
        cells.append(overlay_mask(it.rgb, it.truth, valid=it.valid) if it.truth is not None else it.rgb)
        tt.append("truth" if it.truth is not None else "(no truth)")
        grid.append(cells)
        titles.append(tt)
    return image_grid(grid, titles=titles, cell=2.0)


# ----------------------------------------------------------------------------- key figures


def key_figures(t1: pd.DataFrame, margins: pd.DataFrame, timing: pd.DataFrame,
                synth_seed: int, scores: pd.DataFrame | None = None) -> dict[str, dict]:
    """The key figures for ``02_path_detection.json`` (``scores`` adds SAD against truth
    on the synthetic scenes: Table 1's measure with the truth as the reference)."""
    figs: dict[str, dict] = {}
    if scores is not None and (scores["set"] == "synth").any():
        syn = scores[scores["set"] == "synth"].groupby("method")["sad"].mean()
        for m, label in (("invariant", "invariant"), ("color", "color"), ("likelihood", "ours")):
            if m in syn:
                figs[f"sad_{label}_synth_vs_truth"] = figure(
                    float(syn[m]), "pixels", None,
                    f"mean SAD against the true path mask on the synthetic scenes, seed {synth_seed}")
    short = {"synth": "synth", "camvid_0016E5": "camvid_train", "camvid_0001TP": "camvid",
             "kitti_road": "kitti", "diplodoc": "diplodoc"}
    for s, row in margins.iterrows():
        key = short.get(str(s), str(s))
        split = "TRAIN split (used for tuning)" if s == "camvid_0016E5" else "held out"
        what = (f"synthetic scenes with cast shadows, seed {synth_seed}" if s == "synth" else str(s))
        for m, label in (("invariant", "invariant"), ("color", "color"), ("likelihood", "ours")):
            figs[f"iou_{label}_{key}"] = figure(float(row[f"iou_{m}"]), "IoU", None,
                                                f"mean IoU of the {m} detector on {what} ({int(row['frames'])} frames, {split})")
        figs[f"iou_margin_invariant_minus_color_{key}"] = figure(
            float(row["invariant_minus_color"]), "IoU", None,
            f"invariant minus color, mean over {what}; invariant better on "
            f"{int(row['frames_invariant_better'])}/{int(row['frames'])} frames")
        figs[f"iou_margin_ours_minus_invariant_{key}"] = figure(
            float(row["likelihood_minus_invariant"]), "IoU", None,
            f"ours (likelihood) minus invariant, mean over {what}; ours better on "
            f"{int(row['frames_likelihood_better'])}/{int(row['frames'])} frames")
    thesis_inv = float(np.nanmean(THESIS_TABLE1["thesis_sad_invariant"].astype(float)))
    thesis_col = float(np.nanmean(THESIS_TABLE1["thesis_sad_color"].astype(float)))
    n = len(t1)
    for m, th in (("invariant", thesis_inv), ("color", thesis_col), ("likelihood", None)):
        figs[f"sad_{m}_mean"] = figure(float(t1[f"sad_{m}"].mean()), "pixels", th,
                                       f"mean SAD against hand-tuned k-means over our {n} Table 1 images "
                                       "(different images from the thesis's; thesis: mean of its rows 1-9)")
    figs["table1_rows_invariant_below_color"] = figure(
        int((t1["sad_invariant"] < t1["sad_color"]).sum()), "rows", 9,
        f"Table 1 rows (of {n}) where the invariant detector is closer to k-means than the color one")
    for m in timing.index:
        key = "ms_per_frame_" + m.split(" ")[0]
        th = THESIS_COLOR_STAGE_S * 1e3 if m == "invariant" else None
        figs[key] = figure(float(timing.loc[m, "ms_per_frame"]), "ms", th,
                           f"median time per 240x320 frame, one core: {m}"
                           + (" (thesis: its colour stage in MATLAB, 15.6 ms)" if th else ""))
    return figs
