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

Splits. :data:`TRAIN_CAMVID_SEQUENCES` and :data:`TRAIN_SYNTH_SEED` define the training
split once: every CamVid frame of sequences 0016E5 (daylight) and 0001TP (dusk) and the
synthetic scenes of seed 0. Everything else is held out: KITTI road, DIPLODOC and the
synthetic scenes of ``synth_seed`` (1 by default). The learned road model (``train``)
and every default chosen on data (``tune``) use the training split alone::

    python -m visnav.experiments.path_detection train   # visnav/models/road_mlp.npz
    python -m visnav.experiments.path_detection tune    # prints each default's choice

Because both bundled CamVid sequences are training data, :func:`sequence_holdout`
also scores the learned model across sequences (trained on one, scored on the other).
"""

from __future__ import annotations

import inspect
import json
import math
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

import numpy as np
import pandas as pd

from visnav import datasets, segment, thesis
from visnav.bench import time_call
from visnav.experiments._report import Prose, figure, paragraph
from visnav.image import WORKING_SIZE, resize_mask, resize_to_working
from visnav.metrics import bootstrap_mean_interval, mask_scores, sad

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
    "margin_figures",
    "holdout_figures",
    "half_split_figures",
    "half_split_paragraph",
    "ablation_figures",
    "INVARIANCE_MARGIN",
    "TARGET_MARGIN_OVER_TRAPEZOID",
    "BASELINES",
    "LEARNED_METHODS",
    "CNN_WIDTHS",
    "CNN_EPOCHS",
    "CNN_BATCH",
    "CNN_PLAIN_SHARE",
    "CNN_LR",
    "CNN_WEIGHT_DECAY",
    "CNN_COMMAND",
    "CNN_HOLE_WEIGHT",
    "training_options",
    "build_road_nets",
    "cnn_fold_path",
    "fit_road_net",
    "CAMVID_SETS",
    "REAL_SETS",
    "SWEPT_THETA_DEG",
    "TARGET_IOU",
    "TRAIN_CAMVID_SEQUENCES",
    "TRAIN_SYNTH_SEED",
    "TUNE_GRIDS",
    "KMEANS_REF_GRID",
    "TRAIN_AUGMENTATIONS",
    "TRAIN_BALANCE",
    "augment_item",
    "augment_in_camera",
    "AUGMENT_ASPECTS",
    "camera_view",
    "ablation_table",
    "kmeans_references",
    "build_road_model",
    "camera_angles",
    "cell_labels",
    "invariance_paragraph",
    "results_paragraph",
    "timing_intro",
    "sequence_holdout",
    "synth_half_split",
    "half_split_settings",
    "write_half_split",
    "load_half_split",
    "HALF_SPLIT_COMMAND",
    "HALF_SPLIT_EPOCHS",
    "HALF_SPLIT_RECORD",
    "WIDE_VIEW_ASPECT",
    "split_of",
    "split_table",
    "train_items",
    "more_items",
    "camvid_train_items",
    "CNN_MORE_CAMVID",
    "obstacle_items",
    "obstacle_pose",
    "obstacle_world_seeds",
    "training_world_seeds",
    "TRAIN_OBSTACLE_SCENES",
    "TRAIN_OBSTACLE_PER_PASS",
    "TRAIN_OBSTACLE_DENSITY",
    "TRAIN_OBSTACLE_AHEAD_M",
    "TRAIN_WORLD_SEED_LIMIT",
    "truth_valid",
    "tune",
    "tune_sets",
    "geometry_paragraph",
    "figure_geometry",
    "MARGIN_PAIRS",
    "GEOMETRIC_BASE",
    "CNN_REFINES",
    "CNN_OTHER",
    "CNN_NAME",
    "CNN_GEOMETRY_PAIR",
    "cnn_geometry_settings",
    "geometric_tune_sets",
    "cnn_geometric_tune_sets",
    "CNN_GEOMETRIC_GUARD_ONLY",
    "geometry_grid_scores",
    "unrefined_scores",
    "kmeans_mask",
]

#: Thesis Table 1: E_SAD against k-means, with and without colour invariance; in row 10
#: the invariant detector "outperformed k-means" (no number given).
THESIS_TABLE1 = pd.DataFrame(
    {
        "thesis_sad_invariant": [*thesis.value("table1_sad_invariant"), None],
        "thesis_sad_color": [*thesis.value("table1_sad_color"), None],
    },
    index=pd.RangeIndex(1, 11, name="row"),
)

#: Thesis 3.2: seconds per 240 x 320 frame for the colour-invariance stage (MATLAB).
THESIS_COLOR_STAGE_S = thesis.value("color_stage_s")

#: The project's learned detectors; the one that is not ``best`` is shown by its own name.
LEARNED_METHODS: tuple[str, ...] = ("learned", "cnn")
#: Whether the road network's detector refines its probabilities by the road geometry by
#: default (:func:`visnav.segment.detect_path_cnn`'s ``geometry``, adopted by the
#: ``cnn_geometric`` grid of :func:`tune` when the refinement cost no set of the
#: cross-sequence check anything and raised their mean).
CNN_REFINES: bool = inspect.signature(segment.detect_path_cnn).parameters["geometry"].default
#: The road network the other way round from its default, shown by this name beside it:
#: ``cnn_plain`` (no geometry) when the default refines, else ``cnn_geometry``.
CNN_OTHER = "cnn_plain" if CNN_REFINES else "cnn_geometry"
#: The name the tables give the network at its defaults (``best`` while it is best).
CNN_NAME = "best" if segment.BEST_METHOD == "cnn" else "cnn"
#: The network's (refined, plain) columns: what the road geometry adds to it.
CNN_GEOMETRY_PAIR: tuple[str, str] = (CNN_NAME, CNN_OTHER) if CNN_REFINES else (CNN_OTHER, CNN_NAME)
#: Methods compared against truth (k-means is scored separately: it is tuned per image).
#: ``best`` is :data:`visnav.segment.BEST_METHOD`; the other learned detector of
#: :data:`LEARNED_METHODS` (the road MLP ``learned`` or the road network ``cnn``) is shown
#: by its own name; ``trapezoid`` (no image at all) and ``random_walker`` are the
#: baselines shown beside every method.
METHODS: dict[str, Callable[[np.ndarray], segment.PathDetection]] = {
    "invariant": lambda rgb: segment.detect_path(rgb),
    "color": lambda rgb: segment.detect_path_color(rgb),
    "likelihood": lambda rgb: segment.detect_path_likelihood(rgb),
    "best": lambda rgb: segment.detect(rgb, "best"),
    "geometric": lambda rgb: segment.detect(rgb, "geometric"),
    **{m: (lambda rgb, m=m: segment.detect(rgb, m)) for m in LEARNED_METHODS if m != segment.BEST_METHOD},
    CNN_OTHER: lambda rgb: segment.detect_path_cnn(rgb, geometry=not CNN_REFINES),
    "trapezoid": lambda rgb: segment.detect_path_trapezoid(rgb),
    "random_walker": lambda rgb: segment.detect_path_random_walker(rgb),
}
#: The baselines (every table shows them).
BASELINES = ("trapezoid", "random_walker")

#: The log-chromaticity angle of the best mean IoU of the thesis detector on the training
#: split (``python -m visnav.experiments.path_detection tune --only theta``; grid
#: :data:`TUNE_GRIDS` ``["theta"]``).
SWEPT_THETA_DEG = 135.0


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


# ----------------------------------------------------------------------------- data


def load_kmeans_settings(path: str | Path | None = None) -> dict[str, Any]:
    """The k-means reference settings of the Table 1 images (``data/kmeans_settings.json``,
    written by ``python -m visnav.experiments.path_detection kmeans-refs``).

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


def _table1_item(row: dict, cache: dict) -> Item:
    ds = cache.setdefault(row["dataset"], datasets.load(row["dataset"]))
    smp = ds[row["name"]]
    label = f"camvid_{smp.meta['sequence']}" if row["dataset"] in CAMVID_SETS else row["dataset"]
    return _item(label, row["dataset"], smp, split_of(label))


def table1_items(settings: dict[str, Any], fast: bool = False) -> list[tuple[dict, Item]]:
    """The Table 1 images with their k-means settings, in row order (fast: the first 3).
    Each item's ``split`` says whether its frame belongs to the training split."""
    rows = settings["images"][:3] if fast else settings["images"]
    cache: dict[str, datasets.Dataset] = {}
    return [(row, _table1_item(row, cache)) for row in rows]


#: The path-detection split, defined here once. Training data: every CamVid frame of these
#: sequences (``camvid_shadows`` and ``camvid_train``; the only two CamVid sequences
#: bundled) and the synthetic scenes of this seed. Everything else is held out: KITTI
#: road, DIPLODOC (other cameras, other cities) and synthetic scenes of any other seed. Every default chosen on data
#: (``python -m visnav.experiments.path_detection tune``) and the learned road model
#: (``... train``) use the training split alone.
TRAIN_CAMVID_SEQUENCES: tuple[str, ...] = ("0016E5", "0001TP")
TRAIN_SYNTH_SEED = 0
#: Synthetic training scenes rendered for tuning and training.
TRAIN_SYNTH_SCENES = 24
#: The bundled CamVid sets (same sequences, disjoint frames).
CAMVID_SETS: tuple[str, ...] = ("camvid_shadows", "camvid_train")
#: Real sets with a path truth, in report order (CamVid split by sequence).
REAL_SETS: tuple[str, ...] = ("camvid_0016E5", "camvid_0001TP", "kitti_road", "diplodoc")


def truth_valid(dataset: str, sample: datasets.Sample) -> np.ndarray:
    """Which pixels of a sample carry a path truth: the one validity rule of every experiment.

    CamVid "Unlabelled" pixels (class 11) and KITTI's black border (not evaluated by the
    benchmark) carry none and are left out of every score; every other pixel counts.

    Returns
    -------
    (H, W) bool ndarray at the sample's size
    """
    if dataset in CAMVID_SETS:
        return np.asarray(sample.meta["labels"]) != datasets.CAMVID_CLASSES.index("Unlabelled")
    if "valid_mask" in sample.meta:
        return np.asarray(sample.meta["valid_mask"], dtype=bool)
    return np.ones(sample.shape, dtype=bool)


def _item(set_name: str, dataset: str, sample: datasets.Sample, split: str,
          size: tuple[int, int] = WORKING_SIZE) -> Item:
    truth = None if sample.truth_mask is None else resize_mask(sample.truth_mask, size)
    valid = None if sample.truth_mask is None else resize_mask(truth_valid(dataset, sample), size)
    return Item(set_name, sample.name, resize_to_working(sample.rgb, size), truth, valid, split)


def split_of(set_name: str) -> str:
    """``"train"`` or ``"test"`` (held out) for a set label of :func:`real_items` / :func:`synth_items`."""
    if set_name.startswith("camvid_"):
        return "train" if set_name[len("camvid_"):] in TRAIN_CAMVID_SEQUENCES else "test"
    if set_name.startswith("synth"):
        return "train" if set_name in ("synth_train", "synth_obstacle") else "test"
    return "test"


def real_items(fast: bool = False, split: str = "all", size: tuple[int, int] = WORKING_SIZE) -> list[Item]:
    """Real frames with a true path mask, labelled by set and split (:data:`REAL_SETS`).

    CamVid frames of both bundled CamVid sets are grouped by sequence (``camvid_0016E5``,
    ``camvid_0001TP``; split by :data:`TRAIN_CAMVID_SEQUENCES`); KITTI road and DIPLODOC
    are held out. ``split`` keeps ``"train"``, ``"test"`` or ``"all"`` items.
    Fast: two frames of each CamVid sequence.
    """
    if split not in ("all", "train", "test"):
        raise ValueError(f"split must be 'all', 'train' or 'test', got {split!r}")
    items: list[Item] = []
    cam = [(n, s) for n in CAMVID_SETS for s in datasets.load(n)]
    for seq in sorted({s.meta["sequence"] for _, s in cam}, key=lambda q: (q not in TRAIN_CAMVID_SEQUENCES, q)):
        chosen = sorted((pair for pair in cam if pair[1].meta["sequence"] == seq), key=lambda p: p[1].name)
        if fast:
            chosen = chosen[:2]
        label = f"camvid_{seq}"
        items += [_item(label, n, smp, split_of(label), size) for n, smp in chosen]
    for n in ("kitti_road", "diplodoc"):
        items += [_item(n, n, smp, "test", size) for smp in datasets.load(n) if smp.truth_mask is not None]
    return [it for it in items if split == "all" or it.split == split]


def more_items(fast: bool = False) -> list[Item]:
    """The ``camvid_more`` frames (:mod:`visnav.experiments.road_data`): the other 352
    labelled frames of :data:`TRAIN_CAMVID_SEQUENCES`, labelled ``camvid_<sequence>`` like
    the frames of :func:`real_items` (training split). Fast: the first frame of each sequence."""
    from visnav.experiments import road_data

    out, seen = [], set()
    for name, seq, rgb, truth, valid in road_data.camvid_more_frames():
        if seq not in TRAIN_CAMVID_SEQUENCES or (fast and seq in seen):
            continue
        seen.add(seq)
        out.append(Item(f"camvid_{seq}", name, rgb, truth, valid, "train"))
    return out


def camvid_train_items(fast: bool = False, more: bool = True) -> list[Item]:
    """Every labelled CamVid frame of the training split: :func:`real_items` ``split="train"``
    and, with ``more``, :func:`more_items` (429 frames of two sequences)."""
    return real_items(fast=fast, split="train") + (more_items(fast) if more else [])


def train_items(n_synth: int = TRAIN_SYNTH_SCENES, fast: bool = False, more: bool = False) -> list[Item]:
    """The training split: CamVid frames of :data:`TRAIN_CAMVID_SEQUENCES` (with ``more``
    also the ``camvid_more`` frames, :func:`camvid_train_items`) and ``n_synth`` synthetic
    scenes of :data:`TRAIN_SYNTH_SEED`. The road MLP and the tuning grids use the 77 frames
    of ``camvid_train`` and ``camvid_shadows``; the road network uses all
    (:data:`CNN_MORE_CAMVID`)."""
    return camvid_train_items(fast, more) + synth_items(n_synth, TRAIN_SYNTH_SEED)


def split_table(items: list[Item]) -> pd.DataFrame:
    """Per set: its split (train / held out), frame count and where the frames come from."""
    recs = {}
    for it in items:
        r = recs.setdefault(it.set, {"set": it.set, "split": "train" if it.split == "train" else "held out",
                                     "frames": 0})
        r["frames"] += 1
    src = {"synth": "visnav.synth.render_scenes", "synth_train": "visnav.synth.render_scenes",
           "synth_obstacle": "visnav.experiments.path_detection.obstacle_items",
           "kitti_road": "data/kitti_road", "diplodoc": "data/diplodoc"}
    out = pd.DataFrame(list(recs.values())).set_index("set")
    out["source"] = [src.get(s, "data/camvid_shadows + data/camvid_train") for s in out.index]
    return out


