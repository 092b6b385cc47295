"""Experiment 06: the particle filter of thesis 4.4 / 5.4 (Figs 17-19) in simulation.

The thesis took its visual-odometry path as the "actual" path, simulated landmark
positions along it, added Gaussian noise, and filtered the odometry with a particle
filter whose observation was a multilateration position fix from the landmarks; it
showed the paths and the cloud's standard deviations (Figs 17-19) without numbers.

Here the true path is known, so the filter and dead reckoning are both scored against it
(pose RMSE, landmark RMSE) over many seeds with 95 % confidence intervals, on several
paths, and the effect of particle count and odometry noise is measured. Two observation
settings are run:

``"multilateration"`` (the thesis's 5.4)
    weights from a least-squares position fix on the noisy ranges to the landmarks in
    view (known positions, as in the thesis's simulation); the landmark EKFs are still
    updated, without reweighting, so a map is built and scored.
``"landmarks"`` (FastSLAM proper, beyond the thesis)
    weights from the landmark observations against each particle's own map; no
    landmark position is known in advance.
``"eq6"`` (the thesis's 4.4 placement)
    as ``"landmarks"``, but each landmark is observed in image polar coordinates and
    placed with the thesis's eq 6, ground distance ``scale * r ** (6/5)``
    (:class:`visnav.slam.GroundPlane`), with pixel noise matched to the range sensor
    (:func:`eq6_model`).

:func:`variant_table` runs the filter as the thesis's 5.4 describes it (resampling at
every step, motion noise in world x / y) beside our defaults (resampling when the
effective sample size halves, noise on the odometry increments), with each observation.

:func:`vo_table` drives the filter with real visual odometry: the estimators of
notebooks 04 / 05 on their synthetic drive give the motion input (the thesis took its
visual-odometry path as the "actual" path instead), beside white odometry noise of the
same size; each method's noise is measured on a training drive (:func:`vo_drive`).
"""

from __future__ import annotations

import functools
import math
import time
import warnings
from dataclasses import dataclass

import matplotlib.pyplot as plt
import numpy as np
import pandas as pd
from scipy import stats

from visnav import plots, se2, slam
from visnav.experiments import simulation
from visnav.experiments._report import figure
from visnav.plots import log_axis

__all__ = [
    "result_paragraph",
    "PATHS",
    "OBSERVATIONS",
    "Setting",
    "Run",
    "true_path",
    "run_one",
    "seed_table",
    "mean_ci",
    "summary_table",
    "particle_sweep",
    "noise_sweep",
    "RESAMPLING",
    "FILTER_VARIANTS",
    "MOTION_NOISE",
    "eq6_model",
    "eq6_camera",
    "eq6_scale",
    "OBSERVATION_NOISE",
    "variant_table",
    "variant_summary",
    "variant_figures",
    "variant_paragraph",
    "variant_prose",
    "VO_METHODS",
    "VO_INPUTS",
    "VODrive",
    "vo_error_std",
    "vo_drive",
    "vo_table",
    "vo_summary",
    "vo_figures",
    "vo_paragraph",
    "figure_vo",
    "figure_paths",
    "figure_sweeps",
    "key_figures",
    "KeypointTracks",
    "track_keypoints",
    "keypoint_slam",
    "keypoint_runs",
    "keypoint_table",
    "figure_keypoints",
    "keypoint_figures",
]

PATHS = ("straight", "curved", "loop", "s_curve", "synth_winding")
OBSERVATIONS = ("multilateration", "landmarks")
#: Resampling rules: ``"ess"`` (ours: when ESS < P / 2) or ``"every_step"`` (thesis 4.4).
RESAMPLING = {"ess": 0.5, "every_step": 1.0}
#: Where the filter's motion noise goes (:func:`visnav.experiments.simulation.run_simulation`).
MOTION_NOISE = ("increment", "xy")
#: Where the observation noise goes (:func:`visnav.experiments.simulation.simulate`).
OBSERVATION_NOISE = ("sensor", "xy")
#: Image radius (pixels) of a ground point at the sensing range, for eq 6's pixel scale.
EQ6_RADIUS_AT_RANGE_PX = 240.0


@dataclass(frozen=True)
class Setting:
    """One simulated world and sensor setting (every knob of a run but the seed).

    Attributes
    ----------
    n_steps : int
        Poses per path.
    step_length : float
        Metres between poses.
    n_landmarks : int
        Landmarks scattered along the path.
    band : float
        Landmarks lie within this many metres either side of the path.
    odometry_std : tuple of float
        Noise of each odometry increment ``(dx [m], dy [m], dtheta [rad])``.
    range_std : float
        Noise of each range used for multilateration, metres.
    bearing_std : float
        Noise of each bearing, radians (range-bearing observations use ``range_std`` too).
    sensing_range : float
        Metres.
    fov_deg : float
        Full field of view, degrees.
    n_particles : int
    observation : str
        ``"multilateration"``, ``"landmarks"`` or ``"eq6"``.
    resampling : str
        A key of :data:`RESAMPLING`.
    motion_noise : str
        One of :data:`MOTION_NOISE`.
    observation_noise : str
        One of :data:`OBSERVATION_NOISE`: the sensor's own noise, or the thesis's 5.4
        Gaussian noise on each sighted landmark's position in x and y
        (:func:`visnav.experiments.simulation.simulate`).
    """

    n_steps: int = 200
    step_length: float = 0.25
    n_landmarks: int = 60
    band: float = 3.0
    odometry_std: tuple = (0.02, 0.01, 0.01)
    range_std: float = 0.1
    bearing_std: float = 0.02
    sensing_range: float = 6.0
    fov_deg: float = 120.0
    n_particles: int = 100
    observation: str = "multilateration"
    resampling: str = "ess"
    motion_noise: str = "increment"
    observation_noise: str = "sensor"

    def __post_init__(self) -> None:
        if self.observation_noise not in OBSERVATION_NOISE:
            raise ValueError(f"observation_noise must be one of {OBSERVATION_NOISE}, got {self.observation_noise!r}")
        if self.observation not in OBSERVATIONS + ("eq6",):
            raise ValueError(f"observation must be one of {OBSERVATIONS + ('eq6',)}, got {self.observation!r}")
        if self.resampling not in RESAMPLING:
            raise ValueError(f"resampling must be one of {tuple(RESAMPLING)}, got {self.resampling!r}")
        if self.motion_noise not in MOTION_NOISE:
            raise ValueError(f"motion_noise must be one of {MOTION_NOISE}, got {self.motion_noise!r}")

    def replace(self, **changes) -> "Setting":
        return Setting(**{**self.__dict__, **changes})


@dataclass(frozen=True)
class Run:
    """One seeded run: the simulation and the filter's result on it."""

    path: str
    seed: int
    setting: Setting
    sim: simulation.Simulation
    result: simulation.SimulationResult
    seconds: float


@functools.lru_cache(maxsize=8)
def _synth_path(layout: str, n_steps: int, step_length: float) -> np.ndarray:
    from visnav import synth

    length = (n_steps - 1) * step_length
    for size in (length + 10.0, 1.3 * length + 10.0, 1.8 * length + 10.0):
        world = synth.make_world(0, layout, size_m=float(math.ceil(size)))
        try:
            poses = synth.trajectory(world, n_steps, step_m=step_length, lookahead_m=0.0, rng=0)
        except ValueError:
            continue  # the world's path is too short for the drive: try a larger world
        return se2.relative(poses[0], poses)
    raise ValueError(f"no synthetic {layout!r} world up to {math.ceil(size)} m holds a {length:.0f} m drive")


def true_path(path: str, n_steps: int, step_length: float) -> np.ndarray:
    """A true trajectory (T, 3) by name, starting at the origin heading along x.

    ``"straight"``, ``"curved"``, ``"loop"``, ``"s_curve"``: :func:`visnav.experiments.simulation.make_path`.
    ``"synth_<layout>"`` (e.g. ``"synth_winding"``): the centre-line drive of a
    :mod:`visnav.synth` world of that layout (world seed 0), in its start pose's frame.
    """
    if path.startswith("synth_"):
        return _synth_path(path[len("synth_"):], int(n_steps), float(step_length)).copy()
    return simulation.make_path(path, n_steps, step_length)


#: The camera whose true ground homography renders the eq 6 observations (the project's
#: standard robot camera, :func:`visnav.geometry.default_camera`).
EQ6_CAMERA = None


def eq6_camera():
    """:data:`EQ6_CAMERA`, or the project's standard robot camera when it is None."""
    from visnav import geometry

    return EQ6_CAMERA if EQ6_CAMERA is not None else geometry.default_camera()


