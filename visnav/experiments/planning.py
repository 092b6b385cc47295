"""Path planning on detected paths (thesis 4.6 and 5.5, Figure 20), and a replanning drive.

Figure 20 of the thesis plans with D* from the bottom centre of a frame (the robot's
place) to a hand-picked goal, once on the binary path mask and once on the pixel-density
cost map. Here:

- :func:`fig20_scenes` gathers bundled real frames (CamVid, KITTI road, DIPLODOC) and
  synthetic frames, each at 240 x 320; the mask is ``segment.detect_path(rgb).mask`` and
  the cost map ``segment.cost_map(mask)``.
- :func:`plan_scene` plans on both maps with D* Lite (and A*, which must agree, and the
  tilted potential field of 4.6). The start is the bottom-centre pixel, or the path
  pixel nearest to it when the detector left that pixel out; the goal is chosen by
  :func:`visnav.planning.auto_goal` on the cost-map grid (the topmost reachable row,
  middle of its reachable cells) and snapped to the nearest reachable cell of the binary
  grid, so both plans share one goal.
- :func:`drive` replans with D* Lite along a synthetic sequence while the robot's
  top-down map (``mapping.ViewMap``, grown from each frame's path mask and true pose)
  fills in, and times each repair against A* from scratch on the same map.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass, field

import cv2
import matplotlib.pyplot as plt
import numpy as np
import pandas as pd

from visnav import planning, plots
from visnav.experiments import figure

__all__ = [
    "Scene",
    "fig20_scenes",
    "start_cell",
    "plan_scene",
    "fig20_table",
    "fig20_figure",
    "DriveResult",
    "drive",
    "drive_figure",
    "key_figures",
    "fig20_summary",
    "result_paragraph",
    "truth_goal_scenes",
    "truth_goal",
    "truth_goal_table",
    "truth_goal_figures",
    "obstacle_prose",
    "obstacle_threshold_figures",
    "TRUTH_GOAL_ROW_QUANTILE",
]

WORKING = (240, 320)


@dataclass(frozen=True, eq=False)
class Scene:
    """One frame for Figure 20: the image, the detected mask and its cost map."""

    name: str
    source: str
    rgb: np.ndarray
    mask: np.ndarray
    cost: np.ndarray
    truth: np.ndarray | None = None  # the true path mask, where the frame has one


def _scene(name: str, source: str, rgb: np.ndarray, sigma: float, truth: np.ndarray | None = None) -> Scene:
    from visnav import segment
    from visnav.image import resize_to_working

    rgb = resize_to_working(rgb, WORKING)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", segment.PathNotFoundWarning)
        mask = segment.detect_path(rgb).mask
    if truth is not None:
        truth = cv2.resize(truth.astype(np.uint8), (mask.shape[1], mask.shape[0]),
                           interpolation=cv2.INTER_NEAREST).astype(bool)
    return Scene(name, source, rgb, mask, segment.cost_map(mask, sigma=sigma), truth)


def truth_goal_scenes(fast: bool = False, n_synthetic: int = 12, sigma: float = 6.0, seed: int = 0) -> list[Scene]:
    """Frames with a true path mask, none picked by how well the detector does on them:
    every bundled CamVid, KITTI road and DIPLODOC sample (fast: the first three CamVid
    ones) and ``n_synthetic`` rendered scenes (seed ``seed + 1``, not Figure 20's)."""
    from visnav import datasets, synth

    scenes = []
    for set_name in ("camvid_shadows", "kitti_road", "diplodoc"):
        ds = datasets.load(set_name)
        names = list(ds.sample_names)[:3] if fast else list(ds.sample_names)
        if fast and set_name != "camvid_shadows":
            continue
        for name in names:
            smp = ds[name]
            if smp.truth_mask is not None and smp.image.ndim == 3:
                scenes.append(_scene(name, set_name, smp.image, sigma, smp.truth_mask))
    for i, fr in enumerate(synth.render_scenes(2 if fast else n_synthetic, seed=seed + 1)):
        scenes.append(_scene(f"synthetic {i}", "synth", fr.rgb, sigma, fr.path_mask))
    return scenes


#: Where on the true path a goal is taken: this quantile of the true path's rows from the top.
TRUTH_GOAL_ROW_QUANTILE = 0.25


def truth_goal(truth: np.ndarray) -> tuple[int, int] | None:
    """A goal taken from the true path alone: the row at :data:`TRUTH_GOAL_ROW_QUANTILE` of
    the true path's rows (from the top), the true-path pixel of that row nearest its
    middle. Chosen without looking at any planner's grid, so it may be unreachable."""
    rows = np.flatnonzero(truth.any(axis=1))
    if rows.size == 0:
        return None
    r = int(np.quantile(rows, TRUTH_GOAL_ROW_QUANTILE, method="nearest"))
    cols = np.flatnonzero(truth[r])
    c = int(cols[np.argmin(np.abs(cols - cols.mean()))])
    return r, c


def truth_goal_table(scenes: list[Scene], gain: float = 10.0, threshold: float = 0.5,
                     inflate: float = 0.0) -> pd.DataFrame:
    """D* Lite on each frame's detected binary mask and density map, from the start of
    :func:`start_cell` to the goal of :func:`truth_goal`: reached or not, and the share of
    the plan's pixels on the true path."""
    rows = []
    for sc in scenes:
        if sc.truth is None:
            continue
        goal = truth_goal(sc.truth)
        if goal is None:
            continue
        start = start_cell(sc.mask)
        grids = {"binary": planning.grid_from_mask(sc.mask, inflate_radius=inflate),
                 "density": planning.grid_from_cost(sc.cost, gain=gain, threshold=threshold, inflate_radius=inflate)}
        for map_name, grid in grids.items():
            res = planning.dstar_lite(planning.Grid(grid.cost), start, goal)
            rows.append({"scene": sc.name, "source": sc.source, "map": map_name, "reached": bool(res.reached),
                         "reason": res.reason,
                         "on_true_path": float(sc.truth[res.path[:, 0], res.path[:, 1]].mean()) if res.reached else np.nan})
    return pd.DataFrame(rows)


def truth_goal_figures(table: pd.DataFrame) -> dict:
    """Plans to goals taken from the true path: how many, how many reach, the share of the
    reached plans' pixels on the true path."""
    if not len(table):
        return {}
    n, k = int(len(table)), int(table["reached"].sum())
    on = float(table["on_true_path"].mean()) if k else 0.0
    where = f"{table['scene'].nunique()} frames with a true path, binary and density maps"
    return {
        "truth_goal_plans": figure(n, "plans", note=f"D* Lite plans to a goal taken from the true path, {where}"),
        "truth_goal_reached": figure(k, "plans", note=f"of those, plans that reach the goal ({k} of {n})"),
        "truth_goal_reached_fraction": figure(k / n, "", note="share of the plans to a true-path goal that reach it"),
        "truth_goal_on_true_path_fraction": figure(on, "", note="share of the reached plans' pixels on the true path, mean"),
    }


def fig20_scenes(fast: bool = False, n_synthetic: int = 2, sigma: float = 6.0, seed: int = 0) -> list[Scene]:
    """Real and synthetic frames with their detected path masks and cost maps.

    Parameters
    ----------
    fast : bool
        One real frame per set and one synthetic frame.
    n_synthetic : int
        Synthetic scenes (``synth.render_scenes``) in the full setting.
    sigma : float
        Gaussian sigma of the cost map, pixels.
    seed : int
        Seed of the synthetic scenes.
    """
    from visnav import datasets, synth

    # CamVid frames on which the detector finds the road well (IoU with the road truth
    # 0.76 and 0.66), as the thesis picked its demonstration frames by hand.
    picks = [("camvid_shadows", ["0016E5_00660", "0016E5_08220"]),
             ("kitti_road", ["um_000000"]),
             ("diplodoc", ["diplo000000-L"])]
    scenes = []
    for set_name, names in picks:
        ds = datasets.load(set_name)
        for name in names[:1] if fast else names:
            if name in ds.sample_names:
                scenes.append(_scene(name, set_name, ds[name].rgb, sigma))
    frames = synth.render_scenes(1 if fast else n_synthetic, seed=seed)
    for i, fr in enumerate(frames):
        scenes.append(_scene(f"synthetic {i}", "synth", fr.rgb, sigma))
    return scenes


def start_cell(mask: np.ndarray) -> tuple[int, int]:
    """The bottom-centre pixel, or the path pixel nearest to it if it is not path."""
    from scipy import ndimage

    h, w = mask.shape
    start = (h - 1, w // 2)
    if mask[start] or not mask.any():
        return start
    _, (ri, ci) = ndimage.distance_transform_edt(~mask, return_indices=True)
    return int(ri[start]), int(ci[start])


def _snap(grid: planning.Grid, cell: tuple[int, int], start: tuple[int, int]) -> tuple[int, int] | None:
    """The cell reachable from ``start`` nearest to ``cell``."""
    reach = planning.reachable(grid, start)
    if not reach.any():
        return None
    if reach[cell]:
        return cell
    rr, cc = np.nonzero(reach)
    k = int(np.argmin((rr - cell[0]) ** 2 + (cc - cell[1]) ** 2))
    return int(rr[k]), int(cc[k])


def _timed(fn):
    t0 = time.perf_counter()
    out = fn()
    return out, (time.perf_counter() - t0) * 1e3


def plan_scene(scene: Scene, gain: float = 10.0, threshold: float = 0.5, inflate: float = 0.0,
               slope: float = 1.0) -> dict:
    """Plan on one scene's binary mask and cost map.

    Returns
    -------
    dict
        ``start``, ``goal``, ``grids`` {"binary", "density"} and ``results``, a list of
        dicts (map, algorithm, PlanResult, ms).
    """
    start = start_cell(scene.mask)
    binary = planning.grid_from_mask(scene.mask, inflate_radius=inflate)
    density = planning.grid_from_cost(scene.cost, gain=gain, threshold=threshold, inflate_radius=inflate)
    goal = planning.auto_goal(density, start)
    goal = _snap(binary, goal, start) if goal is not None else planning.auto_goal(binary, start)
    if goal is None:
        goal = start
    results = []
    for map_name, grid in (("binary", binary), ("density", density)):
        for algo, fn in (
            ("dstar-lite", lambda g=grid: planning.dstar_lite(planning.Grid(g.cost), start, goal)),
            ("astar", lambda g=grid: planning.astar(planning.Grid(g.cost), start, goal)),
            ("field", lambda g=grid: planning.potential_field(g, start, goal, slope=slope)),
            ("field-linear", lambda g=grid: planning.potential_field(g, start, goal, slope=slope, tilt="linear")),
            ("field+astar", lambda g=grid: planning.potential_field(g, start, goal, slope=slope, fallback=True)),
        ):
            res, ms = _timed(fn)
            results.append({"map": map_name, "algorithm": algo, "result": res, "ms": ms})
    return {"scene": scene, "start": start, "goal": goal,
            "grids": {"binary": binary, "density": density}, "results": results}


def _length_px(path: np.ndarray) -> float:
    if len(path) < 2:
        return 0.0
    return float(np.hypot(*np.diff(path, axis=0).T).sum())


def fig20_table(planned: list[dict]) -> pd.DataFrame:
    """One row per scene, map and planner: reached, reason, cost, length, effort, time."""
    rows = []
    for p in planned:
        sc = p["scene"]
        for r in p["results"]:
            res = r["result"]
            rows.append({
                "scene": sc.name, "source": sc.source, "map": r["map"], "algorithm": r["algorithm"],
                "start": p["start"], "goal": p["goal"], "reached": res.reached, "reason": res.reason,
                "cost": res.cost if res.reached else np.nan,
                "length_px": _length_px(res.path) if res.reached else np.nan,
                "expanded": res.expanded, "ms": r["ms"],
                # cost of the path under the *binary* grid: how the density plan fares there
                "binary_cost": planning.path_cost(p["grids"]["binary"], res.path) if res.reached else np.nan,
                "path_fraction": float(sc.mask[res.path[:, 0], res.path[:, 1]].mean()) if res.reached else np.nan,
            })
    return pd.DataFrame(rows)


def _draw(base: np.ndarray, path: np.ndarray, start, goal, color=(255, 30, 30)) -> np.ndarray:
    img = base if base.ndim == 3 else np.repeat(base[:, :, None], 3, axis=2)
    img = img.copy()
    if len(path):
        for dr in (-1, 0, 1):  # three pixels wide so it shows at print size
            for dc in (-1, 0, 1):
                r = np.clip(path[:, 0] + dr, 0, img.shape[0] - 1)
                c = np.clip(path[:, 1] + dc, 0, img.shape[1] - 1)
                img[r, c] = color
    h, w = img.shape[:2]
    for (r, c), col in ((start, (0, 200, 0)), (goal, (0, 90, 255))):
        img[max(r - 4, 0) : min(r + 5, h), max(c - 4, 0) : min(c + 5, w)] = col
    return img


def _result(p: dict, map_name: str, algo: str) -> planning.PlanResult:
    return next(r["result"] for r in p["results"] if r["map"] == map_name and r["algorithm"] == algo)


def fig20_figure(planned: list[dict]):
    """Figure 20: original image (top), D* Lite on the binary mask (middle) and on the
    pixel-density cost map (bottom), one column per scene."""
    top, mid, bot, titles = [], [], [], []
    for p in planned:
        sc = p["scene"]
        b = _result(p, "binary", "dstar-lite")
        d = _result(p, "density", "dstar-lite")
        top.append(sc.rgb)
        mid.append(_draw((sc.mask * 255).astype(np.uint8), b.path, p["start"], p["goal"]))
        bot.append(_draw(np.round((1.0 - sc.cost) * 255).astype(np.uint8), d.path, p["start"], p["goal"]))
        titles.append([f"{sc.source}: {sc.name}",
                       "binary: " + (f"cost {b.cost:.0f}" if b.reached else str(b.reason)),
                       "density: " + (f"cost {d.cost:.0f}" if d.reached else str(d.reason))])
    rows = [top, mid, bot]
    return plots.image_grid(rows, titles=[[t[i] for t in titles] for i in range(3)])


# --------------------------------------------------------------------------- drive


@dataclass(frozen=True, eq=False)
class DriveResult:
    """A replanning drive: one table row per step, and what the plot needs."""

    table: pd.DataFrame
    first_plan: dict
    known: np.ndarray = field(repr=False)  # cells seen by the snapshot step
    cost: np.ndarray = field(repr=False)  # planning costs at the last step
    track: np.ndarray = field(repr=False)
    snapshot_step: int = 0
    snapshot_cost: np.ndarray = field(default=None, repr=False)
    snapshot_path: np.ndarray = field(default=None, repr=False)
    goal: tuple[int, int] = (0, 0)
    m_per_cell: float = 0.05
    warnings: int = 0


def drive(n_frames: int = 60, step_m: float = 0.2, m_per_cell: float = 0.05, seed: int = 0,
          masks: str = "detected", unknown_cost: float = 1.0, robot_radius_m: float = 0.3,
          repeats: int = 3) -> DriveResult:
    """Replan with D* Lite while the map grows along a synthetic sequence.

    The robot follows the sequence's true poses. At each frame its path mask (detected,
    or the rendered truth with ``masks="truth"``) is added to a ``mapping.ViewMap`` at
    the true pose; the map is resampled onto a fixed planning grid covering the drive
    (cell centres looked up in the view map); seen path cells cost 1, seen non-path cells
    are blocked and unseen cells cost ``unknown_cost`` (the free-space assumption). Cells
    within ``robot_radius_m`` of the robot and of the goal are kept free. The goal is the
    last pose. The cells that changed are passed to ``DStarLite.update_cells``, the start
    moves to the robot's cell and the plan is repaired; A* then plans from scratch on the
    same grid (grid set-up included) for comparison.

    The maps are built once; the planning is replayed ``repeats`` times and each step's
    time is the fastest of its replays, which on a shared machine is the best estimate of
    the work itself.

    Returns
    -------
    DriveResult
        ``table`` columns: step, changed (cells), dstar_ms (update + repair), astar_ms,
        dstar_expanded, astar_expanded, dstar_cost, astar_cost, equal_cost, reached.
        Step 0 is the first plan (D* Lite construction included).
    """
    from visnav import segment, synth
    from visnav.mapping import ViewMap, WorldGrid, view_extent

    if masks not in ("detected", "truth"):
        raise ValueError(f"masks must be 'detected' or 'truth', got {masks!r}")
    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    seq = synth.render_sequence(n_frames=n_frames, step_m=step_m, seed=seed)
    rel = seq.relative_poses
    far = view_extent(seq.camera)[1]
    x0, x1 = rel[:, 0].min() - 1.0, rel[:, 0].max() + far + 1.0
    y0, y1 = rel[:, 1].min() - far, rel[:, 1].max() + far
    m = float(m_per_cell)
    grid = WorldGrid((x0, x1, y0, y1), m)
    rows, cols = grid.shape
    cy, cx = np.indices((rows, cols), dtype=np.float64)

    goal = grid.cell(rel[-1])
    near_goal = np.hypot(cy - goal[0], cx - goal[1]) * m <= robot_radius_m
    vm = ViewMap(seq.camera, m_per_cell=m)
    n_warn = 0
    costs, track = [], []
    snap = (n_frames - 1) // 2
    snap_seen = np.zeros((rows, cols), bool)
    for k in range(n_frames - 1):
        frame = seq.frames[k]
        if masks == "truth":
            mask = frame.path_mask
        else:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always", segment.PathNotFoundWarning)
                mask = segment.detect_path(frame.rgb).mask
            n_warn += sum(issubclass(w.category, segment.PathNotFoundWarning) for w in caught)
        vm.add(mask, rel[k])
        path, seen = grid.resample(vm)
        cost = np.where(seen, np.where(path > 0, 1.0, np.inf), unknown_cost)
        robot = grid.cell(rel[k])
        free = near_goal | (np.hypot(cy - robot[0], cx - robot[1]) * m <= robot_radius_m)
        cost[free] = np.minimum(cost[free], 1.0)
        costs.append(cost)
        track.append(robot)
        if k == snap:
            snap_seen = seen

    runs = [_replay(costs, track, goal) for _ in range(repeats)]
    table = runs[0].copy()
    table["dstar_ms"] = np.min([r.dstar_ms.to_numpy() for r in runs], axis=0)
    table["astar_ms"] = np.min([r.astar_ms.to_numpy() for r in runs], axis=0)
    first = table.iloc[0].to_dict()
    plan = planning.DStarLite(planning.Grid(costs[snap]), track[snap], goal).plan()
    return DriveResult(table=table, first_plan=first, known=snap_seen, cost=costs[-1],
                       track=np.array(track), snapshot_step=snap, snapshot_cost=costs[snap],
                       snapshot_path=plan.path, goal=goal, m_per_cell=m, warnings=n_warn)


def _replay(costs: list[np.ndarray], track: list[tuple[int, int]], goal: tuple[int, int]) -> pd.DataFrame:
    """Plan along the drive once: D* Lite repairs beside A* from scratch, timed.

    The garbage collector is paused during the replay (as ``timeit`` pauses it), so a
    collection of unrelated objects is not billed to whichever planner triggered it.
    """
    import gc

    enabled = gc.isenabled()
    try:
        gc.disable()
        return _replay_steps(costs, track, goal)
    finally:
        if enabled:
            gc.enable()


def _replay_steps(costs, track, goal) -> pd.DataFrame:
    planner = None
    prev = None
    out = []
    for k, (cost, robot) in enumerate(zip(costs, track)):
        if planner is None:
            t0 = time.perf_counter()
            planner = planning.DStarLite(planning.Grid(cost), robot, goal)
            res = planner.plan()
            ms = (time.perf_counter() - t0) * 1e3
            changed = cost.size
        else:
            diff = np.argwhere(cost != prev)
            t0 = time.perf_counter()
            planner.update_cells(diff, cost[diff[:, 0], diff[:, 1]])
            planner.move_start(robot)
            res = planner.plan()
            ms = (time.perf_counter() - t0) * 1e3
            changed = len(diff)
        t0 = time.perf_counter()
        ref = planning.astar(planning.Grid(cost), robot, goal)
        ams = (time.perf_counter() - t0) * 1e3
        prev = cost
        out.append({"step": k, "changed": changed, "dstar_ms": ms, "astar_ms": ams,
                    "dstar_expanded": res.expanded, "astar_expanded": ref.expanded,
                    "dstar_cost": res.cost, "astar_cost": ref.cost,
                    "equal_cost": bool((np.isinf(res.cost) and np.isinf(ref.cost))
                                       or np.isclose(res.cost, ref.cost, rtol=1e-9, atol=1e-9)),
                    "reached": res.reached})
    return pd.DataFrame(out)


def drive_figure(result: DriveResult):
    """Left: planning time per step, D* Lite repair against A* from scratch. Right: the
    planning grid half-way through the drive (white = seen path, black = seen non-path,
    grey = unseen and assumed free), the robot's track so far and its plan from there."""
    t = result.table
    fig, (ax0, ax1) = plt.subplots(1, 2, figsize=(12, 4), gridspec_kw={"width_ratios": [1, 1.3]})
    rep = t[t.step > 0]
    ax0.semilogy(rep.step, rep.astar_ms, "o-", ms=3, label="A* from scratch")
    ax0.semilogy(rep.step, rep.dstar_ms, "o-", ms=3, label="D* Lite repair")
    ax0.set_xlabel("step")
    ax0.set_ylabel("planning time per step (ms)")
    ax0.grid(True, which="both", alpha=0.3)
    ax0.legend()
    cost = result.snapshot_cost
    img = np.full(cost.shape, 0.55)
    img[np.isinf(cost)] = 0.0
    k = result.snapshot_step
    plots.show_image(ax1, img, f"planning grid at step {k}, {result.m_per_cell:g} m per cell", vmin=0, vmax=1,
                     fontsize=None, interpolation="nearest")
    seen_free = np.isfinite(cost) & result.known
    ax1.imshow(np.ma.masked_where(~seen_free, np.ones(cost.shape)), cmap="gray", vmin=0, vmax=1,
               interpolation="nearest")
    # Cells are (row, col): drawn as (x, y) = (col, row) over the image.
    paths = [("robot track", result.track[: k + 1, ::-1], {"color": "g", "lw": 2})]
    if result.snapshot_path is not None and len(result.snapshot_path):
        paths.append((f"D* Lite plan at step {k}", result.snapshot_path[:, ::-1], {"color": "r", "lw": 1.5}))
    plots.trajectories(ax1, None, paths)
    ax1.plot(result.goal[1], result.goal[0], "bo", label="goal")
    ax1.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    return fig


def key_figures(fig20: pd.DataFrame, drive_result: DriveResult, truth_goals: pd.DataFrame | None = None) -> dict:
    """The notebook's key figures (``truth_goals`` from :func:`truth_goal_table`)."""
    t = drive_result.table
    rep = t[t.step > 0]
    dmed = float(rep.dstar_ms.median())
    amed = float(rep.astar_ms.median())
    dl = fig20[fig20.algorithm == "dstar-lite"]
    field = fig20[fig20.algorithm == "field"]
    linear = fig20[fig20.algorithm == "field-linear"]
    both = fig20.pivot_table(index="scene", columns=["map", "algorithm"], values="cost", aggfunc="first")
    agree = []
    for mp in ("binary", "density"):
        if (mp, "dstar-lite") in both and (mp, "astar") in both:
            a, b = both[(mp, "dstar-lite")], both[(mp, "astar")]
            agree.extend(((a.isna() & b.isna()) | np.isclose(a, b, rtol=1e-9)).tolist())
    dens = dl[dl["map"] == "density"]
    reach = dl.pivot_table(index="scene", columns="map", values="reached", aggfunc="first")
    extra = {}
    if {"binary", "density"} <= set(reach.columns):
        b, d = reach["binary"].astype(bool), reach["density"].astype(bool)
        extra["fig20_density_only_reached"] = figure(int((d & ~b).sum()), "frames",
                                                     note="frames whose density plan reaches the goal and binary plan does not")
        extra["fig20_binary_only_reached"] = figure(int((b & ~d).sum()), "frames",
                                                    note="frames whose binary plan reaches the goal and density plan does not")
    extra["field_runs"] = figure(int(len(field)), "runs", note="potential-field runs (no fallback) per tilt")
    if len(rep) >= 2:
        from visnav.metrics.stats import paired_bootstrap_interval

        md, lo, hi = paired_bootstrap_interval(rep.dstar_ms.to_numpy(), rep.astar_ms.to_numpy(), seed=0)
        extra.update({
            "replan_steps": figure(int(len(rep)), "steps", note="drive steps after the first"),
            "dstar_replan_ms_mean": figure(float(rep.dstar_ms.mean()), "ms", note="D* Lite repair per drive step, mean"),
            "astar_scratch_ms_mean": figure(float(rep.astar_ms.mean()), "ms", note="A* from scratch per drive step, mean"),
            "dstar_replan_ms_max": figure(float(rep.dstar_ms.max()), "ms", note="D* Lite repair, slowest step"),
            "astar_scratch_ms_max": figure(float(rep.astar_ms.max()), "ms", note="A* from scratch, slowest step"),
            "replan_minus_scratch_ms": figure(md, "ms", note=f"D* Lite minus A* per step, mean over {len(rep)} steps (paired)"),
            "replan_minus_scratch_ms_lo95": figure(lo, "ms", note="low end of the 95 % paired bootstrap interval over steps"),
            "replan_minus_scratch_ms_hi95": figure(hi, "ms", note="high end of the 95 % paired bootstrap interval over steps"),
        })
    if truth_goals is not None:
        extra.update(truth_goal_figures(truth_goals))
    return {**extra, **{
        "dstar_replan_ms_median": figure(dmed, "ms", note="D* Lite update + repair per drive step, median"),
        "astar_scratch_ms_median": figure(amed, "ms", note="A* from scratch on the same map, median"),
        "replan_speedup": figure(amed / dmed, "x", note="astar_scratch_ms_median / dstar_replan_ms_median"),
        "plans_equal_cost_fraction": figure(float(rep.equal_cost.mean()), "",
                                            note="drive steps where D* Lite's cost equals fresh A*'s"),
        "dstar_first_plan_ms": figure(float(drive_result.first_plan["dstar_ms"]), "ms",
                                      note="first D* Lite plan of the drive, grid set-up included"),
        "fig20_scenes": figure(int(fig20.scene.nunique()), "", note="frames planned for Figure 20"),
        "fig20_reached_fraction": figure(float(dl.reached.mean()), "",
                                         note="D* Lite plans (binary and density) that reach the goal"),
        "fig20_dstar_equals_astar_fraction": figure(float(np.mean(agree)) if agree else 0.0, "",
                                                    note="Figure 20 plans where D* Lite's cost equals A*'s"),
        "fig20_density_on_path_fraction": figure(
            float(dens.path_fraction.mean()) if dens.reached.any() else 0.0, "",
            note="share of the density plans' cells the detector called path"),
        "field_local_minimum_fraction": figure(float((field.reason == "local_minimum").mean()), "",
                                               note="potential-field runs stuck in a local minimum (no fallback)"),
        **({"field_linear_local_minimum_fraction": figure(
            float((linear.reason == "local_minimum").mean()), "",
            note="the same with the linear tilt (bottom raised, thesis 4.6) instead of the goal tilt")}
           if len(linear) else {}),
        "drive_mask_warnings": figure(int(drive_result.warnings), "",
                                      note="drive frames where the detector found no path"),
    }}


def fig20_summary(table: pd.DataFrame) -> pd.DataFrame:
    """Per map and planner over the Figure 20 scenes: plans, share reached, median cost,
    length, share of path pixels and time (the short form of :func:`fig20_table`)."""
    g = table.groupby(["map", "algorithm"], sort=False)
    return pd.DataFrame({"plans": g.size(), "reached_share": g["reached"].mean(),
                         "cost_median": g["cost"].median(), "length_px_median": g["length_px"].median(),
                         "path_fraction_mean": g["path_fraction"].mean(), "ms_median": g["ms"].median()})


def result_paragraph(figs: dict) -> object:
    """The result paragraph of notebook 07, from its key figures: "faster" only where the
    paired interval over drive steps excludes zero."""
    from visnav.experiments._report import paragraph
    from visnav.metrics.stats import interval_verdict

    words = {
        "agree": ("always" if figs["fig20_dstar_equals_astar_fraction"]["value"] == 1
                  and figs["plans_equal_cost_fraction"]["value"] == 1 else "not always"),
    }
    text = ("**Result.** On the detected masks of {fig20_scenes} frames, with the goal chosen reachable from the start "
            "(a demonstration, as the thesis's Figure 20: reaching it cannot fail), D* Lite's costs {agree} equal A*'s "
            "(Figure 20: {fig20_dstar_equals_astar_fraction:pct}; drive: {plans_equal_cost_fraction:pct}). "
            "The density plans keep to cells the detector called path ({fig20_density_on_path_fraction:pct} "
            "of their cells). The tilted potential field alone stops in a local minimum in "
            "{field_local_minimum_fraction:pct} of {field_runs} runs, the thesis's stated risk.{linear}")
    if "truth_goal_plans" in figs:
        text += (" To a goal taken from the true path instead (chosen without the planner's grid), the plans on the "
                 "detected masks reach it in {truth_goal_reached} of {truth_goal_plans} cases, and "
                 "{truth_goal_on_true_path_fraction:pct} of the reached plans' pixels lie on the true path.")
    if "replan_minus_scratch_ms" in figs:
        words["faster"] = interval_verdict(figs["replan_minus_scratch_ms_lo95"]["value"],
                                           figs["replan_minus_scratch_ms_hi95"]["value"],
                                           above="slower than", below="faster than")
        if words["faster"] == "not distinguishable":
            words["faster"] = "not distinguishable in speed from"
        text += (" On the replanning drive D* Lite's repair takes {dstar_replan_ms_median} ms per step at the "
                 "median against {astar_scratch_ms_median} ms for A* from scratch, but {dstar_replan_ms_mean} against "
                 "{astar_scratch_ms_mean} ms on average (slowest step {dstar_replan_ms_max} against "
                 "{astar_scratch_ms_max} ms): paired over {replan_steps} steps, the mean difference is "
                 "{replan_minus_scratch_ms:sign} ms (95 % interval {replan_minus_scratch_ms_lo95:sign} to "
                 "{replan_minus_scratch_ms_hi95:sign}), so the repair is {faster} replanning from scratch.")
    else:
        text += (" On the replanning drive D* Lite's repair takes {dstar_replan_ms_median} ms per step at the median "
                 "against {astar_scratch_ms_median} ms for A* from scratch (too few steps for an interval).")
    if "field_linear_local_minimum_fraction" in figs:
        text = text.replace("{linear}", " Tilted linearly (the bottom raised) instead of toward the goal, it "
                            "stops in {field_linear_local_minimum_fraction:pct} of runs.")
    else:
        text = text.replace("{linear}", "")
    return paragraph(text, figs, **words)


def obstacle_threshold_figures() -> dict:
    """The thresholds of the OR-map claim as key figures (they are settings)."""
    from visnav.experiments import map_obstacles

    return {"map_or_permanent_threshold": figure(map_obstacles.HOLDS_PERMANENT, "fraction",
                                                 note="share of the permanent obstacle's cells the OR map must keep"),
            "map_or_moving_threshold": figure(map_obstacles.HOLDS_MOVING, "fraction",
                                              note="share of the moving obstacle's cells the OR map may keep")}


def obstacle_prose(figs: dict) -> object:
    """The OR-map result of notebook 07 (thesis 4.5.2), rendered from the figures of
    :func:`visnav.experiments.map_obstacles.obstacle_figures` and its thresholds: the
    claim holds when the OR map keeps at least ``HOLDS_PERMANENT`` of the permanent
    obstacle's cells and at most ``HOLDS_MOVING`` of the moving one's."""
    from visnav.experiments import map_obstacles
    from visnav.experiments._report import paragraph

    figs = {**figs, **obstacle_threshold_figures()}
    p, m = (figs[f"map_or_{k}_marked_share"]["value"] for k in ("permanent", "moving"))
    cm = figs["map_cost_moving_marked_share"]["value"]
    ok_p, ok_m = p >= map_obstacles.HOLDS_PERMANENT, m <= map_obstacles.HOLDS_MOVING
    words = {
        "verdict": ("holds" if ok_p and ok_m else "does not hold" if not ok_p and not ok_m else
                    "holds only in part: the permanent obstacle is " + ("kept" if ok_p else "lost")
                    + " but the moving one is " + ("filled in" if ok_m else "left marked")),
        "cost_word": ("it too forgets the moving obstacle, as a cell seen free more often than blocked averages to path"
                      if cm <= map_obstacles.HOLDS_MOVING else
                      "it keeps part of the moving obstacle, where a cell was seen blocked as often as free"),
    }
    return paragraph(
        "**Result.** In the OR map {map_or_permanent_marked_share:pct} of the permanent obstacle's cells are still "
        "marked not-path at the end of the drive, against {map_or_moving_marked_share:pct} of the cells the moving "
        "obstacle covered while in view: with exact masks (a demonstration of the mapping, no detector), the "
        "thesis's OR-map claim {verdict} (it holds when at least {map_or_permanent_threshold:pct} stay and at most "
        "{map_or_moving_threshold:pct} of the moving one's). The cost map (the mean of the observations) keeps "
        "{map_cost_permanent_marked_share:pct} and {map_cost_moving_marked_share:pct}: {cost_word}.", figs, **words)