def synth_items(n: int, seed: int, split: str | None = None) -> list[Item]:
    """``n`` synthetic scenes (independent worlds, times of day and weather, cast shadows)
    from :func:`visnav.synth.render_scenes` with ``seed``; truth = the rendered path mask.
    Scenes of :data:`TRAIN_SYNTH_SEED` are the training split (set ``"synth_train"``),
    any other seed is held out (``"synth"``)."""
    from visnav import synth

    frames = synth.render_scenes(n, seed=seed)
    is_train = seed == TRAIN_SYNTH_SEED
    label = "synth_train" if is_train else "synth"
    sp = ("train" if is_train else "test") if split is None else split
    return [Item(label, f"seed{seed}_{i:02d}", f.rgb, f.path_mask, None, sp) for i, f in enumerate(frames)]


#: Extra training scenes of the road network that look at a rock or puddle on the path
#: (:func:`obstacle_items`): in the plain scenes an obstacle is rarely in view, and a
#: closed-loop run fails where the network calls one road.
TRAIN_OBSTACLE_SCENES = 48
#: Of those, the scenes each training pass of the shipped network sees (a new draw each
#: pass; 0: none, the network is trained without them). No setting tried beat the network
#: trained without them on both training-split checks: the closed loop's failures on
#: worlds 0-39 (``python -m visnav.experiments.closed_loop failures 0 40 best``) and the
#: cross-sequence check (:func:`sequence_holdout`); ``train-cnn --obstacle-per-pass K
#: [--hole-weight W] --out-dir DIR``, then ``holdout --cnn-dir DIR`` and ``closed_loop
#: obstacles 0 40`` / ``failures 0 40 best`` with that network, re-run the comparison.
TRAIN_OBSTACLE_PER_PASS = 0
#: Rocks and puddles per 10 m of path in the worlds of those scenes (a default world has 1).
TRAIN_OBSTACLE_DENSITY = 3.0
#: Distance ahead, metres, of the obstacle each of those scenes looks at (the loop's camera
#: sees the ground from 1.06 m on).
TRAIN_OBSTACLE_AHEAD_M = (1.3, 4.0)
#: Every training world's seed is below this. Scenes of seed ``s`` use worlds
#: ``make_world(100003 * s + i)``: seed 0's scenes ``i < 100`` are worlds 0-99, no world of
#: another seed's scenes (100003 and up) and none of the closed loop's held-out worlds (100-119).
TRAIN_WORLD_SEED_LIMIT = 100


def obstacle_world_seeds(n: int = TRAIN_OBSTACLE_SCENES) -> list[int]:
    """World seeds of the ``n`` obstacle scenes: they go on from the plain scenes of
    :data:`TRAIN_SYNTH_SEED` (worlds ``TRAIN_SYNTH_SCENES .. TRAIN_SYNTH_SCENES + n - 1``)
    and stay below :data:`TRAIN_WORLD_SEED_LIMIT`."""
    first = TRAIN_SYNTH_SEED * 100003 + TRAIN_SYNTH_SCENES
    if not 0 <= n or first + n > TRAIN_WORLD_SEED_LIMIT:
        raise ValueError(f"n obstacle scenes must be in [0, {TRAIN_WORLD_SEED_LIMIT - first}] so that every "
                         f"training world seed stays below {TRAIN_WORLD_SEED_LIMIT}, got {n!r}")
    return list(range(first, first + n))


def training_world_seeds(n_synth: int = TRAIN_SYNTH_SCENES, n_obstacle: int = TRAIN_OBSTACLE_SCENES) -> list[int]:
    """Every :func:`visnav.synth.make_world` seed the road network's training scenes use."""
    return [TRAIN_SYNTH_SEED * 100003 + i for i in range(n_synth)] + obstacle_world_seeds(n_obstacle)


def obstacle_pose(world, rng: np.random.Generator, ahead_m: tuple[float, float] = TRAIN_OBSTACLE_AHEAD_M,
                  tries: int = 20) -> np.ndarray:
    """A robot pose (world frame, (3,) x, y metres, theta radians) that looks at an obstacle.

    A random obstacle cell of ``world`` is projected onto the path's centre line; the pose
    stands ``ahead_m`` (uniform) before it along the line, up to 0.2 m off the line and
    turned up to 10 deg from its direction, redrawn (up to ``tries`` times) until the
    ground 1.1 m straight ahead is path (the robot stands on the path). Without obstacles,
    any place at least 6 m along the path.
    """
    from visnav import se2, synth

    line = world.centreline
    sl = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(line, axis=0).T))])
    cells = np.argwhere(world.obstacle)
    pose = None
    for _ in range(int(tries)):
        if len(cells):
            xy = world.grid.to_ground(cells[rng.integers(len(cells))].astype(float))
            s_obst = float(sl[np.argmin(np.hypot(*(line - xy).T))])
        else:
            s_obst = float(rng.uniform(6.0, sl[-1] - 2.0))
        s = float(np.clip(s_obst - rng.uniform(*ahead_m), 0.5, sl[-1] - 2.0))
        base = synth.trajectory(world, 1, start_m=s, wobble_m=0.0, lookahead_m=2.0)[0]
        lateral = rng.uniform(-0.2, 0.2)
        pose = base + np.array([-math.sin(base[2]) * lateral, math.cos(base[2]) * lateral,
                                math.radians(rng.uniform(-10.0, 10.0))])
        if world.sample_path(se2.transform_points(pose, np.array([[1.1, 0.0], [1.1, 0.15], [1.1, -0.15]]))).all():
            break
    return pose


def obstacle_items(n: int = TRAIN_OBSTACLE_SCENES) -> list[Item]:
    """``n`` training scenes (set ``"synth_obstacle"``) with a rock or puddle ahead.

    Scene ``k`` is world :func:`obstacle_world_seeds` ``[k]`` (24 m, a random layout,
    :data:`TRAIN_OBSTACLE_DENSITY` obstacles per 10 m), seen by the closed loop's camera
    (:func:`visnav.geometry.default_camera`, broadband sensor) from the path's centre line
    (:func:`obstacle_pose`: :data:`TRAIN_OBSTACLE_AHEAD_M` before a random obstacle),
    under a random time of day (7-17 h) and weather as :func:`visnav.synth.render_scenes`
    draws them; truth = the rendered path mask, which
    excludes the obstacles. Deterministic.
    """
    from visnav import synth

    seeds = obstacle_world_seeds(n)
    rng = np.random.default_rng(np.random.SeedSequence([TRAIN_SYNTH_SEED, 29]))
    wprob = np.array([2.0 if w == "clear" else 1.0 for w in synth.WEATHERS])
    items = []
    for k, ws in enumerate(seeds):
        world = synth.make_world(ws, str(rng.choice(synth.LAYOUTS)), size_m=24.0,
                                 obstacles_per_10m=TRAIN_OBSTACLE_DENSITY)
        pose = obstacle_pose(world, rng)
        lt = synth.Lighting.at(float(rng.uniform(7.0, 17.0)), str(rng.choice(synth.WEATHERS, p=wprob / wprob.sum())))
        f = synth.render_frame(world, pose, lighting=lt, rng=int(rng.integers(0, 2 ** 63)), keep_linear=False)
        items.append(Item("synth_obstacle", f"obstacle{ws:02d}", f.rgb, f.path_mask, None, "train"))
    return items


# ----------------------------------------------------------------------------- running


def _quiet(fn: Callable[[np.ndarray], segment.PathDetection], rgb: np.ndarray) -> segment.PathDetection:
    # A frame where no path is found is a result here (an empty or fallback mask), not an error.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", segment.PathNotFoundWarning)
        return fn(rgb)


def _iou(mask: np.ndarray, it: Item) -> float:
    return mask_scores(mask, it.truth, it.valid)["iou"]


def _mean_iou(fn: Callable[[np.ndarray], segment.PathDetection], items: list[Item]) -> float:
    return float(np.mean([_iou(_quiet(fn, it.rgb).mask, it) for it in items]))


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
               "split": "train" if it.split == "train" else "held out",
               "kmeans": f"k={row['k']} {'+'.join(row['features'])} w={row['weights']}"}
        for m, fn in METHODS.items():
            if m in BASELINES:
                continue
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
            recs.append({"set": it.set, "split": "train" if it.split == "train" else "held out",
                         "frame": it.name, "method": m,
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


#: The column of the detector whose probabilities ``geometric`` refines (the road MLP,
#: :func:`visnav.segment.road_probability`): ``best`` while the MLP is best, else ``learned``.
GEOMETRIC_BASE = "best" if segment.BEST_METHOD == "learned" else "learned"
#: The differences of :func:`margin_table`: what colour invariance buys, what ``best`` adds
#: to the thesis detector and to the trapezoid, and what the road geometry adds to the map it
#: refines: the road MLP's (:data:`GEOMETRIC_BASE`) and the road network's (:data:`CNN_GEOMETRY_PAIR`).
MARGIN_PAIRS = (("invariant", "color"), ("best", "invariant"), ("best", "trapezoid"), ("geometric", GEOMETRIC_BASE),
                CNN_GEOMETRY_PAIR)


def margin_table(scores: pd.DataFrame, seed: int = 0) -> pd.DataFrame:
    """Per data set: mean IoU of each method, invariant - color (what colour invariance
    buys), best - invariant and best - trapezoid, with the number of frames on which
    each difference is positive (also geometric - :data:`GEOMETRIC_BASE`: what the road geometry adds),
    and a 95 % bootstrap interval over frames (seeded by
    ``seed``) of best - trapezoid (``best_minus_trapezoid_lo95`` / ``_hi95``)."""
    piv = scores.pivot_table(index=["set", "frame"], columns="method", values="iou")
    split = scores.groupby("set")["split"].first()
    recs = []
    for s_, grp in piv.groupby(level="set"):
        rec = {"set": s_, "split": "train" if split[s_] == "train" else "held out", "frames": len(grp)}
        for m in grp.columns:
            rec[f"iou_{m}"] = grp[m].mean()
        for a, b in MARGIN_PAIRS:
            if a in grp and b in grp:
                d = grp[a] - grp[b]
                rec[f"{a}_minus_{b}"] = d.mean()
                if (a, b) == ("best", "trapezoid"):  # the headline: a 95 % bootstrap over frames,
                    # its interval right beside the margin it belongs to
                    rec["best_minus_trapezoid_lo95"], rec["best_minus_trapezoid_hi95"] = \
                        bootstrap_mean_interval(d.to_numpy(), seed=seed)
                rec[f"frames_{a}_better_than_{b}"] = int((d > 0).sum())
        recs.append(rec)
    return pd.DataFrame(recs).set_index("set")


def timing_table(rgb: np.ndarray, repeats: int = 15, include_kmeans: bool = True) -> pd.DataFrame:
    """Median ms per 240 x 320 frame of each method on one core, beside the thesis's
    colour stage (:data:`THESIS_COLOR_STAGE_S`) (the thesis gives no per-method time beyond that). ``cost_map`` is the
    cost map alone, from a ready mask."""
    from visnav.bench import single_thread

    single_thread()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", segment.PathNotFoundWarning)
        mask = segment.detect_path(rgb).mask
    fns = {"invariant": lambda: segment.detect_path(rgb), "color": lambda: segment.detect_path_color(rgb),
           "likelihood": lambda: segment.detect_path_likelihood(rgb),
           "best": lambda: segment.detect(rgb, "best"),
           "geometric": lambda: segment.detect(rgb, "geometric"),
           **{m: (lambda m=m: segment.detect(rgb, m)) for m in LEARNED_METHODS if m != segment.BEST_METHOD},
           CNN_OTHER: lambda: METHODS[CNN_OTHER](rgb),
           "trapezoid": lambda: segment.detect_path_trapezoid(rgb),
           "random_walker": lambda: segment.detect_path_random_walker(rgb),
           "cost_map": lambda: segment.cost_map(mask)}
    if include_kmeans:
        fns["kmeans (k=3, l2+xy)"] = lambda: segment.detect_path_kmeans(rgb)
    recs = []
    for name, fn in fns.items():
        reps = 3 if name.startswith(("kmeans", "random_walker")) else repeats
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", segment.PathNotFoundWarning)
            ms = time_call(fn, repeats=reps, number=1 if name.startswith(("kmeans", "random_walker")) else None)
        recs.append({"method": name, "ms_per_frame": ms, "fps": 1000.0 / ms,
                     "thesis_ms": THESIS_COLOR_STAGE_S * 1e3 if name == "invariant" else None})
    return pd.DataFrame(recs).set_index("method")


# ----------------------------------------------------------------------------- figures


def figure3(item: Item, method: str = "invariant"):
    """Fig 3: the detected path over the frame, blue = path, red = non-path."""
    import matplotlib.pyplot as plt

    from visnav.plots import overlay_mask, show_image

    det = _quiet(METHODS[method], item.rgb)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    show_image(axes[0], item.rgb, f"{item.set}/{item.name}")
    show_image(axes[1], overlay_mask(item.rgb, det.mask), f"{method} detector (seed region in yellow)")
    r0, r1, c0, c1 = det.seed_box
    axes[1].add_patch(plt.Rectangle((c0 - 0.5, r0 - 0.5), c1 - c0, r1 - r0, fill=False, ec="yellow", lw=1))
    fig.tight_layout()
    return fig


def figure4(item: Item, method: str = "invariant", sigma: float = 6.0):
    """Fig 4: the pixel-density cost map ``1 - GaussianBlur(mask)``, blue = low, red = high."""
    import matplotlib.pyplot as plt

    from visnav.plots import show_image

    det = _quiet(METHODS[method], item.rgb)
    cost = segment.cost_map(det.mask, sigma=sigma)
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.4))
    show_image(axes[0], det.mask, "path mask")
    im = show_image(axes[1], cost, f"cost map (sigma = {sigma:g} px)", cmap="jet", vmin=0, vmax=1)
    fig.colorbar(im, ax=axes[1], fraction=0.035)
    fig.tight_layout()
    return fig


def figure8(rows: list[tuple[dict, Item]], masks: dict):
    """Fig 8: per Table 1 image, k-means | invariant | color | likelihood | best | truth."""
    from visnav.plots import image_grid, overlay_mask

    grid, titles = [], []
    for row, it in rows:
        cells, tt = [], []
        for m in ("kmeans", "invariant", "color", "likelihood", "best"):
            cells.append(overlay_mask(it.rgb, masks[(it.name, m)]))
            tt.append(f"{row['row']}: {m}" + ("" if m == "kmeans" else
                                               f" (SAD {sad(masks[(it.name, 'kmeans')], masks[(it.name, m)])})"))
        cells.append(overlay_mask(it.rgb, it.truth, valid=it.valid) if it.truth is not None else it.rgb)
        tt.append("truth" if it.truth is not None else "(no truth)")
        grid.append(cells)
        titles.append(tt)
    return image_grid(grid, titles=titles, cell=2.0)


def cnn_geometry_settings() -> dict[str, float]:
    """The road geometry's settings of :func:`visnav.segment.detect_path_cnn` (its defaults:
    ``min_support``, ``edge_weight``, ``level``, ``weight``; the ``cnn_geometric`` tune's choice)."""
    pars = inspect.signature(segment.detect_path_cnn).parameters
    return {k: float(pars[k].default) for k in ("min_support", "edge_weight", "level", "weight")}