def eq6_scale(camera, exponent: float = 1.2, max_range: float = 6.0) -> float:
    """The scale of eq 6 (metres per pixel ** exponent) fitted by least squares to the
    camera's ground plane: for every fourth pixel below the horizon whose ground point
    lies within ``max_range``, the ground distance from the robot against the pixel's
    radius from the bottom-centre pixel raised to ``exponent``. A calibration of the
    camera (the thesis "chose experimentally"), not of any run."""
    from visnav import geometry

    top = int(np.ceil(geometry.horizon_row(camera))) + 2
    vv, uu = np.mgrid[top:camera.height:4, 0:camera.width:4]
    uv = np.column_stack([uu.ravel(), vv.ravel()]).astype(float)
    xy = geometry.image_to_ground(camera, uv)
    rho = np.hypot(xy[:, 0], xy[:, 1])
    keep = np.isfinite(rho) & (rho <= max_range)
    r = slam.image_polar(uv[keep], (camera.height, camera.width))[:, 0] ** exponent
    return float(np.sum(rho[keep] * r) / np.sum(r * r))


def eq6_model(setting: Setting, camera=None) -> slam.GroundPlane:
    """The thesis's eq 6 placement as an observation model matched to ``setting``'s sensor.

    With ``camera``, the scale is :func:`eq6_scale` of that camera (the observations are
    then rendered through its true ground homography); without, a ground point at the
    sensing range lies :data:`EQ6_RADIUS_AT_RANGE_PX` pixels from the bottom-centre pixel
    (``scale = range / radius ** 1.2``). The radial pixel noise is the one that gives
    ``setting.range_std`` of ground distance at half the sensing range, and the angle
    noise is ``setting.bearing_std``.
    """
    k = 1.2
    scale = (eq6_scale(camera, k, setting.sensing_range) if camera is not None
             else setting.sensing_range / EQ6_RADIUS_AT_RANGE_PX**k)
    rho = setting.sensing_range / 2.0
    r = (rho / scale) ** (1.0 / k)
    r_std = setting.range_std * r / (k * rho)  # d rho = k rho / r * d r
    return slam.GroundPlane(r_std=r_std, theta_std=setting.bearing_std, exponent=k, scale=scale)


def run_one(path: str, seed: int, setting: Setting) -> Run:
    """Simulate ``path`` with ``seed`` and run the filter and dead reckoning on it.

    The seed is split into independent streams for the landmarks, the sensor noise and
    the filter, so changing one knob does not reshuffle the others' randomness. A run is
    a pure function of its arguments, so it is computed once per process: the figure
    cells, the seed table and the sweeps share the runs they have in common (the sweeps'
    100-particle, unscaled-noise points are runs of the seed table).
    """
    return _run_one(str(path), int(seed), setting)


@functools.lru_cache(maxsize=1024)
def _run_one(path: str, seed: int, setting: Setting) -> Run:
    s_world, s_noise, s_filter = np.random.SeedSequence(seed).spawn(3)
    truth = true_path(path, setting.n_steps, setting.step_length)
    lm = simulation.scatter_landmarks(truth, setting.n_landmarks, setting.band, rng=np.random.default_rng(s_world))
    camera = None
    if setting.observation == "eq6":
        camera = eq6_camera()  # observations rendered through the true homography, read with eq 6
        model = eq6_model(setting, camera)
    else:
        model = slam.RangeBearing(setting.range_std, setting.bearing_std)
    sim = simulation.simulate(truth, lm, setting.odometry_std, model, range_std=setting.range_std,
                              sensing_range=setting.sensing_range, fov_deg=setting.fov_deg,
                              seed=np.random.default_rng(s_noise), observation_noise=setting.observation_noise,
                              camera=camera)
    t0 = time.perf_counter()
    observation = "landmarks" if setting.observation == "eq6" else setting.observation
    res = simulation.run_simulation(sim, setting.n_particles, observation=observation,
                                    resample_threshold=RESAMPLING[setting.resampling],
                                    motion_noise=setting.motion_noise, seed=np.random.default_rng(s_filter))
    return Run(path, int(seed), setting, sim, res, time.perf_counter() - t0)


def _row(run: Run) -> dict:
    r = run.result
    return {
        "path": run.path,
        "observation": run.setting.observation,
        "resampling": run.setting.resampling,
        "motion_noise": run.setting.motion_noise,
        "observation_noise": run.setting.observation_noise,
        "seed": run.seed,
        "n_particles": run.setting.n_particles,
        "pose_rmse_filter_m": r.pose_rmse_filter,
        "pose_rmse_odometry_m": r.pose_rmse_odometry,
        "landmark_rmse_filter_m": r.landmark_rmse,
        "landmark_rmse_odometry_m": r.landmark_rmse_odometry,
        "final_error_filter_m": float(np.linalg.norm(r.filtered[-1, :2] - run.sim.truth[-1, :2])),
        "final_error_odometry_m": float(np.linalg.norm(r.odometry[-1, :2] - run.sim.truth[-1, :2])),
        "mean_cloud_std_m": float(np.mean(np.hypot(r.cloud_std[:, 0], r.cloud_std[:, 1]))),
        "resampled_steps": r.n_resampled,
        "weight_resets": r.n_weight_resets,
        "ms_per_step": 1e3 * run.seconds / run.sim.truth.shape[0],
    }


def seed_table(paths=PATHS, seeds=range(20), setting: Setting = Setting(),
               observations=OBSERVATIONS) -> pd.DataFrame:
    """One row per (observation, path, seed) with the errors of the filter and of dead reckoning."""
    rows = [_row(run_one(p, s, setting.replace(observation=o))) for o in observations for p in paths for s in seeds]
    return pd.DataFrame(rows)


def mean_ci(values, level: float = 0.95) -> tuple[float, float]:
    """Mean and half-width of its ``level`` Student-t confidence interval (0 for one value)."""
    v = np.asarray(values, dtype=np.float64)
    m = float(v.mean())
    if v.size < 2 or np.all(v == v[0]):
        return m, 0.0  # one value, or the same value every time (no rounding residue)
    half = float(stats.t.ppf(0.5 + level / 2, v.size - 1) * v.std(ddof=1) / np.sqrt(v.size))
    return m, half


def summary_table(table: pd.DataFrame, by=("observation", "path")) -> pd.DataFrame:
    """Mean and 95 % CI of each error, and of the paired odometry-minus-filter difference."""
    out = []
    keys = list(by)
    groups = table.groupby(keys, sort=False) if keys else [((), table)]
    for key, g in groups:
        key = key if isinstance(key, tuple) else (key,)
        row = dict(zip(keys, key))
        row["n_seeds"] = int(g["seed"].nunique())
        for col in ("pose_rmse_filter_m", "pose_rmse_odometry_m", "landmark_rmse_filter_m", "landmark_rmse_odometry_m"):
            m, h = mean_ci(g[col])
            row[col] = m
            row[col.replace("_m", "_ci95_m")] = h
        m, h = mean_ci(g["pose_rmse_odometry_m"] - g["pose_rmse_filter_m"])
        row["pose_gain_m"], row["pose_gain_ci95_m"] = m, h
        row["filter_better_share"] = float(np.mean(g["pose_rmse_filter_m"] < g["pose_rmse_odometry_m"]))
        out.append(row)
    return pd.DataFrame(out)


def particle_sweep(counts=(10, 30, 100, 300, 1000), path: str = "loop", seeds=range(10),
                   setting: Setting = Setting(), observations=OBSERVATIONS) -> pd.DataFrame:
    """Pose RMSE (mean, 95 % CI) and time per step against the number of particles."""
    rows = []
    for o in observations:
        for n in counts:
            runs = [_row(run_one(path, s, setting.replace(n_particles=int(n), observation=o))) for s in seeds]
            t = pd.DataFrame(runs)
            m, h = mean_ci(t["pose_rmse_filter_m"])
            lm, lh = mean_ci(t["landmark_rmse_filter_m"])
            rows.append({"observation": o, "n_particles": int(n), "pose_rmse_filter_m": m, "pose_rmse_ci95_m": h,
                         "landmark_rmse_filter_m": lm, "landmark_rmse_ci95_m": lh,
                         "pose_rmse_odometry_m": float(t["pose_rmse_odometry_m"].mean()),
                         "ms_per_step": float(t["ms_per_step"].median())})
    return pd.DataFrame(rows)


def noise_sweep(scales=(0.25, 0.5, 1.0, 2.0, 4.0), path: str = "loop", seeds=range(10),
                setting: Setting = Setting(), observations=OBSERVATIONS) -> pd.DataFrame:
    """Pose RMSE of the filter and of odometry as the odometry noise is scaled.

    The filter's motion model is told the scaled noise; the sensor noise stays fixed.
    """
    rows = []
    base = np.asarray(setting.odometry_std, dtype=np.float64)
    for o in observations:
        for k in scales:
            st = setting.replace(odometry_std=tuple(base * float(k)), observation=o)
            t = pd.DataFrame([_row(run_one(path, s, st)) for s in seeds])
            mf, hf = mean_ci(t["pose_rmse_filter_m"])
            mo, ho = mean_ci(t["pose_rmse_odometry_m"])
            rows.append({"observation": o, "noise_scale": float(k), "dtheta_std_rad": float(base[2] * k),
                         "pose_rmse_filter_m": mf, "pose_rmse_filter_ci95_m": hf,
                         "pose_rmse_odometry_m": mo, "pose_rmse_odometry_ci95_m": ho})
    return pd.DataFrame(rows)


