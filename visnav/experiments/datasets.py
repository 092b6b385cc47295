"""Notebook 00: what the bundled real data sets hold, with their truth overlaid.

One table of the sets (samples, files, size, truth, licence, which experiment uses them)
and one gallery figure per set, plus a few consistency figures: the DIPLODOC polygon
truth against the upstream raster (IoU), the KITTI odometry path length, the leuven
homographies' largest corner excursion. A last gallery shows the synthetic world
(:mod:`visnav.synth`) the same way: sun vs overcast, times of day, a short drive.
"""

from __future__ import annotations

from typing import Any

import cv2
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from visnav import datasets
from visnav.experiments._report import figure
from visnav.plots import ground_axes, overlay_mask, panel_grid, show_image

__all__ = [
    "result_paragraph",
    "diplodoc_agreement",
    "gallery",
    "key_figures",
    "load_all",
    "leuven_corner_excursion",
    "odometry_path_length",
    "outline_homography",
    "run",
    "summary_table",
    "synth_gallery",
    "synth_overlay",
]

#: Tints for the galleries (RGB).
PATH_TINT = (0, 90, 255)
NOT_PATH_TINT = (255, 40, 40)
SHADOW_TINT = (255, 210, 0)
LANE_TINT = (0, 220, 90)


def _set_files(ds: datasets.Dataset) -> tuple[int, int]:
    """(number of checksummed files, their total bytes) of a loaded set."""
    sums = datasets.read_checksums(ds.root / "CHECKSUMS.sha256")
    return len(sums), sum((ds.root / rel).stat().st_size for rel in sums)


def _sizes(ds: datasets.Dataset) -> str:
    shapes = sorted({s.shape for s in ds}, key=lambda hw: hw[0] * hw[1])
    txt = [f"{w}x{h}" for h, w in shapes]
    return txt[0] if len(txt) == 1 else f"{txt[0]} .. {txt[-1]}"


def summary_table(sets: dict[str, datasets.Dataset]) -> pd.DataFrame:
    """One row per set: samples, files, size, image size, truth, licence, experiments.

    Parameters
    ----------
    sets : dict of str to Dataset
        Loaded sets by name.

    Returns
    -------
    DataFrame indexed by set name; ``size_mb`` is the bundled files' total in MB (1e6 bytes).
    """
    rows = []
    for name, ds in sets.items():
        n_files, n_bytes = _set_files(ds)
        rows.append({
            "set": name,
            "samples": len(ds),
            "files": n_files,
            "size_mb": round(n_bytes / 1e6, 2),
            "image size (WxH)": _sizes(ds),
            "gray": all(s.is_gray for s in ds),
            "truth": ds.truth,
            "licence": ds.licence,
            "used by": ds.meta.get("experiments", ""),
        })
    return pd.DataFrame(rows).set_index("set")


# --------------------------------------------------------------------------- checks


def diplodoc_agreement(ds: datasets.Dataset) -> float:
    """IoU of the rasterised DIPLODOC polygons against the upstream -gt.png raster."""
    s = next(s for s in ds if s.truth_mask is not None and "raster_mask" in s.meta)
    m, r = s.truth_mask, s.meta["raster_mask"]
    return float((m & r).sum() / max(int((m | r).sum()), 1))


def odometry_path_length(ds: datasets.Dataset) -> float:
    """Length of a sequence's ground-plane path: sum of (x, y) steps, metres."""
    p = np.asarray(ds.poses)
    return float(np.sum(np.hypot(*np.diff(p[:, :2], axis=0).T)))


def _corners(shape: tuple[int, int]) -> np.ndarray:
    h, w = shape
    return np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], np.float64)


def _apply_h(H: np.ndarray, xy: np.ndarray) -> np.ndarray:
    p = np.c_[xy, np.ones(len(xy))] @ H.T
    return p[:, :2] / p[:, 2:]