def figure_geometry(items: list[Item], per_set: int = 1):
    """The road geometry on the road network's probabilities, on the first ``per_set``
    frames of each set: the plain network | the network refined by the geometry
    (:func:`visnav.segment.detect_path_cnn` with ``geometry=True`` and its settings,
    :func:`cnn_geometry_settings`) with the vanishing point and the two borders drawn
    (magenta) | truth. A frame without a confident vanishing point says so in its title."""
    import matplotlib.pyplot as plt

    from visnav import road_geometry
    from visnav.plots import overlay_mask, show_image

    chosen, seen = [], {}
    for it in items:
        if it.truth is not None and seen.get(it.set, 0) < per_set:
            chosen.append(it)
            seen[it.set] = seen.get(it.set, 0) + 1
    settings = cnn_geometry_settings()
    fig, axes = plt.subplots(len(chosen), 3, figsize=(9, 2.4 * len(chosen)), squeeze=False)
    for ax, it in zip(axes, chosen):
        prob = segment.road_net_probability(it.rgb)
        geo = road_geometry.find_road_geometry(prob, it.rgb, min_support=settings["min_support"],
                                               edge_weight=settings["edge_weight"], level=settings["level"])
        plain = _quiet(lambda x: segment.detect_path_cnn(x, geometry=False), it.rgb).mask
        refined = _quiet(lambda x: segment.detect_path_cnn(x, geometry=True), it.rgb).mask
        show_image(ax[0], overlay_mask(it.rgb, plain), f"{it.set}: cnn, no geometry")
        show_image(ax[1], overlay_mask(it.rgb, refined),
                   "cnn + geometry" + ("" if geo else " (no vanishing point: unrefined)"))
        if geo is not None:
            (x, y), far = geo.vp, float(np.hypot(*it.rgb.shape[:2]))
            for a in (geo.left, geo.right):
                r = np.radians(a)
                ax[1].plot([x, x + far * np.sin(r)], [y, y + far * np.cos(r)], color="magenta", lw=1.5)
            ax[1].plot([x], [y], "o", color="magenta", ms=4)
            ax[1].set_xlim(-0.5, it.rgb.shape[1] - 0.5)
            ax[1].set_ylim(it.rgb.shape[0] - 0.5, -0.5)
        show_image(ax[2], overlay_mask(it.rgb, it.truth, valid=it.valid), "truth")
    fig.tight_layout()
    return fig


# ----------------------------------------------------------------------------- key figures


#: Real held-out sets on which notebook 02 states its targets for ``best``.
TARGET_IOU = 0.80
TARGET_MARGIN_OVER_TRAPEZOID = 0.15
#: Difference in mean IoU beyond which the ablation says colour invariance helped (or hurt).
INVARIANCE_MARGIN = 0.02


def margin_figures(margins: pd.DataFrame, synth_seed: int) -> dict[str, dict]:
    """The per-set figures of :func:`margin_table` (mean IoU per method, the margins, the
    frames, the bootstrap interval of best minus trapezoid), the mean IoU of ``best`` over
    the held-out real frames and the targets it is held to: every number
    :func:`results_paragraph` quotes about the sets."""
    figs: dict[str, dict] = {}
    for s_, row in margins.iterrows():
        split = row["split"]
        what = (f"synthetic scenes with cast shadows, seed {synth_seed}" if s_ == "synth" else str(s_))
        figs[f"frames_{s_}"] = figure(int(row["frames"]), "frames", None, f"frames scored on {what} ({split})")
        for col in row.index:
            if col.startswith("iou_"):
                m = col[4:]
                figs[f"iou_{m}_{s_}"] = figure(float(row[col]), "IoU", None,
                                               f"mean IoU of {m} on {what} ({int(row['frames'])} frames, {split})")
        for a, b in MARGIN_PAIRS:
            if f"{a}_minus_{b}" in row:
                figs[f"iou_margin_{a}_minus_{b}_{s_}"] = figure(
                    float(row[f"{a}_minus_{b}"]), "IoU", None,
                    f"{a} minus {b}, mean over {what} ({split}); {a} better on "
                    f"{int(row[f'frames_{a}_better_than_{b}'])}/{int(row['frames'])} frames")
        for end in ("lo95", "hi95"):
            col = f"best_minus_trapezoid_{end}"
            if col in row and np.isfinite(row[col]):
                figs[f"iou_margin_best_minus_trapezoid_{end}_{s_}"] = figure(
                    float(row[col]), "IoU", None,
                    f"{'low' if end == 'lo95' else 'high'} end of the 95 % bootstrap interval over frames "
                    f"of best minus trapezoid on {what} ({split})")
    real_test = margins[(margins["split"] == "held out") & (margins.index != "synth")]
    if len(real_test) and "iou_best" in real_test:
        frames = real_test["frames"].astype(float)
        figs["iou_best_real_held_out"] = figure(
            float((real_test["iou_best"] * frames).sum() / frames.sum()), "IoU", TARGET_IOU,
            f"mean IoU of best over the {int(frames.sum())} held-out real frames ({', '.join(real_test.index)}); "
            f"target {TARGET_IOU}")
    figs["target_iou"] = figure(TARGET_IOU, "IoU", None, "mean IoU aimed for by best on the held-out real frames")
    figs["target_margin_over_trapezoid"] = figure(
        TARGET_MARGIN_OVER_TRAPEZOID, "IoU", None, "margin of best over the trapezoid aimed for on each real set")
    return figs


def holdout_figures(holdout: pd.DataFrame) -> dict[str, dict]:
    """The figures of :func:`sequence_holdout`: per CamVid sequence the learned model trained
    without it, the trapezoid and the KITTI-like view, the margin over the trapezoid, and the
    mean over the sequences (what the cross-sequence part of :func:`results_paragraph` quotes)."""
    figs: dict[str, dict] = {}
    for s_, row in holdout.iterrows():
        figs[f"iou_best_sequence_holdout_{s_}"] = figure(
            float(row["iou_best"]), "IoU", TARGET_IOU,
            f"mean IoU on CamVid {s_} of the learned model trained without that sequence")
        for col, what in (("iou_geometric", "the road MLP's probabilities (trained without it) refined by the road geometry"),
                          ("iou_wide_geometric", "the geometric refinement on the KITTI-like view"),
                          ("iou_trapezoid", "the trapezoid on the same frames"),
                          ("iou_wide_best", "the same model on the same frames seen as a KITTI-like "
                                            f"{WIDE_VIEW_ASPECT}:1 camera"),
                          ("iou_wide_trapezoid", f"the trapezoid on the {WIDE_VIEW_ASPECT}:1 view")):
            if col in row:
                figs[f"{col}_sequence_holdout_{s_}"] = figure(
                    float(row[col]), "IoU", TARGET_IOU if col == "iou_wide_best" else None,
                    f"cross-sequence check on CamVid {s_}: {what}")
        for m in (*LEARNED_METHODS, CNN_OTHER):
            for view, what in (("", ""), ("wide_", f" seen as a KITTI-like {WIDE_VIEW_ASPECT}:1 camera")):
                if f"iou_{view}{m}" in row:
                    figs[f"iou_{view}{m}_sequence_holdout_{s_}"] = figure(
                        float(row[f"iou_{view}{m}"]), "IoU", None,
                        f"cross-sequence check on CamVid {s_}{what}: the {m} detector trained without that sequence "
                        "(not best)")
        if "iou_trapezoid" in row:
            figs[f"iou_margin_best_minus_trapezoid_sequence_holdout_{s_}"] = figure(
                float(row["iou_best"] - row["iou_trapezoid"]), "IoU", None,
                f"cross-sequence check on CamVid {s_}: best minus the trapezoid")
    if len(holdout):
        figs["iou_best_sequence_holdout_mean"] = figure(
            float(holdout["iou_best"].mean()), "IoU", None,
            f"mean over the {len(holdout)} CamVid sequences of the model trained without each")
    for m in ("geometric", "wide_best", "wide_geometric",
              *(f"{v}{lm}" for lm in (*LEARNED_METHODS, CNN_OTHER) for v in ("", "wide_"))):
        if len(holdout) and f"iou_{m}" in holdout:
            figs[f"iou_{m}_sequence_holdout_mean"] = figure(
                float(holdout[f"iou_{m}"].mean()), "IoU", None,
                f"cross-sequence check, mean over the {len(holdout)} CamVid sequences: {m}")
    if "iou_wide_best" in holdout:
        figs["wide_view_aspect"] = figure(WIDE_VIEW_ASPECT, ":1", None,
                                          "width over height of the KITTI-like view of the cross-sequence check")
    ref, pla = CNN_GEOMETRY_PAIR
    cols = [f"iou_{view}{m}" for view in ("", "wide_") for m in (ref, pla)]
    if len(holdout) and all(c in holdout for c in cols):
        r = holdout[[f"iou_{ref}", f"iou_wide_{ref}"]].to_numpy()
        q = holdout[[f"iou_{pla}", f"iou_wide_{pla}"]].to_numpy()
        n = r.size
        figs["iou_cnn_refined_protocol_mean"] = figure(
            float(r.mean()), "IoU", None, f"cross-sequence check, mean of its {n} numbers (each sequence, both views): "
                                          "the road network refined by the road geometry")
        figs["iou_cnn_plain_protocol_mean"] = figure(
            float(q.mean()), "IoU", None, f"cross-sequence check, mean of its {n} numbers: the plain road network")
        figs["cnn_geometry_protocol_not_worse"] = figure(
            int((r >= q).sum()), "numbers", None,
            f"of the {n} numbers of the cross-sequence check, those on which the road geometry costs the network nothing")
        figs["cnn_geometry_protocol_numbers"] = figure(n, "numbers", None,
                                                       "numbers of the cross-sequence check (sequences x views)")
        for s_, row in holdout.iterrows():
            for view in ("", "wide_"):
                figs[f"iou_margin_{view}cnn_geometry_sequence_holdout_{s_}"] = figure(
                    float(row[f"iou_{view}{ref}"] - row[f"iou_{view}{pla}"]), "IoU", None,
                    f"cross-sequence check on CamVid {s_}{' (KITTI-like view)' if view else ''}: the road network "
                    "refined by the road geometry minus the plain network")
    return figs


def half_split_figures(half: pd.DataFrame) -> dict[str, dict]:
    """The figures of :func:`synth_half_split` (its record, :func:`load_half_split`): per
    half and method the mean IoU, and per method the mean over the two halves (what
    :func:`half_split_paragraph` quotes)."""
    figs: dict[str, dict] = {}
    cols = [c for c in half.columns if c.startswith("iou_")]
    for h, row in half.iterrows():
        for c in cols:
            figs[f"{c}_half_split_{h}"] = figure(
                float(row[c]), "IoU", None, f"synthetic half split, the {h} half of the seed-{TRAIN_SYNTH_SEED} "
                                            f"scenes ({int(row['frames'])} scenes, train) held out: {c[4:]}")
    for c in cols:
        figs[f"{c}_half_split_mean"] = figure(float(half[c].mean()), "IoU", None,
                                              f"synthetic half split, mean over the two halves: {c[4:]}")
    figs["half_split_seed"] = figure(TRAIN_SYNTH_SEED, "", None, "seed of the synthetic training scenes the half split cuts")
    return figs


def half_split_paragraph(figs: dict[str, dict]) -> Prose:
    """Markdown: the synthetic half-split check (figures of :func:`half_split_figures`):
    ``best`` on each half beside the other learned detector, the network the other way
    round (:data:`CNN_OTHER`), the trapezoid and the thesis detector; verdicts by comparison."""
    def v(key: str):
        return figs[key]["value"]

    if "iou_best_half_split_mean" not in figs:
        return paragraph("", figs)
    words = {}
    others = [m for m in ("learned", "cnn", CNN_OTHER, "trapezoid", "invariant") if f"iou_{m}_half_split_mean" in figs]
    bits = []
    for m in others:
        d = v("iou_best_half_split_mean") - v(f"iou_{m}_half_split_mean")
        words[f"hs_{m}"] = "above" if d > 0 else ("below" if d < 0 else "level with")
        name = {"invariant": "the thesis detector", "trapezoid": "the trapezoid"}.get(m, f"`{m}`")
        bits.append(f"{name} {{iou_{m}_half_split_mean}} (`best` **{{hs_{m}}}**)")
    text = (f"On the synthetic half split (a second training-split check: the seed-{{half_split_seed}} scenes cut in "
            "two, each half scored by a road MLP and a road network trained on the CamVid training frames and the "
            f"other half; recorded by `{HALF_SPLIT_COMMAND}` in `docs/synth_half_split.csv`), `best` scores "
            "{iou_best_half_split_first} and {iou_best_half_split_second} on the two halves, a mean of "
            "{iou_best_half_split_mean}, against " + ", ".join(bits) + ".")
    return paragraph(text, figs, **words)


def ablation_figures(ablation: pd.DataFrame) -> dict[str, dict]:
    """The figures of :func:`ablation_table` (mean IoU per variant and set, each set's camera
    angle) and the count of sets on which invariance helped: what :func:`invariance_paragraph`
    quotes."""
    figs: dict[str, dict] = {}
    for s_, row in ablation.iterrows():
        for col in ablation.columns:
            if col != "verdict":
                figs[f"ablation_{col}_{s_}"] = figure(float(row[col]), "deg" if col == "camera_theta_deg" else "IoU",
                                                      None, f"ablation on {s_}: {col}")
    figs["ablation_sets_helped"] = figure(int((ablation["verdict"] == "helped").sum()), "sets", None,
                                          "sets on which the thesis detector beats the same procedure on RGB")
    figs["ablation_sets"] = figure(len(ablation), "sets", None, "sets of the ablation")
    figs["ablation_margin"] = figure(INVARIANCE_MARGIN, "IoU", None,
                                     "difference in mean IoU beyond which invariance is said to help or hurt")
    return figs


def key_figures(t1: pd.DataFrame, margins: pd.DataFrame, timing: pd.DataFrame,
                synth_seed: int, scores: pd.DataFrame | None = None,
                ablation: pd.DataFrame | None = None, holdout: pd.DataFrame | None = None,
                half: pd.DataFrame | None = None) -> dict[str, dict]:
    """The key figures for ``02_path_detection.json`` (``scores`` adds SAD against truth
    on the synthetic scenes: Table 1's measure with the truth as the reference).

    Every IoU figure names its set's split; the Table 1 means are over the held-out rows
    only (``sad_*_mean``), with the all-rows means beside them (``sad_*_mean_all_rows``).
    The figures of :func:`margin_figures`, :func:`holdout_figures`,
    :func:`half_split_figures` (``half``, the record of :func:`synth_half_split`) and
    :func:`ablation_figures` are among them."""
    figs: dict[str, dict] = {}
    if scores is not None and (scores["set"] == "synth").any():
        syn = scores[scores["set"] == "synth"].groupby("method")["sad"].mean()
        for m in ("invariant", "color", "likelihood", "best"):
            if m in syn:
                figs[f"sad_{m}_synth_vs_truth"] = figure(
                    float(syn[m]), "pixels", None,
                    f"mean SAD against the true path mask on the synthetic scenes, seed {synth_seed}")
    figs.update(margin_figures(margins, synth_seed))
    if holdout is not None and len(holdout):
        figs.update(holdout_figures(holdout))
    if half is not None and len(half):
        figs.update(half_split_figures(half))
    if ablation is not None:
        figs.update(ablation_figures(ablation))
    thesis_inv = float(np.nanmean(THESIS_TABLE1["thesis_sad_invariant"].astype(float)))
    thesis_col = float(np.nanmean(THESIS_TABLE1["thesis_sad_color"].astype(float)))
    held = t1[t1["split"] == "held out"]
    for m, th in (("invariant", thesis_inv), ("color", thesis_col), ("likelihood", None), ("best", None)):
        if len(held):
            figs[f"sad_{m}_mean"] = figure(float(held[f"sad_{m}"].mean()), "pixels", th,
                                       f"mean SAD against the k-means references over our {len(held)} held-out "
                                       "Table 1 images (different images from the thesis's; thesis: its rows 1-9)")
        figs[f"sad_{m}_mean_all_rows"] = figure(float(t1[f"sad_{m}"].mean()), "pixels", th,
                                                f"the same over all {len(t1)} rows, training-split rows included")
    figs["table1_rows_invariant_below_color"] = figure(
        int((held["sad_invariant"] < held["sad_color"]).sum()), "rows", 9,
        f"held-out Table 1 rows (of {len(held)}) where the invariant detector is closer to k-means than the color one")
    for m in timing.index:
        key = "ms_per_frame_" + m.split(" ")[0]
        th = THESIS_COLOR_STAGE_S * 1e3 if m == "invariant" else None
        figs[key] = figure(float(timing.loc[m, "ms_per_frame"]), "ms", th,
                           f"median time per 240x320 frame, one core: {m}"
                           + (f" (thesis: its colour stage in MATLAB, {th:.1f} ms)" if th else ""))
    return figs