#: The filter settings of :func:`variant_table`: name -> (resampling, motion noise).
FILTER_VARIANTS = {
    "ours": ("ess", "increment", "sensor"),
    "thesis 5.4": ("every_step", "increment", "xy"),
    "every-step resampling only": ("every_step", "increment", "sensor"),
    "x / y observation noise only": ("ess", "increment", "xy"),
    "x / y noise only": ("ess", "xy", "sensor"),
}


def variant_table(path: str = "loop", seeds=range(20), setting: Setting = Setting(),
                  observations=("multilateration", "eq6"), variants=tuple(FILTER_VARIANTS)) -> pd.DataFrame:
    """One row per (observation, filter variant, seed): the filter as the thesis's 5.4 runs
    it beside our defaults, with the multilateration fix and with eq 6 placement.

    Every variant of one seed shares that seed's true path, landmarks and sensor noise
    (the observation model aside), so differences between variants are paired.
    """
    rows = []
    for o in observations:
        for v in variants:
            res, mn, on = FILTER_VARIANTS[v]
            st = setting.replace(observation=o, resampling=res, motion_noise=mn, observation_noise=on)
            for s in seeds:
                rows.append({"variant": v, **_row(run_one(path, s, st))})
    return pd.DataFrame(rows)


def _paired(table: pd.DataFrame, o: str, v: str) -> pd.Series:
    g = table[(table["observation"] == o) & (table["variant"] == v)]
    if g.empty:
        raise ValueError(f"setting ({o!r}, {v!r}) is not in the table")
    return g.set_index("seed")["pose_rmse_filter_m"]


def variant_summary(table: pd.DataFrame, reference: tuple = ("multilateration", "ours")) -> pd.DataFrame:
    """Per (observation, variant): mean pose RMSE with its 95 % CI, and the paired (same
    seed) difference from the ``reference`` setting and from the setting with the lowest
    mean, each with its 95 % CI (positive: worse). The reference is the first row."""
    ref = _paired(table, *reference)
    keys = list(table.groupby(["observation", "variant"], sort=False).groups)
    keys = [tuple(reference)] + [k for k in keys if k != tuple(reference)]
    means = {k: float(_paired(table, *k).mean()) for k in keys}
    best = min(keys, key=means.get)
    best_s = _paired(table, *best)
    out = []
    for o, v in keys:
        g = table[(table["observation"] == o) & (table["variant"] == v)]
        x = _paired(table, o, v)
        m, h = mean_ci(x)
        d, dh = mean_ci(x - ref.reindex(x.index))
        db, dbh = mean_ci(x - best_s.reindex(x.index))
        out.append({"observation": o, "variant": v, "resampling": g["resampling"].iloc[0],
                    "motion_noise": g["motion_noise"].iloc[0],
                    "observation_noise": g["observation_noise"].iloc[0], "n_seeds": int(x.size),
                    "pose_rmse_filter_m": m, "pose_rmse_filter_ci95_m": h,
                    "pose_rmse_odometry_m": float(g["pose_rmse_odometry_m"].mean()),
                    "vs_reference_m": d, "vs_reference_ci95_m": dh,
                    "vs_best_m": db, "vs_best_ci95_m": dbh,
                    "resampled_steps": float(g["resampled_steps"].mean())})
    return pd.DataFrame(out)


def _slug(observation: str, variant: str) -> str:
    return f"{observation}_{variant}".replace(" / ", "").replace(" ", "_").replace(".", "").replace("-", "_")


def variant_figures(summary: pd.DataFrame) -> dict:
    """Key figures of :func:`variant_summary`: each setting's pose RMSE and paired
    difference from the reference, and which setting has the lowest mean."""
    figs = {}
    for r in summary.itertuples(index=False):
        k = _slug(r.observation, r.variant)
        figs[f"variant_{k}_pose_rmse_m"] = figure(float(r.pose_rmse_filter_m), "m",
                                                  note=f"{r.observation}, {r.variant}, {r.n_seeds} seeds")
        figs[f"variant_{k}_pose_rmse_ci95_m"] = figure(float(r.pose_rmse_filter_ci95_m), "m",
                                                       note="half-width of the 95% t interval")
        figs[f"variant_{k}_vs_reference_m"] = figure(float(r.vs_reference_m), "m",
                                                     note="paired difference from the reference, positive is worse")
        figs[f"variant_{k}_vs_reference_ci95_m"] = figure(float(r.vs_reference_ci95_m), "m",
                                                          note="half-width of the 95% t interval")
    if len(summary):
        figs["variant_n_seeds"] = figure(int(summary["n_seeds"].min()), "seeds", note="seeds per filter setting")
    return figs


def _differs(d: float, half: float) -> int:
    """+1 / -1 when the interval ``d +/- half`` lies above / below zero, else 0."""
    return 1 if d - half > 0 else -1 if d + half < 0 else 0


def variant_paragraph(summary: pd.DataFrame) -> str:
    """Markdown: which filter setting wins, every number and verdict from ``summary``
    (:func:`variant_summary`; its first row is the reference).

    A setting is better or worse than another only when the 95 % interval of their
    paired difference excludes zero; otherwise the two are not distinguishable.
    """
    if summary.empty:
        raise ValueError("the variant summary is empty")
    f = lambda v: f"{v + 0.0:.3f}"  # noqa: E731  (+ 0.0: no "-0.000")
    d = lambda v: f"{round(v, 3) + 0.0:+.3f}"  # noqa: E731
    name = lambda r: f"{r.observation} with {r.variant}"  # noqa: E731
    rows = list(summary.itertuples(index=False))
    ref = rows[0]
    words = {1: "worse than", -1: "better than", 0: "not distinguishable from"}

    def vs_ref(r) -> str:
        return (f"{name(r)}: {f(r.pose_rmse_filter_m)} ± {f(r.pose_rmse_filter_ci95_m)} m, "
                f"{words[_differs(r.vs_reference_m, r.vs_reference_ci95_m)]} the default "
                f"(paired {d(r.vs_reference_m)} ± {f(r.vs_reference_ci95_m)} m)")

    text = (f"**Result.** Our default ({name(ref)}) has pose RMSE {f(ref.pose_rmse_filter_m)} ± "
            f"{f(ref.pose_rmse_filter_ci95_m)} m over {ref.n_seeds} seeds (odometry alone "
            f"{f(ref.pose_rmse_odometry_m)} m). ")
    key = [r for r in rows[1:] if r.variant in ("ours", "thesis 5.4")]
    if key:
        text += "Paired by seed, " + "; ".join(vs_ref(r) for r in key) + ". "
    best = min(rows, key=lambda r: r.pose_rmse_filter_m)
    ties = [r for r in rows if r is not best and _differs(r.vs_best_m, r.vs_best_ci95_m) == 0]
    text += f"The lowest mean is {name(best)} ({f(best.pose_rmse_filter_m)} m)"
    if ties:
        text += (f", but it is not distinguishable from {len(ties)} of the other {len(rows) - 1} settings "
                 f"({', '.join(name(r) for r in ties)}): no single setting wins outright.")
    else:
        text += ", better than every other setting (each paired 95 % interval excludes zero): it wins."
    return text


