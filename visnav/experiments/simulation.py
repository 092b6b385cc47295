"""Simulated runs of the particle filter (thesis 5.4): true paths, landmarks, noisy sensors.

The experiments of notebook 06 drive :class:`visnav.slam.FastSLAM` over seeded simulations:
a true trajectory (:func:`make_path`), landmarks scattered along it
(:func:`scatter_landmarks`), noisy odometry and observations from one of the filter's
observation models (:func:`simulate`), and the filter against dead reckoning on that
simulation (:func:`run_simulation`). Frames and units are those of :mod:`visnav.slam`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from visnav import slam
from visnav._checks import check_array, check_int, check_nonnegative_vector, check_positive
from visnav.se2 import integrate, relative_unchecked, wrap_angle

__all__ = [
    "PATH_KINDS",
    "make_path",
    "reference_paths",
    "scatter_landmarks",
    "Simulation",
    "simulate",
    "SimulationResult",
    "run_simulation",
]

#: The shapes :func:`make_path` draws.
PATH_KINDS = ("straight", "curved", "loop", "s_curve")

_TWO_PI = 2.0 * np.pi


def make_path(kind: str, n_steps: int = 200, step_length: float = 0.25) -> np.ndarray:
    """A true trajectory starting at the origin heading along ``x``.

    Parameters
    ----------
    kind : {"straight", "curved", "loop", "s_curve"}
        ``"curved"`` bends left through 90 degrees at constant curvature; ``"loop"`` is a
        closed circle; ``"s_curve"`` a sinusoidal weave.
    n_steps : int
        Number of poses ``T``, ``>= 2``.
    step_length : float
        Distance between consecutive poses, metres.

    Returns
    -------
    (T, 3) float64 array
        Poses ``(x, y, theta)``, theta tangent to the path.
    """
    T = check_int(n_steps, "n_steps", minimum=2)
    ds = check_positive(step_length, "step_length")
    length = ds * (T - 1)
    s = np.arange(T) * ds
    if kind == "straight":
        heading = np.zeros(T)
    elif kind == "curved":
        heading = (np.pi / 2) * s / length
    elif kind == "loop":
        heading = _TWO_PI * s / length
    elif kind == "s_curve":
        heading = 0.6 * np.sin(_TWO_PI * 1.5 * s / length)
    else:
        raise ValueError(f"kind must be 'straight', 'curved', 'loop' or 's_curve', got {kind!r}")
    # Integrate the heading at mid-steps so a constant curvature gives an exact arc.
    mid = 0.5 * (heading[1:] + heading[:-1])
    xy = np.zeros((T, 2))
    xy[1:, 0] = np.cumsum(ds * np.cos(mid))
    xy[1:, 1] = np.cumsum(ds * np.sin(mid))
    return np.column_stack([xy, wrap_angle(heading)])


def reference_paths(n_steps: int = 200, step_length: float = 0.25) -> dict[str, np.ndarray]:
    """The named reference trajectories ``{"straight", "curved", "loop", "s_curve"}`` -> (T, 3)."""
    return {k: make_path(k, n_steps, step_length) for k in PATH_KINDS}


def scatter_landmarks(path: Any, n: int, band: float = 3.0, rng: Any = None) -> np.ndarray:
    """Scatter ``n`` landmarks uniformly along a path within ``band`` metres either side.

    Parameters
    ----------
    path : (T, 3) array_like
        Poses; landmarks are placed at a uniformly drawn arc length, offset
        perpendicular to the heading by ``U(-band, band)``.
    n : int
        Number of landmarks, ``>= 1``.
    band : float
        Half-width of the band, metres, ``> 0``.
    rng : numpy.random.Generator or int, optional

    Returns
    -------
    (n, 2) float64 array
    """
    rng = np.random.default_rng(rng)
    p = check_array(path, "path", (None, 3))
    if p.shape[0] < 2:
        raise ValueError(f"path must hold at least 2 poses, got {p.shape[0]}")
    n = check_int(n, "n", minimum=1)
    band = check_positive(band, "band")
    seg = np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    s = rng.uniform(0.0, arc[-1], n)
    x = np.interp(s, arc, p[:, 0])
    y = np.interp(s, arc, p[:, 1])
    th = np.interp(s, arc, np.unwrap(p[:, 2]))
    off = rng.uniform(-band, band, n)
    return np.column_stack([x - off * np.sin(th), y + off * np.cos(th)])


@dataclass(frozen=True)
class Simulation:
    """A seeded simulated run (thesis 5.4).

    Attributes
    ----------
    truth : (T, 3) float64 array
        True poses.
    landmarks : (N, 2) float64 array
        True landmark positions.
    odometry : (T-1, 3) float64 array
        Noisy robot-frame increments.
    observations : list of (M_t, 2) float64 arrays
        Noisy landmark observations at each pose (``observations[0]`` at the start), in
        the units of ``model``.
    ids : list of (M_t,) int64 arrays
        The landmark observed by each row.
    ranges : list of (M_t,) float64 arrays
        Noisy ranges to the same landmarks (the multilateration observation).
    model : visnav.slam.RangeBearing or visnav.slam.GroundPlane
    odometry_std : (3,) float64 array
    range_std : float
    """

    truth: np.ndarray
    landmarks: np.ndarray
    odometry: np.ndarray
    observations: list
    ids: list
    ranges: list
    model: Any
    odometry_std: np.ndarray
    range_std: float


def simulate(
    truth: Any,
    landmarks: Any,
    odometry_std: Any = (0.02, 0.01, 0.01),
    model: slam.RangeBearing | slam.GroundPlane | None = None,
    range_std: float = 0.1,
    sensing_range: float = 5.0,
    fov_deg: float = 360.0,
    seed: Any = None,
    observation_noise: str = "sensor",
    camera: Any = None,
) -> Simulation:
    """Noisy odometry and landmark observations along a true trajectory, from one seed.

    Parameters
    ----------
    truth : (T, 3) array_like
        True poses (e.g. :func:`make_path`, or a synthetic world's truth poses).
    landmarks : (N, 2) array_like
        True landmark positions.
    odometry_std : (3,) array_like
        Gaussian noise of each increment ``(dx [m], dy [m], dtheta [rad])``.
    model : visnav.slam.RangeBearing or visnav.slam.GroundPlane, optional
        Observation model and its noise (default :class:`visnav.slam.RangeBearing`).
    range_std : float
        Noise of the separate range measurements used for multilateration, metres.
    sensing_range : float
        Landmarks farther than this (metres) are not seen.
    fov_deg : float
        Full field of view centred on the heading, degrees, in ``(0, 360]``.
    seed : int or numpy.random.Generator, optional
    observation_noise : {"sensor", "xy"}
        ``"sensor"``: each observation carries the model's own noise (range and bearing,
        or image radius and angle) and each multilateration range its ``range_std``.
        ``"xy"``: the thesis's 5.4, "Gaussian observation noise was added to simulate actual
        measurements in x and y directions": each sighting of a landmark is its position
        plus Gaussian noise of ``range_std`` in world x and in world y, and both the
        model's observation and the multilateration range are computed from that noisy
        position (no further noise).
    camera : visnav.geometry.Camera, optional
        Render the observations through this camera instead of ``model``: each landmark
        in view (in front, inside the image, within ``sensing_range``) is projected
        through the camera's true ground homography to a pixel, and the observation is
        that pixel's image polar coordinates about the bottom-centre pixel
        (:func:`visnav.slam.image_polar`) plus the noise of ``model`` (a
        :class:`visnav.slam.GroundPlane`), or, with ``observation_noise="xy"``, of the
        sighted position noisy in x and y and no pixel noise. The filter then reads them
        with ``model``, the thesis's eq 6, which only approximates the perspective.

    Returns
    -------
    Simulation
    """
    if observation_noise not in ("sensor", "xy"):
        raise ValueError(f"observation_noise must be 'sensor' or 'xy', got {observation_noise!r}")
    rng = np.random.default_rng(seed)
    X = check_array(truth, "truth", (None, 3))
    if X.shape[0] < 2:
        raise ValueError(f"truth must hold at least 2 poses, got {X.shape[0]}")
    lm = check_array(landmarks, "landmarks", (None, 2))
    sd = check_nonnegative_vector(odometry_std, "odometry_std", 3)
    model = slam.RangeBearing() if model is None else model
    rs = check_positive(range_std, "range_std")
    rmax = check_positive(sensing_range, "sensing_range")
    fov = check_positive(fov_deg, "fov_deg")
    if fov > 360.0:
        raise ValueError(f"fov_deg must be in (0, 360], got {fov_deg!r}")
    odo = relative_unchecked(X[:-1], X[1:]) + rng.standard_normal((X.shape[0] - 1, 3)) * sd
    odo[:, 2] = wrap_angle(odo[:, 2])
    rb = slam.range_bearing_predict(X[:, None, :], lm[None, :, :])  # (T, N, 2)
    visible = (rb[..., 0] <= rmax) & (rb[..., 0] > 1e-6) & (np.abs(rb[..., 1]) <= np.radians(fov) / 2)
    if camera is not None:
        if not isinstance(model, slam.GroundPlane):
            raise ValueError(f"a camera renders image observations for a GroundPlane model, got {type(model).__name__}")
        from visnav import geometry

        sighted = lm[None, :, :]
        if observation_noise == "xy":  # the sighted position carries the noise, the pixel none
            sighted = sighted + rng.standard_normal((X.shape[0],) + lm.shape) * rs
        dx, dy = sighted[..., 0] - X[:, None, 0], sighted[..., 1] - X[:, None, 1]
        c, s = np.cos(X[:, None, 2]), np.sin(X[:, None, 2])
        fwd, left = c * dx + s * dy, -s * dx + c * dy  # robot frame: forward, left
        T, N = fwd.shape
        pts = np.column_stack([fwd.ravel(), left.ravel()])
        uv = np.full((T * N, 2), np.nan)
        ahead = pts[:, 0] > 0.05
        uv[ahead] = geometry.ground_to_image(camera, pts[ahead], behind="nan")
        inside = (np.isfinite(uv).all(axis=1) & (uv[:, 0] >= 0) & (uv[:, 0] <= camera.width - 1)
                  & (uv[:, 1] >= 0) & (uv[:, 1] <= camera.height - 1))
        visible = inside.reshape(T, N) & (rb[..., 0] <= rmax)
        zall = np.zeros((T * N, 2))
        zall[inside] = slam.image_polar(uv[inside], (camera.height, camera.width))
        zall = zall.reshape(T, N, 2)
        if observation_noise != "xy":
            zall = zall + rng.standard_normal((T, N, 2)) * np.sqrt(np.diag(model.noise_cov))
        rall = np.abs(rb[..., 0] + rng.standard_normal(rb.shape[:2]) * rs)
    elif observation_noise == "xy":
        seen = lm[None, :, :] + rng.standard_normal((X.shape[0],) + lm.shape) * rs  # (T, N, 2) noisy positions
        zall = model.predict(X[:, None, :], seen)
        rall = np.hypot(seen[..., 0] - X[:, None, 0], seen[..., 1] - X[:, None, 1])
    else:
        zall = model.predict(X[:, None, :], lm[None, :, :])
        noise = rng.standard_normal(zall.shape) * np.sqrt(np.diag(model.noise_cov))
        zall = zall + noise
        rall = np.abs(rb[..., 0] + rng.standard_normal(rb.shape[:2]) * rs)
    zall[..., 0] = np.abs(zall[..., 0])  # a range or radius is never negative
    zall[..., 1] = wrap_angle(zall[..., 1])
    obs, ids, rng_list = [], [], []
    for t in range(X.shape[0]):
        k = np.flatnonzero(visible[t])
        obs.append(zall[t, k])
        ids.append(k.astype(np.int64))
        rng_list.append(rall[t, k])
    return Simulation(X, lm, odo, obs, ids, rng_list, model, sd, rs)


@dataclass(frozen=True)
class SimulationResult:
    """The filter and dead reckoning on one :class:`Simulation`.

    Attributes
    ----------
    filtered : (T, 3) float64 array
        Mean pose of the cloud after each step.
    cloud_std : (T, 3) float64 array
        Weighted standard deviation of the cloud per axis after each step's update (and
        its resampling, when the step resampled).
    odometry : (T, 3) float64 array
        Dead-reckoned poses.
    landmarks : (N, 2) float64 array
        Estimated landmarks (best particle), matched to the truth rows; rows never seen
        are NaN-free zeros with ``landmark_seen`` False.
    landmark_seen : (N,) bool array
    pose_rmse_filter : float
        RMS position error of ``filtered`` against the truth, metres.
    pose_rmse_odometry : float
        RMS position error of dead reckoning, metres.
    landmark_rmse : float
        RMS position error of the seen landmarks, metres (0.0 if none was seen).
    landmark_rmse_odometry : float
        RMS error of the same landmarks placed by dead reckoning from their first sighting.
    n_resampled : int
        Steps that resampled.
    n_weight_resets : int
        Steps whose weights all underflowed.
    """

    filtered: np.ndarray
    cloud_std: np.ndarray
    odometry: np.ndarray
    landmarks: np.ndarray
    landmark_seen: np.ndarray
    pose_rmse_filter: float
    pose_rmse_odometry: float
    landmark_rmse: float
    landmark_rmse_odometry: float
    n_resampled: int
    n_weight_resets: int


def run_simulation(
    sim: Simulation,
    n_particles: int = 100,
    observation: Literal["landmarks", "multilateration"] = "landmarks",
    association: Literal["known", "nearest"] = "known",
    motion_std: Any = None,
    resample_threshold: float = 0.5,
    motion_noise: Literal["increment", "xy"] = "increment",
    seed: Any = None,
) -> SimulationResult:
    """Run :class:`visnav.slam.FastSLAM` and dead reckoning over a :class:`Simulation`.

    Parameters
    ----------
    sim : Simulation
    n_particles : int
    observation : {"landmarks", "multilateration"}
        ``"landmarks"``: FastSLAM proper, weights from the landmark observations against
        each particle's own map. ``"multilateration"`` (thesis 5.4): weights from a
        least-squares position fix on the ranges to the (known) landmarks seen, when at
        least three are seen; the landmark EKFs are still updated from the observations,
        without reweighting, so a map is built.
    association : {"known", "nearest"}
    motion_std : (3,) array_like, optional
        The filter's motion noise; defaults to the simulation's odometry noise.
    resample_threshold : float
        Resample when the effective sample size falls below this share of the particles;
        ``1.0`` resamples at every step whose weights are not uniform (the thesis's 4.4).
    motion_noise : {"increment", "xy"}
        Where the filter's motion noise goes. ``"increment"``: on each robot-frame odometry
        increment (dx, dy, dtheta), our default. ``"xy"`` (the thesis's 5.4, noise "in x and
        y directions"): the increment's translation noise is added to each particle's
        world ``x`` and ``y`` instead, each axis with std ``hypot(sdx, sdy) / sqrt(2)`` (the
        same positional variance), the heading noise staying on the increment.
    seed : int or numpy.random.Generator, optional
        Seeds the filter.

    Returns
    -------
    SimulationResult
    """
    if observation not in ("landmarks", "multilateration"):
        raise ValueError(f"observation must be 'landmarks' or 'multilateration', got {observation!r}")
    if motion_noise not in ("increment", "xy"):
        raise ValueError(f"motion_noise must be 'increment' or 'xy', got {motion_noise!r}")
    N = sim.landmarks.shape[0]
    T = sim.truth.shape[0]
    ms = check_nonnegative_vector(sim.odometry_std if motion_std is None else motion_std, "motion_std", 3)
    xy_std = 0.0
    if motion_noise == "xy":
        xy_std = float(np.hypot(ms[0], ms[1]) / np.sqrt(2.0))
        ms = np.array([0.0, 0.0, ms[2]])
    # The nearest-neighbour filter may create a few spurious landmarks; give it headroom.
    cap = N if association == "known" else 2 * N + 16
    f = slam.FastSLAM(
        n_particles, cap, motion_std=ms, model=sim.model, association=association,
        resample_threshold=resample_threshold, initial_pose=sim.truth[0], rng=seed,
    )
    est = np.empty((T, 3))
    std = np.empty((T, 3))
    n_res = n_reset = 0
    mlat = slam.Multilateration(sim.range_std)
    for t in range(T):
        if t > 0:
            f.predict(sim.odometry[t - 1])
            if xy_std > 0:
                f.poses[:, :2] += f.rng.standard_normal((f.n_particles, 2)) * xy_std
        d = _observe(f, sim, t, observation, mlat)
        n_res += d.resampled
        n_reset += d.weights_reset
        e = f.estimate()
        est[t], std[t] = e.pose, e.std
    odo = integrate(sim.odometry, sim.truth[0])
    lm, seen = _matched_landmarks(sim, f.estimate("best"), association)
    err_lm = np.linalg.norm(lm - sim.landmarks, axis=1)[seen]
    odo_lm, ever = _dead_reckoned_landmarks(sim, odo)
    err_odo_lm = np.linalg.norm(odo_lm - sim.landmarks, axis=1)[ever]
    return SimulationResult(
        filtered=est,
        cloud_std=std,
        odometry=odo,
        landmarks=lm,
        landmark_seen=seen,
        pose_rmse_filter=_rmse(est[:, :2] - sim.truth[:, :2]),
        pose_rmse_odometry=_rmse(odo[:, :2] - sim.truth[:, :2]),
        landmark_rmse=_rmse(err_lm) if err_lm.size else 0.0,
        landmark_rmse_odometry=_rmse(err_odo_lm) if err_odo_lm.size else 0.0,
        n_resampled=int(n_res),
        n_weight_resets=int(n_reset),
    )


def _observe(f: slam.FastSLAM, sim: Simulation, t: int, observation: str,
             mlat: slam.Multilateration) -> slam.StepDiagnostics:
    """Step ``t``'s update: FastSLAM on the landmarks, or (multilateration) the landmark
    EKFs without reweighting and the weights from a position fix on three or more ranges."""
    z, ids = sim.observations[t], sim.ids[t]
    if observation == "landmarks":
        return f.update(z, ids=ids)
    f.update(z, ids=ids, reweight=False)
    if ids.size < 3:
        return slam.StepDiagnostics()
    try:
        fix = mlat.inverse(sim.landmarks[ids], sim.ranges[t])
    except ValueError:
        return slam.StepDiagnostics()  # collinear anchors: no fix this step
    return f.update_position(fix.position, fix.covariance)


def _matched_landmarks(sim: Simulation, e: slam.Estimate, association: str) -> tuple[np.ndarray, np.ndarray]:
    """The filter's landmarks in the rows of the true ones (N, 2), and which were seen (N,)."""
    if association == "known":
        return e.landmarks, e.seen
    # Match each true landmark that was ever observed to the nearest estimated one.
    N = sim.landmarks.shape[0]
    lm = np.zeros((N, 2))
    seen = np.zeros(N, dtype=bool)
    have = e.landmarks[e.seen]
    if have.shape[0]:
        d = np.linalg.norm(sim.landmarks[:, None, :] - have[None], axis=2)
        lm = have[np.argmin(d, axis=1)]
        seen[np.concatenate(sim.ids)] = True
    return lm, seen


def _dead_reckoned_landmarks(sim: Simulation, odo: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each landmark placed from its first sighting with the dead-reckoned pose (N, 2), and
    which landmarks were ever seen (N,)."""
    N = sim.landmarks.shape[0]
    first = {}
    for t in range(len(sim.ids)):
        for row, k in enumerate(sim.ids[t]):
            first.setdefault(int(k), (t, row))
    odo_lm = np.zeros((N, 2))
    for k, (t, row) in first.items():
        odo_lm[k] = sim.model.inverse(odo[t], sim.observations[t][row])
    ever = np.zeros(N, dtype=bool)
    ever[list(first)] = True
    return odo_lm, ever


def _rmse(e: np.ndarray) -> float:
    e = np.asarray(e, dtype=np.float64)
    if e.ndim == 2:
        return float(np.sqrt(np.mean(np.sum(e * e, axis=1))))
    return float(np.sqrt(np.mean(e * e)))