# ----------------------------------------------------------------------------- ablation and prose


def camera_angles(items: list[Item]) -> dict[str, float]:
    """The invariant angle of each set from its own frames, by entropy minimisation
    (:func:`visnav.color.calibrate_angle`, as Alvarez & Lopez calibrate a camera): no truth used."""
    from visnav.color import calibrate_angle

    by_set: dict[str, list[np.ndarray]] = {}
    for it in items:
        by_set.setdefault(it.set, []).append(it.rgb)
    return {s_: float(calibrate_angle(frames, n_bootstrap=0, rng=0).theta_deg) for s_, frames in by_set.items()}


def ablation_table(items: list[Item], angles: dict[str, float] | None = None,
                   swept_theta: float = SWEPT_THETA_DEG) -> pd.DataFrame:
    """The ablation the thesis never ran: mean IoU per set of the thesis detector with the
    L2 band only, the log-chromaticity band only and their AND (at 43.58 degrees), the AND
    at each set's camera angle (:func:`camera_angles`) and at the angle swept on the
    training split, beside the same procedure on RGB (no invariance) and the trapezoid.

    ``verdict`` says whether invariance helped on the set: the thesis detector (AND at
    43.58) against RGB, "helped" / "hurt" beyond :data:`INVARIANCE_MARGIN` IoU, else
    "no clear difference".
    """
    angles = camera_angles(items) if angles is None else angles
    variants: dict[str, Callable[[Item], np.ndarray]] = {
        "and_43.58": lambda it: segment.detect_path(it.rgb),
        "l2_only": lambda it: segment.detect_path(it.rgb, bands="l2"),
        "chroma_only_43.58": lambda it: segment.detect_path(it.rgb, bands="chroma"),
        "and_camera": lambda it: segment.detect_path(it.rgb, theta_deg=angles[it.set]),
        "chroma_only_camera": lambda it: segment.detect_path(it.rgb, bands="chroma", theta_deg=angles[it.set]),
        "and_swept": lambda it: segment.detect_path(it.rgb, theta_deg=swept_theta),
        "rgb (no invariance)": lambda it: segment.detect_path_color(it.rgb),
        "trapezoid": lambda it: segment.detect_path_trapezoid(it.rgb),
    }
    recs = {}
    for it in items:
        if it.truth is None:
            continue
        r = recs.setdefault(it.set, {v: [] for v in variants})
        for v, fn in variants.items():
            r[v].append(mask_scores(_quiet(lambda x, fn=fn, it=it: fn(it), it.rgb).mask, it.truth, it.valid)["iou"])
    out = pd.DataFrame({s_: {v: float(np.mean(x)) for v, x in r.items()} for s_, r in recs.items()}).T
    out.insert(0, "camera_theta_deg", [angles[s_] for s_ in out.index])
    d = out["and_43.58"] - out["rgb (no invariance)"]
    out["verdict"] = np.where(d > INVARIANCE_MARGIN, "helped",
                              np.where(d < -INVARIANCE_MARGIN, "hurt", "no clear difference"))
    out.index.name = "set"
    return out


def invariance_paragraph(ablation: pd.DataFrame, splits: dict[str, str] | None = None) -> Prose:
    """Markdown: per set, whether colour invariance helped, from :func:`ablation_table`,
    its numbers the figures of :func:`ablation_figures` (which the key figures record)."""
    splits = splits or {}
    figs = ablation_figures(ablation)
    parts = []
    for s_, row in ablation.iterrows():
        best_var = max(("and_43.58", "l2_only", "chroma_only_43.58", "and_camera", "chroma_only_camera", "and_swept"),
                       key=lambda v: row[v])
        a = f"ablation_{{}}_{s_}".format
        parts.append(
            f"- **{s_}** ({splits.get(s_, 'held out')}): invariance **{row['verdict']}**: the thesis detector "
            f"{{{a('and_43.58')}}} against {{{a('rgb (no invariance)')}}} on RGB; L2 alone "
            f"{{{a('l2_only')}}}, log-chroma alone {{{a('chroma_only_43.58')}}}; the camera's angle "
            f"({{{a('camera_theta_deg')}}} deg) gives {{{a('and_camera')}}}, the swept one {{{a('and_swept')}}}; "
            f"best variant `{best_var}` ({{{a(best_var)}}}), the trapezoid {{{a('trapezoid')}}}.")
    head = ("Colour invariance helped the thesis's procedure on {ablation_sets_helped} of {ablation_sets} sets "
            "(against the same procedure on RGB, margin {ablation_margin} IoU):")
    return paragraph(head + "\n\n" + "\n".join(parts), figs)


def timing_intro(thesis_ms: float = THESIS_COLOR_STAGE_S * 1e3) -> str:
    """Markdown introducing the timing table, with the thesis's time per frame from
    :mod:`visnav.thesis` (never typed into the notebook)."""
    return (f"Median of repeated runs on one core. The thesis gives {thesis_ms:.1f} ms per frame for its "
            "colour stage in MATLAB (3.2) and no per-method times beyond that. k-means is timed once per "
            "run (it is the slow reference the thesis sets out to replace).")


def results_paragraph(margins: pd.DataFrame, figs: dict[str, dict]) -> Prose:
    """Markdown: how ``best`` did against the trapezoid and the thesis detector per set,
    and whether the targets were met (each verdict chosen by a comparison here).

    ``margins`` (:func:`margin_table`) gives the sets and their splits; every number is a
    figure of ``figs``, the key figures (:func:`margin_figures`, :func:`holdout_figures`)."""
    def v(key: str):
        return figs[key]["value"]

    words: dict[str, str] = {}
    lines = []
    for s_, row in margins.iterrows():
        if f"iou_best_{s_}" not in figs:
            continue
        words[f"side_{s_}"] = "above" if v(f"iou_margin_best_minus_trapezoid_{s_}") > 0 else "below"
        ci = ""
        if f"iou_margin_best_minus_trapezoid_lo95_{s_}" in figs:
            ci = (f"; 95 % bootstrap interval of the margin over frames {{iou_margin_best_minus_trapezoid_lo95_{s_}:sign}}"
                  f" to {{iou_margin_best_minus_trapezoid_hi95_{s_}:sign}}"
                  f"{', from one frame only' if v(f'frames_{s_}') == 1 else ''}")
        words[f"frames_word_{s_}"] = "frame" if v(f"frames_{s_}") == 1 else "frames"
        lines.append(f"- **{s_}** ({row['split']}, {{frames_{s_}}} {{frames_word_{s_}}}): best {{iou_best_{s_}}}, "
                     f"{{iou_margin_best_minus_trapezoid_{s_}:abs}} {{side_{s_}}} the trapezoid "
                     f"({{iou_trapezoid_{s_}}}{ci}); thesis detector "
                     f"{{iou_invariant_{s_}}}, random walker {{iou_random_walker_{s_}}}.")
    text = "\n".join(lines)
    real = [s_ for s_ in margins.index[(margins["split"] == "held out") & (margins.index != "synth")]
            if f"iou_best_{s_}" in figs]
    if "iou_best_real_held_out" in figs and real:
        words["met"] = "met" if v("iou_best_real_held_out") >= TARGET_IOU else "not met"
        words["margin_met"] = ("met" if all(v(f"iou_margin_best_minus_trapezoid_{s_}") >= TARGET_MARGIN_OVER_TRAPEZOID
                                            for s_ in real) else "not met")
        text += ("\n\nOn the held-out real frames the mean IoU of `best` is {iou_best_real_held_out}: the target of "
                 "{target_iou} is **{met}**, and the target of {target_margin_over_trapezoid} above the trapezoid "
                 "on each real held-out set is **{margin_met}**.")
    if "iou_best_synth" in figs:
        words["synth_side"] = "at least" if v("iou_best_synth") >= v("iou_invariant_synth") else "below"
        text += (" On the held-out synthetic shadow scenes `best` scores {iou_best_synth}, {synth_side} "
                 "the thesis detector's {iou_invariant_synth}.")
    holdout_text, holdout_words = _holdout_sentences(figs)
    return paragraph(text + holdout_text, figs, **{**words, **holdout_words})


def _holdout_sentences(figs: dict[str, dict]) -> tuple[str, dict[str, str]]:
    """The cross-sequence part of :func:`results_paragraph` (a template and its verdict
    words), from the ``*_sequence_holdout_*`` figures of :func:`holdout_figures`."""
    pre = "iou_best_sequence_holdout_"
    seqs = [k[len(pre):] for k in figs if k.startswith(pre) and k != pre + "mean"]
    if not seqs:
        return "", {}
    def v(key: str):
        return figs[key]["value"]

    words, parts = {}, []
    for q in seqs:
        txt = f"camvid_{q} {{{pre}{q}}}"
        if f"iou_trapezoid_sequence_holdout_{q}" in figs:
            d = v(f"iou_margin_best_minus_trapezoid_sequence_holdout_{q}")
            words[f"seq_side_{q}"] = "above" if d >= 0 else "below"
            words[f"seq_target_{q}"] = "met" if d >= TARGET_MARGIN_OVER_TRAPEZOID else "not met"
            txt += (f" ({{iou_margin_best_minus_trapezoid_sequence_holdout_{q}:abs}} {{seq_side_{q}}} the trapezoid's "
                    f"{{iou_trapezoid_sequence_holdout_{q}}}: margin target {{seq_target_{q}}})")
        if f"iou_wide_best_sequence_holdout_{q}" in figs and f"iou_wide_trapezoid_sequence_holdout_{q}" in figs:
            txt += (f", as a KITTI-like {{wide_view_aspect}}:1 camera {{iou_wide_best_sequence_holdout_{q}}} "
                    f"against the trapezoid's {{iou_wide_trapezoid_sequence_holdout_{q}}}")
        parts.append(txt)
    words["seq_mean_side"] = "at or above" if v(pre + "mean") >= TARGET_IOU else "below"
    text = ("\n\nAcross CamVid sequences (the model trained without the sequence it is scored on): "
            + "; ".join(parts) + ". Their mean, {" + pre + "mean}, is **{seq_mean_side}** the {target_iou} target.")
    for m in LEARNED_METHODS:
        if f"iou_{m}_sequence_holdout_mean" in figs:
            words[f"seq_other_side_{m}"] = "above" if v(f"iou_{m}_sequence_holdout_mean") > v(pre + "mean") else \
                "at or below"
            text += (f" The `{m}` detector, trained the same way, averages {{iou_{m}_sequence_holdout_mean}} "
                     f"({', '.join(f'camvid_{q} {{iou_{m}_sequence_holdout_{q}}}' for q in seqs)}): "
                     f"**{{seq_other_side_{m}}}** `best`.")
    return text, words


def _geometry_side(d: float) -> str:
    return "adds" if d > 0 else ("costs" if d < 0 else "changes nothing")


def _cnn_geometry_sentences(margins: pd.DataFrame, figs: dict[str, dict]) -> tuple[str, dict[str, str]]:
    """The road network's part of :func:`geometry_paragraph`: refined against plain per
    sequence and view of the cross-sequence check (the four numbers the default is decided
    on), the verdict, then the held-out sets."""
    def v(key: str):
        return figs[key]["value"]

    ref, pla = CNN_GEOMETRY_PAIR
    views = (("", "on the frames themselves"), ("wide_", "on the KITTI-like view"))
    pre = "iou_best_sequence_holdout_"
    seqs = [k[len(pre):] for k in figs if k.startswith(pre) and k != pre + "mean"]
    keys = [(q, view) for q in seqs for view, _ in views]
    if not seqs or "cnn_geometry_protocol_numbers" not in figs \
            or not all(f"iou_{view}{m}_sequence_holdout_{q}" in figs for q, view in keys for m in (ref, pla)):
        return "", {}
    words: dict[str, str] = {}
    parts = []
    for q in seqs:
        bits = []
        for view, label in views:
            r, p = f"iou_{view}{ref}_sequence_holdout_{q}", f"iou_{view}{pla}_sequence_holdout_{q}"
            words[f"cnn_{view}side_{q}"] = _geometry_side(v(r) - v(p))
            bits.append(f"{label} {{{r}}} against {{{p}}} (**{{cnn_{view}side_{q}}}** "
                        f"{{iou_margin_{view}cnn_geometry_sequence_holdout_{q}:sign}})")
        parts.append(f"camvid_{q}: " + ", ".join(bits))
    passes = (v("cnn_geometry_protocol_not_worse") == v("cnn_geometry_protocol_numbers")
              and v("iou_cnn_refined_protocol_mean") > v("iou_cnn_plain_protocol_mean"))
    words.update(cnn_rule="holds" if passes else "does not hold",
                 cnn_default=("refines by the road geometry" if CNN_REFINES else "runs the plain network"),
                 cnn_agree=("as the rule asks" if passes == CNN_REFINES else
                            "against what the rule asks of these networks: rerun the tune"))
    text = ("**The road network.** Refined by the road geometry with the settings chosen for its own "
            "probabilities (`python -m visnav.experiments.path_detection tune --only cnn_geometric`, on the "
            "fold networks' probabilities of the CamVid sequences and their KITTI-like views, averaged; the "
            "synthetic training scenes, which every shipped network saw, only guard the choice: no setting "
            "that scores them below the plain network is kept), the network against the "
            f"plain network (`{ref}` against `{pla}`) on the cross-sequence check: " + "; ".join(parts)
            + ". The geometry is at least as good on {cnn_geometry_protocol_not_worse} of the "
            "{cnn_geometry_protocol_numbers} numbers, with a mean of {iou_cnn_refined_protocol_mean} against "
            "{iou_cnn_plain_protocol_mean}: the rule for making it the default (at least as good on "
            "every one and better on the mean) **{cnn_rule}**, and `best` **{cnn_default}**, {cnn_agree}.")
    held = []
    for s_, row in margins.iterrows():
        key = f"iou_margin_{ref}_minus_{pla}_{s_}"
        if row["split"] != "held out" or key not in figs:
            continue
        words[f"cnn_held_{s_}"] = "better" if v(key) > 0 else ("worse" if v(key) < 0 else "the same")
        held.append(f"{s_} {{iou_{ref}_{s_}}} against {{iou_{pla}_{s_}}} ({{cnn_held_{s_}}})")
    if held:
        text += (f" On the held-out sets (never used to choose anything), `{ref}` against `{pla}`: "
                 + "; ".join(held) + ".")
    return text, words


