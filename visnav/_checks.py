"""Input checks shared by every stage.

Each check raises ``ValueError`` with one sentence that names the argument and says
what was received, so a command-line user sees what to fix.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = [
    "SizeLimitError",
    "check_cells",
    "check_finite",
    "check_gray",
    "check_int",
    "check_mask",
    "check_positive",
    "check_unit",
    "check_rgb",
    "check_array",
    "check_nonnegative_vector",
]


class SizeLimitError(ValueError):
    """An input larger than a stated limit (pixels, grid cells, map cells).

    A ``ValueError``, so library callers handle it like any other bad input; the command
    line gives it its own exit status.
    """


def check_cells(rows: Any, cols: Any, limit: int, what: str, unit: str = "cells") -> tuple[int, int]:
    """Return ``(rows, cols)`` as ints after checking ``rows * cols <= limit``.

    Call it before allocating, so an oversized request fails at once with a sentence that
    names the size, instead of running out of memory part way through.

    Raises
    ------
    SizeLimitError
        When the product exceeds ``limit`` (also for non-finite sizes).
    """
    try:
        r, c = float(rows), float(cols)
    except (TypeError, ValueError):
        raise ValueError(f"{what}: size must be numbers, got {rows!r} x {cols!r}") from None
    n = r * c
    if not np.isfinite(n) or n > limit:
        total = f"{n:,.0f}" if np.isfinite(n) and n < 1e15 else f"{n:.3g}"
        raise SizeLimitError(f"{what} is {r:g} x {c:g} = {total} {unit}, "
                             f"more than the limit of {limit:,} {unit}")
    return int(r), int(c)


def check_finite(value: Any, name: str) -> float:
    """Return ``value`` as a float after checking it is a finite number (not NaN or inf)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(v):
        raise ValueError(f"{name} must be a finite number, got {value!r}")
    return v


def check_rgb(image: Any, name: str = "image") -> np.ndarray:
    """Return ``image`` as an array after checking it is (H, W, 3) and non-empty."""
    arr = np.asarray(image)
    if arr.ndim != 3 or arr.shape[2] != 3:
        raise ValueError(f"{name} must be an RGB array of shape (H, W, 3), got shape {arr.shape}")
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError(f"{name} must not be empty, got shape {arr.shape}")
    if not (np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)):
        raise ValueError(f"{name} must hold integer or float values, got dtype {arr.dtype}")
    return arr


def check_gray(image: Any, name: str = "image") -> np.ndarray:
    """Return ``image`` as an array after checking it is (H, W) and non-empty."""
    arr = np.asarray(image)
    if arr.ndim != 2:
        raise ValueError(f"{name} must be a single-channel array of shape (H, W), got shape {arr.shape}")
    if arr.shape[0] == 0 or arr.shape[1] == 0:
        raise ValueError(f"{name} must not be empty, got shape {arr.shape}")
    return arr


def check_mask(mask: Any, shape: tuple[int, int] | None = None, name: str = "mask") -> np.ndarray:
    """Return ``mask`` as a boolean (H, W) array, optionally checking its shape."""
    arr = np.asarray(mask)
    if arr.ndim != 2:
        raise ValueError(f"{name} must be a 2-D array, got shape {arr.shape}")
    if shape is not None and arr.shape != tuple(shape):
        raise ValueError(f"{name} must have shape {tuple(shape)}, got {arr.shape}")
    return arr.astype(bool, copy=False)


def check_positive(value: Any, name: str, *, allow_zero: bool = False) -> float:
    """Return ``value`` as a float after checking it is finite and > 0 (or >= 0)."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if not np.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        bound = ">= 0" if allow_zero else "> 0"
        raise ValueError(f"{name} must be a finite number {bound}, got {value!r}")
    return v


def check_unit(value: Any, name: str, *, zero: bool = False, one: bool = False) -> float:
    """Return ``value`` as a float after checking it lies in the unit interval: (0, 1) by
    default, 0 allowed with ``zero``, 1 with ``one``."""
    lo, hi = "[" if zero else "(", "]" if one else ")"
    try:
        v = float(value)
    except (TypeError, ValueError):
        v = float("nan")
    if not (np.isfinite(v) and (0 <= v if zero else 0 < v) and (v <= 1 if one else v < 1)):
        raise ValueError(f"{name} must be in {lo}0, 1{hi}, got {value!r}")
    return v


def check_int(value: Any, name: str, *, minimum: int | None = None) -> int:
    """Return ``value`` as an int after checking it is integral and >= ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        if isinstance(value, (float, np.floating)) and float(value).is_integer():
            value = int(value)
        else:
            raise ValueError(f"{name} must be an integer, got {value!r}")
    v = int(value)
    if minimum is not None and v < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {v}")
    return v


def check_array(value: Any, name: str, shape: tuple) -> np.ndarray:
    """``value`` as a finite float64 array of ``shape`` (None = any length)."""
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numeric, got {type(value).__name__}") from None
    if arr.ndim != len(shape) or any(s is not None and s != n for s, n in zip(shape, arr.shape)):
        want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
        raise ValueError(f"{name} must have shape {want}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got NaN or inf")
    return arr


def check_nonnegative_vector(value: Any, name: str, n: int) -> np.ndarray:
    """``value`` as a finite float64 vector of length ``n`` with every component >= 0."""
    arr = check_array(value, name, (n,))
    if np.any(arr < 0):
        raise ValueError(f"{name} must be >= 0 in every component, got {arr.tolist()}")
    return arr