def variant_prose(summary: pd.DataFrame, figs: dict) -> object:
    """:func:`variant_paragraph` rendered from the key figures of :func:`variant_figures`
    (``figs``), so every number it prints is a figure of the notebook's JSON. A setting
    is better or worse than the default only when the 95 % interval of their paired
    difference excludes zero."""
    from visnav.experiments._report import paragraph

    if summary.empty:
        raise ValueError("the variant summary is empty")
    rows = list(summary.itertuples(index=False))
    ref = rows[0]
    rk = _slug(ref.observation, ref.variant)
    words_of = {1: "worse than", -1: "better than", 0: "not distinguishable from"}
    words: dict[str, str] = {}

    def name(r) -> str:  # section numbers stay out of result prose (they read as measurements)
        variant = "the thesis's settings" if r.variant == "thesis 5.4" else r.variant
        return f"{r.observation} with {variant}"

    text = (f"**Result.** Our default ({name(ref)}) has pose RMSE {{variant_{rk}_pose_rmse_m}} ± "
            f"{{variant_{rk}_pose_rmse_ci95_m}} m over {{variant_n_seeds}} seeds.")
    parts = []
    for i, r in enumerate(rows[1:]):
        k = _slug(r.observation, r.variant)
        words[f"w{chr(97 + i)}"] = words_of[_differs(r.vs_reference_m, r.vs_reference_ci95_m)]
        parts.append(f"{name(r)}: {{variant_{k}_pose_rmse_m}} ± {{variant_{k}_pose_rmse_ci95_m}} m, "
                     f"{{w{chr(97 + i)}}} the default (paired {{variant_{k}_vs_reference_m:sign}} ± "
                     f"{{variant_{k}_vs_reference_ci95_m}} m)")
    if parts:
        text += " Paired by seed, " + "; ".join(parts) + "."
    best = min(rows, key=lambda r: r.pose_rmse_filter_m)
    ties = [name(r) for r in rows if r is not best and _differs(r.vs_best_m, r.vs_best_ci95_m) == 0]
    text += f" The lowest mean is {name(best)}"
    text += (f", but it is not distinguishable from {', '.join(ties)}: no single setting wins outright." if ties
             else ", better than every other setting (each paired 95 % interval excludes zero).")
    return paragraph(text, figs, **words)


# --------------------------------------------- the filter driven by visual odometry (5.4)

#: The visual-odometry methods of notebooks 04 and 05 (:mod:`visnav.motion`) that drive
#: the filter in :func:`vo_drive`, with the options those notebooks run them with.
VO_METHODS: dict[str, dict] = {
    "block": {},
    "flow": {},
    "sift": {"contrast_threshold": 0.01, "use_masks": True},
    "epipolar": {},
}
#: The two odometry inputs of :func:`vo_table` for each method.
VO_INPUTS = ("visual odometry", "white noise, same size")
#: Least per-step motion noise the filter is told (m, m, rad): a method that matched the
#: training drive perfectly still gets a cloud of non-zero width.
VO_MIN_STD = (1e-3, 1e-3, 1e-3)
#: Steps over which :func:`vo_error_std` measures the drift (1 m at the drives' 0.1 m steps).
VO_NOISE_WINDOW = 10


@dataclass(frozen=True, eq=False)
class VODrive:
    """A rendered drive with each visual-odometry method's increments on it.

    Attributes
    ----------
    truth : (T, 3) float64
        True poses, in the first pose's frame.
    increments : dict of str to (T-1, 3) float64
        Each method's estimated robot-frame increments (dx [m], dy [m], dtheta [rad]).
    motion_std : dict of str to (3,) float64
        Each method's per-step noise on the training drive (:func:`vo_error_std`): the
        motion noise the filter is told.
    step_m : float
        Metres between frames.
    train_seed : int
        Seed of the training drive ``motion_std`` was measured on.
    """

    truth: np.ndarray
    increments: dict
    motion_std: dict
    step_m: float
    train_seed: int


def _vo_increments(drive, method: str) -> np.ndarray:
    from visnav.experiments import odometry

    opts = dict(VO_METHODS[method])
    use_masks = bool(opts.pop("use_masks", False))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        poses = odometry.run_method(drive, method, "gray", use_masks=use_masks, **opts).trajectory.poses
    return se2.relative(poses[:-1], poses[1:])


def vo_error_std(increments: np.ndarray, truth: np.ndarray, window: int = VO_NOISE_WINDOW) -> np.ndarray:
    """The per-step motion noise (3,) that explains odometry ``increments`` (T-1, 3)
    against the true poses ``truth`` (T, 3).

    The RMS error of the relative motion over ``window`` steps (dx, dy in the window's
    start frame, dtheta), divided by ``sqrt(window)``: the per-step noise of a random walk
    that drifts as far over the window. An error that repeats from step to step (a scale
    or heading bias) drifts faster than white noise, and so is told to the filter as
    larger noise than the per-step error alone. Floored at :data:`VO_MIN_STD`; the window
    is cut to the drive's length.
    """
    inc = np.asarray(increments, dtype=np.float64)
    truth = np.asarray(truth, dtype=np.float64)
    if inc.ndim != 2 or inc.shape != (truth.shape[0] - 1, 3):
        raise ValueError(f"increments must be ({truth.shape[0] - 1}, 3) for {truth.shape[0]} poses, got {inc.shape}")
    w = max(1, min(int(window), inc.shape[0]))
    est = se2.integrate(inc, truth[0])
    rel_est = se2.relative(est[:-w], est[w:])
    rel_true = se2.relative(truth[:-w], truth[w:])
    err = rel_est - rel_true
    err[:, 2] = se2.wrap_angle(err[:, 2])
    return np.maximum(np.sqrt(np.mean(err * err, axis=0) / w), VO_MIN_STD)


def vo_drive(n_frames: int = 200, seed: int = 0, step_m: float = 0.1, methods=tuple(VO_METHODS),
             train_frames: int = 60) -> VODrive:
    """Run the visual-odometry methods of notebooks 04 / 05 on their synthetic drive.

    The drive is :func:`visnav.experiments.odometry.synthetic_sequence` (seed ``seed``,
    held out in 04 / 05). Each method's error per step is measured on the first
    training drive of :data:`visnav.experiments.odometry.TRAINING_SEEDS` (``train_frames``
    frames), never on the drive it is then scored on; the filter is told that error as
    its motion noise.
    """
    from visnav.experiments import odometry

    unknown = [m for m in methods if m not in VO_METHODS]
    if unknown:
        raise ValueError(f"methods must be drawn from {', '.join(VO_METHODS)}, got {unknown}")
    if int(train_frames) < 2:
        raise ValueError(f"train_frames must be at least 2, got {train_frames!r}")
    drive = odometry.synthetic_sequence(n_frames=n_frames, seed=seed, step_m=step_m)
    train_seed = odometry.TRAINING_SEEDS[0]
    train = odometry.synthetic_sequence(n_frames=int(train_frames), seed=train_seed, step_m=step_m)
    inc = {m: _vo_increments(drive, m) for m in methods}
    std = {m: vo_error_std(_vo_increments(train, m), train.truth) for m in methods}
    return VODrive(np.asarray(drive.truth, dtype=np.float64), inc, std, float(step_m), int(train_seed))


def vo_table(drive: VODrive, seeds=range(10), setting: Setting = Setting()) -> pd.DataFrame:
    """The filter on the drive with each method's visual odometry as its motion input,
    beside the same filter on white odometry noise of the same size.

    Per seed, landmarks are scattered along the true path at the density of ``setting``
    (``n_landmarks`` per ``(n_steps - 1) * step_length`` metres) and observed with its
    sensor; both inputs of one (method, seed) share the landmarks, the observations and
    the filter's random stream, so their difference is paired. ``"visual odometry"``: the
    method's increments as estimated; ``"white noise, same size"``: the true increments
    plus Gaussian noise with the method's training-drive error
    (:attr:`VODrive.motion_std`), the idealised odometry the simulations assume. The
    filter is told that error as its motion noise in both.

    Returns
    -------
    DataFrame
        One row per (method, odometry input, seed): pose RMSE of the filter and of the
        odometry alone (metres), their paired difference, the motion noise told.
    """
    T = drive.truth.shape[0]
    rows = []
    for s, m, name, n_lm, sim, r, seconds in _vo_runs(drive, seeds, setting):
        std = drive.motion_std[m]
        rows.append({"method": m, "odometry_input": name, "seed": int(s), "steps": T, "landmarks": n_lm,
                     "pose_rmse_filter_m": r.pose_rmse_filter, "pose_rmse_odometry_m": r.pose_rmse_odometry,
                     "pose_gain_m": r.pose_rmse_odometry - r.pose_rmse_filter,
                     "motion_std_dx_m": float(std[0]), "motion_std_dtheta_rad": float(std[2]),
                     "ms_per_step": 1e3 * seconds / T})
    return pd.DataFrame(rows)


def _vo_runs(drive: VODrive, seeds, setting: Setting):
    """Yield ``(seed, method, input, landmarks, simulation, result, seconds)`` for every run
    of :func:`vo_table`."""
    import dataclasses

    length = float(np.sum(np.linalg.norm(np.diff(drive.truth[:, :2], axis=0), axis=1)))
    density = setting.n_landmarks / max((setting.n_steps - 1) * setting.step_length, 1e-9)
    n_lm = max(3, int(round(density * length)))
    if setting.observation == "eq6":
        raise ValueError("vo_table runs the 'multilateration' or 'landmarks' observation, got 'eq6'")
    model = slam.RangeBearing(setting.range_std, setting.bearing_std)
    for s in seeds:
        s_world, s_noise, s_filter = np.random.SeedSequence(int(s)).spawn(3)
        lm = simulation.scatter_landmarks(drive.truth, n_lm, setting.band, rng=np.random.default_rng(s_world))
        for m, inc in drive.increments.items():
            sim = simulation.simulate(drive.truth, lm, drive.motion_std[m], model, range_std=setting.range_std,
                                      sensing_range=setting.sensing_range, fov_deg=setting.fov_deg,
                                      seed=np.random.default_rng(s_noise))
            for name, sm in ((VO_INPUTS[0], dataclasses.replace(sim, odometry=np.asarray(inc, np.float64))),
                             (VO_INPUTS[1], sim)):
                t0 = time.perf_counter()
                r = simulation.run_simulation(sm, setting.n_particles, observation=setting.observation,
                                              resample_threshold=RESAMPLING[setting.resampling],
                                              motion_noise=setting.motion_noise,
                                              seed=np.random.default_rng(s_filter))
                yield int(s), m, name, n_lm, sm, r, time.perf_counter() - t0