def geometry_paragraph(margins: pd.DataFrame, figs: dict[str, dict]) -> Prose:
    """Markdown: what the road geometry adds to the road network (:data:`CNN_GEOMETRY_PAIR`,
    and whether that makes it ``best``'s default) and to the road MLP (``geometric``
    against :data:`GEOMETRIC_BASE`), first on the training protocol (the cross-sequence
    check, both views: what each was tuned on), then on the held-out sets as they fall;
    each verdict chosen by a comparison here. Every number is a figure of ``figs``
    (:func:`holdout_figures`, :func:`margin_figures`)."""
    def v(key: str):
        return figs[key]["value"]

    cnn_text, words = _cnn_geometry_sentences(margins, figs)
    parts = []
    for view, label in (("", "the frames themselves"), ("wide_", "the KITTI-like view")):
        g, b = f"iou_{view}geometric_sequence_holdout_mean", f"iou_{view}{GEOMETRIC_BASE}_sequence_holdout_mean"
        if g not in figs or (b not in figs and view):
            continue
        b = b if b in figs else f"iou_{GEOMETRIC_BASE}_sequence_holdout_mean"
        words[f"{view}verdict"] = _geometry_side(v(g) - v(b))
        parts.append(f"on {label} `geometric` scores {{{g}}} against `{GEOMETRIC_BASE}`'s {{{b}}} (the geometry "
                     f"**{{{view}verdict}}**)")
    text = ""
    if parts:
        text = ("**The road MLP** (`geometric`, its own settings: `tune --only geometric`). On the training "
                "protocol (the cross-sequence check: each CamVid sequence scored with the model "
                "trained without it; the geometry's settings were chosen on these frames and the synthetic "
                "training scenes), " + "; ".join(parts) + ".")
    held = []
    for s_, row in margins.iterrows():
        if row["split"] != "held out" or f"iou_margin_geometric_minus_{GEOMETRIC_BASE}_{s_}" not in figs:
            continue
        d = v(f"iou_margin_geometric_minus_{GEOMETRIC_BASE}_{s_}")
        words[f"held_{s_}"] = "better" if d > 0 else ("worse" if d < 0 else "the same")
        held.append(f"{s_} {{iou_geometric_{s_}}} against {{iou_{GEOMETRIC_BASE}_{s_}}} ({{held_{s_}}})")
    if held:
        text += (f" On the held-out sets (never used to choose anything), `geometric` against `{GEOMETRIC_BASE}`: "
                 + "; ".join(held) + ".")
    return paragraph("\n\n".join(t for t in (cnn_text, text) if t), figs, **words)


#: The KITTI-like view of the cross-sequence check: KITTI's 3.3:1 frames stretched to 4:3.
WIDE_VIEW_ASPECT = 3.3


def cnn_fold_path(sequence: str, folder: str | Path | None = None) -> Path:
    """The road network trained without CamVid ``sequence`` (for :func:`sequence_holdout`),
    in ``folder`` (default: the shipped one, beside :data:`visnav.segment.ROAD_NET_PATH`)."""
    base = segment.ROAD_NET_PATH.parent if folder is None else Path(folder)
    return base / f"road_cnn_without_{sequence}.npz"


def _fold_net(sequence: str, folder: str | Path | None = None) -> segment.RoadNet:
    path = cnn_fold_path(sequence, folder)
    net = segment.RoadNet.load(path)
    if net.info.get("held_out_sequence") != sequence:
        raise ValueError(f"{path} was not trained without CamVid {sequence} "
                         f"(its info: {net.info.get('held_out_sequence')!r}); rebuild it with {CNN_COMMAND}")
    return net


def sequence_holdout(n_synth: int = TRAIN_SYNTH_SCENES, fast: bool = False,
                     cnn_dir: str | Path | None = None) -> pd.DataFrame:
    """Cross-sequence check of the learned detectors: for each CamVid training sequence,
    the models built on the rest of the training split, scored on that sequence (mean IoU),
    the road MLP's fold probabilities refined by the road geometry (``geometric``,
    :func:`visnav.segment.detect_path_geometric`), and the trapezoid and the thesis
    detector on the same frames; the ``wide_``
    columns score the same frames seen as a KITTI-like camera (:func:`camera_view` at
    aspect :data:`WIDE_VIEW_ASPECT`, full width, the road's far end 45 % down).

    The road MLP (``learned``) is trained here per sequence; the road network (``cnn``)
    of each sequence is the shipped one built without it by the same command as the
    shipped network (:func:`cnn_fold_path`, ``train-cnn``; training it takes minutes), or
    the one in ``cnn_dir``; :data:`CNN_OTHER` is it the other way round from its default
    (``cnn_plain`` without the road geometry when the default refines, else ``cnn_geometry``).
    Command: ``python -m visnav.experiments.path_detection holdout``.
    ``iou_best`` is :data:`visnav.segment.BEST_METHOD`'s, the other learned detector is
    named."""
    cam = real_items(fast=fast, split="train")
    syn = synth_items(4 if fast else n_synth, TRAIN_SYNTH_SEED)
    recs = []
    for seq in TRAIN_CAMVID_SEQUENCES:
        held = [it for it in cam if it.set == f"camvid_{seq}"]
        rest = [it for it in cam if it.set != f"camvid_{seq}"] + syn
        fns = _fold_methods(_fit(rest, fast=fast), _fold_net(seq, cnn_dir))
        views = {"": held, "wide_": [camera_view(it, WIDE_VIEW_ASPECT) for it in held]}
        sc = {f"{v}{m}": [_iou(_quiet(fn, it.rgb).mask, it) for it in items]
              for v, items in views.items() for m, fn in fns.items() if not (v and m == "invariant")}
        recs.append({"held_out_sequence": seq, "frames": len(held), "trained_on": ", ".join(sorted({i.set for i in rest})),
                     **{f"iou_{m}": float(np.mean(v)) for m, v in sc.items()}})
    return pd.DataFrame(recs).set_index("held_out_sequence")


def _fold_methods(mlp: segment.RoadModel, net: segment.RoadNet) -> dict[str, Callable[[np.ndarray], segment.PathDetection]]:
    """The detectors a training-split check scores with one fold's road MLP and road
    network: ``best`` (:data:`visnav.segment.BEST_METHOD` at its defaults), the other
    learned detector, ``geometric`` (the MLP refined by the road geometry),
    :data:`CNN_OTHER`, the trapezoid and the thesis detector."""
    learned = {"learned": lambda x: segment.detect_path_learned(x, model=mlp),
               "cnn": lambda x: segment.detect_path_cnn(x, model=net)}
    return {"best": learned[segment.BEST_METHOD],
            **{m: fn for m, fn in learned.items() if m != segment.BEST_METHOD},
            "geometric": lambda x: segment.detect_path_geometric(x, model=mlp),
            CNN_OTHER: lambda x: segment.detect_path_cnn(x, model=net, geometry=not CNN_REFINES),
            "trapezoid": METHODS["trapezoid"], "invariant": METHODS["invariant"]}


#: The command of :func:`synth_half_split` and the file it records its output in.
HALF_SPLIT_COMMAND = "python -m visnav.experiments.path_detection half-split"
HALF_SPLIT_RECORD = Path(__file__).resolve().parents[2] / "docs" / "synth_half_split.csv"


#: Passes of the half split's networks: it trains on the 77 frames of ``camvid_train`` and
#: ``camvid_shadows`` (not :func:`more_items`) with the passes of that recipe.
HALF_SPLIT_EPOCHS = 120


def half_split_settings() -> dict[str, Any]:
    """What :func:`synth_half_split`'s numbers depend on besides the data: the training
    settings of both learned detectors and the road network's geometry settings. The
    record stores them; a record whose settings differ from these is stale."""
    return {"train_synth_scenes": TRAIN_SYNTH_SCENES, "train_augmentations": TRAIN_AUGMENTATIONS,
            "cnn_epochs": HALF_SPLIT_EPOCHS, "cnn_widths": list(CNN_WIDTHS), "cnn_batch": CNN_BATCH, "cnn_lr": CNN_LR,
            "cnn_weight_decay": CNN_WEIGHT_DECAY, "cnn_plain_share": CNN_PLAIN_SHARE,
            **{f"cnn_{k}": v for k, v in training_options(CNN_HOLE_WEIGHT, TRAIN_OBSTACLE_SCENES,
                                                           TRAIN_OBSTACLE_PER_PASS).items()},
            "best": segment.BEST_METHOD, "cnn_other": CNN_OTHER,
            "cnn_geometry": CNN_REFINES, **{f"cnn_{k}": v for k, v in cnn_geometry_settings().items()}}


def synth_half_split(n_synth: int = TRAIN_SYNTH_SCENES, fast: bool = False, seed: int = 0) -> pd.DataFrame:
    """A second training-split check of the learned detectors, beside :func:`sequence_holdout`:
    the synthetic training scenes (seed :data:`TRAIN_SYNTH_SEED`) cut into two halves by
    index; for each half, a road MLP and a road network trained as the shipped ones are
    (:func:`_fit`, :func:`fit_road_net` with their defaults, the network also with the
    pool of :func:`obstacle_items`) on the CamVid training frames and the other half, scored on that half (mean IoU), with the detectors of
    :func:`_fold_methods`. The networks are trained here (about 2 min each on one core;
    ``fast``: 4 scenes, the fast CamVid frames and two passes) and not kept.

    Command: :data:`HALF_SPLIT_COMMAND` (writes :data:`HALF_SPLIT_RECORD`, which notebook
    02 shows: :func:`load_half_split`).

    Returns
    -------
    DataFrame indexed by ``held_out_half`` (``"first"``, ``"second"``)
        ``frames``, ``scenes`` (the indices held out), ``trained_on``, ``iou_<method>``.
    """
    cam = real_items(fast=fast, split="train")
    syn = synth_items(4 if fast else n_synth, TRAIN_SYNTH_SEED)
    pool = obstacle_items(2 if fast else TRAIN_OBSTACLE_SCENES) if TRAIN_OBSTACLE_PER_PASS > 0 else []
    k = len(syn) // 2
    if k < 1:
        raise ValueError(f"n_synth must be at least 2 to cut the synthetic scenes in halves, got {n_synth!r}")
    recs = []
    for name, idx in (("first", range(0, k)), ("second", range(k, len(syn)))):
        held = [syn[i] for i in idx]
        rest = cam + [it for i, it in enumerate(syn) if i not in idx]
        net = fit_road_net(rest, seed=seed, epochs=2 if fast else HALF_SPLIT_EPOCHS, hole_weight=CNN_HOLE_WEIGHT,
                           pool=pool, pool_per_pass=min(TRAIN_OBSTACLE_PER_PASS, len(pool)),
                           info={"held_out_half": name, "synth_seed": TRAIN_SYNTH_SEED})
        fns = _fold_methods(_fit(rest, seed=seed, fast=fast), net)
        recs.append({"held_out_half": name, "frames": len(held), "scenes": f"{idx[0]}-{idx[-1]}",
                     "trained_on": f"{', '.join(sorted({i.set for i in cam}))}, the other synth_train half",
                     **{f"iou_{m}": float(np.mean([_iou(_quiet(fn, it.rgb).mask, it) for it in held]))
                        for m, fn in fns.items()}})
    return pd.DataFrame(recs).set_index("held_out_half")


def write_half_split(table: pd.DataFrame, path: str | Path | None = None, minutes: float | None = None) -> Path:
    """Write :func:`synth_half_split`'s table as the record :func:`load_half_split` reads:
    ``#`` lines (the command, the settings of :func:`half_split_settings` as JSON) then CSV;
    written to a temporary name and renamed."""
    p = Path(path) if path is not None else HALF_SPLIT_RECORD
    took = f" (about {minutes:.1f} min on one core)" if minutes is not None else ""
    head = (f"# Output of `{HALF_SPLIT_COMMAND}`{took}: the synthetic half-split check of notebook 02.\n"
            f"# settings: {json.dumps(half_split_settings(), sort_keys=True)}\n")
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(head + table.to_csv(float_format="%.6f"), encoding="utf-8")
    tmp.replace(p)
    return p


def load_half_split(path: str | Path | None = None) -> tuple[pd.DataFrame, dict[str, Any]]:
    """Read the record of :func:`synth_half_split` (default :data:`HALF_SPLIT_RECORD`).

    Returns
    -------
    table : DataFrame
        As :func:`synth_half_split` returned it.
    settings : dict
        :func:`half_split_settings` when it was written.

    Raises
    ------
    FileNotFoundError
        If there is no record (run :data:`HALF_SPLIT_COMMAND`).
    ValueError
        If the file is not such a record.
    """
    import io

    p = Path(path) if path is not None else HALF_SPLIT_RECORD
    if not p.exists():
        raise FileNotFoundError(f"half-split record {p} does not exist; write it with {HALF_SPLIT_COMMAND}")
    text = p.read_text(encoding="utf-8")
    line = next((ln for ln in text.splitlines() if ln.startswith("# settings: ")), None)
    if line is None:
        raise ValueError(f"half-split record {p} has no '# settings: ' line; rewrite it with {HALF_SPLIT_COMMAND}")
    try:
        settings = json.loads(line[len("# settings: "):])
        table = pd.read_csv(io.StringIO(text), comment="#", index_col="held_out_half")
    except (ValueError, KeyError) as e:
        raise ValueError(f"half-split record {p} cannot be read ({e}); rewrite it with {HALF_SPLIT_COMMAND}") from None
    if "iou_best" not in table or len(table) != 2:
        raise ValueError(f"half-split record {p} must hold two halves with an iou_best column, got "
                         f"{len(table)} rows and columns {list(table.columns)}")
    return table, settings


# ----------------------------------------------------------------------------- the learned road model


