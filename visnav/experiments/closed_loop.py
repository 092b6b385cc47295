"""Experiment 08: closed-loop navigation in the synthetic world (beyond the thesis).

The thesis ran each stage offline. Here a robot drives: at every step it renders its
camera frame at the true pose, detects the path, estimates its motion from the previous
frame, paints the path into a growing top-down map, replans with D* Lite on that map's
cost and moves (with motion noise) along the first part of the plan. Four pipelines
are compared on the same worlds and lighting:

``invariant``
    the thesis detector (L2 AND log-chroma around the seed statistics);
``color``
    the same detector on plain RGB (color classification, Table 1's third column);
``likelihood``
    our detector of experiment 02 (noise-aware log-chromaticity bands with a shadow
    allowance, :func:`visnav.segment.detect_path_likelihood`);
``best``
    the project's recommended detector (``visnav detect --method best``: the convolutional
    road network of :func:`visnav.segment.detect_path_cnn`);
``fused``
    two cues in one map: each frame's map observation is the mean of the ``best`` and the
    ``invariant`` masks, so ground that only one of them calls path gets a belief of 0.5,
    which costs the planner more than unseen ground (the odometry uses ``best``'s mask).
    The two detectors fail differently (the learned model takes many puddles and rocks
    for road, the thesis detector loses the road in some lights), and a place where they
    disagree is one to go around.

All use the same odometry (block matching on the ground inside the detected path,
gated against the commanded motion), mapping and planner (:mod:`visnav.navigation`: the
cost map with its doubt cost and inflation, D* Lite, the recovery), so the difference
between them is the path detection.

A run succeeds when the robot's true position comes within ``goal_tol_m`` of the goal
without leaving the path (standing off the true path, or on an obstacle, for
``off_path_limit`` consecutive steps) and within ``max_steps``. The goal is given to the
robot in its start frame, as a point a fixed arc length along the path.

Frames of reference: the robot's estimate, the map and the plan live in the *start
frame* (x forward, y left of the start pose); the renderer works in the world frame.
"""

from __future__ import annotations

import functools
import math
import time
import warnings
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from visnav import geometry, motion, se2, segment, synth
from visnav._checks import check_int
from visnav.experiments._report import figure, paragraph
from visnav.mapping import ViewMap
from visnav.metrics.paired import mcnemar_exact, paired_verdict
from visnav.metrics.stats import wilson_interval
from visnav.navigation import LoopConfig, Navigator, PlanningGrid, arc, believes_arrived, gate_odometry

__all__ = [
    "PIPELINES",
    "REPORT_PIPELINES",
    "LoopConfig",
    "LoopRun",
    "point_along",
    "shortest_on_path_m",
    "PlanningGrid",
    "CAUSES",
    "failure_cause",
    "failure_causes",
    "run_loop",
    "worlds",
    "run_many",
    "TRAIN_WORLDS",
    "HELD_OUT_WORLDS",
    "TUNE_GRID",
    "TUNE_PIPELINE",
    "tune",
    "tuned_defaults",
    "failures",
    "obstacle_mask",
    "obstacle_check",
    "OBSTACLE_VIEW_STEP_M",
    "wilson_interval",
    "summary",
    "COMPARISONS",
    "BEFORE_SETTINGS",
    "BEFORE_RECORD",
    "run_before",
    "load_before",
    "before_after_table",
    "paired",
    "paired_table",
    "sensitivity",
    "sensitivity_figures",
    "sensitivity_paragraph",
    "AIM_SUCCESS_RATE",
    "AIM_CI95_LOW",
    "held_out",
    "split_caption",
    "key_figures",
    "result_paragraph",
    "pick_runs",
    "plot_run",
]

PIPELINES = ("invariant", "color", "likelihood", "best", "fused")
#: The pipelines notebook 08 runs by default. ``fused`` is left out: with the cnn road detector
#: as ``best`` it did not beat ``best`` on worlds 0-39 (``python -m
#: visnav.experiments.closed_loop failures 0 40 best fused``), and it adds a fifth to the run's time.
REPORT_PIPELINES = ("invariant", "color", "likelihood", "best")
#: The detectors whose masks a pipeline's map averages (the first one's mask is the odometry's).
_FUSED = {"fused": ("best", "invariant")}
#: The navigator and the motion increment under their earlier names here.
_Navigator = Navigator
_arc = arc
_DETECTORS = {"invariant": segment.detect_path, "color": segment.detect_path_color,
              "best": lambda rgb, **kw: segment.detect(rgb, "best", **kw),
              "likelihood": segment.detect_path_likelihood}


@dataclass(frozen=True)
class LoopRun:
    """The outcome of one closed-loop run.

    Attributes
    ----------
    world_seed : int
    layout, pipeline : str
    success : bool
    reason : str
        ``"reached"``, ``"left_path"``, ``"believed_arrived"`` (the robot's estimate reached
        the goal but the true position did not), ``"no_plan"`` or ``"max_steps"``.
    steps : int
    driven_m, shortest_m : float
        True distance driven, and the shortest on-path distance from the start to within
        ``goal_tol_m`` of the goal.
    final_error_m : float
        True distance from the goal at the end.
    pipeline_ms : (steps,) float ndarray
        Per-step time of detection + odometry + mapping + planning (rendering excluded).
    render_ms : float
        Median time to render one frame.
    true_poses, est_poses : (steps + 1, 3) float ndarray
        In the start frame; ``est_poses[i]`` is the robot's estimate of ``true_poses[i]``
        (the last one dead-reckoned from the command when the run ended after a move).
    goal_xy : (2,) float ndarray
        In the start frame.
    strip : list of (rgb, mask) pairs
        A few frames with their detected masks, for figures.
    view_map : ViewMap
    camera_fraction : float
        Share of steps whose motion came from the camera (the rest: dead-reckoning).
    cause : str
        Why a run failed, judged after the run from the world's truth (one of
        :data:`CAUSES`; ``"none"`` for a success); see :func:`failure_cause`.
    pose_error_m : float
        Distance between the true and the estimated position at the end.
    recoveries, recovery_steps : int
        Recoveries the robot began (it stopped and turned in place to look again) and the
        steps they took (:meth:`visnav.navigation.Navigator.command`).
    heading_fixes : int
        Steps at which the map check replaced the odometry's heading
        (:meth:`visnav.navigation.Navigator.align_heading`).
    """

    world_seed: int
    layout: str
    pipeline: str
    success: bool
    reason: str
    steps: int
    driven_m: float
    shortest_m: float
    final_error_m: float
    pipeline_ms: np.ndarray = field(repr=False)
    render_ms: float = 0.0
    true_poses: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)), repr=False)
    est_poses: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)), repr=False)
    goal_xy: np.ndarray = field(default_factory=lambda: np.zeros(2), repr=False)
    strip: list = field(default_factory=list, repr=False)
    view_map: ViewMap | None = field(default=None, repr=False)
    camera_fraction: float = 0.0
    cause: str = "none"
    pose_error_m: float = 0.0
    recoveries: int = 0
    recovery_steps: int = 0
    heading_fixes: int = 0

    @property
    def distance_ratio(self) -> float:
        """Driven distance over the shortest on-path distance (1 is the best possible)."""
        return self.driven_m / self.shortest_m if self.shortest_m > 0 else float("inf")


