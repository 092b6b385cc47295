"""Particle-filter SLAM: FastSLAM 1.0 over SE(2) poses with one EKF per landmark.

Thesis sections 4.4 (particle filter), 4.5.1 (localisation) and 5.4 (simulation with a
multilateration position fix as the observation); Montemerlo et al. 2002 for FastSLAM.

Frames and units
----------------
World and robot frames are right-handed and planar: ``x`` forward, ``y`` to the left,
``theta`` counter-clockwise from the world ``x`` axis; metres and radians. A pose is
``(x, y, theta)``; an odometry increment ``(dx, dy, dtheta)`` is expressed in the robot
frame of the pose it starts from.

State
-----
A :class:`FastSLAM` filter holds its particles as arrays, never as Python objects:

``poses``        (P, 3) float64, one pose per particle;
``means``        (P, L, 2) float64, landmark means in the world frame (metres);
``covs``         (P, L, 2, 2) float64, landmark covariances;
``seen``         (P, L) bool, whether landmark slot ``j`` of particle ``p`` is in use;
``log_weights``  (P,) float64, normalised so that ``logsumexp(log_weights) == 0``.

Every step is vectorised over particles and over the landmarks observed in the step;
the landmark EKFs live in copy-on-write blocks shared between particles, updated by the
compiled loops of :mod:`visnav._slam_kernels`.

Observation models
------------------
Each model is a small set of pure functions (``*_predict``, ``*_jacobian``,
``*_inverse``) and a frozen dataclass holding its noise that the filter calls:

:class:`RangeBearing`
    ``z = (range [m], bearing [rad])`` of a landmark in the robot frame.
:class:`GroundPlane`
    the thesis's image-plane placement (eq 6), ``z = (r [px], theta [rad])`` measured
    in the image with the robot at the bottom centre (see :func:`ground_plane_predict`).
:class:`Multilateration`
    ranges to several *known* landmarks; its inverse is a least-squares position fix of
    the robot with a covariance (:func:`multilaterate`), the thesis's 5.4 observation,
    used by :meth:`FastSLAM.update_position`.

References
----------
.. [1] M. Montemerlo, S. Thrun, D. Koller, B. Wegbreit, "FastSLAM: A factored solution
   to the simultaneous localization and mapping problem", AAAI 2002.
.. [2] S. Thrun, W. Burgard, D. Fox, "Probabilistic Robotics", MIT Press 2005,
   ch. 4.3 (low-variance resampling) and ch. 13 (FastSLAM).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from visnav._checks import check_array, check_int, check_nonnegative_vector, check_positive
from visnav.se2 import compose_unchecked, wrap_angle

__all__ = [
    "range_bearing_predict",
    "range_bearing_jacobian",
    "range_bearing_inverse",
    "ground_plane_predict",
    "ground_plane_jacobian",
    "ground_plane_inverse",
    "image_polar",
    "multilateration_predict",
    "multilateration_jacobian",
    "multilaterate",
    "RangeBearing",
    "GroundPlane",
    "Multilateration",
    "PositionFix",
    "normalize_log_weights",
    "effective_sample_size",
    "systematic_resample",
    "StepDiagnostics",
    "Estimate",
    "FastSLAM",
]

_TWO_PI = 2.0 * np.pi
_LOG_TWO_PI = float(np.log(_TWO_PI))
# Below this distance (metres) a landmark is treated as on top of the robot, where the
# bearing is undefined; predictions clamp to it instead of dividing by zero.
_MIN_RANGE = 1e-9


# --------------------------------------------------------------- observation models


def _robot_frame(poses: np.ndarray, landmarks: np.ndarray) -> tuple[np.ndarray, ...]:
    """World-frame differences and robot-frame offsets of landmarks; all broadcast."""
    dx = landmarks[..., 0] - poses[..., 0]
    dy = landmarks[..., 1] - poses[..., 1]
    c, s = np.cos(poses[..., 2]), np.sin(poses[..., 2])
    fwd = c * dx + s * dy
    left = -s * dx + c * dy
    return dx, dy, fwd, left


def range_bearing_predict(poses: Any, landmarks: Any) -> np.ndarray:
    """Range (m) and bearing (rad, counter-clockwise from the robot's forward axis).

    Parameters
    ----------
    poses : (..., 3) array_like
        Robot poses ``(x, y, theta)``.
    landmarks : (..., 2) array_like
        World positions, broadcast against ``poses[..., :2]``.

    Returns
    -------
    (..., 2) float64 array
        ``(range, bearing)`` with bearing in ``[-pi, pi)``.

    Examples
    --------
    >>> range_bearing_predict([0.0, 0.0, np.pi / 2], [0.0, 2.0]).round(6).tolist()
    [2.0, 0.0]
    """
    p = np.asarray(poses, dtype=np.float64)
    m = np.asarray(landmarks, dtype=np.float64)
    _, _, fwd, left = _robot_frame(p, m)
    return np.stack([np.hypot(fwd, left), np.arctan2(left, fwd)], axis=-1)


def range_bearing_jacobian(poses: Any, landmarks: Any) -> np.ndarray:
    """Jacobian of :func:`range_bearing_predict` with respect to the landmark; (..., 2, 2).

    Rows are ``(range, bearing)``, columns the landmark's world ``(x, y)``.
    """
    p = np.asarray(poses, dtype=np.float64)
    m = np.asarray(landmarks, dtype=np.float64)
    dx, dy, _, _ = _robot_frame(p, m)
    q = np.maximum(dx * dx + dy * dy, _MIN_RANGE**2)
    rho = np.sqrt(q)
    row0 = np.stack([dx / rho, dy / rho], axis=-1)
    row1 = np.stack([-dy / q, dx / q], axis=-1)
    return np.stack([row0, row1], axis=-2)


def range_bearing_inverse(poses: Any, z: Any) -> np.ndarray:
    """World position of a landmark seen at ``z = (range, bearing)`` from ``poses``; (..., 2)."""
    p = np.asarray(poses, dtype=np.float64)
    z = np.asarray(z, dtype=np.float64)
    a = p[..., 2] + z[..., 1]
    return np.stack([p[..., 0] + z[..., 0] * np.cos(a), p[..., 1] + z[..., 0] * np.sin(a)], axis=-1)


def ground_plane_predict(poses: Any, landmarks: Any, exponent: float = 1.2, scale: float = 1.0) -> np.ndarray:
    """Image polar coordinates ``(r [px], theta [rad])`` of a ground landmark (thesis eq 6).

    The image frame has its origin at the bottom-centre pixel, where the thesis places
    the robot; ``u`` points to the right of the image and ``v`` up the image (towards
    the horizon), both in pixels. ``r = hypot(u, v)`` and ``theta = atan2(u, v)`` is the
    angle between the keypoint and the image's vertical centreline, positive to the
    right. Eq 6 linearises the ground plane as a ground distance of
    ``scale * r ** exponent`` metres along the direction ``theta``, so in the robot frame
    (``x`` forward, ``y`` left) the keypoint lies at
    ``scale * r**exponent * (cos theta, -sin theta)``.

    The thesis writes eq 6 as ``x_i = X_t + r**(6/5) [sin theta, cos theta]``, which is
    this model with the robot heading along the world ``y`` axis (``theta_robot = pi/2``)
    and ``scale = 1``; here the offset is rotated by the robot heading.

    Parameters
    ----------
    poses : (..., 3) array_like
        Robot poses.
    landmarks : (..., 2) array_like
        World positions (metres).
    exponent : float
        The thesis's 6/5: ground distance grows as ``r ** exponent``.
    scale : float
        Metres per ``pixel ** exponent``.

    Returns
    -------
    (..., 2) float64 array
        ``(r, theta)``.
    """
    rb = range_bearing_predict(poses, landmarks)
    r = (np.maximum(rb[..., 0], _MIN_RANGE) / scale) ** (1.0 / exponent)
    return np.stack([r, -rb[..., 1]], axis=-1)


def ground_plane_jacobian(poses: Any, landmarks: Any, exponent: float = 1.2, scale: float = 1.0) -> np.ndarray:
    """Jacobian of :func:`ground_plane_predict` with respect to the landmark; (..., 2, 2)."""
    p = np.asarray(poses, dtype=np.float64)
    m = np.asarray(landmarks, dtype=np.float64)
    h = range_bearing_jacobian(p, m)
    rho = np.maximum(range_bearing_predict(p, m)[..., 0], _MIN_RANGE)
    r = (rho / scale) ** (1.0 / exponent)
    # r = (rho / s)^(1/k)  =>  dr/drho = r / (k rho); theta = -bearing.
    out = np.empty_like(h)
    out[..., 0, :] = h[..., 0, :] * (r / (exponent * rho))[..., None]
    out[..., 1, :] = -h[..., 1, :]
    return out


def ground_plane_inverse(poses: Any, z: Any, exponent: float = 1.2, scale: float = 1.0) -> np.ndarray:
    """World position of a keypoint at image polar ``z = (r, theta)`` seen from ``poses``; (..., 2)."""
    z = np.asarray(z, dtype=np.float64)
    rho = scale * np.maximum(z[..., 0], 0.0) ** exponent
    return range_bearing_inverse(poses, np.stack([rho, -z[..., 1]], axis=-1))


def image_polar(points: Any, image_shape: tuple[int, int]) -> np.ndarray:
    """Polar coordinates ``(r [px], theta [rad])`` of pixels about the bottom-centre pixel.

    Parameters
    ----------
    points : (N, 2) array_like
        Pixel positions as ``(x, y)`` = (column, row), OpenCV's keypoint order.
    image_shape : (int, int)
        ``(H, W)`` of the image.

    Returns
    -------
    (N, 2) float64 array
        ``r = hypot(u, v)`` and ``theta = atan2(u, v)`` with ``u = x - (W - 1) / 2`` to the
        right and ``v = (H - 1) - y`` up the image, as :func:`ground_plane_predict` uses.
    """
    pts = check_array(points, "points", (None, 2))
    h, w = int(image_shape[0]), int(image_shape[1])
    u = pts[:, 0] - (w - 1) / 2.0
    v = (h - 1) - pts[:, 1]
    return np.stack([np.hypot(u, v), np.arctan2(u, v)], axis=-1)


def multilateration_predict(poses: Any, anchors: Any) -> np.ndarray:
    """Ranges (m) from robot positions to known landmarks.

    Parameters
    ----------
    poses : (..., 2) or (..., 3) array_like
        Robot positions (a heading, if given, is ignored).
    anchors : (K, 2) array_like
        Known landmark positions.

    Returns
    -------
    (..., K) float64 array
    """
    p = np.asarray(poses, dtype=np.float64)[..., None, :2]
    a = np.asarray(anchors, dtype=np.float64)
    return np.linalg.norm(a - p, axis=-1)


def multilateration_jacobian(poses: Any, anchors: Any) -> np.ndarray:
    """Jacobian of :func:`multilateration_predict` with respect to the robot position; (..., K, 2)."""
    p = np.asarray(poses, dtype=np.float64)[..., None, :2]
    a = np.asarray(anchors, dtype=np.float64)
    d = p - a
    return d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), _MIN_RANGE)


@dataclass(frozen=True)
class PositionFix:
    """A least-squares robot position from ranges to known landmarks.

    Attributes
    ----------
    position : (2,) float64 array
        World ``(x, y)``, metres.
    covariance : (2, 2) float64 array
        ``range_std**2 (J^T J)^-1`` at the solution, m^2.
    rms_residual : float
        Root-mean-square range residual at the solution, metres.
    n_anchors : int
        Number of ranges used.
    """

    position: np.ndarray
    covariance: np.ndarray
    rms_residual: float
    n_anchors: int


def multilaterate(anchors: Any, ranges: Any, range_std: float, iterations: int = 10) -> PositionFix:
    """Position of the robot from ranges to three or more known landmarks.

    A linear solution (each squared-range equation minus their mean) starts a few
    Gauss-Newton steps on the range residuals; the covariance is the Gauss-Newton one,
    ``range_std**2 (J^T J)^-1``.

    Parameters
    ----------
    anchors : (K, 2) array_like
        Known landmark positions, ``K >= 3``, not all on one line.
    ranges : (K,) array_like
        Measured ranges, metres, ``>= 0``.
    range_std : float
        Standard deviation of one range measurement, metres, ``> 0``.
    iterations : int
        Gauss-Newton steps after the linear solution.

    Returns
    -------
    PositionFix

    Raises
    ------
    ValueError
        Fewer than three anchors, mismatched shapes, negative ranges, or anchors so close
        to collinear that the position is not determined.
    """
    a = check_array(anchors, "anchors", (None, 2))
    r = check_array(ranges, "ranges", (a.shape[0],))
    sigma = check_positive(range_std, "range_std")
    if a.shape[0] < 3:
        raise ValueError(f"anchors must hold at least 3 landmarks for a 2-D position fix, got {a.shape[0]}")
    if np.any(r < 0):
        raise ValueError(f"ranges must be >= 0, got a minimum of {r.min()!r}")
    # Linear start: |p|^2 - 2 a_i.p + |a_i|^2 = r_i^2; subtracting the mean removes |p|^2.
    # Two unknowns: every least-squares solve below is a 2x2 normal-equation solve.
    sq = np.sum(a * a, axis=1) - r * r
    A = 2.0 * (a - a.mean(axis=0))
    AtA = A.T @ A
    ev = np.linalg.eigvalsh(AtA)  # squared singular values of A
    if ev[0] <= 1e-18 * max(ev[1], 1e-300):
        raise ValueError("anchors must not all lie on one line, or the position fix is not determined")
    p = _solve2(AtA, A.T @ (sq - sq.mean()))
    for _ in range(int(iterations)):
        d = p - a
        dist = np.sqrt(np.einsum("ki,ki->k", d, d))
        J = d / np.maximum(dist, _MIN_RANGE)[:, None]
        step = _solve2(J.T @ J, J.T @ (r - dist))
        p = p + step
        if step[0] * step[0] + step[1] * step[1] < 1e-24:
            break
    J = multilateration_jacobian(p, a)
    JtJ = J.T @ J
    if np.linalg.cond(JtJ) > 1e12:
        raise ValueError("anchors must not all lie on one line as seen from the robot, or the position fix is not determined")
    cov = sigma**2 * _inv2(JtJ)
    res = r - multilateration_predict(p, a)
    return PositionFix(p, 0.5 * (cov + cov.T), float(np.sqrt(np.mean(res**2))), int(a.shape[0]))


def _solve2(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Solve the 2x2 system ``M x = v`` by Cramer's rule.

    Raises ValueError when ``M`` is singular (or not finite): for multilateration that means
    the anchors are collinear as seen from the estimate, so the position is not determined.
    """
    det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
    if not (np.isfinite(det) and det != 0.0):
        raise ValueError("the anchors are collinear as seen from the position estimate, so the position fix is not determined")
    return np.array([M[1, 1] * v[0] - M[0, 1] * v[1], M[0, 0] * v[1] - M[1, 0] * v[0]]) / det


@dataclass(frozen=True)
class RangeBearing:
    """Range-bearing sensor with independent Gaussian noise.

    Attributes
    ----------
    range_std : float
        Metres.
    bearing_std : float
        Radians.
    """

    range_std: float = 0.1
    bearing_std: float = 0.02

    def __post_init__(self) -> None:
        check_positive(self.range_std, "range_std")
        check_positive(self.bearing_std, "bearing_std")

    @property
    def noise_cov(self) -> np.ndarray:
        """(2, 2) measurement covariance."""
        return np.diag([self.range_std**2, self.bearing_std**2])

    def predict(self, poses: Any, landmarks: Any) -> np.ndarray:
        return range_bearing_predict(poses, landmarks)

    def jacobian(self, poses: Any, landmarks: Any) -> np.ndarray:
        return range_bearing_jacobian(poses, landmarks)

    def inverse(self, poses: Any, z: Any) -> np.ndarray:
        return range_bearing_inverse(poses, z)

    def residual(self, z: Any, zhat: Any) -> np.ndarray:
        """``z - zhat`` with the bearing difference wrapped; (..., 2)."""
        d = np.asarray(z, dtype=np.float64) - np.asarray(zhat, dtype=np.float64)
        return np.stack([d[..., 0], wrap_angle(d[..., 1])], axis=-1)

    def validate(self, z: np.ndarray) -> None:
        if np.any(z[:, 0] < 0):
            raise ValueError(f"observed ranges must be >= 0, got a minimum of {z[:, 0].min()!r}")


@dataclass(frozen=True)
class GroundPlane:
    """The thesis's image-plane keypoint placement (eq 6) with Gaussian noise.

    See :func:`ground_plane_predict` for the image frame.

    Attributes
    ----------
    r_std : float
        Noise of the radial image distance, pixels.
    theta_std : float
        Noise of the angle from the image centreline, radians.
    exponent : float
        Ground distance grows as ``r ** exponent`` (the thesis's 6/5).
    scale : float
        Metres per ``pixel ** exponent``.
    """

    r_std: float = 2.0
    theta_std: float = 0.02
    exponent: float = 1.2
    scale: float = 1.0

    def __post_init__(self) -> None:
        check_positive(self.r_std, "r_std")
        check_positive(self.theta_std, "theta_std")
        check_positive(self.exponent, "exponent")
        check_positive(self.scale, "scale")

    @property
    def noise_cov(self) -> np.ndarray:
        """(2, 2) measurement covariance."""
        return np.diag([self.r_std**2, self.theta_std**2])

    def predict(self, poses: Any, landmarks: Any) -> np.ndarray:
        return ground_plane_predict(poses, landmarks, self.exponent, self.scale)

    def jacobian(self, poses: Any, landmarks: Any) -> np.ndarray:
        return ground_plane_jacobian(poses, landmarks, self.exponent, self.scale)

    def inverse(self, poses: Any, z: Any) -> np.ndarray:
        return ground_plane_inverse(poses, z, self.exponent, self.scale)

    def residual(self, z: Any, zhat: Any) -> np.ndarray:
        """``z - zhat`` with the angle difference wrapped; (..., 2)."""
        d = np.asarray(z, dtype=np.float64) - np.asarray(zhat, dtype=np.float64)
        return np.stack([d[..., 0], wrap_angle(d[..., 1])], axis=-1)

    def validate(self, z: np.ndarray) -> None:
        if np.any(z[:, 0] < 0):
            raise ValueError(f"observed image radii must be >= 0, got a minimum of {z[:, 0].min()!r}")


@dataclass(frozen=True)
class Multilateration:
    """Ranges to known landmarks; its inverse is a position fix (thesis 5.4).

    Attributes
    ----------
    range_std : float
        Noise of one range, metres.
    """

    range_std: float = 0.1

    def __post_init__(self) -> None:
        check_positive(self.range_std, "range_std")

    def predict(self, poses: Any, anchors: Any) -> np.ndarray:
        return multilateration_predict(poses, anchors)

    def jacobian(self, poses: Any, anchors: Any) -> np.ndarray:
        return multilateration_jacobian(poses, anchors)

    def inverse(self, anchors: Any, ranges: Any) -> PositionFix:
        return multilaterate(anchors, ranges, self.range_std)


# ----------------------------------------------------------------------- weights


def normalize_log_weights(log_weights: Any) -> tuple[np.ndarray, bool]:
    """Normalise log weights so they sum to one in linear space (log-sum-exp).

    Parameters
    ----------
    log_weights : (P,) array_like
        Unnormalised log weights; ``-inf`` is a zero weight. NaN is refused: it means a
        likelihood went wrong upstream, and treating it as any weight would hide that.

    Returns
    -------
    log_weights : (P,) float64 array
        Normalised.
    reset : bool
        True when no weight was finite (every weight underflowed); the weights are then
        reset to uniform, ``-log P`` each.
    """
    lw = np.asarray(log_weights, dtype=np.float64)
    if np.isnan(lw).any():
        raise ValueError(f"log_weights must not hold NaN, got {int(np.isnan(lw).sum())} NaN of {lw.size}")
    top = np.max(lw) if lw.size else -np.inf
    if not np.isfinite(top):
        # -inf everywhere (or +inf, an overflow): nothing to tell particles apart by.
        return np.full(lw.shape, -np.log(max(lw.size, 1))), True
    lse = top + np.log(np.sum(np.exp(lw - top)))
    return lw - lse, False


def effective_sample_size(log_weights: Any) -> float:
    """Effective sample size ``1 / sum(w**2)`` of (possibly unnormalised) log weights."""
    lw, _ = normalize_log_weights(log_weights)
    return float(1.0 / np.sum(np.exp(2.0 * lw)))


def systematic_resample(log_weights: Any, rng: Any = None) -> np.ndarray:
    """Low-variance (systematic) resampling: indices of the particles to keep.

    One uniform offset ``u0 ~ U[0, 1/P)`` and ``P`` evenly spaced pointers
    ``u0 + k / P`` are read off the cumulative weights [2]_.

    Parameters
    ----------
    log_weights : (P,) array_like
        Log weights (normalised or not).
    rng : numpy.random.Generator or int, optional

    Returns
    -------
    (P,) int64 array
        Sorted indices into the particles; particle ``k`` appears about ``P w_k`` times.
    """
    rng = np.random.default_rng(rng)
    lw, _ = normalize_log_weights(log_weights)
    n = lw.size
    if n == 0:
        raise ValueError("log_weights must hold at least one particle, got none")
    cdf = np.cumsum(np.exp(lw))
    cdf[-1] = 1.0  # guard the last pointer against round-off
    pointers = (rng.random() + np.arange(n)) / n
    return np.minimum(np.searchsorted(cdf, pointers, side="right"), n - 1).astype(np.int64)


# ------------------------------------------------------------------------- filter


@dataclass(frozen=True)
class StepDiagnostics:
    """What one predict or update step did.

    Attributes
    ----------
    n_observations : int
        Observations passed to the step.
    n_associated : int
        (particle, observation) pairs that updated an existing landmark (0 for a
        position fix, which updates no landmark).
    n_new : int
        (particle, observation) pairs that initialised a new landmark.
    n_dropped : int
        Pairs neither associated nor initialised (ambiguous, duplicate or no free slot).
    ess : float
        Effective sample size after the update, before any resampling.
    resampled : bool
        Whether the particles were resampled.
    weights_reset : bool
        True when every weight underflowed and the weights were reset to uniform.
    """

    n_observations: int = 0
    n_associated: int = 0
    n_new: int = 0
    n_dropped: int = 0
    ess: float = 0.0
    resampled: bool = False
    weights_reset: bool = False


@dataclass(frozen=True)
class Estimate:
    """Summary of the particle cloud.

    Attributes
    ----------
    pose : (3,) float64 array
        Weighted mean ``(x, y, theta)``; ``theta`` is the circular mean.
    std : (3,) float64 array
        Weighted standard deviation per axis (``theta``: circular, radians).
    landmarks : (L, 2) float64 array
        Landmark means of the chosen particle (or the weighted mean, see
        :meth:`FastSLAM.estimate`); rows not in use are zero.
    landmark_covs : (L, 2, 2) float64 array
        Their covariances.
    seen : (L,) bool array
        Rows of ``landmarks`` in use.
    best : int
        Index of the highest-weight particle.
    """

    pose: np.ndarray
    std: np.ndarray
    landmarks: np.ndarray
    landmark_covs: np.ndarray
    seen: np.ndarray
    best: int


def _circular_std(theta: np.ndarray, w: np.ndarray, mean: float, rbar: float) -> float:
    """Weighted circular standard deviation ``sqrt(-2 ln R)`` of headings ``theta`` (rad).

    ``1 - R`` is summed from the deviations about the mean heading, ``w @ 2 sin^2(d / 2)``,
    rather than taken as ``1 - |w @ exp(i theta)|``: near ``R = 1`` the subtraction keeps
    only the rounding of the dot products (one ulp of ``R`` reads as a spread of about
    1.5e-8 rad, and which ulp depends on the BLAS kernel), while the sum of squared sines
    is zero when every heading is the same and accurate to its last bits otherwise.
    """
    if rbar <= 0.0:
        return float(np.pi)
    d = np.sin(0.5 * (theta - mean))
    one_minus_r = float(w @ (2.0 * d * d))
    if one_minus_r >= 1.0:
        return float(np.pi)
    return float(np.sqrt(-2.0 * np.log1p(-one_minus_r)))


class FastSLAM:
    """FastSLAM 1.0: particles over SE(2) poses, one 2-D EKF per landmark per particle.

    Parameters
    ----------
    n_particles : int
        Number of particles ``P``, ``>= 1``.
    max_landmarks : int
        Landmark slots ``L`` per particle, ``>= 1``.
    motion_std : (3,) array_like of float
        Standard deviation of the noise added to each odometry increment
        ``(dx [m], dy [m], dtheta [rad])``, per step, each ``>= 0``.
    model : RangeBearing or GroundPlane
        Observation model for landmark observations.
    association : {"known", "nearest"}
        ``"known"``: every observation carries a landmark id (simulation).
        ``"nearest"``: nearest neighbour by Mahalanobis distance per particle, gated at
        ``gate`` (and by descriptor distance when descriptors are given); an observation
        no landmark passes the gate for initialises a new one.
    gate : float
        Mahalanobis gate (in standard deviations) for ``"nearest"``.
    descriptor_gate : float, optional
        Largest Euclidean descriptor distance for an association, when descriptors are given.
    new_landmark_log_likelihood : float, optional
        Log likelihood credited to a particle for each landmark it initialises; by
        default the Gaussian log density at the gate distance with the measurement noise.
    resample_threshold : float
        Resample when ``ESS < resample_threshold * P``; in ``[0, 1]``.
    initial_pose : (3,) array_like
        Every particle starts here (the thesis starts every map at ``[0 0 0]``).
    initial_std : (3,) array_like
        Spread of the initial cloud, ``>= 0``.
    rng : numpy.random.Generator or int, optional
        Source of all randomness.

    Examples
    --------
    >>> f = FastSLAM(100, 10, motion_std=(0.05, 0.02, 0.01), rng=0)
    >>> f.predict((1.0, 0.0, 0.0))
    >>> d = f.update([[2.0, 0.1]], ids=[3])
    >>> bool(f.seen[0, 3])
    True
    """

    def __init__(
        self,
        n_particles: int,
        max_landmarks: int,
        motion_std: Any = (0.05, 0.05, 0.01),
        model: RangeBearing | GroundPlane | None = None,
        association: Literal["known", "nearest"] = "known",
        gate: float = 3.0,
        descriptor_gate: float | None = None,
        new_landmark_log_likelihood: float | None = None,
        resample_threshold: float = 0.5,
        initial_pose: Any = (0.0, 0.0, 0.0),
        initial_std: Any = (0.0, 0.0, 0.0),
        rng: Any = None,
    ) -> None:
        self.rng = np.random.default_rng(rng)
        P = check_int(n_particles, "n_particles", minimum=1)
        L = check_int(max_landmarks, "max_landmarks", minimum=1)
        self.motion_std = check_nonnegative_vector(motion_std, "motion_std", 3)
        self.model = RangeBearing() if model is None else model
        if not isinstance(self.model, (RangeBearing, GroundPlane)):
            raise ValueError(f"model must be a RangeBearing or GroundPlane, got {type(self.model).__name__}")
        if association not in ("known", "nearest"):
            raise ValueError(f"association must be 'known' or 'nearest', got {association!r}")
        self.association = association
        self.gate = check_positive(gate, "gate")
        self.descriptor_gate = None if descriptor_gate is None else check_positive(descriptor_gate, "descriptor_gate")
        thr = float(resample_threshold)
        if not 0.0 <= thr <= 1.0:
            raise ValueError(f"resample_threshold must be in [0, 1], got {resample_threshold!r}")
        self.resample_threshold = thr
        R = self.model.noise_cov
        if new_landmark_log_likelihood is None:
            new_landmark_log_likelihood = -0.5 * self.gate**2 - _LOG_TWO_PI - 0.5 * np.log(np.linalg.det(R))
        self.new_landmark_log_likelihood = float(new_landmark_log_likelihood)
        if not np.isfinite(self.new_landmark_log_likelihood):
            raise ValueError(f"new_landmark_log_likelihood must be finite, got {new_landmark_log_likelihood!r}")

        start = check_array(initial_pose, "initial_pose", (3,))
        spread = check_nonnegative_vector(initial_std, "initial_std", 3)
        self.poses = np.tile(start, (P, 1)) + self.rng.standard_normal((P, 3)) * spread
        self.poses[:, 2] = wrap_angle(self.poses[:, 2])
        self.log_weights = np.full(P, -np.log(P))
        self._store = _LandmarkStore(P, L)
        # Descriptors of landmarks live once in a bank; particles point into it (through
        # the landmark store), so a landmark carries one index, not a descriptor.
        self._bank: np.ndarray | None = None

    # -- properties ----------------------------------------------------------------

    @property
    def n_particles(self) -> int:
        return self.poses.shape[0]

    @property
    def max_landmarks(self) -> int:
        return self._store.n_landmarks

    @property
    def means(self) -> np.ndarray:
        """(P, L, 2) landmark means of every particle (a new array; metres)."""
        return self._store.gather("means")

    @property
    def covs(self) -> np.ndarray:
        """(P, L, 2, 2) landmark covariances of every particle (a new array; m^2)."""
        return self._store.gather("covs")

    @property
    def seen(self) -> np.ndarray:
        """(P, L) bool: which landmark slots each particle has initialised (a new array)."""
        return self._store.gather("seen")

    @property
    def descriptor_index(self) -> np.ndarray:
        """(P, L) int64 row of each landmark's descriptor in the bank, -1 for none (a new array)."""
        return self._store.gather("desc")

    @property
    def memory_bytes(self) -> int:
        """Bytes held by the landmark estimates (shared blocks counted once) and the block table."""
        return self._store.nbytes

    @property
    def memory_allocated_bytes(self) -> int:
        """Bytes allocated for the landmark store, free pool blocks included."""
        return self._store.capacity_bytes

    @property
    def copied_bytes(self) -> int:
        """Bytes of landmark blocks written afresh so far (copies of shared blocks)."""
        return self._store.blocks_copied * self._store.block_bytes

    @property
    def weights(self) -> np.ndarray:
        """(P,) normalised linear weights."""
        return np.exp(self.log_weights)

    # -- motion --------------------------------------------------------------------

    def predict(self, u: Any) -> None:
        """Move every particle by the odometry increment ``u = (dx, dy, dtheta)`` plus noise.

        Parameters
        ----------
        u : (3,) array_like
            Robot-frame increment, metres and radians; each particle draws its own
            Gaussian noise with standard deviations ``motion_std``.
        """
        inc = check_array(u, "u", (3,))
        noisy = inc + self.rng.standard_normal((self.n_particles, 3)) * self.motion_std
        self.poses = compose_unchecked(self.poses, noisy)

    # -- landmark update -------------------------------------------------------------

    def update(
        self,
        z: Any,
        ids: Any = None,
        descriptors: Any = None,
        reweight: bool = True,
    ) -> StepDiagnostics:
        """Fold one step's landmark observations into every particle, then maybe resample.

        The step's parts: associate the observations with landmarks (known ids, or
        :meth:`_associate_nearest`), update the landmarks (an EKF update of each
        associated landmark, an initialisation of each new one, both giving each
        particle's log likelihood), weight the particles and resample them
        (:meth:`_weight`).

        Parameters
        ----------
        z : (M, 2) array_like
            Observations in the model's units (``M`` may be 0).
        ids : (M,) array_like of int, optional
            Landmark ids in ``[0, max_landmarks)``, distinct; required for ``"known"``
            association and ignored for ``"nearest"``.
        descriptors : (M, D) array_like, optional
            Feature descriptors, for descriptor gating under ``"nearest"``.
        reweight : bool
            When False the landmark EKFs are updated but the weights are not (the map is
            built given each particle's pose while another observation, such as a position
            fix, weights the particles).

        Returns
        -------
        StepDiagnostics
        """
        zz = self._check_observations(z)
        M = zz.shape[0]
        if M == 0:
            return self._weight(np.zeros(self.n_particles), 0, 0, 0, 0, reweight=False)
        desc = self._check_descriptors(descriptors, M)
        if self.association == "known":
            idv = self._check_ids(ids, M)
            loglik, na, nn = self._update_landmarks_known(zz, idv)
            dropped = 0
        else:
            pa, ma, ja, pn, mn, jn, dropped = self._associate_nearest(zz, desc)
            loglik, na, nn = self._update_landmarks(zz, pa, ma, ja, pn, mn, jn)
            if desc is not None and pn.size:
                self._store_descriptors(pn, mn, jn, desc)
        return self._weight(loglik, M, na, nn, dropped, reweight=reweight)

    def _check_observations(self, z: Any) -> np.ndarray:
        zz = np.asarray(z, dtype=np.float64) if _is_empty(z) else z
        zz = np.zeros((0, 2)) if _is_empty(zz) else check_array(zz, "z", (None, 2))
        self.model.validate(zz)
        return zz

    def _check_descriptors(self, descriptors: Any, M: int) -> np.ndarray | None:
        if descriptors is None:
            return None
        desc = np.asarray(descriptors, dtype=np.float32)
        if desc.ndim != 2 or desc.shape[0] != M:
            raise ValueError(f"descriptors must have shape ({M}, D) to match z, got {desc.shape}")
        if not np.all(np.isfinite(desc)):
            raise ValueError("descriptors must be finite, got NaN or inf")
        if self._bank is not None and self._bank.shape[1] != desc.shape[1]:
            raise ValueError(f"descriptors must have {self._bank.shape[1]} columns like earlier steps, got {desc.shape[1]}")
        return desc

    def _check_ids(self, ids: Any, M: int) -> np.ndarray:
        if ids is None:
            raise ValueError("ids must be given for known data association, got None")
        idv = np.asarray(ids)
        if idv.shape != (M,) or not (idv.size == 0 or np.issubdtype(idv.dtype, np.integer)):
            raise ValueError(f"ids must be {M} integers matching z, got shape {idv.shape} and dtype {idv.dtype}")
        if idv.size and (idv.min() < 0 or idv.max() >= self.max_landmarks):
            raise ValueError(f"ids must lie in [0, {self.max_landmarks}), got values from {idv.min()} to {idv.max()}")
        if np.unique(idv).size != M:
            raise ValueError("ids must be distinct within one step, got a repeated id")
        return idv.astype(np.int64)

    def _model_args(self) -> tuple:
        """The observation model as the compiled landmark update takes it."""
        from visnav import _slam_kernels as K

        R = np.ascontiguousarray(self.model.noise_cov, dtype=np.float64)
        if isinstance(self.model, GroundPlane):
            return K.GROUND_PLANE, float(self.model.exponent), float(self.model.scale), R
        return K.RANGE_BEARING, 1.0, 1.0, R

    def _kernel_inputs(self, z: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple]:
        """Poses and observations as contiguous float64 arrays, and the model's arguments."""
        return np.ascontiguousarray(self.poses, dtype=np.float64), np.ascontiguousarray(z), self._model_args()

    def _update_landmarks_known(self, z: np.ndarray, ids: np.ndarray) -> tuple[np.ndarray, int, int]:
        """Update landmarks ``ids`` in every particle: EKF where seen, initialised where not.

        Returns each particle's log likelihood (P,), the associated and the new pair counts.
        """
        from visnav import _slam_kernels as K

        st, P = self._store, self.n_particles
        poses, zc, model = self._kernel_inputs(z)
        ll, n_new = np.zeros(P), np.zeros(P, np.int64)
        st.until_done(lambda n_free, k: K.update_known(poses, zc, ids, st.table, st.ref, *st.kernel_pool(), n_free,
                                                        st.count, st.B, *model, ll, n_new, k)[:2], P * ids.size)
        nn = int(n_new.sum())
        if nn:
            ll += self.new_landmark_log_likelihood * n_new
        return ll, P * ids.size - nn, nn

    def _update_landmarks(self, z: np.ndarray, pa: np.ndarray, ma: np.ndarray, ja: np.ndarray,
                          pn: np.ndarray, mn: np.ndarray, jn: np.ndarray) -> tuple[np.ndarray, int, int]:
        """EKF update of the associated pairs (pa, ma, ja), initialisation of the new (pn, mn, jn).

        Returns each particle's log likelihood (P,), the associated and the new pair counts.
        """
        from visnav import _slam_kernels as K

        st = self._store
        ll = np.zeros(self.n_particles)
        poses, zc, model = self._kernel_inputs(z)
        pa, ma, ja, pn, mn, jn = (np.ascontiguousarray(a, dtype=np.int64) for a in (pa, ma, ja, pn, mn, jn))
        for p, m, j, new in ((pa, ma, ja, False), (pn, mn, jn, True)):
            if p.size:
                def call(n_free, k, p=p, m=m, j=j, new=new):
                    return K.update_pairs(poses, zc, p, m, j, st.table, st.ref, *st.kernel_pool(), n_free, st.count,
                                          st.B, *model, ll, new, k)
                st.until_done(call, p.size)
        if pn.size:
            ll += self.new_landmark_log_likelihood * np.bincount(pn, minlength=self.n_particles)
        return ll, int(pa.size), int(pn.size)

    def _associate_nearest(self, z: np.ndarray, desc: np.ndarray | None):
        """Per-particle nearest-neighbour association by Mahalanobis distance."""
        P, L, M = self.n_particles, self.max_landmarks, z.shape[0]
        counts = self._store.count
        n_used = int(counts.max())
        best_j = np.full((P, M), -1, dtype=np.int64)
        best_d2 = np.full((P, M), np.inf)
        if n_used:
            mu = self._store.gather("means", n_used)
            sig = self._store.gather("covs", n_used)
            pose = self.poses[:, None, :]
            zhat = self.model.predict(pose, mu)  # (P, n, 2)
            H = self.model.jacobian(pose, mu)
            Sinv = _inv2(_mm(_mm(H, sig), _T(H)) + self.model.noise_cov)  # (P, n, 2, 2)
            nu = self.model.residual(z[None, :, None, :], zhat[:, None, :, :])  # (P, M, n, 2)
            Sn = _mv(Sinv[:, None], nu)
            d2 = nu[..., 0] * Sn[..., 0] + nu[..., 1] * Sn[..., 1]
            valid = np.broadcast_to(self._store.gather("seen", n_used)[:, None, :], d2.shape)
            if desc is not None and self.descriptor_gate is not None and self._bank is not None:
                di = self._store.gather("desc", n_used)
                has = di >= 0
                uniq, inv = np.unique(np.where(has, di, 0), return_inverse=True)
                dd = _pairwise_dist(desc, self._bank[uniq])[:, inv.reshape(di.shape)]  # (M, P, n)
                ok = np.moveaxis(dd, 0, 1) <= self.descriptor_gate
                valid = valid & (ok | ~has[:, None, :])
            d2 = np.where(valid, d2, np.inf)
            best_j = np.argmin(d2, axis=2)
            best_d2 = np.take_along_axis(d2, best_j[..., None], axis=2)[..., 0]
        assoc = best_d2 <= self.gate**2
        # One observation per landmark per particle: keep the closest, drop the rest.
        pa, ma = np.nonzero(assoc)
        ja, da = best_j[pa, ma], best_d2[pa, ma]
        order = np.lexsort((da, pa * L + ja))
        key = (pa * L + ja)[order]
        first = np.ones(key.size, dtype=bool)
        first[1:] = key[1:] != key[:-1]
        keep = order[first]
        dup = assoc.sum() - keep.size
        pa, ma, ja = pa[keep], ma[keep], ja[keep]
        # The rest start landmarks in the particle's next free slots.
        newmask = ~assoc
        rank = np.cumsum(newmask, axis=1) - 1
        slot = counts[:, None] + rank
        fits = newmask & (slot < L)
        pn, mn = np.nonzero(fits)
        jn = slot[pn, mn]
        full = int(newmask.sum() - fits.sum())
        return pa, ma, ja, pn, mn, jn, int(dup) + full

    def _store_descriptors(self, pn: np.ndarray, mn: np.ndarray, jn: np.ndarray, desc: np.ndarray) -> None:
        used, inv = np.unique(mn, return_inverse=True)
        base = 0 if self._bank is None else self._bank.shape[0]
        chunk = desc[used]
        self._bank = chunk.copy() if self._bank is None else np.concatenate([self._bank, chunk])
        self._store.write(pn, jn, desc=base + inv.reshape(-1))

    # -- position fix (thesis 5.4) ----------------------------------------------------

    def update_position(self, position: Any, covariance: Any) -> StepDiagnostics:
        """Weight particles by a position fix ``N(position; particle xy, covariance)``.

        Parameters
        ----------
        position : (2,) array_like
            World ``(x, y)`` of the robot, metres, e.g. :attr:`PositionFix.position`.
        covariance : (2, 2) array_like
            Its covariance, symmetric positive definite, m^2.

        Returns
        -------
        StepDiagnostics
        """
        z = check_array(position, "position", (2,))
        C = check_array(covariance, "covariance", (2, 2))
        # 2x2: symmetric positive definite <=> symmetric, positive diagonal, positive det
        det = float(C[0, 0] * C[1, 1] - C[0, 1] * C[1, 0])
        if not (abs(C[0, 1] - C[1, 0]) <= 1e-8 + 1e-5 * abs(C[1, 0]) and C[0, 0] > 0 and det > 0):
            raise ValueError("covariance must be symmetric positive definite, got a matrix that is not")
        nu = z - self.poses[:, :2]
        Cinv = _inv2(C)
        ll = (-0.5 * (Cinv[0, 0] * nu[:, 0] ** 2 + (Cinv[0, 1] + Cinv[1, 0]) * nu[:, 0] * nu[:, 1]
                      + Cinv[1, 1] * nu[:, 1] ** 2) - 0.5 * np.log(det) - _LOG_TWO_PI)
        return self._weight(ll, 1, 0, 0, 0, reweight=True)

    # -- weights and resampling ------------------------------------------------------------

    def _weight(self, loglik: np.ndarray, M: int, na: int, nn: int, nd: int, reweight: bool) -> StepDiagnostics:
        """Weight the particles by their step log likelihoods, then resample when the ESS is low."""
        reset = False
        if reweight:
            self.log_weights, reset = normalize_log_weights(self.log_weights + loglik)
        ess = effective_sample_size(self.log_weights)
        resampled = False
        if reweight and ess < self.resample_threshold * self.n_particles:
            self.resample()
            resampled = True
        return StepDiagnostics(M, na, nn, nd, ess, resampled, reset)

    def resample(self, indices: Any = None) -> np.ndarray:
        """Replace the particles by copies of the ones chosen by systematic resampling.

        Parameters
        ----------
        indices : (P,) array_like of int, optional
            Use these instead of drawing them (for tests and custom schemes).

        Returns
        -------
        (P,) int64 array
            The indices used. Poses are copied; landmark estimates are not: the
            resampled particles share their parents' landmark blocks until one of them
            updates a landmark, which then copies only that block (copy on write), so a
            resample costs O(particles x blocks) index work, not a copy of every map.
        """
        if indices is None:
            idx = systematic_resample(self.log_weights, self.rng)
        else:
            idx = np.asarray(indices)
            if idx.shape != (self.n_particles,) or not np.issubdtype(idx.dtype, np.integer):
                raise ValueError(f"indices must be {self.n_particles} integers, got shape {idx.shape} and dtype {idx.dtype}")
            if idx.min() < 0 or idx.max() >= self.n_particles:
                raise ValueError(f"indices must lie in [0, {self.n_particles}), got values from {idx.min()} to {idx.max()}")
        self.poses = self.poses[idx]
        self._store.resample(idx)
        self.log_weights = np.full(self.n_particles, -np.log(self.n_particles))
        return idx

    # -- summary ----------------------------------------------------------------------

    def estimate(self, landmarks: Literal["best", "weighted"] = "best") -> Estimate:
        """Mean pose and spread of the cloud, and a landmark map.

        Parameters
        ----------
        landmarks : {"best", "weighted"}
            ``"best"``: the highest-weight particle's landmarks. ``"weighted"``: the
            weight-averaged landmark means over the particles that have each slot (only
            meaningful with known ids, where a slot is the same landmark in every particle).

        Returns
        -------
        Estimate
        """
        if landmarks not in ("best", "weighted"):
            raise ValueError(f"landmarks must be 'best' or 'weighted', got {landmarks!r}")
        w = self.weights
        xy = w @ self.poses[:, :2]
        s, c = w @ np.sin(self.poses[:, 2]), w @ np.cos(self.poses[:, 2])
        th = float(np.arctan2(s, c))
        var_xy = w @ (self.poses[:, :2] - xy) ** 2
        std_th = _circular_std(self.poses[:, 2], w, th, float(np.hypot(s, c)))
        pose = np.array([xy[0], xy[1], th])
        std = np.array([np.sqrt(var_xy[0]), np.sqrt(var_xy[1]), std_th])
        best = int(np.argmax(self.log_weights))
        if landmarks == "best":
            one = np.array([best])
            lm, lc, seen = (self._store.gather(k, rows=one)[0] for k in ("means", "covs", "seen"))
        else:
            ws = w[:, None] * self.seen
            means, covs = self.means, self.covs
            tot = ws.sum(axis=0)
            seen = tot > 0
            safe = np.where(seen, tot, 1.0)
            lm = np.einsum("pl,pli->li", ws, means) / safe[:, None]
            lc = np.einsum("pl,plij->lij", ws, covs) / safe[:, None, None]
        return Estimate(pose, std, lm, lc, seen, best)


class _LandmarkStore:
    """Every particle's landmark EKFs in shared, copy-on-write blocks.

    The ``L`` landmark slots of a particle are cut into blocks of :attr:`BLOCK` slots. A
    pool holds block contents (each slot's mean and covariance packed as 6 floats, its
    seen flag and, once descriptors are used, its descriptor row); a ``(P, n_blocks)``
    table says which pool block each particle's block is, and a reference count per pool
    block says how many particles share it. Resampling only reindexes the table; writing
    to a shared block first gives the writer its own copy of that block (the last sharer
    to write keeps the original). A step that updates ``M`` landmarks in ``P`` particles
    thus costs O(P x M) (plus O(P x L / BLOCK) table indexing on a resample) however
    large the map. Initially every block of every particle is the one empty block.

    Writes run in the compiled loops of :mod:`visnav._slam_kernels`; ``free[:n_free]``
    lists the pool blocks nobody uses, and :meth:`reserve` grows the pool before a write
    that may need more.
    """

    BLOCK = 8

    def __init__(self, n_particles: int, n_landmarks: int) -> None:
        self.n_landmarks = int(n_landmarks)
        self.B = min(self.BLOCK, self.n_landmarks)
        self.nb = -(-self.n_landmarks // self.B)
        self.table = np.zeros((n_particles, self.nb), dtype=np.int64)
        self.count = np.zeros(n_particles, dtype=np.int64)  # slots initialised per particle
        self.pool = {"est": np.zeros((1, self.B, 6)), "seen": np.zeros((1, self.B), dtype=bool)}
        self.ref = np.array([n_particles * self.nb], dtype=np.int64)
        self._free = np.zeros(0, dtype=np.int64)
        self.n_free = 0
        self.blocks_copied = 0  # pool blocks taken for writes so far (copies and first writes)
        self._no_desc = np.zeros((0, self.B), dtype=np.int64)

    @property
    def free(self) -> np.ndarray:
        """Pool blocks nobody uses (a view)."""
        return self._free[:self.n_free]

    @property
    def nbytes(self) -> int:
        """Bytes of the blocks in use, the table and the reference counts."""
        used = len(self.ref) - self.n_free
        return int(used * self.block_bytes + self.table.nbytes + self.ref.nbytes)

    @property
    def block_bytes(self) -> int:
        """Bytes of one pool block (all its fields)."""
        return int(sum(a[0].nbytes for a in self.pool.values()))

    @property
    def capacity_bytes(self) -> int:
        """Bytes allocated for the pool (free blocks included), the table and the counts."""
        return int(sum(a.nbytes for a in self.pool.values()) + self.table.nbytes + self.ref.nbytes
                   + self._free.nbytes)

    def kernel_pool(self) -> tuple[np.ndarray, ...]:
        """``(est, seen, desc, free)`` as the compiled loops take them."""
        return self.pool["est"], self.pool["seen"], self.pool.get("desc", self._no_desc), self._free

    def gather(self, field: str, n: int | None = None, rows: np.ndarray | None = None) -> np.ndarray:
        """``means`` (.., 2), ``covs`` (.., 2, 2), ``seen`` or ``desc`` of the first ``n``
        landmark slots (all by default) of ``rows`` (all particles)."""
        n = self.n_landmarks if n is None else int(n)
        nb = -(-n // self.B)
        t = self.table[:, :nb] if rows is None else self.table[rows, :nb]
        if field == "desc" and "desc" not in self.pool:
            return np.full((t.shape[0], n), -1, dtype=np.int64)
        src = self.pool["est" if field in ("means", "covs") else field]
        a = src[t].reshape((t.shape[0], nb * self.B) + src.shape[2:])[:, :n]
        if field == "means":
            return a[..., :2].copy()
        if field == "covs":
            return a[..., 2:].reshape(a.shape[:2] + (2, 2))
        return a

    def write(self, p: np.ndarray, j: np.ndarray, **values) -> None:
        """Set fields (``est`` (N, 6), ``seen``, ``desc``) at (p[k], j[k]), copying any
        block the writer shares with others first. Pairs must be distinct."""
        from visnav import _slam_kernels as K

        if p.size == 0:
            return
        if "desc" in values and "desc" not in self.pool:
            self.pool["desc"] = np.full(self.pool["seen"].shape, -1, dtype=np.int64)
        p = np.ascontiguousarray(p, dtype=np.int64)
        j = np.ascontiguousarray(j, dtype=np.int64)
        s = np.empty(p.size, np.int64)
        self.until_done(lambda n_free, k: K.claim_pairs(self.table, self.ref, *self.kernel_pool(), n_free, p, j,
                                                         self.B, s, k), p.size)
        o = j % self.B
        if values.get("seen") is True:
            fresh = ~self.pool["seen"][s, o]
            self.count += np.bincount(p[fresh], minlength=self.count.size)
        for name, v in values.items():
            self.pool[name][s, o] = v

    def until_done(self, call, total: int) -> None:
        """Run a compiled write loop ``call(n_free, start) -> (stop, n_free)`` over ``total``
        pairs, growing the pool whenever it stops for want of free blocks."""
        k = 0
        while True:
            before = self.n_free
            k, self.n_free = call(self.n_free, k)
            self.blocks_copied += before - self.n_free
            if k >= total:
                return
            self.grow()

    def grow(self, n: int | None = None) -> None:
        """Add ``n`` free pool blocks (default: a quarter of the pool, at least 64)."""
        cap = len(self.ref)
        n = max(cap // 4, 64) if n is None else int(n)
        for name, a in self.pool.items():
            self.pool[name] = np.concatenate([a, np.full((n,) + a.shape[1:], -1 if name == "desc" else 0, a.dtype)])
        self.ref = np.concatenate([self.ref, np.zeros(n, np.int64)])
        self._free = np.concatenate([self._free[:self.n_free], np.arange(cap, cap + n, dtype=np.int64)])
        self.n_free = self._free.size

    def resample(self, idx: np.ndarray) -> None:
        """Particle k becomes a copy of particle idx[k]: shares its blocks, copies nothing.

        When more than half the pool is then free, the blocks in use are moved to the
        front and the pool shrinks to them plus half as many free blocks (a map filled
        before the particles shared anything no longer holds its peak size).
        """
        from visnav import _slam_kernels as K

        self.table = self.table[idx]
        self.count = self.count[idx]
        self.ref = K.recount(self.table, len(self.ref))
        used = self.ref > 0
        n_used = int(used.sum())
        if len(self.ref) - n_used > max(n_used, 1024):
            keep = np.flatnonzero(used)
            spare = max(n_used // 2, 64)
            new = np.zeros(len(self.ref), dtype=np.int64)
            new[keep] = np.arange(n_used)
            self.table = new[self.table]
            for name, a in self.pool.items():
                self.pool[name] = np.concatenate([a[keep], np.full((spare,) + a.shape[1:], -1 if name == "desc" else 0,
                                                                  a.dtype)])
            self.ref = np.concatenate([self.ref[keep], np.zeros(spare, np.int64)])
            self._free = np.arange(n_used, n_used + spare, dtype=np.int64)
        else:
            self._free = np.flatnonzero(~used)
        self.n_free = self._free.size


# ------------------------------------------------------------------------ helpers


def _is_empty(value: Any) -> bool:
    try:
        return np.size(value) == 0
    except (TypeError, ValueError):
        return False


def _mm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Products of stacks of 2x2 matrices, written out: several times faster than ``@``."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    a00, a01, a10, a11 = a[..., 0, 0], a[..., 0, 1], a[..., 1, 0], a[..., 1, 1]
    b00, b01, b10, b11 = b[..., 0, 0], b[..., 0, 1], b[..., 1, 0], b[..., 1, 1]
    out[..., 0, 0] = a00 * b00 + a01 * b10
    out[..., 0, 1] = a00 * b01 + a01 * b11
    out[..., 1, 0] = a10 * b00 + a11 * b10
    out[..., 1, 1] = a10 * b01 + a11 * b11
    return out


def _mv(a: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Stacks of 2x2 matrices times stacks of 2-vectors; (..., 2)."""
    return np.stack([a[..., 0, 0] * v[..., 0] + a[..., 0, 1] * v[..., 1],
                     a[..., 1, 0] * v[..., 0] + a[..., 1, 1] * v[..., 1]], axis=-1)


def _T(a: np.ndarray) -> np.ndarray:
    return np.swapaxes(a, -1, -2)


def _det2(a: np.ndarray) -> np.ndarray:
    return a[..., 0, 0] * a[..., 1, 1] - a[..., 0, 1] * a[..., 1, 0]


def _inv2(a: np.ndarray) -> np.ndarray:
    """Closed-form inverse of a stack of 2x2 matrices (much faster than a batched LAPACK call)."""
    det = _det2(a)
    out = np.empty_like(a)
    out[..., 0, 0] = a[..., 1, 1]
    out[..., 1, 1] = a[..., 0, 0]
    out[..., 0, 1] = -a[..., 0, 1]
    out[..., 1, 0] = -a[..., 1, 0]
    return out / det[..., None, None]


def _pairwise_dist(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Euclidean distances between rows of ``a`` (M, D) and ``b`` (K, D); (M, K)."""
    d2 = np.sum(a * a, axis=1)[:, None] + np.sum(b * b, axis=1)[None, :] - 2.0 * a @ b.T
    return np.sqrt(np.maximum(d2, 0.0))