def cell_labels(item: Item, cell: int = 4) -> np.ndarray:
    """Per ``cell`` x ``cell`` block of an item: 1.0 road, 0.0 not road, NaN where under
    half of the block has a truth (by :func:`truth_valid`); majority vote within the block."""
    import cv2

    h, w = item.truth.shape
    gh, gw = max(1, h // cell), max(1, w // cell)
    valid = np.ones_like(item.truth) if item.valid is None else item.valid
    road = cv2.resize((item.truth & valid).astype(np.float32), (gw, gh), interpolation=cv2.INTER_AREA)
    vf = cv2.resize(valid.astype(np.float32), (gw, gh), interpolation=cv2.INTER_AREA)
    out = np.where(vf >= 0.5, (road / np.maximum(vf, 1e-6) > 0.5).astype(np.float64), np.nan)
    return out


#: Augmented copies of each training frame (chosen by :func:`sequence_holdout` on the
#: training split: 3 copies scored higher than 2 on both held-out sequences).
TRAIN_AUGMENTATIONS = 3
#: Aspect ratios (width / height) of the cameras :func:`augment_item` mimics: CamVid's
#: 4:3 up to KITTI's 3.3:1, every view stretched to the working size as a user's frame is.
AUGMENT_ASPECTS = (4.0 / 3.0, 3.4)


def _horizon_row(truth: np.ndarray) -> int:
    """The highest row holding road in a truth mask (the road's vanishing end), or the middle row."""
    rows = np.flatnonzero(truth.any(axis=1))
    return int(rows[0]) if rows.size else truth.shape[0] // 2


def camera_view(item: Item, aspect: float, width: float = 1.0, horizon_at: float = 0.45,
                left: float = 0.5, mirror: bool = False) -> Item:
    """An item as a camera of another shape would see it, stretched back to the item's size.

    A window ``width`` times the frame's width and ``width * W / aspect`` rows tall is cut
    so that the road's far end (:func:`_horizon_row` of the truth) lies ``horizon_at`` of
    the way down it (clipped to the frame), ``left`` sets its horizontal place (0 = left
    edge, 1 = right edge), and it is resized to the item's size. ``aspect`` 3.3 with
    ``width`` 1 is a KITTI-like view of a CamVid frame. Truth and validity follow.
    """
    import cv2

    h, w = item.truth.shape
    if not (1.0 <= aspect <= 10.0) or not (0.1 <= width <= 1.0) or not (0.0 <= horizon_at <= 1.0) \
            or not (0.0 <= left <= 1.0):
        raise ValueError(f"aspect must be in [1, 10], width in [0.1, 1], horizon_at and left in [0, 1]; got "
                         f"{aspect!r}, {width!r}, {horizon_at!r}, {left!r}")
    rgb, t = item.rgb, item.truth
    v = np.ones_like(t) if item.valid is None else item.valid
    if mirror:
        rgb, t, v = rgb[:, ::-1], t[:, ::-1], v[:, ::-1]
    cw = max(8, int(round(w * width)))
    ch = max(8, min(h, int(round(cw / aspect))))
    r0 = int(np.clip(round(_horizon_row(t) - horizon_at * ch), 0, h - ch))
    c0 = int(round(left * (w - cw)))
    rgb, t, v = (cv2.resize(np.ascontiguousarray(x[r0:r0 + ch, c0:c0 + cw]), (w, h), interpolation=ip)
                 for x, ip in ((rgb, cv2.INTER_LINEAR), (t.view(np.uint8), cv2.INTER_NEAREST),
                               (v.view(np.uint8), cv2.INTER_NEAREST)))
    return Item(item.set, item.name, rgb, t > 0, v > 0, item.split)


def _photometric(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Another camera's colour response: per-channel gains 0.7-1.4 (white balance) times an
    exposure of 0.4-1.6 and a gamma of 0.6-1.6; float32 in [0, 1]."""
    gain = (rng.uniform(0.7, 1.4, 3) * rng.uniform(0.4, 1.6)).astype(np.float32)
    return np.clip((rgb.astype(np.float32) / 255.0) ** np.float32(rng.uniform(0.6, 1.6)) * gain, 0.0, 1.0)


def _cast_shadow(f: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A soft-edged shadow (a random quadrilateral in the lower 70 % of the frame) darkened to
    30-70 % and tinted blue (skylight), as a building or tree casts on the road."""
    import cv2

    h, w = f.shape[:2]
    pts = np.stack([rng.uniform(0, w, 4), rng.uniform(0.3 * h, h, 4)], axis=1).astype(np.int32)
    m = np.zeros((h, w), np.float32)
    cv2.fillConvexPoly(m, cv2.convexHull(pts), 1.0)
    m = cv2.blur(m, (7, 7))[..., None]
    k = np.float32(rng.uniform(0.3, 0.7)) * np.array([0.9, 1.0, 1.15], np.float32)
    return np.clip(f * (1.0 - m) + f * k * m, 0.0, 1.0)


def augment_item(item: Item, rng: np.random.Generator) -> Item:
    """A training frame as another camera might see it: mirrored half the time; half the
    time a :func:`camera_view` of aspect :data:`AUGMENT_ASPECTS` (uniform), 75-100 % of the
    width, the road's far end 25-60 % down the view (cameras of other shapes, fields of view
    and pitch); then another colour response (:func:`_photometric`) and, 30 % of the time,
    a cast shadow (:func:`_cast_shadow`). Truth and validity follow the same geometry."""
    mirror = bool(rng.random() < 0.5)
    if rng.random() < 0.5:
        it = camera_view(item, float(rng.uniform(*AUGMENT_ASPECTS)), float(rng.uniform(0.75, 1.0)),
                         float(rng.uniform(0.25, 0.6)), float(rng.random()), mirror)
    else:
        v = np.ones_like(item.truth) if item.valid is None else item.valid
        it = Item(item.set, item.name, item.rgb, item.truth, v, item.split)
        if mirror:
            it = Item(it.set, it.name, it.rgb[:, ::-1], it.truth[:, ::-1], it.valid[:, ::-1], it.split)
    f = _photometric(it.rgb, rng)
    if rng.random() < 0.3:
        f = _cast_shadow(f, rng)
    return Item(item.set, item.name + "_aug", np.round(f * 255).astype(np.uint8),
                np.ascontiguousarray(it.truth), np.ascontiguousarray(it.valid), item.split)


def augment_in_camera(item: Item, rng: np.random.Generator) -> Item:
    """A frame as the same camera might see it another time: mirrored half the time, then
    another colour response (:func:`_photometric`) and, 30 % of the time, a cast shadow;
    the frame's geometry (horizon, field of view, aspect) is kept, unlike
    :func:`augment_item`'s camera views. Truth and validity follow the mirror."""
    v = np.ones_like(item.truth) if item.valid is None else item.valid
    rgb, t = item.rgb, item.truth
    if rng.random() < 0.5:
        rgb, t, v = rgb[:, ::-1], t[:, ::-1], v[:, ::-1]
    f = _photometric(rgb, rng)
    if rng.random() < 0.3:
        f = _cast_shadow(f, rng)
    return Item(item.set, item.name + "_aug", np.round(f * 255).astype(np.uint8),
                np.ascontiguousarray(t), np.ascontiguousarray(v), item.split)


#: Whether the road model sees :func:`visnav.segment.balance_image` of each frame.
TRAIN_BALANCE = True


def _fit(items: list[Item], seed: int = 0, fast: bool = False, n_aug: int = TRAIN_AUGMENTATIONS,
         augment: Callable[[Item, np.random.Generator], Item] | None = None,
         balance: bool = TRAIN_BALANCE) -> segment.RoadModel:
    cell = 4
    augment = augment_item if augment is None else augment
    rng = np.random.default_rng(seed)
    everything = list(items) + [augment(it, rng) for it in items for _ in range(n_aug)]
    feats = [segment.road_features(it.rgb, cell=cell, balance=balance) for it in everything]
    labels = [cell_labels(it, cell) for it in everything]
    info = {"command": "python -m visnav.experiments.path_detection train",
            "train_sets": sorted({it.set for it in items}), "train_frames": len(items),
            "augmented_copies": int(n_aug),
            "camvid_sequences": list(TRAIN_CAMVID_SEQUENCES), "synth_seed": TRAIN_SYNTH_SEED,
            "seed": int(seed)}
    return segment.fit_road_model(feats, labels, seed=seed, cell=cell, max_iter=5 if fast else 40, info=info,
                                  balanced=balance)


def build_road_model(out: str | Path | None = None, *, n_synth: int = TRAIN_SYNTH_SCENES, seed: int = 0,
                     fast: bool = False) -> segment.RoadModel:
    """Train the road model of :func:`visnav.segment.detect_path_learned` on the training split.

    Command: ``python -m visnav.experiments.path_detection train`` (writes
    :data:`visnav.segment.ROAD_MODEL_PATH`; ``--out FILE`` elsewhere). Uses only
    :func:`train_items` (the CamVid sequences of :data:`TRAIN_CAMVID_SEQUENCES` and the
    synthetic scenes of :data:`TRAIN_SYNTH_SEED`); about 30 s on one core.

    Returns
    -------
    RoadModel
    """
    items = train_items(n_synth=4 if fast else n_synth, fast=fast)
    model = _fit(items, seed=seed, fast=fast)
    if out is not None:
        model.save(out)
    return model


# ----------------------------------------------------------------------------- the convolutional road network

#: Channel widths of the road network's layers ``e1``, ``e2``, ``e3`` (and the context
#: stack) and ``d1`` (:mod:`visnav._road_net`).
CNN_WIDTHS: tuple[int, int, int, int] = (16, 32, 48, 24)
#: Passes over the training frames, each with fresh augmentations (:func:`augment_item`).
CNN_EPOCHS = 120
#: Whether the shipped road network trains on every labelled frame of the training
#: sequences (:func:`more_items` too: 429 CamVid frames, not 77). ``train-cnn --camvid-more
#: --epochs 30`` builds that recipe (5.6 times the frames, a quarter of the passes: about the
#: same cost). It is not the default: on the cross-sequence check (``frames_429`` beside
#: ``frames_77`` in ``docs/road_ablation.csv``, notebook 02) it did not score above the
#: 77-frame recipe.
CNN_MORE_CAMVID = False
#: Frames per gradient step.
CNN_BATCH = 8
#: Share of each pass's frames used as they are, without augmentation. Chosen with the
#: weight decay below by the cross-sequence mean of :func:`sequence_holdout` (training
#: split only): a quarter plain frames and a decay of 1e-4 came first; every frame
#: augmented and a decay of 1e-3 each raised the score on 0001TP (the sequence the network
#: transferred to worst) and together raised the mean over both sequences. ``train-cnn
#: --only 0016E5 0001TP --plain-share S --weight-decay D --out-dir DIR`` then
#: ``holdout --cnn-dir DIR`` re-run the comparison.
CNN_PLAIN_SHARE = 0.0
#: Adam's starting learning rate (cosine-annealed to zero over the passes) and weight decay.
CNN_LR = 3e-3
CNN_WEIGHT_DECAY = 1e-3
#: Loss weight of the non-road pixels between road pixels of the same row in the training
#: truths (rocks and puddles on the path, cars on the road; :func:`_net_arrays`). A weight
#: of 4 (with obstacle scenes) called fewer obstacles road on worlds 0-39 but scored lower
#: on both CamVid sequences of the cross-sequence check, so the shipped network has none.
CNN_HOLE_WEIGHT = 1.0
#: The command that builds the shipped road networks.
CNN_COMMAND = "python -m visnav.experiments.path_detection train-cnn"


def _torch_net(widths: tuple[int, int, int, int]):
    """The road network of :mod:`visnav._road_net` as a ``torch.nn.Module`` (training only)."""
    import torch
    import torch.nn.functional as F

    from visnav import _road_net

    class RoadNet(torch.nn.Module):
        def __init__(self):
            super().__init__()
            self.convs = torch.nn.ModuleDict({
                name: torch.nn.Conv2d(s[1], s[0], s[2]) for name, s in _road_net.layer_shapes(widths).items()})

        def _conv(self, name, a, stride=1, dilation=1):
            c = self.convs[name]
            pad = dilation * (c.kernel_size[0] // 2)
            return F.conv2d(a, c.weight, c.bias, stride=stride, padding=pad, dilation=dilation)

        def forward(self, x):
            a = F.relu(self._conv("e1", x, 2))
            skip = F.relu(self._conv("e2", a, 2))
            a = F.relu(self._conv("e3", skip, 2))
            for name, d in zip(("c1", "c2", "c3"), _road_net.DILATIONS):
                a = a + F.relu(self._conv(name, a, 1, d))
            up = F.interpolate(a, scale_factor=2, mode="nearest")
            a = F.relu(self._conv("d1", torch.cat([up, skip], dim=1)))
            return self._conv("head", a)[:, 0]

        def params(self) -> dict[str, np.ndarray]:
            return {f"{n}.{k}": getattr(c, k).detach().numpy().astype(np.float32).copy()
                    for n, c in self.convs.items() for k in ("weight", "bias")}

    return RoadNet()


def training_options(hole_weight: float, pool_frames: int, pool_per_pass: int) -> dict[str, Any]:
    """The road network's training options beyond the plain recipe, as its info records them:
    the hole weight when it is not 1, the obstacle pool (its size, frames per pass and
    :data:`TRAIN_OBSTACLE_DENSITY`) when a pass draws from it; empty for the plain recipe,
    so that a network built without them carries the info it always did."""
    out: dict[str, Any] = {}
    if hole_weight != 1.0:
        out["hole_weight"] = float(hole_weight)
    if pool_per_pass > 0:
        out.update(pool_frames=int(pool_frames), pool_per_pass=int(pool_per_pass),
                   obstacle_density_per_10m=TRAIN_OBSTACLE_DENSITY)
    return out


def _net_arrays(items: list[Item], hole_weight: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inputs (N, 11, h, w), road share of each input pixel's valid area (N, h, w) and
    each pixel's loss weight (N, h, w), at :data:`visnav._road_net.INPUT_SIZE`: 0 where
    under half of it has a truth, ``hole_weight`` on non-road with road to its left and
    to its right in the same row (a rock or puddle on the path, a car on the road, the
    verge between two branches), else 1."""
    import cv2

    from visnav import _road_net

    h, w = _road_net.INPUT_SIZE
    xs, ys, vs = [], [], []
    for it in items:
        box = segment.SeedRegion().box(it.rgb.shape)
        xs.append(_road_net.net_input(segment.balance_image(it.rgb), box).transpose(2, 0, 1))
        valid = np.ones_like(it.truth) if it.valid is None else it.valid
        road = cv2.resize((it.truth & valid).astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)
        vf = cv2.resize(valid.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)
        share = np.clip(road / np.maximum(vf, 1e-6), 0.0, 1.0)
        ys.append(share)
        weight = (vf >= 0.5).astype(np.float32)
        if hole_weight != 1.0:
            on = share >= 0.5
            between = np.maximum.accumulate(on, axis=1) & np.maximum.accumulate(on[:, ::-1], axis=1)[:, ::-1]
            weight[between & ~on] *= np.float32(hole_weight)
        vs.append(weight)
    return np.stack(xs), np.stack(ys).astype(np.float32), np.stack(vs).astype(np.float32)


def fit_road_net(items: list[Item], *, seed: int = 0, epochs: int = CNN_EPOCHS, batch: int = CNN_BATCH,
                 widths: tuple[int, int, int, int] = CNN_WIDTHS, lr: float = CNN_LR,
                 weight_decay: float = CNN_WEIGHT_DECAY, plain_share: float = CNN_PLAIN_SHARE,
                 hole_weight: float = 1.0, pool: list[Item] | None = None, pool_per_pass: int = 0,
                 info: dict | None = None, log: list | None = None,
                 init: segment.RoadNet | None = None) -> segment.RoadNet:
    """Train the road network of :func:`visnav.segment.detect_path_cnn` on labelled frames.

    PyTorch (the ``train`` extra) on one thread with deterministic algorithms and a fixed
    data order: a seed gives one model, bit for bit. Each pass takes every frame of
    ``items`` and ``pool_per_pass`` frames of ``pool`` (drawn anew each pass, without
    replacement) and draws, for every frame, either the frame itself (``plain_share`` of the time) or :func:`augment_item` of it
    (other camera shapes, white balance, exposure, gamma, shadows, mirror), balances it
    (:func:`visnav.segment.balance_image`) and reduces it to the network's input; the
    loss is the binary cross-entropy of the logits upsampled bilinearly to the input size
    against the share of road in each input pixel, over pixels with a truth, weighted
    ``hole_weight`` on non-road between road in the same row (:func:`_net_arrays`). Adam,
    cosine-annealed learning rate.

    Parameters
    ----------
    items : list of Item
        Training frames with truth.
    seed : int
        Seeds the weights' initialisation, the augmentations and the data order.
    epochs, batch : int
        Passes over ``items`` and frames per step.
    hole_weight : float
        Loss weight (> 0) of non-road between road pixels of the same row.
    pool : list of Item, optional
        Frames of which each pass sees only ``pool_per_pass`` (so that many of them add
        variety without outweighing ``items``).
    pool_per_pass : int
        In [0, len(pool)].
    log : list, optional
        Receives the mean loss of each pass.
    init : RoadNet, optional
        Start from these weights (fine-tuning; its widths are used) instead of a seeded
        initialisation. Frames of a set named ``drive...`` (self-supervised labels of one
        camera, :mod:`visnav.experiments.road_adapt`) are augmented by
        :func:`augment_in_camera`, which keeps that camera's geometry.

    Returns
    -------
    RoadNet
    """
    if not items or any(it.truth is None for it in items):
        raise ValueError(f"items must be a non-empty list of frames with a truth, got {len(items)} items")
    if not (math.isfinite(hole_weight) and hole_weight > 0):
        raise ValueError(f"hole_weight must be a positive number, got {hole_weight!r}")
    pool = list(pool or [])
    if any(it.truth is None for it in pool) or not 0 <= int(pool_per_pass) <= len(pool):
        raise ValueError(f"pool_per_pass must be in [0, {len(pool)}] (the pool's frames, each with a truth), "
                         f"got {pool_per_pass!r}")
    import torch
    import torch.nn.functional as F

    from visnav import _road_net

    k = int(pool_per_pass)
    epochs = int(epochs)
    torch.set_num_threads(1)
    torch.use_deterministic_algorithms(True)
    torch.manual_seed(int(seed))
    rng = np.random.default_rng(seed)
    if init is not None:
        widths = tuple(init.widths)
    net = _torch_net(tuple(int(v) for v in widths))
    if init is not None:
        with torch.no_grad():
            for name, conv in net.convs.items():
                conv.weight.copy_(torch.from_numpy(np.asarray(init.params[f"{name}.weight"], np.float32)))
                conv.bias.copy_(torch.from_numpy(np.asarray(init.params[f"{name}.bias"], np.float32)))
    opt = torch.optim.Adam(net.parameters(), lr=float(lr), weight_decay=float(weight_decay))
    n = len(items) + k
    steps = epochs * -(-n // int(batch))
    sched = torch.optim.lr_scheduler.LambdaLR(opt, lambda k: 0.5 * (1.0 + math.cos(math.pi * min(k, steps) / steps)))
    size = _road_net.INPUT_SIZE
    for _ in range(epochs):
        chosen = items + [pool[j] for j in rng.choice(len(pool), k, replace=False)] if k else items
        drawn = [it if rng.random() < plain_share else
                 (augment_in_camera(it, rng) if it.set.startswith("drive") else augment_item(it, rng))
                 for it in chosen]
        X, Y, V = (torch.from_numpy(a) for a in _net_arrays(drawn, hole_weight))
        order = rng.permutation(n)
        total = 0.0
        for b in range(0, len(order), int(batch)):
            idx = torch.from_numpy(order[b:b + int(batch)])
            logits = F.interpolate(net(X[idx])[:, None], size=size, mode="bilinear", align_corners=False)[:, 0]
            v = V[idx]
            loss = (F.binary_cross_entropy_with_logits(logits, Y[idx], reduction="none") * v).sum() / v.sum().clamp(min=1.0)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            total += float(loss.detach()) * len(idx)
        if log is not None:
            log.append(total / n)
    used = items + pool if k else items
    if init is not None:
        meta0 = {f"start_{key}": val for key, val in init.info.items() if key in ("command", "train_frames", "epochs")}
    else:
        meta0 = {}
    meta = {**meta0, "command": CNN_COMMAND, "train_sets": sorted({it.set for it in used}), "train_frames": len(items),
            "epochs": epochs, "batch": int(batch), "seed": int(seed), "lr": float(lr),
            "plain_share": float(plain_share), "torch": str(torch.__version__), **training_options(hole_weight, len(pool) if k else 0, k),
            **(info or {})}
    return segment.RoadNet(net.params(), tuple(int(v) for v in widths), meta)


def build_road_nets(out_dir: str | Path | None = None, *, which: tuple[str, ...] = ("full", *TRAIN_CAMVID_SEQUENCES),
                    seed: int = 0, fast: bool = False, epochs: int = CNN_EPOCHS,
                    plain_share: float = CNN_PLAIN_SHARE, weight_decay: float = CNN_WEIGHT_DECAY,
                    n_obstacle: int = TRAIN_OBSTACLE_SCENES,
                    hole_weight: float = CNN_HOLE_WEIGHT,
                    per_pass: int = TRAIN_OBSTACLE_PER_PASS,
                    more: bool = CNN_MORE_CAMVID) -> dict[str, segment.RoadNet]:
    """Train the road networks of :func:`visnav.segment.detect_path_cnn` on the training split.

    Command: ``python -m visnav.experiments.path_detection train-cnn`` (about 2 min per
    network on one core). ``"full"`` is the shipped network (:data:`visnav.segment.ROAD_NET_PATH`),
    trained on :func:`train_items` and, ``per_pass`` of them in each pass, ``n_obstacle``
    :func:`obstacle_items` (:func:`fit_road_net`'s ``pool``); a CamVid sequence of :data:`TRAIN_CAMVID_SEQUENCES`
    names the network trained on the rest of the training split, without it
    (:func:`cnn_fold_path`), which :func:`sequence_holdout` scores on it. Files are
    written into ``out_dir`` (default ``visnav/models``) when it is given or by the
    command; ``fast``: a few frames and two passes (the tests).

    Returns
    -------
    dict of str -> RoadNet
        By the names of ``which``.
    """
    bad = [w for w in which if w != "full" and w not in TRAIN_CAMVID_SEQUENCES]
    if bad or not which:
        raise ValueError(f"which must name 'full' or CamVid sequences of {TRAIN_CAMVID_SEQUENCES}, got {which!r}")
    items = train_items(n_synth=4 if fast else TRAIN_SYNTH_SCENES, fast=fast, more=more)
    pool = obstacle_items(min(2, n_obstacle) if fast else n_obstacle) if per_pass > 0 else []
    out: dict[str, segment.RoadNet] = {}
    for w in which:
        rest = items if w == "full" else [it for it in items if it.set != f"camvid_{w}"]
        net = fit_road_net(rest, seed=seed, epochs=2 if fast else epochs, plain_share=plain_share,
                           weight_decay=weight_decay, hole_weight=hole_weight, pool=pool,
                           pool_per_pass=min(per_pass, len(pool)),
                           info={"held_out_sequence": None if w == "full" else w, "camvid_more": bool(more),
                                 "camvid_sequences": list(TRAIN_CAMVID_SEQUENCES), "synth_seed": TRAIN_SYNTH_SEED})
        if out_dir is not None:
            name = segment.ROAD_NET_PATH.name if w == "full" else cnn_fold_path(w).name
            net.save(Path(out_dir) / name)
        out[w] = net
    return out


#: The balanced grid the k-means references are chosen from: every feature family (RGB, L2,
#: log-chromaticity) alone and with position, equally often, k = 2..6.
KMEANS_REF_GRID = {"k": [2, 3, 4, 5, 6],
                   "features": [["rgb"], ["l2"], ["chroma"], ["rgb", "xy"], ["l2", "xy"], ["chroma", "xy"]]}
#: Features of the reference for images without a truth: all families, equal weights.
KMEANS_REF_NO_TRUTH_FEATURES = ["rgb", "l2", "chroma", "xy"]


def kmeans_references(settings: dict[str, Any] | None = None) -> dict[str, Any]:
    """Choose the Table 1 k-means references by a rule that favours no method's features.

    For an image with a truth: the setting of :data:`KMEANS_REF_GRID` (every colour
    family alone and with position, equally represented) with the highest IoU against
    the truth; never a method's SAD. For an image without one: all four feature groups
    with equal weights (:data:`KMEANS_REF_NO_TRUTH_FEATURES`) and the median k of the
    truth-chosen references. Command: ``python -m visnav.experiments.path_detection
    kmeans-refs`` (rewrites ``data/kmeans_settings.json``).
    """
    settings = load_kmeans_settings() if settings is None else settings
    cache: dict = {}
    rows, ks = [], []
    for row in settings["images"]:
        it = _table1_item(row, cache)
        base = {k: row[k] for k in ("row", "dataset", "name")}
        if it.truth is None:
            rows.append((base, it))
            continue
        best, best_iou = None, -1.0
        for p in _grid_points(KMEANS_REF_GRID):
            m = _quiet(lambda x: segment.detect_path_kmeans(x, k=p["k"], features=tuple(p["features"])), it.rgb).mask
            v = mask_scores(m, it.truth, it.valid)["iou"]
            if v > best_iou + 1e-12:
                best, best_iou = p, v
        ks.append(best["k"])
        rows.append((dict(base, k=best["k"], features=best["features"], weights=[1] * len(best["features"]),
                          seed=0, note=f"highest truth IoU of the grid: {best_iou:.3f}"), it))
    k_free = int(np.median(ks)) if ks else 3
    images = []
    for rec, it in rows:
        if "k" not in rec:
            rec = dict(rec, k=k_free, features=KMEANS_REF_NO_TRUTH_FEATURES,
                       weights=[1] * len(KMEANS_REF_NO_TRUTH_FEATURES), seed=0,
                       note="no truth: all feature groups, equal weights, the median k of the truth-chosen rows")
        images.append(rec)
    desc = ("k-means references of the Table 1 images (thesis 5.1), chosen by a rule that favours no "
            "method's features: where the image has a true path mask, the setting with the highest IoU "
            "against it from a balanced grid (k = 2..6; RGB, L2 or log-chromaticity features, each alone "
            "and with xy position, equal weights); otherwise all four feature groups with equal weights "
            "and the median k of the truth-chosen rows. Written by "
            "python -m visnav.experiments.path_detection kmeans-refs. KMeans runs with n_init = 4 and "
            "random_state = seed on a seeded subset of 20000 pixels at 240 x 320; the path cluster is the "
            "one most of the seed region falls in, then the seed-connected blob is kept.")
    return {"description": desc, "images": images}


def _main(argv: list[str] | None = None) -> int:
    import argparse

    p = argparse.ArgumentParser(prog="python -m visnav.experiments.path_detection",
                                description="re-derive the path detectors' data-chosen settings on the training split")
    sub = p.add_subparsers(dest="cmd", required=True)
    t = sub.add_parser("train", help="build the learned road model (visnav/models/road_mlp.npz)")
    t.add_argument("--out", default=str(segment.ROAD_MODEL_PATH), help="model file to write")
    t.add_argument("--seed", type=int, default=0)
    c = sub.add_parser("train-cnn", help="build the road networks (visnav/models/road_cnn*.npz)")
    c.add_argument("--out-dir", default=str(segment.ROAD_NET_PATH.parent), help="folder to write the networks into")
    c.add_argument("--only", nargs="*", default=["full", *TRAIN_CAMVID_SEQUENCES],
                   choices=["full", *TRAIN_CAMVID_SEQUENCES],
                   help="full: the shipped network; a CamVid sequence: the network trained without it")
    c.add_argument("--seed", type=int, default=0)
    c.add_argument("--epochs", type=int, default=CNN_EPOCHS)
    c.add_argument("--plain-share", type=float, default=CNN_PLAIN_SHARE)
    c.add_argument("--weight-decay", type=float, default=CNN_WEIGHT_DECAY)
    c.add_argument("--hole-weight", type=float, default=CNN_HOLE_WEIGHT,
                   help="loss weight of non-road between road pixels of the same row")
    c.add_argument("--obstacle-scenes", type=int, default=TRAIN_OBSTACLE_SCENES,
                   help="training scenes with a rock or puddle ahead (obstacle_items)")
    c.add_argument("--obstacle-per-pass", type=int, default=TRAIN_OBSTACLE_PER_PASS,
                   help="of those, the scenes each training pass sees")
    c.add_argument("--camvid-more", action=argparse.BooleanOptionalAction, default=CNN_MORE_CAMVID,
                   help="also train on the 352 frames of data/camvid_more (default: %(default)s)")
    hs = sub.add_parser("half-split", help="the synthetic half-split check of the learned detectors "
                                           "(trains two road networks, minutes; writes docs/synth_half_split.csv)")
    hs.add_argument("--out", default=str(HALF_SPLIT_RECORD), help="record to write")
    h = sub.add_parser("holdout", help="print the cross-sequence check of the learned detectors")
    h.add_argument("--cnn-dir", default=str(segment.ROAD_NET_PATH.parent),
                   help="folder holding the road networks trained without each CamVid sequence")
    u = sub.add_parser("tune", help="re-derive the data-chosen defaults on the training split")
    u.add_argument("--only", nargs="*", default=list(TUNE_GRIDS), choices=list(TUNE_GRIDS))
    u.add_argument("--record", default=None,
                   help="tuning record to write (default: data/tuned_defaults.json; grids not run are kept)")
    r = sub.add_parser("kmeans-refs", help="re-choose the Table 1 k-means references (data/kmeans_settings.json)")
    r.add_argument("--out", default=None, help="file to write (default: data/kmeans_settings.json)")
    args = p.parse_args(argv)
    if args.cmd == "kmeans-refs":
        refs = kmeans_references()
        out = Path(args.out) if args.out else datasets.data_dir() / "kmeans_settings.json"
        out.write_text(json.dumps(refs, indent=1) + "\n", encoding="utf-8")
        for rec in refs["images"]:
            print(rec["row"], rec["name"], rec["k"], "+".join(rec["features"]), rec["note"])
    if args.cmd == "tune":
        from visnav.experiments import tuning

        table = tuning.run_tune(which=tuple(args.only), path=args.record)
        with pd.option_context("display.width", 200, "display.max_colwidth", 60):
            print(table.to_string(index=False))
        print(f"record written to {args.record or tuning.record_path()}")
    if args.cmd == "train-cnn":
        try:
            obstacle_world_seeds(args.obstacle_scenes)
        except ValueError as exc:
            print(f"error: --obstacle-scenes: {exc}", file=sys.stderr)
            return 1
        if not 0 <= args.obstacle_per_pass <= args.obstacle_scenes:
            print(f"error: --obstacle-per-pass must be in [0, --obstacle-scenes = {args.obstacle_scenes}], "
                  f"got {args.obstacle_per_pass}", file=sys.stderr)
            return 1
        if not (math.isfinite(args.hole_weight) and args.hole_weight > 0):
            print(f"error: --hole-weight must be a positive number, got {args.hole_weight!r}", file=sys.stderr)
            return 1
        nets = build_road_nets(args.out_dir, which=tuple(args.only), seed=args.seed, epochs=args.epochs,
                               plain_share=args.plain_share, weight_decay=args.weight_decay,
                               n_obstacle=args.obstacle_scenes, hole_weight=args.hole_weight,
                               per_pass=args.obstacle_per_pass, more=args.camvid_more)
        for w, net in nets.items():
            print(f"road network {w}: {net.info['train_frames']} training frames, {net.info['epochs']} passes "
                  f"-> {args.out_dir}")
    if args.cmd == "half-split":
        import time

        if not Path(args.out).parent.is_dir():  # before minutes of training, not after
            print(f"half-split: --out {args.out}: folder {Path(args.out).parent} does not exist", file=sys.stderr)
            return 1
        t0 = time.perf_counter()
        table = synth_half_split()
        out = write_half_split(table, args.out, minutes=(time.perf_counter() - t0) / 60.0)
        with pd.option_context("display.width", 200, "display.max_columns", 30):
            print(table.to_string())
        print(f"record written to {out}")
    if args.cmd == "holdout":
        with pd.option_context("display.width", 200, "display.max_columns", 30):
            print(sequence_holdout(cnn_dir=args.cnn_dir).to_string())
    if args.cmd == "train":
        m = build_road_model(args.out, seed=args.seed)
        print(f"road model: {m.info['train_frames']} training frames, {m.info['cells']} cells -> {args.out}")
    return 0



# ----------------------------------------------------------------------------- tuning on the training split

#: The grids that chose each data-chosen default (``python -m visnav.experiments.path_detection tune``).
TUNE_GRIDS: dict[str, dict[str, list]] = {
    "invariant": {"k": [1.5, 2.0, 2.5, 3.0, 4.0]},
    "color": {"k": [1.5, 2.0, 2.5, 3.0, 4.0]},
    "theta": {"theta_deg": [0.0, 15.0, 30.0, 43.58, 60.0, 75.0, 90.0, 105.0, 120.0, 135.0, 150.0, 165.0]},
    "trapezoid": {"top": [0.4, 0.45, 0.5, 0.55, 0.6], "top_width": [0.05, 0.1, 0.2, 0.3],
                  "bottom_width": [0.8, 1.0, 1.2, 1.5]},
    "likelihood": {"k": [1.5, 2.0, 2.5, 3.0], "illuminant_span": [0.1, 0.2, 0.3]},
    "kmeans": {"k": [2, 3, 4, 5, 6], "features": [["rgb"], ["l2"], ["chroma"], ["rgb", "xy"],
                                                   ["l2", "xy"], ["chroma", "xy"]]},
    # Scored on cross-sequence probabilities (:func:`geometric_tune_sets`), not the shipped
    # model's on its own training frames.
    "geometric": {"min_support": [0.25, 0.5, 1.0], "edge_weight": [0.0, 0.02, 0.05],
                  "level": [0.5, 0.6], "weight": [0.2, 0.3, 0.4]},
    # The same refinement of the road network's probabilities (``detect_path_cnn(geometry=True)``),
    # scored on the fold networks' probabilities (:func:`cnn_geometric_tune_sets`); wider than
    # ``geometric``'s grid, whose choice sat on its edges (level, weight), and down to a
    # min_support of 0 (every frame's best vanishing point trusted).
    "cnn_geometric": {"min_support": [0.0, 0.25, 0.5, 1.0], "edge_weight": [0.0, 0.02, 0.05, 0.1],
                      "level": [0.3, 0.4, 0.5, 0.6, 0.7], "weight": [0.1, 0.2, 0.3, 0.4, 0.5]},
}

#: Training frames used for the k-means grid (k-means is slow): every n-th CamVid training frame.
KMEANS_TUNE_STRIDE = 5


def _grid_points(grid: dict[str, list]) -> list[dict]:
    import itertools

    keys = list(grid)
    return [dict(zip(keys, vals)) for vals in itertools.product(*(grid[k] for k in keys))]




def tune_sets(items: list[Item], name: str) -> dict[str, list[Item]]:
    """The training items grid ``name`` of :data:`TUNE_GRIDS` scores, by set (k-means, which
    is slow, sees every :data:`KMEANS_TUNE_STRIDE`-th CamVid frame; the geometric grid sees
    each CamVid sequence also as the KITTI-like view, set ``<set>_wide``)."""
    by_set: dict[str, list[Item]] = {}
    for it in items:
        by_set.setdefault(it.set, []).append(it)
    if name == "kmeans":
        return {s: v[::KMEANS_TUNE_STRIDE] for s, v in by_set.items() if s.startswith("camvid")}
    if name in ("geometric", "cnn_geometric"):
        for s_ in [s_ for s_ in by_set if s_.startswith("camvid")]:
            by_set[f"{s_}_wide"] = [camera_view(it, WIDE_VIEW_ASPECT) for it in by_set[s_]]
    return by_set


#: Sets of the ``cnn_geometric`` grid that guard its choice (no point that scores them
#: below the unrefined network is kept) but do not enter its mean: the synthetic training
#: scenes, scored with the shipped network, which saw them.
CNN_GEOMETRIC_GUARD_ONLY: tuple[str, ...] = ("synth_train",)


def geometric_tune_sets(items: list[Item], fast: bool = False) -> dict[str, list[tuple[Item, np.ndarray]]]:
    """The sets of the geometric grid, each frame with the road probability
    (:func:`visnav.segment.road_probability`) of a model that never saw it: a CamVid
    sequence (and its KITTI-like view) by the model trained on the rest of ``items``
    (as in :func:`sequence_holdout`), the synthetic scenes by the model trained on the
    CamVid frames alone."""
    sets = tune_sets(items, "geometric")
    out: dict[str, list[tuple[Item, np.ndarray]]] = {}
    for s_ in sorted({it.set for it in items}):
        model = _fit([it for it in items if it.set != s_], fast=fast)
        for name in (s_, f"{s_}_wide"):
            if name in sets:
                out[name] = [(it, segment.road_probability(it.rgb, model=model)) for it in sets[name]]
    return out


def cnn_geometric_tune_sets(items: list[Item], cnn_dir: str | Path | None = None
                            ) -> dict[str, list[tuple[Item, np.ndarray]]]:
    """The sets of the ``cnn_geometric`` grid, each frame with a road probability
    (:func:`visnav.segment.road_net_probability`): each CamVid sequence of ``items`` and
    its KITTI-like view (set ``<set>_wide``) by the fold network trained without that
    sequence (:func:`cnn_fold_path`, in ``cnn_dir`` or the shipped folder), as
    :func:`sequence_holdout` scores them. Every shipped network saw the synthetic training
    scenes, so no network's probabilities there are those of an unseen frame: they are
    scored with the shipped network (:func:`visnav.segment.default_road_net`) and only
    guard the choice (:data:`CNN_GEOMETRIC_GUARD_ONLY`): their straight-line-free scenes
    give spurious vanishing points, which a low ``min_support`` trusts."""
    sets = tune_sets(items, "cnn_geometric")
    out: dict[str, list[tuple[Item, np.ndarray]]] = {}
    for name in CNN_GEOMETRIC_GUARD_ONLY:
        if name in sets:
            out[name] = [(it, segment.road_net_probability(it.rgb)) for it in sets[name]]
    for seq in TRAIN_CAMVID_SEQUENCES:
        names = [n for n in (f"camvid_{seq}", f"camvid_{seq}_wide") if n in sets]
        if not names:
            continue
        net = _fold_net(seq, cnn_dir)
        for name in names:
            out[name] = [(it, segment.road_net_probability(it.rgb, model=net)) for it in sets[name]]
    return out


def geometry_grid_scores(held: dict[str, list[tuple[Item, np.ndarray]]], grid: dict[str, list]) -> pd.DataFrame:
    """Mean IoU per set of the road-geometry refinement at every point of ``grid``.

    Each frame's mask is :func:`visnav.segment.path_from_probability` of its probability
    refined by :func:`visnav.road_geometry.refine_probability` with the point's
    ``min_support``, ``edge_weight``, ``level`` and ``weight``: the mask of
    ``detect_path_geometric(rgb, prob=prob, **point)`` and of ``detect_path_cnn(rgb,
    geometry=True, **point)`` on the network that gave ``prob``. The vanishing point is
    found once per frame and the borders once per (``edge_weight``, ``level``), so a grid
    of hundreds of points takes about a minute.

    Parameters
    ----------
    held : dict
        Set name -> ``[(item, prob), ...]`` (:func:`geometric_tune_sets`,
        :func:`cnn_geometric_tune_sets`).
    grid : dict
        ``{"min_support": [...], "edge_weight": [...], "level": [...], "weight": [...]}``.

    Returns
    -------
    DataFrame
        One row per grid point (in :func:`_grid_points` order), the four parameters and one
        column per set; ``unrefined`` rows are not included (see :func:`unrefined_scores`).
    """
    from visnav import road_geometry

    keys = ("min_support", "edge_weight", "level", "weight")
    if sorted(grid) != sorted(keys):
        raise ValueError(f"grid must vary exactly {', '.join(keys)}, got {sorted(grid)}")
    points = _grid_points(grid)
    cols: dict[str, list[float]] = {}
    for s_, frames in held.items():
        per_point = np.zeros((len(points), len(frames)))
        for j, (it, prob) in enumerate(frames):
            plain = _iou(_quiet(segment.path_from_probability, prob).mask, it)
            vanishing = road_geometry.vanishing_point_support(it.rgb)
            geos = {(ew, lv): road_geometry.find_road_geometry(prob, it.rgb, min_support=0.0, edge_weight=ew,
                                                               level=lv, vanishing=vanishing)
                    for ew in grid["edge_weight"] for lv in grid["level"]}
            seen: dict[tuple, float] = {}
            for i, p in enumerate(points):
                geo = geos[(p["edge_weight"], p["level"])]
                if geo is None or geo.support < p["min_support"]:
                    per_point[i, j] = plain
                    continue
                key = (p["edge_weight"], p["level"], p["weight"])
                if key not in seen:
                    refined = road_geometry.apply_geometry(prob, geo, weight=p["weight"])
                    seen[key] = _iou(_quiet(segment.path_from_probability, refined).mask, it)
                per_point[i, j] = seen[key]
        cols[s_] = per_point.mean(axis=1).tolist()
    return pd.concat([pd.DataFrame(points), pd.DataFrame(cols)], axis=1)


def unrefined_scores(held: dict[str, list[tuple[Item, np.ndarray]]]) -> dict[str, float]:
    """Mean IoU per set of the probabilities thresholded as they are (no geometry): the
    plain detector the refinement is compared with."""
    return {s_: float(np.mean([_iou(_quiet(segment.path_from_probability, prob).mask, it) for it, prob in v]))
            for s_, v in held.items()}


def tune(items: list[Item] | None = None, which: tuple[str, ...] = tuple(TUNE_GRIDS)) -> pd.DataFrame:
    """Re-derive the data-chosen defaults on the training split: best mean IoU on each grid.

    Each set counts once (the mean of per-set mean IoUs over the CamVid and synthetic
    training sets). ``items`` defaults to :func:`train_items`; only training items may
    be passed.

    ``cnn_geometric`` keeps, of the points that score no set below the unrefined network
    (:func:`unrefined_scores`), the one of the highest mean over the CamVid sets (the
    highest mean of all when none does; the synthetic scenes of
    :data:`CNN_GEOMETRIC_GUARD_ONLY` guard, they are not averaged); its ``adopted`` is
    whether that point also beats the unrefined network's mean, the condition for
    ``detect_path_cnn(geometry=True)`` to be the default.

    Returns
    -------
    DataFrame indexed by detector
        ``chosen`` (the best grid point), ``iou`` (its score), ``points`` (grid size);
        for ``cnn_geometric`` also ``set_iou`` (the chosen point per set), ``unrefined_iou``
        (per set and ``mean``) and ``adopted``.
    """
    items = train_items() if items is None else items
    if any(it.split != "train" for it in items):
        raise ValueError("tune must only see training items; got held-out ones: "
                         + ", ".join(sorted({it.set for it in items if it.split != "train"})))
    makers: dict[str, Callable[[dict], Callable]] = {
        "invariant": lambda p: (lambda x: segment.detect_path(x, **p)),
        "theta": lambda p: (lambda x: segment.detect_path(x, **p)),
        "color": lambda p: (lambda x: segment.detect_path_color(x, **p)),
        "trapezoid": lambda p: (lambda x: segment.detect_path_trapezoid(x, **p)),
        "likelihood": lambda p: (lambda x: segment.detect_path_likelihood(x, **p)),
        "kmeans": lambda p: (lambda x: segment.detect_path_kmeans(x, k=p["k"], features=tuple(p["features"]))),
    }
    recs = []
    for name in which:
        if name not in TUNE_GRIDS:
            raise ValueError(f"which must be drawn from {', '.join(TUNE_GRIDS)}, got {name!r}")
        rec = {"detector": name, "points": len(_grid_points(TUNE_GRIDS[name]))}
        if name in ("geometric", "cnn_geometric"):
            held = geometric_tune_sets(items) if name == "geometric" else cnn_geometric_tune_sets(items)
            rec.update(_choose_geometry(held, TUNE_GRIDS[name], guarded=name == "cnn_geometric",
                                        guard_only=CNN_GEOMETRIC_GUARD_ONLY if name == "cnn_geometric" else ()))
        else:
            sets = tune_sets(items, name)
            best, best_iou = None, -1.0
            for p in _grid_points(TUNE_GRIDS[name]):
                fn = makers[name](p)
                score = float(np.mean([_mean_iou(fn, v) for v in sets.values()]))
                if score > best_iou + 1e-12:
                    best, best_iou = p, score
            rec.update(chosen=best, iou=best_iou)
        recs.append(rec)
    return pd.DataFrame(recs).set_index("detector")


def _choose_geometry(held: dict[str, list[tuple[Item, np.ndarray]]], grid: dict[str, list],
                     guarded: bool, guard_only: tuple[str, ...] = ()) -> dict[str, Any]:
    """The grid point of :func:`tune` for a road-geometry grid: the highest mean over the
    sets (the first such point in grid order); ``guarded``: among the points that cost no
    set anything against the unrefined map, when there are any, with the per-set scores
    and whether it is adopted. Sets named in ``guard_only`` guard but are not averaged."""
    table = geometry_grid_scores(held, grid)
    sets = list(held)
    scored = [s_ for s_ in sets if s_ not in guard_only]
    mean = table[scored].mean(axis=1).to_numpy()
    pick = np.ones(len(table), bool)
    out: dict[str, Any] = {}
    if guarded:
        plain = unrefined_scores(held)
        pick = (table[sets].to_numpy() >= np.array([plain[s_] for s_ in sets]) - 1e-12).all(axis=1)
        if not pick.any():
            pick[:] = True
    i = int(np.flatnonzero(pick)[np.argmax(mean[pick])])
    row = table.iloc[i]
    chosen = {k: float(row[k]) for k in grid}
    out.update(chosen=chosen, iou=float(mean[i]))
    if guarded:
        plain_mean = float(np.mean([plain[s_] for s_ in scored]))
        set_iou = {s_: float(row[s_]) for s_ in sets}
        out.update(set_iou=set_iou, unrefined_iou={**plain, "mean": plain_mean}, guard_only=list(guard_only),
                   adopted=bool(all(set_iou[s_] >= plain[s_] - 1e-12 for s_ in sets)
                                and mean[i] > plain_mean + 1e-12))
    return out


if __name__ == "__main__":
    raise SystemExit(_main())
