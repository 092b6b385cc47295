"""Frame-source options and progress reporting shared by ``visnav detect`` and ``visnav odometry``.

A source is a folder of images, a video file or a ROS bag (see :func:`visnav.io.open_source`);
``--topic`` picks a bag's image topic, ``--stride`` / ``--start`` / ``--end`` select frames.
Long inputs show a progress bar on a terminal and a plain line every tenth of the way
otherwise (a log file gets a few readable lines, not carriage returns).
"""

from __future__ import annotations

import argparse
import sys
from typing import Iterable, Iterator, TypeVar

__all__ = [
    "PROGRESS_MIN_FRAMES",
    "add_source_arguments",
    "open_from_args",
    "progress",
]

T = TypeVar("T")

#: Inputs with at least this many frames get a progress display.
PROGRESS_MIN_FRAMES = 50


def add_source_arguments(p: argparse.ArgumentParser) -> None:
    """Register ``--topic``, ``--stride``, ``--start`` and ``--end``."""
    g = p.add_argument_group("frame sources (videos and ROS bags)")
    g.add_argument("--topic", metavar="TOPIC",
                   help="image topic of a ROS bag (default: its only sensor_msgs/Image or CompressedImage topic)")
    g.add_argument("--stride", type=int, default=1, metavar="N", help="use every N-th frame (default 1)")
    g.add_argument("--start", type=float, default=None, metavar="S",
                   help="first frame at S seconds after the source's first frame")
    g.add_argument("--end", type=float, default=None, metavar="S",
                   help="last frame at S seconds after the source's first frame")


def open_from_args(path, args, gray: bool = False):
    """:func:`visnav.io.open_source` with the options of :func:`add_source_arguments`."""
    from visnav.io import open_source

    if args.stride < 1:
        raise ValueError(f"--stride must be >= 1, got {args.stride}")
    for name in ("start", "end"):
        v = getattr(args, name)
        if v is not None and not v >= 0:
            raise ValueError(f"--{name} must be a number of seconds >= 0, got {v}")
    if args.start is not None and args.end is not None and args.end < args.start:
        raise ValueError(f"--end ({args.end}) must not be before --start ({args.start})")
    return open_source(path, topic=args.topic, gray=gray, stride=args.stride,
                       start_s=args.start, end_s=args.end)


def progress(items: Iterable[T], total: int, label: str, stream=None) -> Iterator[T]:
    """Yield ``items`` while showing how far along they are on ``stream`` (stderr).

    A bar (tqdm) when ``stream`` is a terminal; otherwise a line ``label: i/total frames``
    at every tenth of ``total``. Nothing is shown when ``total`` is below
    :data:`PROGRESS_MIN_FRAMES` (or unknown, 0).
    """
    stream = sys.stderr if stream is None else stream
    if total < PROGRESS_MIN_FRAMES:
        yield from items
        return
    if getattr(stream, "isatty", lambda: False)():
        from tqdm import tqdm

        yield from tqdm(items, total=total, desc=label, unit="frame", file=stream, leave=False)
        return
    step = max(1, total // 10)
    n = 0
    for item in items:
        yield item
        n += 1
        if n % step == 0 or n == total:
            print(f"{label}: {n}/{total} frames", file=stream, flush=True)