def leuven_corner_excursion(ds: datasets.Dataset) -> float:
    """Largest distance (px) by which img1's corners, mapped by H1toN, fall outside imgN."""
    ref = ds[0]
    worst = 0.0
    for s in ds.samples[1:]:
        p = _apply_h(s.homography, _corners(ref.shape))
        h, w = s.shape
        out = np.maximum.reduce([-p[:, 0], p[:, 0] - (w - 1), -p[:, 1], p[:, 1] - (h - 1), np.zeros(len(p))])
        worst = max(worst, float(out.max()))
    return worst


def outline_homography(rgb: np.ndarray, H: np.ndarray, ref_shape: tuple[int, int],
                       step: int = 100, color=(255, 210, 0)) -> np.ndarray:
    """Draw the reference image's border and a point grid, mapped by ``H``, on ``rgb``.

    Parameters
    ----------
    rgb : (H, W, 3) uint8
    H : (3, 3) float
        Reference pixel coordinates to ``rgb``'s.
    ref_shape : (H, W) of the reference image.
    step : int
        Grid spacing in reference pixels.

    Returns
    -------
    (H, W, 3) uint8 copy with the outline drawn.
    """
    out = np.ascontiguousarray(rgb.copy())
    border = _apply_h(H, _corners(ref_shape))
    cv2.polylines(out, [np.round(border).astype(np.int32)], True, color, 3, cv2.LINE_AA)
    h, w = ref_shape
    gx, gy = np.meshgrid(np.arange(step // 2, w, step), np.arange(step // 2, h, step))
    for x, y in np.round(_apply_h(H, np.c_[gx.ravel(), gy.ravel()])).astype(int):
        cv2.circle(out, (int(x), int(y)), 5, color, -1, cv2.LINE_AA)
    return out


# --------------------------------------------------------------------------- galleries


def _pick(ds: datasets.Dataset, n: int, prefer=None) -> list[datasets.Sample]:
    """``n`` samples spread over the set; ``prefer`` (a predicate) first."""
    pool = [s for s in ds if prefer is None or prefer(s)]
    rest = [s for s in ds if s not in pool]
    pool = pool + rest
    if len(pool) <= n:
        return pool
    idx = np.round(np.linspace(0, len(pool) - 1, n)).astype(int)
    return [pool[i] for i in idx]


def _num(v: float, spec: str) -> str:
    """``format(v, spec)`` without a negative zero ("-0.0" prints as "0.0")."""
    text = format(float(v), spec)
    return format(0.0, spec) if float(text) == 0 else text


def _grid(cells: list[tuple[np.ndarray, str]], title: str, ncols: int, cell_w: float = 3.6):
    import textwrap

    aspect = max(c[0].shape[0] / c[0].shape[1] for c in cells)
    # Constrained layout leaves room for the suptitle and each (wrapped) cell title, so no
    # title runs into the image above it or into its neighbour.
    fig, axes = panel_grid(len(cells), ncols, (cell_w, cell_w * aspect + 0.45), extra_height=0.5,
                           layout="constrained")
    width = max(int(cell_w * 12), 20)
    for ax, (img, label) in zip(axes, cells):
        show_image(ax, img, "\n".join(textwrap.wrap(label, width)) or label, fontsize=8, interpolation="antialiased")
    fig.suptitle(title, fontsize=10)
    return fig


def _tint_only(rgb: np.ndarray, mask: np.ndarray, tint, alpha: float = 0.5) -> np.ndarray:
    return overlay_mask(rgb, mask, alpha=alpha, inside=tint, outside=tint, valid=mask)


def gallery(ds: datasets.Dataset, n: int = 4):
    """One figure: ``n`` samples of ``ds`` with their truth overlaid.

    Road / path truth: blue = path, red = not path. Shadow masks: yellow. KITTI road:
    the ego lane green inside the road, the unevaluated area untinted. Leuven: img1's
    border and a point grid mapped into imgN by the ground-truth homography. KITTI
    odometry: frames and the ground-plane trajectory.
    """
    n = _check_n(n)
    name = ds.name
    if name == "kitti_odometry":
        return _odometry_gallery(ds, n)
    cells: list[tuple[np.ndarray, str]] = []
    ncols = 2 if name in ("kitti_road",) else min(n, 4)
    if name in ("camvid_shadows", "camvid_train"):
        for s in _pick(ds, n):
            img = overlay_mask(s.rgb, s.truth_mask)
            img = _tint_only(img, s.meta["pavement_mask"], LANE_TINT, 0.35)
            cells.append((img, f"{s.name} ({s.meta['lighting']}), road {s.truth_mask.mean():.0%}"))
        title = f"{name}: road (label 3) blue, pavement (4) green, rest red"
    elif name == "kitti_road":
        for s in _pick(ds, n):
            cells.append((s.rgb, s.name))
            img = overlay_mask(s.rgb, s.truth_mask, valid=s.meta["valid_mask"])
            img = _tint_only(img, s.meta["lane_mask"], LANE_TINT, 0.4)
            cells.append((img, f"{s.name}: road {s.truth_mask.mean():.0%}, ego lane green"))
        title = "kitti_road: road blue, not road red, ego lane green, unevaluated area untinted"
    elif name == "diplodoc":
        for s in ds:
            if s.truth_mask is None:
                cells.append((s.rgb, f"{s.name} (no truth)"))
                continue
            cells.append((overlay_mask(s.rgb, s.truth_mask), f"{s.name}: polygons rasterised"))
            r = s.meta["raster_mask"]
            diff = np.zeros(s.shape + (3,), np.uint8)
            diff[s.truth_mask & r] = (200, 200, 200)
            diff[s.truth_mask & ~r] = (255, 0, 255)
            diff[~s.truth_mask & r] = (0, 200, 0)
            cells.append((diff, f"vs upstream raster: IoU {diplodoc_agreement(ds):.3f}\n"
                                "magenta polygon only, green raster only"))
        ncols = 3
        title = "diplodoc: visible road = road polygons minus occluders (blue)"
    elif name == "shadow_ground":
        masked = [s for s in ds if s.shadow_mask is not None]
        for s in masked:
            cells.append((s.rgb, s.name))
            cells.append((_tint_only(s.rgb, s.shadow_mask, SHADOW_TINT), f"{s.name}: shadow {s.shadow_mask.mean():.0%}"))
        free = [s for s in ds if "shadow_free_of" in s.meta]
        for s in free:
            cells.append((s.rgb, f"{s.name} (shadow-free of {s.meta['shadow_free_of']})"))
        for s in _pick(ds, max(n - len(free), 1), prefer=lambda x: x.shadow_mask is None and x not in free):
            if s.shadow_mask is None and s not in free:
                cells.append((s.rgb, f"{s.name} (no mask)"))
        ncols = 4
        title = "shadow_ground: cast-shadow masks (> 127) yellow"
    elif name == "oxford_leuven":
        ref = ds[0]
        for s in _pick(ds, n):
            label = f"{s.name}" + (" (reference)" if s is ref else ": img1 border + grid via H1to" + s.name[3:])
            cells.append((outline_homography(s.rgb, s.homography, ref.shape), label))
        ncols = 3
        title = "oxford_leuven: ground-truth homographies img1 -> imgN"
    else:  # pragma: no cover - every bundled set is handled above
        raise ValueError(f"no gallery for data set {name!r}")
    return _grid(cells, title, ncols)


def _odometry_gallery(ds: datasets.Dataset, n: int):
    frames = _pick(ds, max(n - 1, 1))
    fig = plt.figure(figsize=(12, 2.2 * len(frames) / 2 + 3.2), layout="constrained")
    gs = fig.add_gridspec(len(frames), 2, width_ratios=(2.2, 1))
    for i, s in enumerate(frames):
        show_image(fig.add_subplot(gs[i, 0]), s.gray,
                   f"frame {s.name}: x {_num(s.pose[0], '.1f')} m, y {_num(s.pose[1], '.2f')} m, "
                   f"theta {_num(np.degrees(s.pose[2]), '.2f')} deg", fontsize=8)
    ax = fig.add_subplot(gs[:, 1])
    p = ds.poses
    ax.plot(-p[:, 1], p[:, 0], ".-", lw=1, ms=3)  # left to the left, forward up
    ax.plot(-p[[s.meta["frame"] for s in frames], 1], p[[s.meta["frame"] for s in frames], 0], "o", mfc="none")
    ground_axes(ax, "-y (m, right)", "x (m, forward)")
    ax.set_title(f"ground truth, {odometry_path_length(ds):.1f} m in {len(p)} poses", fontsize=9)
    ax.grid(True, lw=0.3)
    cam = ds.camera
    fig.suptitle(f"kitti_odometry: sequence 06, fx {cam.fx:.1f} px, cx {cam.cx:.1f}, cy {cam.cy:.1f}", fontsize=10)
    return fig


# --------------------------------------------------------------------------- the notebook's work


def load_all() -> dict[str, datasets.Dataset]:
    """Every bundled set, loaded and checksum-verified, by name."""
    return {name: datasets.load(name) for name in datasets.names()}


def key_figures(sets: dict[str, datasets.Dataset], table: pd.DataFrame | None = None) -> dict[str, dict]:
    """The notebook's key figures: sizes and the data's consistency checks."""
    table = summary_table(sets) if table is None else table
    camvid = sets["camvid_shadows"]
    return {
        "bundled_size": figure(float(table["size_mb"].sum()), "MB", note="all bundled data files"),
        "bundled_samples": figure(int(table["samples"].sum()), "images", note=f"samples over the {len(table)} sets"),
        "bundled_sets": figure(int(len(table)), "sets", note="data sets bundled in data/ (rows of the table)"),
        "diplodoc_polygon_vs_raster_iou": figure(
            diplodoc_agreement(sets["diplodoc"]), "IoU", note="rasterised polygons vs upstream -gt.png"),
        "kitti_odometry_path_length": figure(
            odometry_path_length(sets["kitti_odometry"]), "m", note="sequence 06, frames 0-50, ground plane"),
        "leuven_corner_excursion": figure(
            leuven_corner_excursion(sets["oxford_leuven"]), "px",
            note="largest distance img1 corners fall outside imgN under H1toN"),
        "camvid_road_fraction": figure(
            float(np.mean([s.truth_mask.mean() for s in camvid])), "fraction", note="mean road share per frame"),
    }


def result_paragraph(figs: dict) -> object:
    """The summary paragraph of notebook 00, from its key figures."""
    from visnav.experiments._report import paragraph

    iou = figs["diplodoc_polygon_vs_raster_iou"]["value"]
    words = {"agree": "agrees closely with" if iou >= 0.95 else "differs from"}
    return paragraph(
        "**Checks.** {bundled_samples} samples of {bundled_sets} sets in {bundled_size} MB. The DIPLODOC truth rasterised from "
        "its polygons {agree} the raster that ships with it (IoU {diplodoc_polygon_vs_raster_iou}); the "
        "KITTI odometry truth covers {kitti_odometry_path_length} m on the ground plane; the leuven "
        "homographies move img1's corners by up to {leuven_corner_excursion} px; the road is "
        "{camvid_road_fraction:pct} of a CamVid frame on average.", figs, **words)


def run(n_per_set: int = 4) -> tuple[pd.DataFrame, dict[str, Any], dict[str, dict]]:
    """Load every bundled set; the table, one gallery per set and the key figures.

    Parameters
    ----------
    n_per_set : int
        Samples shown per gallery (at least 1).

    Returns
    -------
    table : DataFrame (see :func:`summary_table`)
    galleries : dict of set name to matplotlib Figure
    figures : dict of key figures (made by :func:`visnav.experiments.figure`)
    """
    _check_n(n_per_set)
    sets = load_all()
    table = summary_table(sets)
    galleries = {name: gallery(ds, int(n_per_set)) for name, ds in sets.items()}
    return table, galleries, key_figures(sets, table)


def _check_n(n: Any) -> int:
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n must be an integer >= 1, got {n!r}")
    return int(n)


# --------------------------------------------------------------------------- the synthetic world


def synth_overlay(frame, alpha: float = 0.35) -> np.ndarray:
    """A synthetic frame with its truth drawn on: path blue, off-path ground red (sky
    untinted), cast-shadow outline yellow.

    Parameters
    ----------
    frame : visnav.synth.Frame

    Returns
    -------
    (H, W, 3) uint8
    """
    out = overlay_mask(frame.rgb, frame.path_mask, alpha=alpha, valid=frame.ground_mask)
    contours, _ = cv2.findContours(frame.shadow_mask.astype(np.uint8), cv2.RETR_LIST, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(out, contours, -1, SHADOW_TINT, 1, cv2.LINE_8)
    return out


def _synth_label(frame) -> str:
    lt = frame.lighting
    when = f"{lt.time_of_day:.1f} h " if lt.time_of_day is not None else ""
    return (f"{when}{lt.weather}: path {frame.path_mask.mean():.0%}, "
            f"shadow {frame.shadow_mask.mean():.0%}")


def synth_gallery(seed: int = 0, fast: bool = False) -> dict[str, Any]:
    """Galleries of the synthetic world, with path and shadow truth overlaid.

    Three figures: ``"sun_vs_overcast"`` (one pose in clear sun, with cast shadows, and
    overcast, without), ``"times_of_day"`` (that pose from morning to evening) and
    ``"sequence"`` (a short drive along the path, 0.5 m between frames, 10 h clear sky).

    Parameters
    ----------
    seed : int
        Seeds the world, the drive and the sensor noise.
    fast : bool
        Fewer frames (for the test suite).

    Returns
    -------
    dict of name to matplotlib Figure
    """
    from visnav import synth

    n_frames = 3 if fast else 8
    times = (9.0, 15.0) if fast else (7.0, 9.0, 12.0, 15.0, 17.0)
    seq = synth.render_sequence(n_frames=n_frames, step_m=0.5, seed=seed,
                                lighting=synth.Lighting.at(10.0, "clear"))
    k = int(np.argmax([f.shadow_mask.mean() for f in seq.frames]))
    pose = seq.poses[k]
    sunny = seq.frames[k]
    overcast = synth.render_frame(seq.world, pose, seq.camera, synth.Lighting.at(10.0, "overcast"),
                                  seq.sensor, seq.capture, rng=seed)
    cells = [(sunny.rgb, "10 h clear (sun and sky)"), (synth_overlay(sunny), _synth_label(sunny)),
             (overcast.rgb, "10 h overcast (sky only)"), (synth_overlay(overcast), _synth_label(overcast))]
    figs = {"sun_vs_overcast": _grid(cells, "synthetic world: the same pose in sun and under cloud "
                                            "(path blue, off path red, shadow outline yellow)", 4)}
    tod = synth.render_times_of_day(world=seq.world, pose=pose, times=times, weather="clear",
                                    camera=seq.camera, sensor=seq.sensor, capture=seq.capture, seed=seed)
    figs["times_of_day"] = _grid([(synth_overlay(f), _synth_label(f)) for f in tod],
                                 "synthetic world: one pose through a clear day", min(len(tod), 5))
    rel = seq.relative_poses
    cells = [(synth_overlay(f), f"frame {i}: x {_num(rel[i, 0], '.1f')} m, y {_num(rel[i, 1], '+.2f')} m, "
                                f"shadow {f.shadow_mask.mean():.0%}")
             for i, f in enumerate(seq.frames)]
    figs["sequence"] = _grid(cells, f"synthetic drive, {len(seq)} frames 0.5 m apart, 10 h clear "
                                    f"({seq.world.path_length_m:.0f} m path)", 4)
    return figs
