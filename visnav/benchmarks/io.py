"""Frame-source benchmarks: streaming a video through :func:`visnav.io.open_source`.

The same-run baseline is the loop a user writes by hand: ``cv2.VideoCapture.read`` and
``cv2.cvtColor`` to RGB. The memory case streams a long video (10,000 frames; 500 with
``--quick``) and reports how far the process's resident memory rises above its level at
the first frame (``rss_growth_mb``) beside what a list of all frames would hold
(``frames_mb``): a stream stays flat, a list grows with the video.
"""

from __future__ import annotations

import shutil
import tempfile
import weakref
from pathlib import Path

import cv2
import numpy as np

from visnav.bench import Case, rss_mb
from visnav.io import open_source, write_video

__all__ = [
    "SHAPE",
    "moving_texture",
    "opencv_read_all",
    "opencv_count",
    "stream_count",
    "stream_rss",
    "cases",
]

#: Size of the generated frames (rows, cols): small, so a 10,000-frame video writes in a second.
SHAPE = (48, 64)


def moving_texture(n: int, shape: tuple[int, int] = SHAPE, seed: int = 0):
    """``n`` RGB frames of a random texture sliding sideways one column per frame."""
    rng = np.random.default_rng(seed)
    base = cv2.GaussianBlur(rng.integers(0, 256, (shape[0], 2 * shape[1], 3), dtype=np.uint8), (0, 0), 1.0)
    for i in range(n):
        yield np.ascontiguousarray(np.roll(base, -(i % shape[1]), axis=1)[:, : shape[1]])


def opencv_read_all(path: Path) -> list[np.ndarray]:
    """The hand-written baseline: read every frame with VideoCapture, convert BGR to RGB."""
    cap = cv2.VideoCapture(str(path))
    out = []
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        out.append(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB))
    cap.release()
    return out


def opencv_count(path: Path) -> int:
    """The baseline's timed form: the same loop, each frame converted and dropped."""
    cap = cv2.VideoCapture(str(path))
    n = 0
    while True:
        ok, bgr = cap.read()
        if not ok:
            break
        cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        n += 1
    cap.release()
    return n


def stream_count(path: Path) -> int:
    """Frames of a video streamed through visnav.io (each decoded to RGB, then dropped)."""
    return sum(1 for _ in open_source(path))


def stream_rss(path: Path, every: int = 100) -> dict[str, float]:
    """Stream a video, sampling resident memory every ``every`` frames.

    Returns
    -------
    dict
        ``rss_growth_mb``: highest sample minus the sample at the first frame, MB;
        ``frames_mb``: the bytes of all frames decoded, MB (what a list would hold);
        ``frames``: how many were read.
    """
    start = None
    peak = 0.0
    n = 0
    nbytes = 0
    for frame in open_source(path):
        if start is None:
            start = rss_mb()
        n += 1
        nbytes += frame.image.nbytes
        if n % every == 0:
            peak = max(peak, rss_mb() - start)
    peak = max(peak, rss_mb() - (start or 0.0))
    return {"rss_growth_mb": peak, "frames_mb": nbytes / 1e6, "frames": float(n)}


class _Folder:
    """A handle the cases' closures keep alive while the generated videos are needed."""


def cases(quick: bool = False) -> list[Case]:
    """Streaming a 300-frame video beside the OpenCV loop; memory on a 10,000-frame one."""
    root = Path(tempfile.mkdtemp(prefix="visnav-bench-io-"))
    tmp = _Folder()
    weakref.finalize(tmp, shutil.rmtree, root, True)  # removed once no case holds it
    n_short, n_long = (30, 500) if quick else (300, 10_000)
    short = write_video(root / "short.mp4", moving_texture(n_short, (240, 320)), fps=30.0)
    long = write_video(root / "long.mp4", moving_texture(n_long), fps=30.0)

    def keep(fn):
        # The closure holds the folder open until the case is dropped.
        return lambda: (tmp, fn())[1]

    return [
        Case("io", f"stream video {n_short} frames 240x320 to RGB", keep(lambda: stream_count(short)),
             keep(lambda: opencv_count(short)), "VideoCapture.read + cvtColor loop",
             target_speedup=None if quick else 0.8),
        Case("io", f"stream video {n_long} frames {SHAPE[0]}x{SHAPE[1]}, peak RSS growth",
             keep(lambda: stream_count(long)), measure=keep(lambda: stream_rss(long)),
             limits={"rss_growth_mb": 16.0}),
    ]