def point_along(line: np.ndarray, s: float) -> np.ndarray:
    """The point at arc length ``s`` (metres) along a polyline (N, 2), clipped to its ends."""
    seg = np.hypot(*np.diff(line, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    s = float(np.clip(s, 0.0, cum[-1]))
    return np.array([np.interp(s, cum, line[:, 0]), np.interp(s, cum, line[:, 1])])


def shortest_on_path_m(world: synth.World, a_xy: np.ndarray, b_xy: np.ndarray, tol_m: float = 0.0) -> float:
    """Shortest distance (metres) from ``a`` to within ``tol_m`` of ``b`` (world frame),
    staying on the path raster (8-connected geometric distance, scikit-image's MCP).

    ``a`` is snapped to the nearest path cell; inf when no path cell near ``b`` is
    reachable.
    """
    from skimage.graph import MCP_Geometric

    costs = np.where(world.path, 1.0, -1.0)  # negative = impassable for MCP
    rows, cols = world.path.shape
    rr, cc = np.nonzero(world.path)
    if len(rr) == 0:
        return float("inf")
    ra = world.grid.to_cell(np.asarray(a_xy, float).reshape(1, 2))[0]
    k = int(np.argmin((rr - ra[0]) ** 2 + (cc - ra[1]) ** 2))
    cum, _ = MCP_Geometric(costs, fully_connected=True).find_costs([(int(rr[k]), int(cc[k]))])
    rb = world.grid.to_cell(np.asarray(b_xy, float).reshape(1, 2))[0]
    radius = max(tol_m / world.m_per_cell, 1.0)
    near = (rr - rb[0]) ** 2 + (cc - rb[1]) ** 2 <= radius**2
    if not near.any():
        return float("inf")
    d = float(np.min(cum[rr[near], cc[near]]))
    return d * world.m_per_cell if math.isfinite(d) else float("inf")


@functools.lru_cache(maxsize=2)
def _scene(world_seed: int, layout: str, world_size_m: float, start_m: float, goal_distance_m: float,
           goal_tol_m: float) -> tuple[synth.World, np.ndarray, np.ndarray, float]:
    """The world, start pose, goal point (world frame) and shortest on-path distance of a run.

    Cached: every pipeline driven in the same world shares one world (and its rendering
    caches, such as the ground radiance under a lighting) instead of generating it again.
    """
    world = synth.make_world(seed=world_seed, layout=layout, size_m=world_size_m)
    start_world = synth.trajectory(world, 1, start_m=start_m, wobble_m=0.0)[0]
    goal_world = point_along(world.centreline, start_m + goal_distance_m)
    return world, start_world, goal_world, shortest_on_path_m(world, start_world[:2], goal_world, goal_tol_m)


def _detect_mask(detect, rgb: np.ndarray) -> np.ndarray:
    """The detector's path mask (an empty mask, without a warning, when it finds none)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", segment.PathNotFoundWarning)
        return detect(rgb).mask


def _perceive(pipeline: str, rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """A pipeline's path mask (for the odometry) and its map observation (float32 path
    belief per pixel: the mask, or for a fused pipeline the mean of its detectors' masks)."""
    names = _FUSED.get(pipeline, (pipeline,))
    masks = [_detect_mask(_DETECTORS[n], rgb) for n in names]
    obs = masks[0].astype(np.float32)
    for m in masks[1:]:
        obs += m
    return masks[0], obs / np.float32(len(masks)) if len(masks) > 1 else obs


def _odometry_increment(prev: tuple[np.ndarray, np.ndarray], rgb: np.ndarray, mask: np.ndarray,
                        command: tuple[float, float], camera, cfg: LoopConfig) -> tuple[np.ndarray, bool]:
    """The motion since the previous frame, and whether it came from the camera: block
    matching on the ground inside the path masks, checked against the command
    (:func:`visnav.navigation.gate_odometry`)."""
    est = motion.block_motion(prev[0], rgb, camera, space=cfg.odometry_space, mask_prev=prev[1],
                              mask_curr=mask, max_turn_deg=8.0)
    return gate_odometry(est, command, cfg)


def _drive(command: tuple[float, float], cfg: LoopConfig, rng: np.random.Generator) -> np.ndarray:
    """The increment the robot really makes for ``command``: the arc with motion noise."""
    dist, turn = command
    noisy = _arc(dist * (1.0 + cfg.noise_forward * rng.standard_normal()),
                 turn + math.radians(cfg.noise_turn_deg) * rng.standard_normal())
    noisy[1] += cfg.noise_lateral_m * rng.standard_normal()
    return noisy


def _judge(world: synth.World, world_pose: np.ndarray, true_pose: np.ndarray, goal_xy: np.ndarray,
           off_path: int, cfg: LoopConfig) -> tuple[int, str | None]:
    """The count of consecutive steps off the true path (or on an obstacle), and how
    the run ends here: ``"left_path"``, ``"reached"`` (true position within
    ``goal_tol_m`` of the goal) or None (it goes on)."""
    off_path = 0 if bool(world.sample_path(world_pose[:2][None])[0]) else off_path + 1
    if off_path >= cfg.off_path_limit:
        return off_path, "left_path"
    if np.hypot(*(true_pose[:2] - goal_xy)) <= cfg.goal_tol_m:
        return off_path, "reached"
    return off_path, None


@dataclass
class _Trace:
    """What a run records as it goes: poses (true and estimated, start frame), times,
    the frames kept for a figure, and which steps used the camera's motion."""

    true_poses: list = field(default_factory=lambda: [np.zeros(3)])
    est_poses: list = field(default_factory=lambda: [np.zeros(3)])
    pipeline_ms: list = field(default_factory=list)
    render_ms: list = field(default_factory=list)
    strip: list = field(default_factory=list)
    used_camera: list = field(default_factory=list)
    driven_m: float = 0.0


def run_loop(world_seed: int, pipeline: str = "invariant", layout: str = "curved",
             config: LoopConfig | None = None, *, rng=None, keep_strip: int = 6,
             world_size_m: float = 40.0, odometry_jitter: float = 0.0, jitter_seed: int = 0) -> LoopRun:
    """Drive one robot from the start to the goal in a generated world.

    Each step: render the frame at the true pose, detect the path, estimate the motion
    since the previous frame (:func:`_odometry_increment`, then
    :meth:`visnav.navigation.Navigator.align_heading`), map and replan
    (:class:`visnav.navigation.Navigator`), stop if the robot believes it has arrived,
    else command a move toward the plan (or a turn in place while it recovers) and
    make it with noise (:func:`_drive`); the run ends when the true position reaches
    the goal, leaves the path, or the steps run out.

    Parameters
    ----------
    world_seed : int
        Seed of :func:`visnav.synth.make_world`.
    pipeline : {"invariant", "color", "likelihood", "best", "fused"}
    layout : str
        One of :data:`visnav.synth.LAYOUTS`.
    config : LoopConfig, optional
    rng : {numpy.random.Generator, int, None}
        Motion and sensor noise.
    keep_strip : int
        Frames kept (evenly spaced) for a figure.
    odometry_jitter : float
        Standard deviation of a perturbation added to every odometry increment (metres
        for x and y, radians for the heading), drawn from its own generator seeded by
        ``jitter_seed``, so the motion and sensor noise stay the same: a probe of how
        much a run's outcome hangs on the last bits of a result (0: none).
    jitter_seed : int

    Returns
    -------
    LoopRun
    """
    if pipeline not in PIPELINES:
        raise ValueError(f"pipeline must be one of {PIPELINES}, got {pipeline!r}")
    cfg = config or LoopConfig()
    rng = np.random.default_rng(rng)
    world, start_world, goal_world, shortest = _scene(int(world_seed), layout, float(world_size_m),
                                                      cfg.start_m, cfg.goal_distance_m, cfg.goal_tol_m)
    camera = geometry.default_camera()
    lighting = synth.Lighting.at(cfg.time_of_day, cfg.weather)
    sensor = synth.Sensor.broadband()
    goal_xy = se2.transform_points(se2.inverse(start_world), goal_world)
    nav = Navigator(camera, goal_xy, cfg)
    max_steps = int(math.ceil(cfg.max_steps_factor * cfg.goal_distance_m / cfg.step_m))
    strip_at = set(np.linspace(0, max_steps - 1, keep_strip).astype(int).tolist()) if keep_strip else set()

    jitter = np.random.default_rng([int(jitter_seed), 9]) if odometry_jitter > 0 else None
    trace = _Trace()
    true_pose, est_pose = np.zeros(3), np.zeros(3)
    prev, command, off_path, reason = None, (0.0, 0.0), 0, "max_steps"
    for step in range(max_steps):
        t0 = time.perf_counter()
        rgb = synth.render_frame(world, se2.compose(start_world, true_pose), camera, lighting, sensor,
                                 rng=rng, keep_linear=False).rgb
        t1 = time.perf_counter()
        mask, observation = _perceive(pipeline, rgb)
        if prev is not None:
            inc, used = _odometry_increment(prev, rgb, mask, command, camera, cfg)
            if jitter is not None:
                inc = inc + odometry_jitter * jitter.standard_normal(3)
            est_pose = nav.align_heading(observation, se2.compose(est_pose, inc))
            trace.used_camera.append(used)
            trace.est_poses.append(est_pose.copy())
        plan = nav.replan(observation, est_pose)
        trace.render_ms.append((t1 - t0) * 1e3)
        trace.pipeline_ms.append((time.perf_counter() - t1) * 1e3)
        if step in strip_at:
            trace.strip.append((rgb, mask))
        if not plan.reached:
            reason = "no_plan"
            break
        if believes_arrived(plan, est_pose, goal_xy, cfg):
            reason = "believed_arrived"
            break
        command = nav.command(plan, est_pose)
        step_inc = _drive(command, cfg, rng)
        true_pose = se2.compose(true_pose, step_inc)
        trace.driven_m += float(np.hypot(step_inc[0], step_inc[1]))
        trace.true_poses.append(true_pose.copy())
        prev = (rgb, mask)
        off_path, ended = _judge(world, se2.compose(start_world, true_pose), true_pose, goal_xy, off_path, cfg)
        if ended:
            reason = ended
            break
    if len(trace.est_poses) < len(trace.true_poses):
        # The last move was never seen by the camera: its estimate is the command.
        trace.est_poses.append(se2.compose(est_pose, _arc(*command)))
    return _finish(trace, world_seed, layout, pipeline, reason, true_pose, goal_xy, shortest, nav, cfg, world,
                   start_world, off_path)


#: Why a run failed (:func:`failure_cause`), judged after the run from the world's truth.
CAUSES = {
    "none": "the run succeeded",
    "obstacle taken as path": "it left the path on a rock or puddle that its map called path",
    "verge taken as path": "it left the path onto verge that its map called path",
    "drove off mapped non-path": "it left the path where its map said non-path (planning, control or pose error)",
    "believed arrived": "its estimate reached the goal, its true position did not",
    "no plan or out of steps": "no plan to the goal, or the steps ran out",
}


def failure_cause(reason: str, world: synth.World, world_xy: np.ndarray, map_belief: float,
                  map_seen: bool) -> str:
    """Why a run ended as it did (one of :data:`CAUSES`).

    For a run that left the path, ``world_xy`` (world frame) is where its true position first
    went off the path, and ``map_belief`` / ``map_seen`` are its own map's path belief at
    the position it believed it had there. This uses the world's truth and is for reporting
    only: the robot never sees it.
    """
    if reason == "reached":
        return "none"
    if reason == "believed_arrived":
        return "believed arrived"
    if reason != "left_path":
        return "no plan or out of steps"
    if not (map_seen and map_belief >= 0.5):
        return "drove off mapped non-path"
    rc = np.floor(world.grid.to_cell(np.asarray(world_xy, float).reshape(1, 2))[0] + 0.5).astype(int)
    inside = 0 <= rc[0] < world.grid.shape[0] and 0 <= rc[1] < world.grid.shape[1]
    return ("obstacle taken as path" if inside and world.obstacle[rc[0], rc[1]] else "verge taken as path")


def _finish(trace: _Trace, world_seed: int, layout: str, pipeline: str, reason: str, true_pose: np.ndarray,
            goal_xy: np.ndarray, shortest: float, nav: Navigator, cfg: LoopConfig, world: synth.World,
            start_world: np.ndarray, off_path: int) -> LoopRun:
    """The :class:`LoopRun` of a finished drive (a believed arrival within the goal radius
    counts as reached), with the cause of a failure."""
    final_err = float(np.hypot(*(true_pose[:2] - goal_xy)))
    if reason == "believed_arrived" and final_err <= cfg.goal_tol_m:
        reason = "reached"
    true_poses, est_poses = np.asarray(trace.true_poses), np.asarray(trace.est_poses)
    first_off = len(true_poses) - max(off_path, 1)  # the first of the steps off the path
    belief, seen = nav.view_map.sample(est_poses[first_off, :2][None])
    cause = failure_cause(reason, world, se2.compose(start_world, true_poses[first_off])[:2], float(belief[0]),
                          bool(seen[0]))
    return LoopRun(world_seed, layout, pipeline, reason == "reached", reason, len(trace.true_poses) - 1,
                   trace.driven_m, shortest, final_err, np.asarray(trace.pipeline_ms),
                   float(np.median(trace.render_ms)), true_poses, est_poses,
                   goal_xy, trace.strip, nav.view_map,
                   float(np.mean(trace.used_camera)) if trace.used_camera else 0.0, cause,
                   float(np.hypot(*(true_poses[-1, :2] - est_poses[-1, :2]))), nav.recoveries,
                   nav.recovery_steps, nav.heading_fixes)


def worlds(n: int, seed: int = 0) -> list[dict]:
    """``n`` world settings cycling through layouts and times of day, seeds from ``seed``."""
    n = check_int(n, "n_worlds", minimum=1)
    layouts = ("curved", "straight", "winding", "fork")
    hours = (9.0, 10.5, 12.0, 14.0, 16.0)
    return [{"world_seed": seed + i, "layout": layouts[i % len(layouts)], "time_of_day": hours[i % len(hours)]}
            for i in range(n)]


def _run_row(w: dict, pipe: str, base: LoopConfig, keep: bool, odometry_jitter: float = 0.0,
             jitter_seed: int = 0) -> tuple[dict, LoopRun | None]:
    """One run of :func:`run_many`: its table row, and the run itself when ``keep``."""
    from dataclasses import replace

    cfg = replace(base, time_of_day=w["time_of_day"])
    run = run_loop(w["world_seed"], pipe, w["layout"], cfg, rng=[w["world_seed"], 1], keep_strip=6 if keep else 0,
                   odometry_jitter=odometry_jitter, jitter_seed=jitter_seed)
    row = {"world": w["world_seed"], "layout": w["layout"], "time_of_day": w["time_of_day"],
           "pipeline": pipe, "success": run.success, "reason": run.reason, "steps": run.steps,
           "driven_m": run.driven_m, "shortest_m": run.shortest_m,
           "distance_ratio": run.distance_ratio, "final_error_m": run.final_error_m,
           "ms_per_step": float(np.median(run.pipeline_ms)) if len(run.pipeline_ms) else np.nan,
           "render_ms": run.render_ms, "camera_fraction": run.camera_fraction,
           "cause": run.cause, "pose_error_m": run.pose_error_m, "recoveries": run.recoveries,
           "recovery_steps": run.recovery_steps, "heading_fixes": run.heading_fixes}
    return row, (run if keep else None)


def _run_rows(tasks: list[tuple], jobs: int, progress=None) -> list[tuple[dict, LoopRun | None]]:
    """:func:`_run_row` of every task, in the order given, on ``jobs`` worker processes."""
    if jobs == 1 or len(tasks) <= 1:
        out = []
        for k, t in enumerate(tasks):
            out.append(_run_row(*t))
            if progress:
                progress(k + 1, len(tasks))
        return out
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    # Worlds are dealt out one task at a time, so a slow world does not hold up a block of them.
    ctx = multiprocessing.get_context("fork") if "fork" in multiprocessing.get_all_start_methods() else None
    with ProcessPoolExecutor(min(jobs, len(tasks)), mp_context=ctx) as pool:
        out = []
        for k, r in enumerate(pool.map(_run_row, *zip(*tasks), chunksize=1)):
            out.append(r)
            if progress:
                progress(k + 1, len(tasks))
    return out


def run_many(n_worlds: int = 20, seed: int = 0, config: LoopConfig | None = None,
             pipelines=PIPELINES, progress=None, *, jobs: int = 1, keep_runs=None,
             odometry_jitter: float = 0.0, jitter_seed: int = 0) -> tuple[pd.DataFrame, list[LoopRun]]:
    """Run every pipeline on ``n_worlds`` worlds; one table row per run.

    Parameters
    ----------
    n_worlds, seed : int
        The worlds of :func:`worlds`.
    config : LoopConfig, optional
    pipelines : sequence of str
    progress : callable (done, total), optional
    jobs : int
        Worker processes the runs are spread over (each run is seeded by its world, so the
        table does not depend on it).
    keep_runs : sequence of int, optional
        Worlds whose :class:`LoopRun` objects (with view maps and frames, for figures) are
        returned; default all when ``jobs`` is 1, none otherwise.
    odometry_jitter, jitter_seed : float, int
        See :func:`run_loop`.

    Returns
    -------
    table : pandas.DataFrame
        One row per run (world-major, pipelines in the order given).
    runs : list of LoopRun
        The kept runs, in the table's order.
    """
    base = config or LoopConfig()
    jobs = check_int(jobs, "jobs", minimum=1)
    settings = worlds(n_worlds, seed)
    keep = ({w["world_seed"] for w in settings} if jobs == 1 else set()) if keep_runs is None else set(keep_runs)
    tasks = [(w, pipe, base, w["world_seed"] in keep, float(odometry_jitter), int(jitter_seed))
             for w in settings for pipe in pipelines]
    per_world = max(len(pipelines), 1)
    prog = (lambda k, n: progress(k // per_world, len(settings))
            if k % per_world == 0 else None) if progress else None
    out = _run_rows(tasks, jobs, prog)
    return pd.DataFrame([r for r, _ in out]), [run for _, run in out if run is not None]


#: The worlds the loop's settings are chosen on: ``(first seed, count)``.
TRAIN_WORLDS = (0, 20)
#: The worlds notebook 08 scores (no setting is chosen on them).
HELD_OUT_WORLDS = (100, 100)
#: The loop settings :func:`tune` chooses, and the values it tries (every combination).
#: The defaults of :class:`LoopConfig` are the choice ``python -m
#: visnav.experiments.closed_loop tune`` prints (docs/closed_loop_tune.txt holds its output).
TUNE_GRID = {
    "doubt_k": (0.0, 1.0),
    "inflation_m": (0.0, 0.5),
}
#: The pipeline whose success :func:`tune` maximises (the project's recommended detector).
TUNE_PIPELINE = "best"


def _grid_points(grid: dict) -> list[dict]:
    """Every combination of a grid's values, in the grid's order (the first name varies slowest)."""
    import itertools

    names = list(grid)
    return [dict(zip(names, vals)) for vals in itertools.product(*(grid[k] for k in names))]


def _check_training(seed: int, n_worlds: int, what: str = "tune") -> None:
    lo, n = HELD_OUT_WORLDS
    if seed < lo + n and lo < seed + n_worlds:
        raise ValueError(f"{what} must not see the held-out worlds {lo}-{lo + n - 1}; "
                         f"got worlds {seed}-{seed + n_worlds - 1}")


def _tune_point(point: dict, seed: int, n_worlds: int, base: LoopConfig, pipeline: str, jobs: int = 1) -> dict:
    """One grid point of :func:`tune`: its successes and median distance ratio."""
    from dataclasses import replace

    table, _ = run_many(n_worlds, seed, replace(base, **point), pipelines=(pipeline,), jobs=jobs, keep_runs=())
    s = summary(table).iloc[0]
    return {**point, "successes": int(s["successes"]), "runs": int(s["runs"]),
            "success_rate": float(s["success_rate"]),
            "distance_ratio_median": float(s["distance_ratio_median"]), "failures": s["failures"]}


def tune(grid: dict | None = None, seed: int = TRAIN_WORLDS[0], n_worlds: int = TRAIN_WORLDS[1],
         config: LoopConfig | None = None, pipeline: str = TUNE_PIPELINE, jobs: int = 1,
         progress=None) -> tuple[pd.DataFrame, dict]:
    """Run the loop at every point of ``grid`` on the training worlds; returns one row per
    point and the choice.

    The choice is the point with the most successful runs of ``pipeline``; ties go to
    the lower median distance ratio, then to the earlier point of the grid.

    Parameters
    ----------
    grid : dict of name -> sequence, optional
        :class:`LoopConfig` fields and the values to try (default :data:`TUNE_GRID`).
    seed, n_worlds : int
        The worlds (default :data:`TRAIN_WORLDS`); they may not overlap
        :data:`HELD_OUT_WORLDS`.
    config : LoopConfig, optional
        The other settings (default: :class:`LoopConfig`'s).
    pipeline : str
        One of :data:`PIPELINES`.
    jobs : int
        Worker processes each point's worlds are spread over; the result does not depend on it.

    Returns
    -------
    table : pandas.DataFrame
        Per point: its values, ``successes``, ``runs``, ``success_rate``,
        ``distance_ratio_median`` and ``failures``.
    choice : dict
        The chosen point.
    """
    from dataclasses import fields

    grid = TUNE_GRID if grid is None else grid
    names = {f.name for f in fields(LoopConfig)}
    bad = [k for k in grid if k not in names]
    if bad or not grid:
        raise ValueError(f"grid must name LoopConfig fields, got {sorted(grid) if not bad else bad}")
    if any(len(v) == 0 for v in grid.values()):
        raise ValueError(f"every grid entry needs at least one value, got {grid!r}")
    if pipeline not in PIPELINES:
        raise ValueError(f"pipeline must be one of {PIPELINES}, got {pipeline!r}")
    _check_training(int(seed), check_int(n_worlds, "n_worlds", minimum=1))
    jobs = check_int(jobs, "jobs", minimum=1)
    base = config or LoopConfig()
    points = _grid_points(grid)
    rows = []
    for i, point in enumerate(points):  # each point's worlds are spread over the workers
        rows.append(_tune_point(point, seed, n_worlds, base, pipeline, jobs))
        if progress:
            progress(i + 1, len(points))
    out = pd.DataFrame(rows)
    ratio = out["distance_ratio_median"].fillna(np.inf)
    order = sorted(range(len(out)), key=lambda i: (-out["successes"][i], ratio[i], i))
    return out, dict(points[order[0]])


def tuned_defaults(grid: dict | None = None) -> dict:
    """The defaults of :class:`LoopConfig` for the names of ``grid`` (default :data:`TUNE_GRID`)."""
    d = LoopConfig()
    return {k: getattr(d, k) for k in (TUNE_GRID if grid is None else grid)}


def failures(first_world: int, n_worlds: int, pipelines=PIPELINES, config: LoopConfig | None = None,
             jobs: int = 1) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Success and failure causes of ``pipelines`` on worlds that are not held out.

    Returns :func:`summary`'s table and :func:`failure_causes`' table of
    :func:`run_many` on worlds ``first_world .. first_world + n_worlds - 1``, which may not
    overlap :data:`HELD_OUT_WORLDS` (no world a result is reported on is looked into).
    """
    _check_training(int(first_world), check_int(n_worlds, "n_worlds", minimum=1), "failures")
    bad = [p for p in pipelines if p not in PIPELINES]
    if bad or not len(pipelines):
        raise ValueError(f"pipelines must be some of {PIPELINES}, got {list(pipelines)}")
    table, _ = run_many(n_worlds, int(first_world), config, pipelines=tuple(pipelines), jobs=jobs, keep_runs=())
    return summary(table), failure_causes(table)


def obstacle_mask(world: synth.World, world_pose: np.ndarray, camera) -> np.ndarray:
    """(H, W) bool: the pixels of ``camera`` at ``world_pose`` that see a rock or puddle
    (the nearest world cell, as the renderer samples the path truth)."""
    from visnav.synth.render import camera_rays, world_cells

    rays = camera_rays(camera)
    r, c = world_cells(rays, np.asarray(world_pose, float), world)
    ri, ci = np.floor(r + 0.5).astype(np.int64), np.floor(c + 0.5).astype(np.int64)
    rows, cols = world.grid.shape
    inside = rays["ground"] & (ri >= 0) & (ri < rows) & (ci >= 0) & (ci < cols)
    out = np.zeros(camera.shape, bool)
    out[inside] = world.obstacle[ri[inside], ci[inside]]
    return out


#: Spacing, metres, of the views :func:`obstacle_check` takes along each run's route.
OBSTACLE_VIEW_STEP_M = 0.5


def obstacle_check(first_world: int, n_worlds: int, pipelines=("best",), config: LoopConfig | None = None,
                   step_m: float = OBSTACLE_VIEW_STEP_M) -> pd.DataFrame:
    """How often a detector calls a rock or puddle road, where the loop would see it.

    For each world of :func:`worlds` (not held out), the loop's camera and light look
    along the route of its run (the path's centre line from ``start_m`` to the goal,
    every ``step_m``); every pipeline's map observation of each view is scored against
    the truth. A cheap stand-in for :func:`failures` (every failure of the recommended
    detector on worlds 0-39 was an obstacle it marked as road).

    Returns
    -------
    DataFrame, one row per pipeline
        ``views``; ``views_with_obstacle`` (at least 20 obstacle pixels in view);
        ``obstacle_as_road`` (share of the obstacle pixels in view the observation calls
        path, pooled); ``obstacle_as_road_near`` (the same within the lower half of the
        image, ground nearer than about 2 m); ``path_iou`` (mean IoU with the path truth over all views).
    """
    _check_training(int(first_world), check_int(n_worlds, "n_worlds", minimum=1), "obstacle_check")
    bad = [p for p in pipelines if p not in PIPELINES]
    if bad or not len(pipelines):
        raise ValueError(f"pipelines must be some of {PIPELINES}, got {list(pipelines)}")
    from dataclasses import replace

    from visnav.metrics import mask_scores

    base = config or LoopConfig()
    camera = geometry.default_camera()
    sensor = synth.Sensor.broadband()
    near = np.zeros(camera.shape, bool)
    near[camera.shape[0] // 2:] = True
    acc = {p: {"views": 0, "with": 0, "hit": 0, "obst": 0, "hit_near": 0, "obst_near": 0, "iou": []}
           for p in pipelines}
    for w in worlds(n_worlds, first_world):
        cfg = replace(base, time_of_day=w["time_of_day"])
        world = _scene(w["world_seed"], w["layout"], 40.0, cfg.start_m, cfg.goal_distance_m, cfg.goal_tol_m)[0]
        n_views = int(cfg.goal_distance_m / step_m) + 1
        poses = synth.trajectory(world, n_views, step_m=step_m, start_m=cfg.start_m, wobble_m=0.0)
        lighting = synth.Lighting.at(cfg.time_of_day, cfg.weather)
        rng = np.random.default_rng([w["world_seed"], 3])
        for pose in poses:
            f = synth.render_frame(world, pose, camera, lighting, sensor, rng=rng, keep_linear=False)
            obst = obstacle_mask(world, pose, camera)
            for p in pipelines:
                road = _perceive(p, f.rgb)[1] >= 0.5
                a = acc[p]
                a["views"] += 1
                a["with"] += int(obst.sum() >= 20)
                a["obst"] += int(obst.sum())
                a["hit"] += int((obst & road).sum())
                a["obst_near"] += int((obst & near).sum())
                a["hit_near"] += int((obst & near & road).sum())
                a["iou"].append(mask_scores(road, f.path_mask)["iou"])
    return pd.DataFrame([{"pipeline": p, "views": a["views"], "views_with_obstacle": a["with"],
                          "obstacle_pixels": a["obst"],
                          "obstacle_as_road": a["hit"] / max(a["obst"], 1),
                          "obstacle_as_road_near": a["hit_near"] / max(a["obst_near"], 1),
                          "path_iou": float(np.mean(a["iou"]))} for p, a in acc.items()])


_USAGE = ("usage: python -m visnav.experiments.closed_loop tune [--jobs N]\n"
          "       python -m visnav.experiments.closed_loop before FIRST_WORLD N_WORLDS [PIPELINE ...] [--jobs N]\n"
          "       python -m visnav.experiments.closed_loop failures FIRST_WORLD N_WORLDS [PIPELINE ...]\n"
          "       python -m visnav.experiments.closed_loop obstacles FIRST_WORLD N_WORLDS [PIPELINE ...]")


def _main(argv: list[str] | None = None) -> int:
    """``python -m visnav.experiments.closed_loop tune``: re-derive the loop's settings;
    ``... failures FIRST N [PIPELINE ...]``: why runs fail on worlds that are not held out."""
    import sys

    args = list(sys.argv[1:] if argv is None else argv)
    jobs = 1
    if len(args) >= 2 and args[-2] == "--jobs":
        if not (args[-1].isdigit() and int(args[-1]) >= 1):
            print(_USAGE, file=sys.stderr)
            return 1
        jobs, args = int(args[-1]), args[:-2]
    if args[:1] == ["before"]:
        ok = len(args) >= 3 and args[1].isdigit() and args[2].isdigit() and int(args[2]) >= 1
        if not ok or any(p not in PIPELINES for p in args[3:]):
            print(f"{_USAGE}\n(PIPELINE is one of {', '.join(PIPELINES)})", file=sys.stderr)
            return 1
        from visnav._io import write_text

        first, n = int(args[1]), int(args[2])
        table = run_before(first, n, tuple(args[3:]) or REPORT_PIPELINES, jobs=jobs)
        write_text(_repo_file(BEFORE_RECORD), table.to_csv(index=False))
        print(f"{split_caption(first, n)}, the loop before ({BEFORE_SETTINGS}) -> {BEFORE_RECORD}:")
        print(summary(table)[["pipeline", "runs", "successes", "success_rate", "success_ci95_low",
                              "success_ci95_high", "failures"]].to_string(index=False))
        print(failure_causes(table).to_string())
        return 0
    if args[:1] in (["failures"], ["obstacles"]):
        ok = len(args) >= 3 and args[1].isdigit() and args[2].isdigit() and int(args[2]) >= 1
        if not ok or any(p not in PIPELINES for p in args[3:]):
            print(f"{_USAGE}\n(PIPELINE is one of {', '.join(PIPELINES)})", file=sys.stderr)
            return 1
        first, n = int(args[1]), int(args[2])
        if args[0] == "obstacles":
            try:
                table = obstacle_check(first, n, tuple(args[3:]) or ("best",))
            except ValueError as exc:
                print(f"error: {exc}", file=sys.stderr)
                return 1
            print(f"worlds {first}-{first + n - 1} (not held out), views every {OBSTACLE_VIEW_STEP_M} m along each route:")
            print(table.to_string(index=False))
            return 0
        try:
            stats, causes = failures(first, n, tuple(args[3:]) or PIPELINES, jobs=jobs)
        except ValueError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        print(f"worlds {first}-{first + n - 1} (not held out):")
        print(stats[["pipeline", "runs", "successes", "success_rate", "success_ci95_low", "success_ci95_high",
                     "failures"]].to_string(index=False))
        print("failed runs by cause:")
        print(causes.to_string())
        return 0
    if args != ["tune"]:
        print(_USAGE, file=sys.stderr)
        return 1
    lo, n = TRAIN_WORLDS
    table, choice = tune(jobs=jobs, progress=lambda k, m: print(f"point {k} of {m}", file=sys.stderr, flush=True))
    print(f"training worlds {lo}-{lo + n - 1}, pipeline {TUNE_PIPELINE}, {len(table)} points:")
    print(table.to_string(index=False))
    print(f"choice: {choice}")
    defaults = tuned_defaults()
    print(f"LoopConfig defaults: {defaults} ({'the same' if defaults == choice else 'DIFFERENT'})")
    return 0


def summary(table: pd.DataFrame) -> pd.DataFrame:
    """Success rate (with its 95% Wilson interval), distance ratio (successful runs) and
    time per step, per pipeline."""
    out = []
    for pipe, t in table.groupby("pipeline", sort=False):
        ok = t[t["success"]]
        k = int(t["success"].sum())
        lo, hi = wilson_interval(k, len(t))
        out.append({"pipeline": pipe, "runs": len(t), "successes": k, "success_rate": float(t["success"].mean()),
                    "success_ci95_low": lo, "success_ci95_high": hi,
                    "distance_ratio_median": float(ok["distance_ratio"].median()) if len(ok) else np.nan,
                    "final_error_m_median": float(t["final_error_m"].median()),
                    "ms_per_step_median": float(t["ms_per_step"].median()),
                    "render_ms_median": float(t["render_ms"].median()),
                    "failures": ", ".join(f"{k}: {v}" for k, v in t.loc[~t["success"], "reason"]
                                          .value_counts().items()) or "none"})
    return pd.DataFrame(out)


def failure_causes(table: pd.DataFrame) -> pd.DataFrame:
    """Failed runs per pipeline (rows) and cause (columns: every cause of :data:`CAUSES` but ``"none"``)."""
    failed = table[~table["success"].astype(bool)]
    pipes = list(dict.fromkeys(table["pipeline"]))
    causes = [c for c in CAUSES if c != "none"]
    counts = failed.groupby(["pipeline", "cause"]).size()
    return pd.DataFrame([[int(counts.get((p, c), 0)) for c in causes] for p in pipes], index=pd.Index(pipes, name="pipeline"),
                        columns=causes)


#: The success rate the loop aims for with the recommended detector on held-out worlds.
AIM_SUCCESS_RATE = 0.95
#: ... with the low end of its 95 % Wilson interval above this (on at least 100 worlds).
AIM_CI95_LOW = 0.90


def held_out(first_world: int, n_worlds: int) -> bool:
    """Whether worlds ``first_world .. first_world + n_worlds - 1`` miss the training worlds."""
    lo, n = TRAIN_WORLDS
    return first_world >= lo + n or first_world + n_worlds <= lo


def split_caption(first_world: int, n_worlds: int) -> str:
    """Which worlds a table covers, and whether they are held out or training worlds."""
    lo, n = TRAIN_WORLDS
    last = first_world + n_worlds - 1
    what = "held out" if held_out(first_world, n_worlds) else "NOT held out: they overlap"
    return (f"worlds {first_world}-{last} ({what}; the loop's settings were chosen on the training "
            f"worlds {lo}-{lo + n - 1} by python -m visnav.experiments.closed_loop tune)")


def key_figures(table: pd.DataFrame) -> dict:
    """The notebook's key figures: which worlds, and per pipeline the success rate with its
    95 % Wilson interval, distance ratio and time per step."""
    s = summary(table).set_index("pipeline")
    lo, n = TRAIN_WORLDS
    figs = {"n_worlds": figure(int(table["world"].nunique()), "worlds"),
            "first_world": figure(int(table["world"].min()), "seed", note="first world scored"),
            "last_world": figure(int(table["world"].max()), "seed", note="last world scored"),
            "first_train_world": figure(lo, "seed", note="first world the loop's settings were chosen on"),
            "last_train_world": figure(lo + n - 1, "seed", note="last world the loop's settings were chosen on"),
            "aim_success_rate": figure(AIM_SUCCESS_RATE, "fraction",
                                       note=f"aim for the {TUNE_PIPELINE} pipeline on held-out worlds"),
            "aim_ci95_low": figure(AIM_CI95_LOW, "fraction",
                                   note=f"the low end of {TUNE_PIPELINE}'s 95% interval should be above this")}
    for pipe in s.index:
        figs[f"success_rate_{pipe}"] = figure(float(s.loc[pipe, "success_rate"]), "fraction",
                                              note="goal reached without leaving the path")
        figs[f"successes_{pipe}"] = figure(int(s.loc[pipe, "successes"]), "runs",
                                           note=f"successful runs of {int(s.loc[pipe, 'runs'])}")
        for end in ("low", "high"):
            figs[f"success_ci95_{end}_{pipe}"] = figure(
                float(s.loc[pipe, f"success_ci95_{end}"]), "fraction",
                note=f"{end} end of the 95% Wilson interval of the success rate")
        ratio = s.loc[pipe, "distance_ratio_median"]
        if ratio == ratio:
            figs[f"distance_ratio_{pipe}"] = figure(float(ratio), "x shortest",
                                                    note="median over successful runs")
        figs[f"ms_per_step_{pipe}"] = figure(float(s.loc[pipe, "ms_per_step_median"]), "ms",
                                             note="detect + odometry + map + D* Lite replan; rendering excluded")
        for col, what in (("recoveries", "recoveries begun (stop, turn in place, replan), all runs"),
                          ("heading_fixes", "steps whose heading the map check replaced, all runs")):
            if col in table:
                figs[f"{col}_{pipe}"] = figure(int(table.loc[table["pipeline"] == pipe, col].sum()), "count",
                                               note=what)
    for a, b in COMPARISONS:
        if a in s.index and b in s.index:
            r = paired(table, a, b)
            key = f"{a}_vs_{b}"
            figs[f"paired_n_{key}"] = figure(r.n, "worlds", note=f"worlds both {a} and {b} ran")
            figs[f"paired_only_{a}_{key}"] = figure(r.a_only, "worlds", note=f"worlds only {a} succeeded on")
            figs[f"paired_only_{b}_{key}"] = figure(r.b_only, "worlds", note=f"worlds only {b} succeeded on")
            figs[f"paired_p_{key}"] = figure(r.p_value, "p", note="McNemar exact test, two-sided")
    if TUNE_PIPELINE in s.index and "cause" in table:
        causes = failure_causes(table).loc[TUNE_PIPELINE]
        figs[f"failures_{TUNE_PIPELINE}"] = figure(int(causes.sum()), "runs", note="failed runs")
        for key, name in _CAUSE_KEYS.items():
            figs[f"failures_{key}_{TUNE_PIPELINE}"] = figure(int(causes[name]), "runs", note=f"failed runs: {CAUSES[name]}")
    return figs


#: Short names of the causes of :data:`CAUSES` in the key figures.
_CAUSE_KEYS = {"obstacle_as_path": "obstacle taken as path", "verge_as_path": "verge taken as path",
               "off_mapped_non_path": "drove off mapped non-path", "believed_arrived": "believed arrived",
               "no_plan_or_steps": "no plan or out of steps"}


def result_paragraph(figs: dict) -> object:
    """The result paragraph of notebook 08: which worlds, the success rates with their 95 %
    intervals, whether the recommended pipeline meets :data:`AIM_SUCCESS_RATE`, and
    whether the ranking of the pipelines is significant."""
    pipes = [k[len("success_rate_"):] for k in figs if k.startswith("success_rate_")]
    n = int(figs["n_worlds"]["value"])
    ranked = sorted(pipes, key=lambda p: -figs[f"success_rate_{p}"]["value"])
    parts = [f"{{successes_{p}}} of {{n_worlds}} for **{p}** ({{success_ci95_low_{p}}}–{{success_ci95_high_{p}}})"
             for p in ranked]
    words = {}
    sentences = []
    for a, b in COMPARISONS:
        key = f"{a}_vs_{b}"
        if f"paired_p_{key}" not in figs:
            continue
        verdict = _paired_words(figs, a, b)
        words[f"verdict_{key}"] = verdict
        sentences.append(f"**{a}** against **{b}** on the same {{paired_n_{key}}} worlds: only {a} succeeded on "
                         f"{{paired_only_{a}_{key}}}, only {b} on {{paired_only_{b}_{key}}} (McNemar exact p = "
                         f"{{paired_p_{key}}}): {{verdict_{key}}}")
    if not sentences:
        top = ranked[0]
        words["ranking"] = f"with one pipeline ({top}) there is no pair to compare"
        sentences.append("{ranking}")
    first, count = int(figs["first_world"]["value"]), int(figs["last_world"]["value"]) - int(figs["first_world"]["value"]) + 1
    words["split"] = ("held-out" if held_out(first, count)
                      else "training (not held out, so this is no test of the settings)")
    text = ("**Result.** On the {split} worlds {first_world}–{last_world} (the loop's settings were chosen "
            "on worlds {first_train_world}–{last_train_world}), goal reached (95 % Wilson interval of the "
            "success rate): " + "; ".join(parts) + ". Paired on the same worlds: " + "; ".join(sentences) + ".")
    if f"success_rate_{TUNE_PIPELINE}" in figs:
        rate, aim = figs[f"success_rate_{TUNE_PIPELINE}"]["value"], figs["aim_success_rate"]["value"]
        low = figs[f"success_ci95_low_{TUNE_PIPELINE}"]["value"]
        words["aim"] = ("meets the aim" if rate >= aim else "falls short of the aim")
        words["sure"] = ("and even the low end of its interval is above it" if low >= aim
                         else "though the interval is too wide to show it is reached in general"
                         if rate >= aim else "")
        text += (f" **{TUNE_PIPELINE}** (success rate {{success_rate_{TUNE_PIPELINE}}}) {{aim}} of "
                 "{aim_success_rate}" + (", {sure}" if words["sure"] else "") + ".")
        if "aim_ci95_low" in figs:
            words["bound"] = ("is above" if low > figs["aim_ci95_low"]["value"] else "is not above")
            text += (f" The low end of its interval ({{success_ci95_low_{TUNE_PIPELINE}}}) {{bound}} the "
                     "{aim_ci95_low} the aim asks of it.")
    key = f"failures_{TUNE_PIPELINE}"
    if figs.get(key, {}).get("value"):
        detector = (figs[f"failures_obstacle_as_path_{TUNE_PIPELINE}"]["value"]
                    + figs[f"failures_verge_as_path_{TUNE_PIPELINE}"]["value"])
        words["cause_verdict"] = ("most were the detector's" if 2 * detector > figs[key]["value"]
                                  else "most were not the detector's")
        text += (f" Of its {{{key}}} failed runs {{cause_verdict}}: the robot left the path where its own map "
                 f"called it path on a rock or puddle in {{failures_obstacle_as_path_{TUNE_PIPELINE}}} and on "
                 f"verge in {{failures_verge_as_path_{TUNE_PIPELINE}}}; it drove off where its map said "
                 f"non-path in {{failures_off_mapped_non_path_{TUNE_PIPELINE}}}, believed it had arrived in "
                 f"{{failures_believed_arrived_{TUNE_PIPELINE}}}, and had no plan or ran out of steps in "
                 f"{{failures_no_plan_or_steps_{TUNE_PIPELINE}}}.")
    return paragraph(text, figs, **words)


#: The paired comparisons notebook 08 reports: the recommended detector against the thesis
#: detector, and the thesis detector against colour classification (the thesis's claim).
COMPARISONS = (("best", "invariant"), ("invariant", "color"))


def paired(table: pd.DataFrame, a: str, b: str):
    """McNemar's exact test of pipelines ``a`` and ``b`` on the worlds both ran
    (:func:`visnav.metrics.paired.mcnemar_exact`)."""
    wide = table.pivot_table(index="world", columns="pipeline", values="success", aggfunc="first")
    if a not in wide or b not in wide:
        raise ValueError(f"the table must hold runs of both {a!r} and {b!r}, got {sorted(wide.columns)}")
    both = wide[[a, b]].dropna()
    return mcnemar_exact(both[a].astype(bool).to_numpy(), both[b].astype(bool).to_numpy())


def paired_table(table: pd.DataFrame, comparisons=COMPARISONS) -> pd.DataFrame:
    """One row per comparison of :data:`COMPARISONS` whose pipelines the table holds: the
    worlds, the discordant counts, the difference of success rates, McNemar's exact p and
    the verdict (:func:`visnav.metrics.paired.paired_verdict`, with the pipelines' names)."""
    rows = []
    present = set(table["pipeline"])
    for a, b in comparisons:
        if a in present and b in present:
            r = paired(table, a, b)
            v = paired_verdict(r)
            rows.append({"a": a, "b": b, "worlds": r.n, "both": r.both, "only a": r.a_only, "only b": r.b_only,
                         "neither": r.neither, "rate_a_minus_b": r.difference, "p_value": r.p_value,
                         "verdict": {"a better": f"{a} better", "b better": f"{b} better"}.get(v, v)})
    return pd.DataFrame(rows)


def _paired_words(figs: dict, a: str, b: str) -> str:
    """The verdict of a paired comparison, from its key figures."""
    from visnav.metrics.paired import PairedComparison

    key = f"{a}_vs_{b}"
    ka, kb, n = (int(figs[f"paired_only_{a}_{key}"]["value"]), int(figs[f"paired_only_{b}_{key}"]["value"]),
                 int(figs[f"paired_n_{key}"]["value"]))
    r = PairedComparison(n, ka, kb, 0, 0, (ka - kb) / max(n, 1), float(figs[f"paired_p_{key}"]["value"]), 0.95)
    v = paired_verdict(r)
    if v == "a better":
        return f"{a} is better (the paired test rejects equal success)"
    if v == "b better":
        return f"{b} is better (the paired test rejects equal success)"
    if v == "undecidable":
        return (f"too few worlds split them for the test to decide either way, so at this n {a} and {b} "
                "cannot be told apart")
    return f"{a} and {b} are not distinguishable at this n"


def sensitivity(n_worlds: int, seed: int, config: LoopConfig | None = None, pipeline: str = TUNE_PIPELINE,
                jitter: float = 1e-9, jitter_seeds=(1, 2), jobs: int = 1, reference: pd.DataFrame | None = None
                ) -> pd.DataFrame:
    """How much the closed loop's outcome hangs on the last bits of a result.

    The same runs are driven again with every odometry increment perturbed by ``jitter``
    (:func:`run_loop`'s ``odometry_jitter``: metres and radians), once per seed of
    ``jitter_seeds``; the perturbation is far below any real error, so a run whose
    outcome changes under it is one whose outcome a different BLAS kernel, thread count
    or processor could change too.

    Parameters
    ----------
    n_worlds, seed : int
        The worlds of :func:`worlds`.
    config : LoopConfig, optional
    pipeline : str
    jitter : float
    jitter_seeds : sequence of int
    jobs : int
    reference : DataFrame, optional
        :func:`run_many`'s table holding the unperturbed runs of ``pipeline`` on these
        worlds (run here when not given).

    Returns
    -------
    DataFrame
        One row per variant (``"none"`` for the unperturbed runs, then each seed):
        ``runs``, ``successes``, ``success_rate`` and its Wilson interval,
        ``flipped`` (worlds whose outcome differs from the unperturbed run's).
    """
    if pipeline not in PIPELINES:
        raise ValueError(f"pipeline must be one of {PIPELINES}, got {pipeline!r}")
    check_int(n_worlds, "n_worlds", minimum=1)
    ids = [w["world_seed"] for w in worlds(n_worlds, seed)]
    if reference is None:
        reference, _ = run_many(n_worlds, seed, config, (pipeline,), jobs=jobs, keep_runs=())
    ref = reference[reference["pipeline"] == pipeline].set_index("world")["success"]
    missing = sorted(set(ids) - set(ref.index))
    if missing:
        raise ValueError(f"reference lacks {pipeline} runs on worlds {missing[:5]}")
    ref = ref.loc[ids].astype(bool)
    variants = [("none", ref.to_numpy())]
    for js in jitter_seeds:
        t, _ = run_many(n_worlds, seed, config, (pipeline,), jobs=jobs, keep_runs=(), odometry_jitter=jitter,
                        jitter_seed=int(js))
        variants.append((f"seed {int(js)}", t.set_index("world").loc[ids, "success"].astype(bool).to_numpy()))
    rows = []
    for name, ok in variants:
        k = int(ok.sum())
        lo, hi = wilson_interval(k, len(ok))
        rows.append({"jitter": name, "runs": len(ok), "successes": k, "success_rate": k / len(ok),
                     "success_ci95_low": lo, "success_ci95_high": hi,
                     "flipped": int(np.sum(ok != variants[0][1]))})
    return pd.DataFrame(rows)


def sensitivity_figures(sens: pd.DataFrame, jitter: float, pipeline: str = TUNE_PIPELINE) -> dict:
    """Key figures of :func:`sensitivity`: the spread of the success rate over the jittered
    reruns and the worlds whose outcome flipped, beside the unperturbed interval."""
    jit = sens[sens["jitter"] != "none"]
    ref = sens[sens["jitter"] == "none"].iloc[0]
    rates = jit["success_rate"] if len(jit) else sens["success_rate"]
    return {
        "jitter_size": figure(float(jitter), "m or rad", note="std of the perturbation of each odometry increment"),
        f"jitter_reruns_{pipeline}": figure(int(len(jit)), "reruns", note="seeds of the perturbation"),
        f"jitter_worlds_{pipeline}": figure(int(ref["runs"]), "worlds", note="worlds rerun under each seed"),
        f"jitter_success_min_{pipeline}": figure(float(rates.min()), "fraction", note="lowest rate over the reruns"),
        f"jitter_success_max_{pipeline}": figure(float(rates.max()), "fraction", note="highest rate over the reruns"),
        f"jitter_success_ref_{pipeline}": figure(float(ref["success_rate"]), "fraction",
                                                 note="unperturbed rate on the same worlds"),
        f"jitter_flipped_max_{pipeline}": figure(int(jit["flipped"].max()) if len(jit) else 0, "worlds",
                                                 note="most worlds whose outcome a rerun changed"),
        f"jitter_ci95_halfwidth_{pipeline}": figure(float((ref["success_ci95_high"] - ref["success_ci95_low"]) / 2),
                                                    "fraction", note="half width of the unperturbed 95% interval"),
    }


def sensitivity_paragraph(figs: dict, pipeline: str = TUNE_PIPELINE) -> object:
    """Whether the success rate moves under the jitter by more than its own interval."""
    lo, hi = figs[f"jitter_success_min_{pipeline}"]["value"], figs[f"jitter_success_max_{pipeline}"]["value"]
    ref, half = figs[f"jitter_success_ref_{pipeline}"]["value"], figs[f"jitter_ci95_halfwidth_{pipeline}"]["value"]
    shift = max(abs(lo - ref), abs(hi - ref))
    words = {"within": ("so the rate moves by less than the half width of its own interval"
                        if shift < half else "which is as much as the half width of its own interval or more: "
                        "the rate is not stable at this n")}
    text = (f"**Sensitivity.** Rerun with every odometry increment perturbed by {{jitter_size}} "
            f"({{jitter_reruns_{pipeline}}} seeds, {{jitter_worlds_{pipeline}}} worlds each), **{pipeline}** "
            f"succeeds on a share between {{jitter_success_min_{pipeline}}} and {{jitter_success_max_{pipeline}}} "
            f"(unperturbed {{jitter_success_ref_{pipeline}}}); at most {{jitter_flipped_max_{pipeline}}} worlds "
            f"change outcome, {{within}} ({{jitter_ci95_halfwidth_{pipeline}}}).")
    return paragraph(text, figs, **words)


#: The settings that give the loop as it was before the doubt cost, the inflation and the
#: recovery (with them its runs are those of that loop, bit for bit).
BEFORE_SETTINGS = {"doubt_k": 0.0, "inflation_m": 0.0, "recovery_below": 0.0}
#: Where ``python -m visnav.experiments.closed_loop before`` records its runs.
BEFORE_RECORD = "docs/closed_loop_before.csv"


def _repo_file(rel: str):
    from pathlib import Path

    return Path(__file__).resolve().parents[2] / rel


def run_before(first_world: int, n_worlds: int, pipelines=REPORT_PIPELINES, config: LoopConfig | None = None,
               jobs: int = 1) -> pd.DataFrame:
    """:func:`run_many` with :data:`BEFORE_SETTINGS` (the loop before its doubt cost,
    inflation and recovery): the table of its runs."""
    from dataclasses import replace

    bad = [p for p in pipelines if p not in PIPELINES]
    if bad or not len(pipelines):
        raise ValueError(f"pipelines must be some of {PIPELINES}, got {list(pipelines)}")
    cfg = replace(config or LoopConfig(), **BEFORE_SETTINGS)
    table, _ = run_many(n_worlds, first_world, cfg, tuple(pipelines), jobs=jobs, keep_runs=())
    return table


def load_before(path=None) -> pd.DataFrame | None:
    """The recorded runs of the loop before (:data:`BEFORE_RECORD`), or None when there is
    no record."""
    f = _repo_file(BEFORE_RECORD) if path is None else path
    try:
        t = pd.read_csv(f)
    except FileNotFoundError:
        return None
    need = {"world", "pipeline", "success", "reason", "cause"}
    if not need <= set(t.columns):
        raise ValueError(f"{f} lacks the columns {sorted(need - set(t.columns))}")
    return t


def before_after_table(before: pd.DataFrame, after: pd.DataFrame) -> pd.DataFrame:
    """Per pipeline in both tables: successes before and after on the worlds both ran, and
    McNemar's exact test of the change (a = after, b = before)."""
    rows = []
    for pipe in [p for p in dict.fromkeys(after["pipeline"]) if p in set(before["pipeline"])]:
        a = after[after["pipeline"] == pipe].set_index("world")["success"]
        b = before[before["pipeline"] == pipe].set_index("world")["success"]
        common = sorted(set(a.index) & set(b.index))
        if not common:
            continue
        r = mcnemar_exact(a.loc[common].astype(bool).to_numpy(), b.loc[common].astype(bool).to_numpy())
        v = paired_verdict(r)
        rows.append({"pipeline": pipe, "worlds": r.n, "successes_before": r.b_only + r.both,
                     "successes_after": r.a_only + r.both, "only_after": r.a_only, "only_before": r.b_only,
                     "p_value": r.p_value,
                     "verdict": {"a better": "after better", "b better": "before better"}.get(v, v)})
    return pd.DataFrame(rows)


def pick_runs(runs: list[LoopRun]) -> list[list[LoopRun]]:
    """Worlds to show: the first where every pipeline succeeded and the first where one or
    more failed (each as its list of runs, one per pipeline); fewer if there is none."""
    by_world: dict[int, list[LoopRun]] = {}
    for r in runs:
        by_world.setdefault(r.world_seed, []).append(r)
    good = next((rs for rs in by_world.values() if all(r.success for r in rs)), None)
    bad = next((rs for rs in by_world.values() if not all(r.success for r in rs)), None)
    return [rs for rs in (good, bad) if rs is not None]


def plot_run(run: LoopRun):
    """The run's true and estimated paths over its view map, and a strip of frames."""
    import matplotlib.pyplot as plt

    from visnav import plots

    n = len(run.strip)
    fig = plt.figure(figsize=(2.6 * max(n, 3), 6.5))
    ax = fig.add_subplot(2, 1, 1)
    vm = run.view_map
    # Unseen cells: grey, so every line and marker shows.
    ax.set_facecolor("#d9d9d9")
    if vm is not None and vm.frames:
        im = plots.view_map(ax, vm, image=np.where(vm.observed, vm.grid, np.nan), cmap="viridis", vmin=0, vmax=1,
                            alpha=0.8, interpolation=None, background=None, margin_m=None)
        fig.colorbar(im, ax=ax, fraction=0.03, pad=0.01, label="mean over views (1 = path)")
    plots.trajectories(ax, run.true_poses, [("estimated path", run.est_poses, {"ls": "--", "color": "#e0301e",
                                                                                "lw": 1.6})],
                       truth_style={"ls": "-", "color": "black", "lw": 2.2, "label": "true path"})
    plots.start_end(ax, (0, 0), run.goal_xy, start_color="lime", end_color="red", end_marker="*", end_ms=13,
                    edge="black", labels=("start", "goal"))
    plots.ground_axes(ax, "x (m, start frame)", "y (m)", adjustable="box")
    ax.legend(loc="best", fontsize=7, facecolor="white", framealpha=0.9)
    outcome = "SUCCESS" if run.success else "FAILURE"
    ax.set_title(f"{outcome} — world {run.world_seed} ({run.layout}), {run.pipeline}: {run.reason}, "
                 f"{run.driven_m:.1f} m driven / {run.shortest_m:.1f} m shortest", fontsize=9,
                 color="#176117" if run.success else "#a11")
    for i, (rgb, mask) in enumerate(run.strip):
        plots.show_image(fig.add_subplot(2, max(n, 1), max(n, 1) + i + 1), plots.overlay_mask(rgb, mask),
                         f"frame {i + 1} of the strip", fontsize=7)
    fig.tight_layout()
    return fig


if __name__ == "__main__":
    raise SystemExit(_main())
