"""The colour stage's lookup tables over the 256 uint8 levels (numpy only).

Kept apart from the compiled kernels (:mod:`visnav._color_kernels`), so that importing
:mod:`visnav.color` loads no compiler: the kernels are imported on first use.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "LEVELS_U8",
    "LN_U8",
    "FLOORED_U8",
    "SQUARED_U8",
    "INV_SQUARED_U8",
    "chroma_tables",
]

# Tables over the 256 uint8 levels, built once at import (a few kB). A zero channel is
# floored to 0.5 so that its logarithm and its share of the L2 norm stay finite.
LEVELS_U8 = np.maximum(np.arange(256, dtype=np.float64), 0.5)
LN_U8 = np.log(LEVELS_U8 / 255.0)
FLOORED_U8 = LEVELS_U8.astype(np.float32)
SQUARED_U8 = (LEVELS_U8**2).astype(np.float32)
INV_SQUARED_U8 = (1.0 / LEVELS_U8**2).astype(np.float32)

_CHROMA_CACHE: dict = {}


def chroma_tables(c: float, s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """float32 tables ``(c ln r, -(c + s) ln g, s ln b)`` over the 256 levels, cached.

    ``c, s`` are the cosine and sine of the projection angle; the log-chromaticity of a
    uint8 pixel ``(r, g, b)`` is ``ln_r[r] + ln_g[g] + ln_b[b]``.
    """
    key = (c, s)
    tables = _CHROMA_CACHE.get(key)
    if tables is None:
        tables = ((c * LN_U8).astype(np.float32), (-(c + s) * LN_U8).astype(np.float32),
                  (s * LN_U8).astype(np.float32))
        if len(_CHROMA_CACHE) > 64:
            _CHROMA_CACHE.clear()
        _CHROMA_CACHE[key] = tables
    return tables