def figure_vo(drive: VODrive, seed: int = 0, setting: Setting = Setting()):
    """Fig 18 with real visual odometry: per method (one panel each), the true path, the
    method's visual-odometry path (blue) and the filter's path driven by it (red), with the
    simulated landmarks, for one seed."""
    runs = [(m, sim, r) for _, m, name, _, sim, r, _ in _vo_runs(drive, [seed], setting) if name == VO_INPUTS[0]]
    fig, axes = plt.subplots(1, len(runs), figsize=(3.6 * len(runs), 3.8), squeeze=False)
    for ax, (m, sim, r) in zip(axes[0], runs):
        ax.plot(sim.landmarks[:, 0], sim.landmarks[:, 1], "k+", ms=4, label="landmarks")
        plots.trajectories(ax, sim.truth, [("visual odometry", r.odometry, {"color": "b", "lw": 1.2}),
                                           ("particle filter", r.filtered, {"color": "r", "lw": 1.2})])
        plots.ground_axes(ax)
        ax.set_title(f"{m}: odometry {r.pose_rmse_odometry:.3f} m, filter {r.pose_rmse_filter:.3f} m", fontsize=9)
    axes[0][0].legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


def vo_summary(table: pd.DataFrame) -> pd.DataFrame:
    """Per (method, odometry input): mean pose RMSE of filter and odometry with 95 % t
    intervals, the paired gain (odometry minus filter) and the share of seeds the filter
    wins."""
    if table.empty:
        raise ValueError("the visual-odometry table is empty")
    out = []
    for (m, name), g in table.groupby(["method", "odometry_input"], sort=False):
        f, fh = mean_ci(g["pose_rmse_filter_m"])
        o, oh = mean_ci(g["pose_rmse_odometry_m"])
        d, dh = mean_ci(g["pose_gain_m"])
        out.append({"method": m, "odometry_input": name, "n_seeds": int(g["seed"].nunique()),
                    "pose_rmse_filter_m": f, "pose_rmse_filter_ci95_m": fh,
                    "pose_rmse_odometry_m": o, "pose_rmse_odometry_ci95_m": oh,
                    "pose_gain_m": d, "pose_gain_ci95_m": dh,
                    "filter_better_share": float(np.mean(g["pose_gain_m"] > 0)),
                    "motion_std_dx_m": float(g["motion_std_dx_m"].iloc[0]),
                    "motion_std_dtheta_rad": float(g["motion_std_dtheta_rad"].iloc[0])})
    return pd.DataFrame(out)


def _vo_tag(name: str) -> str:
    return "vo" if name == VO_INPUTS[0] else "white"


def vo_figures(summary: pd.DataFrame, drive: VODrive | None = None) -> dict:
    """Key figures of :func:`vo_summary`: per method and input, the filter's and the
    odometry's pose RMSE and the paired gain with its interval."""
    figs = {}
    for r in summary.itertuples(index=False):
        k = f"vo_{r.method}_{_vo_tag(r.odometry_input)}"
        note = f"{r.method}, {r.odometry_input}, {r.n_seeds} seeds"
        figs[f"{k}_pose_rmse_filter_m"] = figure(float(r.pose_rmse_filter_m), "m", note=f"filter; {note}")
        figs[f"{k}_pose_rmse_odometry_m"] = figure(float(r.pose_rmse_odometry_m), "m", note=f"odometry alone; {note}")
        figs[f"{k}_pose_gain_m"] = figure(float(r.pose_gain_m), "m",
                                          note=f"odometry minus filter pose RMSE, paired; {note}")
        figs[f"{k}_pose_gain_ci95_m"] = figure(float(r.pose_gain_ci95_m), "m", note="half-width of the 95% t interval")
    vo_rows = summary[summary["odometry_input"] == VO_INPUTS[0]]
    if len(vo_rows):
        figs["vo_filter_wins"] = figure(
            int(sum(_differs(r.pose_gain_m, r.pose_gain_ci95_m) > 0 for r in vo_rows.itertuples())), "methods",
            note="visual-odometry methods the filter beats (paired 95% interval of the gain above zero)")
        figs["vo_methods"] = figure(int(len(vo_rows)), "methods", note="visual-odometry methods run")
        figs["vo_n_seeds"] = figure(int(vo_rows["n_seeds"].min()), "seeds",
                                    note="landmark / sensor / filter seeds per visual-odometry method")
    if drive is not None:
        figs["vo_drive_length_m"] = figure(
            float(np.sum(np.linalg.norm(np.diff(drive.truth[:, :2], axis=0), axis=1))), "m",
            note="the synthetic drive of notebooks 04 / 05 the filter runs on")
    return figs


def vo_paragraph(figs: dict, methods) -> object:
    """The result of the visual-odometry runs, rendered from :func:`vo_figures`'s key
    figures: per method, whether the filter beats the visual odometry it is driven by
    (the paired 95 % interval of the gain above zero, below zero, or neither), and how
    the filter fares on white noise of the same size."""
    from visnav.experiments._report import paragraph

    def verdict(k: str) -> str:
        g, h = figs[f"{k}_pose_gain_m"]["value"], figs[f"{k}_pose_gain_ci95_m"]["value"]
        return {1: "beats", -1: "is worse than", 0: "cannot be told apart from"}[_differs(g, h)]

    words, parts = {}, []
    for m in methods:
        k, w = f"vo_{m}_vo", f"vo_{m}_white"
        if f"{k}_pose_gain_m" not in figs:
            continue
        words[f"{m}_vo"], words[f"{m}_white"] = verdict(k), verdict(w)
        parts.append(f"driven by `{m}` the filter ({{{k}_pose_rmse_filter_m}} m) {{{m}_vo}} the odometry alone "
                     f"({{{k}_pose_rmse_odometry_m}} m; paired gain {{{k}_pose_gain_m}} ± {{{k}_pose_gain_ci95_m}} m), "
                     f"and on white noise of the same size it {{{m}_white}} it ({{{w}_pose_rmse_filter_m}} m against "
                     f"{{{w}_pose_rmse_odometry_m}} m)")
    if not parts:
        raise ValueError("no visual-odometry figures to report")
    text = ("**Visual odometry as the motion input.** On the synthetic drive of notebooks 04 and 05 "
            "({vo_drive_length_m} m), with landmarks simulated along it, ")
    if "vo_filter_wins" in figs:
        wins, n = figs["vo_filter_wins"]["value"], figs["vo_methods"]["value"]
        words["wins"] = ("the filter beats every visual odometry it is driven by" if wins == n else
                         "the filter beats none of the visual odometries it is driven by" if wins == 0 else "")
        text += ("{wins}" if words["wins"] else
                 "the filter beats {vo_filter_wins} of the {vo_methods} visual odometries it is driven by")
        text += (": the thesis's claim that the filter improves on odometry "
                 + ("holds" if wins == n else "does not hold" if wins == 0 else "holds only in part")
                 + " with real visual odometry as the motion input. In detail, ")
    text += "; ".join(parts) + "."
    return paragraph(text, figs, **words)


# ------------------------------------------------------------------------ figures


def figure_paths(runs: list[Run]):
    """Figs 17-19, one row per run: (a) true path, (b) odometry and filtered paths,
    (c) standard deviation of the particle cloud in x and y over time."""
    fig, axes = plt.subplots(len(runs), 3, figsize=(13, 3.6 * len(runs)), squeeze=False)
    for i, run in enumerate(runs):
        sim, r = run.sim, run.result
        a, b, c = axes[i]
        plots.trajectories(a, sim.truth, truth_style={"color": "k", "lw": 1.5, "label": None})
        plots.start_end(a, sim.truth[0], sim.truth[-1], ms=6)
        a.set_title(f"a) true path: {run.path}", fontsize=9)
        b.plot(sim.landmarks[:, 0], sim.landmarks[:, 1], "k+", ms=5, label="landmarks (true)")
        seen = r.landmark_seen
        b.plot(r.landmarks[seen, 0], r.landmarks[seen, 1], "x", color="orange", ms=4, label="landmarks (filter)")
        plots.trajectories(b, None, [("odometry", r.odometry, {"color": "b", "lw": 1.2}),
                                     ("particle filter", r.filtered, {"color": "r", "lw": 1.2})])
        plots.trajectories(b, sim.truth)
        b.set_title(f"b) odometry RMSE {r.pose_rmse_odometry:.2f} m, filter {r.pose_rmse_filter:.2f} m "
                    f"({run.setting.observation})", fontsize=9)
        if i == 0:
            b.legend(fontsize=7, loc="best")
        plots.cloud_spread(c, r.cloud_std, "step", "c) particle cloud standard deviation")
        for ax in (a, b):
            plots.ground_axes(ax)
    fig.tight_layout()
    return fig


