"""Road labels from driving itself: the ground the vehicle is about to cross is road now.

A drive with poses says where the vehicle went. The strip of ground its wheels cover
over the next metres (its width times its track) is drivable surface in the frame taken
before it got there, so projecting that future footprint through the ground homography
of the camera (:func:`visnav.geometry.ground_to_image`) into each earlier frame gives road
labels without a person labelling anything. Everything above the horizon
(:func:`visnav.geometry.horizon_row`) is certainly not ground. These are the labels with
which :mod:`visnav.cli.adapt` (``visnav adapt``) fine-tunes the road network to a new
camera; what the rest of the frame is comes from the network itself
(:func:`drive_label_maps`' ``prior``).

Poses are SE(2) ground poses ``(x, y, theta)`` (x forward, y left, metres, radians), one a
frame, as :mod:`visnav.motion` estimates them and :func:`visnav.io.read_trajectory` reads
them; the camera is a :class:`visnav.geometry.Camera` (intrinsics, height, pitch).
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from visnav._checks import check_positive
from visnav.geometry import Camera, ground_to_image, horizon_row
from visnav.se2 import relative_unchecked

__all__ = [
    "AHEAD_M",
    "MIN_AHEAD_M",
    "NEAR_M",
    "VEHICLE_WIDTH_M",
    "drive_label_maps",
    "footprint_mask",
    "future_track",
]

#: Width of the strip labelled road: a vehicle's track width, metres.
VEHICLE_WIDTH_M = 1.6
#: How far along the future track the footprint reaches, metres.
AHEAD_M = 20.0
#: A frame is labelled only when the drive goes on at least this far after it, metres.
MIN_AHEAD_M = 6.0
#: Footprint closer than this to the camera is left out (it lies below the frame, and
#: a ground point under the camera has no image), metres.
NEAR_M = 0.3


def _check_poses(poses) -> np.ndarray:
    p = np.asarray(poses, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] < 2:
        raise ValueError(f"poses must be a (T, 3) array of (x, y, theta) with T >= 2, got shape {np.shape(poses)}")
    if not np.all(np.isfinite(p)):
        raise ValueError("poses must hold finite numbers, got NaN or inf")
    return p


def future_track(poses: np.ndarray, index: int, ahead_m: float = AHEAD_M, step_m: float = 0.25) -> np.ndarray:
    """The drive after frame ``index``, in that frame's ground frame, resampled by distance.

    Parameters
    ----------
    poses : (T, 3) float ndarray
        SE(2) poses of the drive, one a frame.
    index : int
        The frame whose view the track is expressed in.
    ahead_m, step_m : float
        Length of track kept and spacing of its samples, metres.

    Returns
    -------
    (N, 3) float64 ndarray
        Poses ``(x, y, theta)`` relative to frame ``index``, every ``step_m`` along the
        driven path from frame ``index`` to at most ``ahead_m`` (fewer when the drive ends
        sooner; N >= 1, the first is the identity).
    """
    p = _check_poses(poses)
    i = int(index)
    if not 0 <= i < len(p):
        raise ValueError(f"index must be in [0, {len(p) - 1}], got {index!r}")
    ahead, step = check_positive(ahead_m, "ahead_m"), check_positive(step_m, "step_m")
    rel = relative_unchecked(p[i], p[i:])
    rel[:, 2] = np.unwrap(rel[:, 2])
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(rel[:, 0]), np.diff(rel[:, 1])))])
    keep = np.concatenate([[True], np.diff(s) > 1e-9])  # a standstill adds no distance
    rel, s = rel[keep], s[keep]
    if len(s) < 2:
        return rel[:1]
    q = np.arange(0.0, min(ahead, float(s[-1])) + 1e-9, step)
    return np.column_stack([np.interp(q, s, rel[:, k]) for k in range(3)])


def footprint_mask(poses: np.ndarray, index: int, camera: Camera, *, width_m: float = VEHICLE_WIDTH_M,
                   ahead_m: float = AHEAD_M, near_m: float = NEAR_M) -> np.ndarray:
    """Where the vehicle will drive, seen from frame ``index``: its future footprint in that image.

    Each stretch of :func:`future_track` is a quadrilateral ``width_m`` wide on the ground,
    centred on the track; its corners are projected into the image of frame ``index`` by
    the ground homography of ``camera`` and filled. Stretches nearer than ``near_m``
    ahead of the camera, and any that reach behind it, are left out.

    Returns
    -------
    (camera.height, camera.width) bool ndarray
    """
    w = check_positive(width_m, "width_m")
    track = future_track(poses, index, ahead_m)
    mask = np.zeros((camera.height, camera.width), np.uint8)
    if len(track) < 2:
        return mask.astype(bool)
    half = 0.5 * w
    side = np.column_stack([-np.sin(track[:, 2]), np.cos(track[:, 2])])
    left, right = track[:, :2] + half * side, track[:, :2] - half * side
    ahead = np.minimum(left[:, 0], right[:, 0]) >= near_m
    lu = ground_to_image(camera, left, behind="nan")
    ru = ground_to_image(camera, right, behind="nan")
    scale = 16.0  # sub-pixel corners (cv2.fillPoly's shift of 4 bits)
    for k in range(len(track) - 1):
        if not (ahead[k] and ahead[k + 1]):
            continue
        quad = np.array([lu[k], lu[k + 1], ru[k + 1], ru[k]])
        if not np.all(np.isfinite(quad)) or np.abs(quad).max() > 1e5:
            continue
        cv2.fillConvexPoly(mask, np.round(quad * scale).astype(np.int32), 1, lineType=cv2.LINE_8, shift=4)
    return mask.astype(bool)


def drive_label_maps(poses: np.ndarray, camera: Camera, *, prior: list[np.ndarray] | None = None,
                     width_m: float = VEHICLE_WIDTH_M, ahead_m: float = AHEAD_M,
                     min_ahead_m: float = MIN_AHEAD_M, negative_below: float = 0.15,
                     margin_px: int = 3) -> list[tuple[np.ndarray, np.ndarray] | None]:
    """Self-supervised road labels of every frame of a drive.

    Parameters
    ----------
    poses : (T, 3) float ndarray
        The drive's SE(2) poses, one a frame.
    camera : Camera
        The camera the frames were taken with (its size is the labels' size).
    prior : list of T (H, W) float arrays in [0, 1], optional
        A road probability of each frame (the network being adapted, before adapting):
        pixels it gives less than ``negative_below`` and that are more than ``margin_px``
        from the footprint are labelled not road. Without it, only the footprint and the
        sky above the horizon are labelled.
    width_m, ahead_m : float
        The footprint (:func:`footprint_mask`).
    min_ahead_m : float
        Frames after which the drive goes on less than this are not labelled.

    Returns
    -------
    list of T (truth, valid) pairs of (H, W) bool arrays, or None for a frame not labelled
        ``truth`` is the footprint; ``valid`` marks the labelled pixels (the footprint,
        rows above the horizon, and the prior's confident non-road).
    """
    p = _check_poses(poses)
    if not 0.0 <= min_ahead_m <= ahead_m:
        raise ValueError(f"min_ahead_m must be in [0, ahead_m = {ahead_m}], got {min_ahead_m!r}")
    if prior is not None and len(prior) != len(p):
        raise ValueError(f"prior must hold one probability map per pose ({len(p)}), got {len(prior)}")
    if not 0.0 <= negative_below < 1.0:
        raise ValueError(f"negative_below must be in [0, 1), got {negative_below!r}")
    h, w = camera.height, camera.width
    sky = np.zeros((h, w), bool)
    sky[: max(0, min(h, int(math.floor(horizon_row(camera))) - margin_px))] = True
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * margin_px + 1, 2 * margin_px + 1))
    out: list[tuple[np.ndarray, np.ndarray] | None] = []
    for i in range(len(p)):
        track = future_track(p, i, ahead_m)
        if len(track) < 2 or math.hypot(track[-1, 0], track[-1, 1]) < min_ahead_m * 0.999:
            out.append(None)
            continue
        fp = footprint_mask(p, i, camera, width_m=width_m, ahead_m=ahead_m)
        if not fp.any():
            out.append(None)
            continue
        near_fp = cv2.dilate(fp.astype(np.uint8), kernel).astype(bool)
        neg = sky & ~near_fp
        if prior is not None:
            pr = np.asarray(prior[i], dtype=np.float32)
            if pr.shape != (h, w):
                raise ValueError(f"prior[{i}] must have the camera's shape {(h, w)}, got {pr.shape}")
            neg |= (pr < negative_below) & ~near_fp
        out.append((fp, fp | neg))
    return out
