"""SE(2) poses: composition, inverse, relative pose, point transfer and dead reckoning.

A pose is ``(x, y, theta)`` in metres and radians: ``theta`` counter-clockwise from the
world ``x`` axis, wrapped to ``[-pi, pi)``. An increment ``(dx, dy, dtheta)`` is a pose
given in the frame of the pose it starts from (robot frame: ``x`` forward, ``y`` left).

Two layers
----------
The ``*_unchecked`` functions are the core: no validation, any leading shape, numpy
broadcasting between arguments (``(P, 3)`` particles with one ``(3,)`` increment, or
``(P, L, 3)`` against ``(L, 3)``). Inner loops (the particle filter, the closed loop)
call them directly.

The public functions without the suffix check their input at the door (last axis of
length 3, finite values, shapes that broadcast), then call the core. Every module that
does pose maths (geometry, motion, metrics, slam, synth, experiments) uses this one.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "wrap_angle",
    "compose",
    "inverse",
    "relative",
    "transform_points",
    "integrate",
    "compose_unchecked",
    "inverse_unchecked",
    "relative_unchecked",
    "transform_points_unchecked",
]

_TWO_PI = 2.0 * np.pi
_SAME_LENGTH = "a and b must be stacks of the same length or single poses"


def wrap_angle(theta: Any) -> Any:
    """Wrap angles (radians) to ``[-pi, pi)``.

    Parameters
    ----------
    theta : float or array_like
        Angles in radians, any shape.

    Returns
    -------
    numpy.float64 or ndarray of float64
        A scalar for a scalar input (a ``float`` subclass), else an array of the same shape.
    """
    return (np.asarray(theta, dtype=np.float64) + np.pi) % _TWO_PI - np.pi


# --------------------------------------------------------------------------- core


def compose_unchecked(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a ⊕ b`` without checks: pose ``b`` (in ``a``'s frame) taken to ``a``'s parent frame.

    ``a`` and ``b`` are ``(..., 3)`` arrays that broadcast; the result is ``(..., 3)`` float64.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = a[..., 0] + c * b[..., 0] - s * b[..., 1]
    y = a[..., 1] + s * b[..., 0] + c * b[..., 1]
    th = wrap_angle(a[..., 2] + b[..., 2])
    return np.stack(np.broadcast_arrays(x, y, th), axis=-1)


def inverse_unchecked(a: np.ndarray) -> np.ndarray:
    """``a⁻¹`` without checks, so that ``a ⊕ a⁻¹ = 0``; ``(..., 3)`` in and out."""
    a = np.asarray(a, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    x = -(c * a[..., 0] + s * a[..., 1])
    y = -(-s * a[..., 0] + c * a[..., 1])
    return np.stack([x, y, wrap_angle(-a[..., 2])], axis=-1)


def relative_unchecked(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a⁻¹ ⊕ b`` without checks: pose ``b`` in ``a``'s frame; ``(..., 3)`` that broadcast."""
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    c, s = np.cos(a[..., 2]), np.sin(a[..., 2])
    dx, dy = b[..., 0] - a[..., 0], b[..., 1] - a[..., 1]
    th = wrap_angle(b[..., 2] - a[..., 2])
    return np.stack(np.broadcast_arrays(c * dx + s * dy, -s * dx + c * dy, th), axis=-1)