def figure_sweeps(particles: pd.DataFrame, noise: pd.DataFrame):
    """Pose RMSE against particle count and against odometry noise, per observation setting."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(11, 3.6))
    for o, g in particles.groupby("observation", sort=False):
        a.errorbar(g["n_particles"], g["pose_rmse_filter_m"], yerr=g["pose_rmse_ci95_m"], marker="o", capsize=3, label=o)
    if len(particles):
        a.axhline(particles["pose_rmse_odometry_m"].mean(), color="b", ls="--", lw=1, label="odometry")
    log_axis(a, "x", particles["n_particles"].unique() if len(particles) else None)
    a.set_xlabel("particles")
    a.set_ylabel("pose RMSE (m)")
    a.set_title("particle count (95 % CI)", fontsize=9)
    a.legend(fontsize=7)
    for o, g in noise.groupby("observation", sort=False):
        b.errorbar(g["noise_scale"], g["pose_rmse_filter_m"], yerr=g["pose_rmse_filter_ci95_m"], marker="o",
                   capsize=3, label=f"filter: {o}")
    g = noise.drop_duplicates("noise_scale")
    b.errorbar(g["noise_scale"], g["pose_rmse_odometry_m"], yerr=g["pose_rmse_odometry_ci95_m"], marker="s",
               color="b", capsize=3, ls="--", label="odometry")
    log_axis(b, "x", noise["noise_scale"].unique() if len(noise) else None)
    log_axis(b, "y")
    b.set_xlabel("odometry noise scale")
    b.set_ylabel("pose RMSE (m)")
    b.set_title("odometry noise (95 % CI)", fontsize=9)
    b.legend(fontsize=7)
    fig.tight_layout()
    return fig


def key_figures(summary_all: pd.DataFrame, observation: str, particles: pd.DataFrame | None = None) -> dict:
    """Key figures for the JSON record from :func:`summary_table` over all paths.

    ``summary_all`` has one row per observation setting (``by=("observation",)``);
    the headline figures are those of ``observation``.
    """
    row = summary_all.set_index("observation").loc[observation]
    note = f"{observation} observation; mean over seeds and paths"
    figs = {
        "pose_rmse_filter_m": figure(float(row["pose_rmse_filter_m"]), "m", note=note + f", 95% CI +/- {row['pose_rmse_filter_ci95_m']:.3f}"),
        "pose_rmse_odometry_m": figure(float(row["pose_rmse_odometry_m"]), "m", note=note + f", 95% CI +/- {row['pose_rmse_odometry_ci95_m']:.3f}"),
        "n_seeds": figure(int(row["n_seeds"]), "seeds", note="per path"),
        "landmark_rmse_filter_m": figure(float(row["landmark_rmse_filter_m"]), "m", note=note),
        "landmark_rmse_odometry_m": figure(float(row["landmark_rmse_odometry_m"]), "m",
                                           note="landmarks placed from dead reckoning at first sighting"),
        "pose_gain_m": figure(float(row["pose_gain_m"]), "m",
                              note=f"odometry minus filter pose RMSE, paired, 95% CI +/- {row['pose_gain_ci95_m']:.3f}"),
        "pose_gain_ci95_m": figure(float(row["pose_gain_ci95_m"]), "m",
                                   note="half-width of the 95% t interval of the paired pose gain"),
        "filter_better_share": figure(float(row["filter_better_share"]), "fraction",
                                      note="share of (path, seed) runs where the filter beats odometry"),
    }
    for o, r in summary_all.set_index("observation").iterrows():
        if o != observation:
            figs[f"pose_rmse_filter_{o}_m"] = figure(float(r["pose_rmse_filter_m"]), "m",
                                                     note=f"{o} observation, 95% CI +/- {r['pose_rmse_filter_ci95_m']:.3f}")
            figs[f"landmark_rmse_filter_{o}_m"] = figure(float(r["landmark_rmse_filter_m"]), "m", note=f"{o} observation")
    if particles is not None and len(particles):
        p = particles[particles["observation"] == observation]
        if len(p):
            last = p.iloc[-1]
            figs["ms_per_step_max_particles"] = figure(float(last["ms_per_step"]), "ms",
                                                       note=f"{int(last['n_particles'])} particles, whole step incl. bookkeeping")
    return figs


# ------------------------------------------------ beyond the thesis: real keypoints


@dataclass(frozen=True)
class KeypointTracks:
    """SIFT keypoints tracked through a rendered sequence, as landmark observations.

    Attributes
    ----------
    truth : (T, 3) float64
        True poses in the first frame's frame.
    vo : (T - 1, 3) float64
        Visual-odometry increments: a RANSAC rigid fit of each frame pair's matched
        ground points (the thesis's motion input); a pair without a fit repeats the
        previous increment.
    vo_ok : (T - 1,) bool
        Pairs with a fit.
    observations : list of (M_t, 2) float64
        Range (m) and bearing (rad) of each tracked keypoint's ground point, robot frame.
    ids : list of (M_t,) int64
        Track id of each observation (a track = one ground point matched through at
        least ``min_track_length`` frames).
    landmarks_true : (N, 2) float64
        Each track's true ground position: its ground points placed with the true poses
        and averaged (flat ground and an exact camera, so only keypoint localisation
        error remains).
    keypoints_per_frame : float
    matches_per_pair : float
    masks : str
        The path masks the keypoints were found in: ``"truth"`` or a detector's name.
    mask_iou : float
        Mean IoU of those masks with the rendered truth (1.0 for the truth).
    """

    truth: np.ndarray
    vo: np.ndarray
    vo_ok: np.ndarray
    observations: list
    ids: list
    landmarks_true: np.ndarray
    keypoints_per_frame: float
    matches_per_pair: float
    masks: str = "truth"
    mask_iou: float = 1.0


def _path_masks(seq, masks: str) -> tuple[list, float]:
    """Each frame's path mask: the rendered truth (``"truth"``) or a :mod:`visnav.segment`
    detector's (a name of :data:`visnav.segment.METHODS`); and the masks' mean IoU with
    the truth (1.0 for the truth)."""
    from visnav import segment

    if masks == "truth":
        return [fr.path_mask for fr in seq.frames], 1.0
    if masks not in segment.METHODS:
        raise ValueError(f"masks must be 'truth' or one of {', '.join(segment.METHODS)}, got {masks!r}")
    out, iou = [], []
    for fr in seq.frames:
        m = segment.detect(fr.rgb, masks).mask
        out.append(m)
        union = np.logical_or(m, fr.path_mask).sum()
        iou.append(np.logical_and(m, fr.path_mask).sum() / union if union else 1.0)
    return out, float(np.mean(iou))


def _ground_keypoints(seq, space: str, contrast_threshold: float, max_range_m: float,
                      path_masks: list) -> tuple[list, list]:
    """SIFT keypoints inside each frame's path mask whose ground point lies within
    ``max_range_m``, and those ground points (N_t, 2), per frame."""
    from visnav import features, geometry

    cam = seq.camera
    kps, ground = [], []
    for fr, mask in zip(seq.frames, path_masks):
        kp = features.detect_and_describe(features.to_space(fr.rgb, space), mask,
                                          contrast_threshold=contrast_threshold)
        g = geometry.image_to_ground(cam, kp.xy.astype(np.float64), above_horizon="nan") if len(kp) else np.zeros((0, 2))
        g = np.asarray(g).reshape(-1, 2)
        ok = np.all(np.isfinite(g), axis=1) & (np.hypot(g[:, 0], g[:, 1]) <= max_range_m)
        keep = np.flatnonzero(ok)
        kps.append(features.Keypoints(kp.xy[keep], kp.size[keep], kp.angle[keep], kp.response[keep],
                                      kp.descriptors[keep]))
        ground.append(g[keep])
    return kps, ground


def track_keypoints(seq, space: str = "gray", contrast_threshold: float = 0.01, ratio: float = 0.8,
                    max_range_m: float = 6.0, ransac_threshold_m: float = 0.05, min_inliers: int = 6,
                    min_track_length: int = 3, seed: int = 0, masks: str = "truth") -> KeypointTracks:
    """Detect SIFT inside each frame's path mask, track it across frames, odometry from the tracks.

    Consecutive frames are matched with a forward-backward check
    (:func:`visnav.features.match_consecutive`); a RANSAC rigid fit of the matched ground
    points gives the visual odometry, and only its inliers continue a track
    (:func:`visnav.features.chain_tracks`).

    Parameters
    ----------
    seq : visnav.synth.Sequence
        Rendered frames with their truth (path masks, camera, poses).
    space : str
        Image the keypoints are found on (:func:`visnav.features.to_space`).
    contrast_threshold : float
        SIFT contrast threshold (the synthetic ground's texture is faint).
    ratio : float
        Lowe's ratio for matching (mutual matches only).
    max_range_m : float
        Keypoints whose ground point lies farther than this are not used.
    ransac_threshold_m : float
        Inlier distance of the rigid fit; only inlier matches continue a track.
    min_inliers : int
        Fewest inliers for a visual-odometry fit.
    min_track_length : int
        Tracks seen in fewer frames are not used as landmarks.
    seed : int
        Seeds RANSAC.
    masks : str
        Where keypoints are looked for: ``"truth"`` (the rendered path masks) or the name
        of a :mod:`visnav.segment` detector run on each frame (e.g. ``"best"``, or
        ``"invariant"``, the thesis's ``detect_path``).
    """
    from visnav import features, motion

    path_masks, mask_iou = _path_masks(seq, masks)
    kps, ground = _ground_keypoints(seq, space, contrast_threshold, max_range_m, path_masks)
    T = len(kps)
    vo = np.zeros((T - 1, 3))
    vo_ok = np.zeros(T - 1, dtype=bool)
    rng = np.random.default_rng(seed)
    matches = features.match_consecutive(kps, ratio=ratio)
    links = []
    for t, m in enumerate(matches, start=1):
        inl = np.zeros(len(m), dtype=bool)
        if len(m) >= max(min_inliers, 2):
            p, q = ground[t - 1][m.pairs[:, 0]], ground[t][m.pairs[:, 1]]
            inc, inl = motion.fit_se2_ransac(p, q, ransac_threshold_m, iterations=300, rng=rng)
            if inl.sum() >= min_inliers:
                vo[t - 1], vo_ok[t - 1] = inc, True
        if not vo_ok[t - 1]:
            inl[:] = False
            vo[t - 1] = vo[t - 2] if t >= 2 else 0.0  # hold the last speed
        links.append(m.pairs[inl])  # only matches that agree with the motion continue a track
    # A landmark seen twice barely constrains the pose, and each slot costs every particle.
    track = features.chain_tracks(links, [len(k) for k in kps], min_length=min_track_length)
    n_tracks = 1 + max(int(tr.max(initial=-1)) for tr in track)
    n_matches = [len(m) for m in matches]
    truth = se2.relative(seq.poses[0], seq.poses)
    obs, ids = [], []
    sums = np.zeros((n_tracks, 2))
    counts = np.zeros(n_tracks)
    for t in range(T):
        k = track[t] >= 0
        g = ground[t][k]
        obs.append(np.column_stack([np.hypot(g[:, 0], g[:, 1]), np.arctan2(g[:, 1], g[:, 0])]) if k.any() else np.zeros((0, 2)))
        ids.append(track[t][k])
        w = slam.range_bearing_inverse(truth[t], obs[-1]) if k.any() else np.zeros((0, 2))
        np.add.at(sums, track[t][k], w)
        np.add.at(counts, track[t][k], 1.0)
    lm_true = sums / np.maximum(counts, 1.0)[:, None]
    return KeypointTracks(truth, vo, vo_ok, obs, ids, lm_true, float(np.mean([len(k) for k in kps])),
                          float(np.mean(n_matches)) if n_matches else 0.0, masks, mask_iou)


def keypoint_slam(tracks: KeypointTracks, n_particles: int = 100, motion_std=(0.003, 0.003, 0.002),
                  range_std: float = 0.05, bearing_std: float = 0.005, extra_odometry_std=(0.0, 0.0, 0.0),
                  seed: int = 0) -> dict:
    """FastSLAM on tracked keypoints with visual odometry as the motion input.

    ``extra_odometry_std`` adds Gaussian noise to every visual-odometry increment (a
    worse odometer, such as the thesis's); the filter's motion noise is then
    ``hypot(motion_std, extra_odometry_std)``. Returns a dict of the filtered and
    odometry paths (T, 3), cloud std, and the pose and landmark RMSE of the filter and
    of the odometry alone.
    """
    rng = np.random.default_rng(seed)
    extra = np.asarray(extra_odometry_std, dtype=np.float64)
    vo = tracks.vo + rng.standard_normal(tracks.vo.shape) * extra
    n_lm = max(int(tracks.landmarks_true.shape[0]), 1)
    f = slam.FastSLAM(n_particles, n_lm, motion_std=np.hypot(np.asarray(motion_std, dtype=np.float64), extra),
                      model=slam.RangeBearing(range_std, bearing_std), rng=rng)
    T = tracks.truth.shape[0]
    est, std = np.empty((T, 3)), np.empty((T, 3))
    resampled, ess = np.zeros(T, dtype=bool), np.zeros(T)
    for t in range(T):
        if t:
            f.predict(vo[t - 1])
        d = f.update(tracks.observations[t], ids=tracks.ids[t])
        resampled[t], ess[t] = d.resampled, d.ess
        e = f.estimate()
        est[t], std[t] = e.pose, e.std
    odo = se2.integrate(vo)
    e = f.estimate("best")
    seen = e.seen[: tracks.landmarks_true.shape[0]]
    lm_err = np.linalg.norm(e.landmarks[: seen.size][seen] - tracks.landmarks_true[seen], axis=1)
    # Odometry map: each track placed from its first observation with the odometry pose.
    odo_lm = np.zeros_like(tracks.landmarks_true)
    placed = np.zeros(tracks.landmarks_true.shape[0], dtype=bool)
    for t in range(T):
        ids = tracks.ids[t]
        new = ~placed[ids]
        if new.any():
            odo_lm[ids[new]] = slam.range_bearing_inverse(odo[t], tracks.observations[t][new])
            placed[ids[new]] = True
    odo_err = np.linalg.norm(odo_lm[placed] - tracks.landmarks_true[placed], axis=1)
    rm = lambda e: float(np.sqrt(np.mean(np.sum(e * e, axis=1))))  # noqa: E731
    return {
        "filtered": est, "cloud_std": std, "odometry": odo, "landmarks": e.landmarks[seen],
        "pose_rmse_filter_m": rm(est[:, :2] - tracks.truth[:, :2]),
        "pose_rmse_odometry_m": rm(odo[:, :2] - tracks.truth[:, :2]),
        "landmark_rmse_filter_m": float(np.sqrt(np.mean(lm_err**2))) if lm_err.size else 0.0,
        "landmark_rmse_odometry_m": float(np.sqrt(np.mean(odo_err**2))) if odo_err.size else 0.0,
        "n_tracks": int(tracks.landmarks_true.shape[0]),
        "resampled_share": float(resampled.mean()),
        "ess_median_share": float(np.median(ess) / n_particles),
        "drive_length_m": float(np.sum(np.linalg.norm(np.diff(tracks.truth[:, :2], axis=0), axis=1))),
    }


def keypoint_runs(seeds=range(3), n_frames: int = 60, step_m: float = 0.1, n_particles: int = 100,
                  motion_std=(0.003, 0.003, 0.002), space: str = "gray",
                  extra_odometry_std=(0.0, 0.0, 0.0), masks: str = "truth") -> list[tuple[KeypointTracks, dict]]:
    """Render a sequence per seed, track its keypoints and run the filter on them.

    ``masks`` is where keypoints are looked for (:func:`track_keypoints`): the rendered
    truth or a detector's masks.

    Each seed gives two runs on the same tracks: visual odometry as measured
    (``odometry="vo"``) and with ``extra_odometry_std`` noise added (``"vo+noise"``),
    the latter only when that noise is not zero.
    """
    from visnav import synth

    out = []
    noisy = bool(np.any(np.asarray(extra_odometry_std, dtype=np.float64) > 0))
    for s in seeds:
        seq = synth.render_sequence(n_frames=n_frames, step_m=step_m, seed=int(s))
        tr = track_keypoints(seq, space=space, seed=int(s), masks=masks)
        out.append((tr, {"seed": int(s), "odometry_input": "vo", **keypoint_slam(tr, n_particles, motion_std, seed=int(s))}))
        if noisy:
            r = keypoint_slam(tr, n_particles, motion_std, extra_odometry_std=extra_odometry_std, seed=int(s))
            out.append((tr, {"seed": int(s), "odometry_input": "vo+noise", **r}))
    return out


def keypoint_table(runs: list[tuple[KeypointTracks, dict]]) -> pd.DataFrame:
    """Filter against visual odometry alone, one row per run of :func:`keypoint_runs`."""
    rows = []
    for tr, r in runs:
        rows.append({"seed": r["seed"], "masks": tr.masks, "mask_iou": tr.mask_iou,
                     "odometry_input": r["odometry_input"], "keypoints_per_frame": tr.keypoints_per_frame,
                     "matches_per_pair": tr.matches_per_pair, "vo_ok_share": float(tr.vo_ok.mean()),
                     "n_tracks": r["n_tracks"],
                     **{key: r[key] for key in ("pose_rmse_filter_m", "pose_rmse_odometry_m",
                                          "landmark_rmse_filter_m", "landmark_rmse_odometry_m",
                                          "resampled_share", "ess_median_share", "drive_length_m")}})
    return pd.DataFrame(rows)


def figure_keypoints(runs: list[tuple[KeypointTracks, dict]]):
    """Per run: true path, visual odometry and filtered paths with the keypoint map; cloud std."""
    fig, axes = plt.subplots(len(runs), 2, figsize=(11, 3.8 * len(runs)), squeeze=False)
    for i, (tr, r) in enumerate(runs):
        a, c = axes[i]
        a.plot(tr.landmarks_true[:, 0], tr.landmarks_true[:, 1], ".", color="0.7", ms=2, label="keypoints (true)")
        a.plot(r["landmarks"][:, 0], r["landmarks"][:, 1], ".", color="orange", ms=2, label="keypoints (filter)")
        plots.trajectories(a, tr.truth, [("visual odometry", r["odometry"], {"color": "b", "lw": 1.2}),
                                         ("particle filter", r["filtered"], {"color": "r", "lw": 1.2})],
                           truth_style={"color": "k", "ls": ":", "lw": 1.2})
        plots.ground_axes(a)
        a.set_title(f"VO RMSE {r['pose_rmse_odometry_m']:.3f} m, filter {r['pose_rmse_filter_m']:.3f} m, "
                    f"{r['n_tracks']} tracks", fontsize=9)
        if i == 0:
            a.legend(fontsize=7, markerscale=4)
        plots.cloud_spread(c, r["cloud_std"], "frame")
    fig.tight_layout()
    return fig


def keypoint_figures(table: pd.DataFrame) -> dict:
    """Key figures of the keypoint runs (means over seeds), per odometry input."""
    figs = {}
    for name, g in table.groupby("odometry_input", sort=False):
        tag = "vo" if name == "vo" else "noisy_vo"
        n = int(g["seed"].nunique())
        figs[f"keypoints_{tag}_pose_rmse_filter_m"] = figure(float(g["pose_rmse_filter_m"].mean()), "m",
                                                             note=f"FastSLAM on tracked SIFT keypoints, {name} input, {n} seeds")
        figs[f"keypoints_{tag}_pose_rmse_odometry_m"] = figure(float(g["pose_rmse_odometry_m"].mean()), "m",
                                                               note=f"{name} alone, {n} seeds")
        figs[f"keypoints_{tag}_landmark_rmse_filter_m"] = figure(float(g["landmark_rmse_filter_m"].mean()), "m",
                                                                 note=f"tracked keypoints' ground positions, {name} input")
        gm, gh = mean_ci(g["pose_rmse_odometry_m"] - g["pose_rmse_filter_m"])
        figs[f"keypoints_{tag}_pose_gain_m"] = figure(gm, "m", note=f"odometry minus filter pose RMSE, paired over {n} "
                                                                    f"rendered drives, {name} input")
        figs[f"keypoints_{tag}_pose_gain_ci95_m"] = figure(gh, "m", note=f"half-width of the 95% t interval over {n} "
                                                                         "drives (0 for one drive: no interval)")
        if tag == "vo":
            figs["keypoints_n_seeds"] = figure(n, "drives", note="rendered drives of the tracked-keypoint runs")
        if "resampled_share" in g:
            figs[f"keypoints_{tag}_resampled_share"] = figure(
                float(g["resampled_share"].mean()), "fraction", note=f"frames where the filter resampled, {name} input")
            figs[f"keypoints_{tag}_ess_median_share"] = figure(
                float(g["ess_median_share"].mean()), "fraction of particles",
                note=f"median effective sample size per frame over the particle count, {name} input")
    if "drive_length_m" in table:
        figs["keypoints_drive_length_m"] = figure(float(table["drive_length_m"].mean()), "m",
                                                  note="length of each rendered drive (true path)")
    if "masks" in table and len(table):
        figs["keypoints_mask_iou"] = figure(float(table["mask_iou"].mean()), "IoU",
                                            note=f"keypoints found in {', '.join(table['masks'].unique())} path masks; "
                                                 "mean IoU of those masks with the rendered truth")
    return figs


def result_paragraph(figs: dict, masks: str | None = None) -> object:
    """The result paragraph of notebook 06 (simulation and tracked keypoints), from its key figures.

    ``masks`` names the path masks the keypoints were found in (``"truth"`` or a
    :mod:`visnav.segment` detector), said beside their mean IoU with the truth."""
    from visnav.experiments._report import paragraph

    words = {"verdict": {1: "closer to the truth than", -1: "farther from the truth than",
                         0: "not distinguishable from"}[_differs(figs["pose_gain_m"]["value"],
                                                                  figs.get("pose_gain_ci95_m", {"value": 0.0})["value"])]}
    text = ("**Result.** In simulation, with the odometry simulated and the multilateration fix on landmarks of known "
            "position as the observation (the set-up of the thesis's simulation), the filter's pose RMSE is {pose_rmse_filter_m} m "
            "against {pose_rmse_odometry_m} m for odometry alone (paired gain {pose_gain_m} ± {pose_gain_ci95_m} m "
            "over {n_seeds} seeds per path): the filter is {verdict} the odometry. Knowing the landmarks' positions "
            "makes this comparison nearly certain; the informative ones are the filter driven by real visual "
            "odometry: the visual-odometry section above and the tracked keypoints here.")
    if "keypoints_vo_pose_rmse_filter_m" in figs:
        gain_key = "keypoints_vo_pose_gain_m"
        few = figs.get("keypoints_n_seeds", {"value": 0})["value"] < 2  # one drive: no interval, no verdict
        if gain_key in figs:
            words["vo_cmp"] = "cannot be told apart from" if few else {
                1: "is closer to the truth than", -1: "is farther from the truth than",
                0: "cannot be told apart from"}[_differs(figs[gain_key]["value"],
                                                         figs["keypoints_vo_pose_gain_ci95_m"]["value"])]
        else:
            words["vo_cmp"] = "is compared with"
        where = ""
        if masks is not None and "keypoints_mask_iou" in figs:
            words["masks"] = "the rendered truth's" if masks == "truth" else f"the `{masks}` detector's"
            where = " (found in {masks} path masks, mean IoU {keypoints_mask_iou} with the truth)"
        text += (" On the tracked keypoints" + where + " of drives {keypoints_drive_length_m} m long, with the visual "
                 "odometry as measured, the filter ({keypoints_vo_pose_rmse_filter_m} m) {vo_cmp} the "
                 "odometry alone ({keypoints_vo_pose_rmse_odometry_m} m")
        if gain_key in figs:
            text += ", paired gain {keypoints_vo_pose_gain_m} ± {keypoints_vo_pose_gain_ci95_m} m, rendered drives: {keypoints_n_seeds}"
        text += "). This is the setting as measured; the one below adds noise to the odometry."
        if "keypoints_vo_resampled_share" in figs:
            text += (" The filter resampled in {keypoints_vo_resampled_share:pct} of frames, its median effective "
                     "sample size {keypoints_vo_ess_median_share:pct} of the particles.")
    if "keypoints_noisy_vo_pose_rmse_filter_m" in figs:
        if "keypoints_noisy_vo_pose_gain_m" in figs:
            few = figs.get("keypoints_n_seeds", {"value": 0})["value"] < 2
            words["noisy_cmp"] = "cannot be told apart from" if few else {
                1: "holds the path closer to the truth than", -1: "holds the path farther from the truth than",
                0: "cannot be told apart from"}[_differs(figs["keypoints_noisy_vo_pose_gain_m"]["value"],
                                                                           figs["keypoints_noisy_vo_pose_gain_ci95_m"]["value"])]
        else:
            words["noisy_cmp"] = "is compared with"
        text += (" With a worse odometer (extra noise added) the keypoint map {noisy_cmp} dead reckoning: "
                 "{keypoints_noisy_vo_pose_rmse_filter_m} m against {keypoints_noisy_vo_pose_rmse_odometry_m} m.")
    return paragraph(text, figs, **words)
