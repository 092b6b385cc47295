"""``visnav detect``: path masks (and cost maps) for images or folders of images.

For each input image ``<stem>.<ext>`` it writes ``<stem>_mask.png`` (0 = not path,
255 = path, the input's size) and, with ``--cost``, ``<stem>_cost.png`` (uint8,
255 = highest cost). Detection runs at the working size; the mask is resized back with
nearest-neighbour sampling, the cost map with bilinear sampling.

An input that cannot be read is reported on stderr (one line naming it) and skipped;
the exit status is then 1 once every other image is done. A frame where no path is
found still gets its (empty) mask, a warning line on stderr, and exit status 0.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import cv2
import numpy as np

from visnav.cli import CommandError


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("detect", help="detect the traversable path in images (thesis 4.1.3)")
    p.add_argument("images", nargs="+", metavar="IMAGE", help="image files or folders of images")
    p.add_argument("--out", required=True, metavar="DIR", help="folder for <stem>_mask.png files")
    p.add_argument("--method", default="invariant",
                   choices=["invariant", "color", "kmeans", "likelihood"],
                   help="detector (default: invariant, the thesis's)")
    p.add_argument("--theta", type=float, default=None, metavar="DEG",
                   help="log-chromaticity projection angle in degrees (default 43.58)")
    p.add_argument("--cost", action="store_true", help="also write <stem>_cost.png")
    p.add_argument("--working-size", default="240x320", metavar="RxC",
                   help="rows x columns at which to detect (default 240x320)")
    return p


def _parse_size(text: str) -> tuple[int, int]:
    parts = text.lower().replace(",", "x").split("x")
    try:
        rows, cols = (int(v) for v in parts)
    except ValueError:
        raise ValueError(f"--working-size must look like 240x320 (rows x columns), got {text!r}") from None
    if rows < 8 or cols < 8:
        raise ValueError(f"--working-size must be at least 8x8, got {text!r}")
    return rows, cols


def _inputs(items: list[str]) -> list[Path]:
    from visnav.image import list_images

    out: list[Path] = []
    for item in items:
        p = Path(item)
        if p.is_dir():
            found = list_images(p)
            if not found:
                raise ValueError(f"folder {p} holds no image files")
            out.extend(found)
        else:
            out.append(p)
    return out


def run(args) -> int:
    from visnav import segment
    from visnav.image import load_rgb, resize_mask, resize_to_working, save_png

    size = _parse_size(args.working_size)
    if args.theta is not None and not np.isfinite(args.theta):
        raise ValueError(f"--theta must be a finite angle in degrees, got {args.theta}")
    paths = _inputs(args.images)
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CommandError(f"--out {out} exists and is not a folder")
    kwargs = {} if args.theta is None or args.method == "color" else {"theta_deg": args.theta}

    status = 0
    for path in paths:
        try:
            rgb = load_rgb(path)
        except (ValueError, FileNotFoundError, OSError) as exc:
            print(f"visnav detect: skipped {path}: {exc}", file=sys.stderr)
            status = 1
            continue
        small = resize_to_working(rgb, size)
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", segment.PathNotFoundWarning)
            det = segment.detect(small, args.method, **kwargs)
        for w in caught:
            if issubclass(w.category, segment.PathNotFoundWarning):
                print(f"visnav detect: warning: {path}: {w.message}", file=sys.stderr)
            else:  # pass other warnings on unchanged
                warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
        mask = resize_mask(det.mask, rgb.shape[:2])
        save_png(out / f"{path.stem}_mask.png", mask)
        line = f"{path}: {100.0 * det.fraction:.1f}% path -> {out / (path.stem + '_mask.png')}"
        if args.cost:
            cost = segment.cost_map(det.mask)
            cost = cv2.resize(cost, (rgb.shape[1], rgb.shape[0]), interpolation=cv2.INTER_LINEAR)
            save_png(out / f"{path.stem}_cost.png", np.round(np.clip(cost, 0, 1) * 255).astype(np.uint8))
        print(line)
    return status