def transform_points_unchecked(pose: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Points ``(..., 2)`` in ``pose``'s frame mapped to its parent frame, without checks."""
    p = np.asarray(pose, dtype=np.float64)
    q = np.asarray(xy, dtype=np.float64)
    c, s = np.cos(p[..., 2]), np.sin(p[..., 2])
    x = p[..., 0] + c * q[..., 0] - s * q[..., 1]
    y = p[..., 1] + s * q[..., 0] + c * q[..., 1]
    return np.stack(np.broadcast_arrays(x, y), axis=-1)


# --------------------------------------------------------------------------- checked


def _as_poses(p: Any, name: str, width: int = 3) -> np.ndarray:
    arr = np.asarray(p, dtype=np.float64)
    what = "a pose (3,) or a stack of poses (..., 3)" if width == 3 else "a point (2,) or points (..., 2)"
    if arr.ndim == 0 or arr.shape[-1] != width:
        raise ValueError(f"{name} must be {what}, got shape {np.shape(p)}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must hold finite values, got NaN or inf")
    return arr


def _check_broadcast(a: np.ndarray, b: np.ndarray, message: str) -> None:
    try:
        np.broadcast_shapes(a.shape[:-1], b.shape[:-1])
    except ValueError:
        raise ValueError(f"{message}, got shapes {a.shape} and {b.shape}") from None


def compose(a: Any, b: Any) -> np.ndarray:
    """Compose SE(2) poses: ``a ⊕ b``, pose ``b`` (given in ``a``'s frame) taken to the world.

    Parameters
    ----------
    a, b : (3,) or (..., 3) array_like
        Poses ``(x, y, theta)``, metres and radians; the leading shapes broadcast (a single
        pose against a stack).

    Returns
    -------
    (..., 3) float64
        ``theta`` wrapped to ``[-pi, pi)``.

    Raises
    ------
    ValueError
        If a last axis is not 3, a value is not finite, or the stacks do not broadcast.

    Examples
    --------
    >>> compose([1.0, 0.0, np.pi / 2], [1.0, 0.0, 0.0]).round(12)
    array([1.        , 1.        , 1.57079633])
    """
    A, B = _as_poses(a, "a"), _as_poses(b, "b")
    _check_broadcast(A, B, _SAME_LENGTH)
    return compose_unchecked(A, B)


def inverse(a: Any) -> np.ndarray:
    """Inverse SE(2) pose: ``compose(a, inverse(a)) == 0``.

    Parameters
    ----------
    a : (3,) or (..., 3) array_like

    Returns
    -------
    (..., 3) float64
    """
    return inverse_unchecked(_as_poses(a, "a"))


def relative(a: Any, b: Any) -> np.ndarray:
    """Pose ``b`` expressed in pose ``a``'s frame, ``a⁻¹ ⊕ b``: ``compose(a, relative(a, b)) == b``.

    Parameters
    ----------
    a, b : (3,) or (..., 3) array_like
        Poses whose leading shapes broadcast. ``relative(P[:-1], P[1:])`` gives a
        trajectory's increments; ``relative(P[0], P)`` the trajectory in its start frame.

    Returns
    -------
    (..., 3) float64
    """
    A, B = _as_poses(a, "a"), _as_poses(b, "b")
    _check_broadcast(A, B, _SAME_LENGTH)
    return relative_unchecked(A, B)


def transform_points(pose: Any, xy: Any) -> np.ndarray:
    """Map points from a pose's (robot) frame to the world frame.

    Parameters
    ----------
    pose : (3,) or (N, 3) array_like
        One pose for all points, or one pose per point.
    xy : (2,) or (N, 2) array_like
        Points in the robot frame, metres; a single point broadcasts against N poses.

    Returns
    -------
    (2,) or (N, 2) float64
        Points in the world frame.
    """
    P, Q = _as_poses(pose, "pose"), _as_poses(xy, "xy", width=2)
    _check_broadcast(P, Q, "pose must be a single pose or one per point")
    return transform_points_unchecked(P, Q)


def integrate(increments: Any, start: Any = (0.0, 0.0, 0.0)) -> np.ndarray:
    """Chain relative motions into a trajectory (dead reckoning).

    Parameters
    ----------
    increments : (N, 3) array_like
        Motion from pose k to pose k+1, each in pose k's frame (x forward, y left, dtheta).
    start : (3,) array_like
        The first pose.

    Returns
    -------
    (N + 1, 3) float64
        Poses, the first being ``start``.
    """
    inc = np.asarray(increments, dtype=np.float64)
    if inc.ndim == 1 and inc.size == 0:
        inc = inc.reshape(0, 3)
    if inc.ndim != 2 or inc.shape[1] != 3:
        raise ValueError(f"increments must have shape (N, 3), got {np.shape(increments)}")
    if not np.all(np.isfinite(inc)):
        raise ValueError("increments must hold finite values, got NaN or inf")
    s = _as_poses(start, "start")
    if s.shape != (3,):
        raise ValueError(f"start must be a single pose (3,), got shape {np.shape(start)}")
    # Cumulative headings first, then rotate every translation by the heading before it.
    theta = s[2] + np.concatenate([[0.0], np.cumsum(inc[:, 2])])
    c, sn = np.cos(theta[:-1]), np.sin(theta[:-1])
    x = s[0] + np.concatenate([[0.0], np.cumsum(c * inc[:, 0] - sn * inc[:, 1])])
    y = s[1] + np.concatenate([[0.0], np.cumsum(sn * inc[:, 0] + c * inc[:, 1])])
    return np.column_stack([x, y, wrap_angle(theta)])
