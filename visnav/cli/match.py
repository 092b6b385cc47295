"""``visnav match``: feature matches between two images, on grayscale, colour or invariant images.

``--space`` names a method of :data:`visnav.features.METHODS` (or ``<matcher>@<image>``);
``best``, the default, is the one the project recommends for matching across lighting
(:func:`visnav.features.best_method`: :data:`visnav.features.BEST_METHOD` when its matcher
is installed, else the classical :data:`visnav.features.BEST_CLASSICAL`; both chosen on the
training split of experiment 03, and a note on stderr says which ran). Keypoints are
detected at a working size (the thesis's 240 x 320 by default; ``best`` works at each
input's own size unless ``--working-size`` is given) and the reported coordinates are
scaled back to each input image's own pixels; each keypoint pair is matched at most once.
``--draw`` writes the matches drawn on the two images side by side.
"""

from __future__ import annotations

import argparse
import json
import sys

from visnav.cli import EXIT_STATUSES

#: Largest image features are detected on, in pixels (2048 x 2048): SIFT needs about
#: 100 bytes of memory per pixel.
MAX_FEATURE_PIXELS = 2048 * 2048
#: Most match lines ``--draw`` draws (every match's two ends are marked).
DRAWN_LINES = 200

__all__ = [
    "add_parser",
    "run",
]


def _size(text: str) -> tuple[int, int]:
    try:
        rows, cols = (int(v) for v in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected ROWSxCOLS such as 240x320, got {text!r}") from None
    if rows < 8 or cols < 8:
        raise argparse.ArgumentTypeError(f"working size must be at least 8x8, got {text!r}")
    if rows * cols > MAX_FEATURE_PIXELS:
        raise argparse.ArgumentTypeError(f"working size {rows}x{cols} is more than the limit of "
                                         f"{MAX_FEATURE_PIXELS:,} pixels")
    return rows, cols


def _theta(text: str):
    if text == "auto":
        return text
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an angle in degrees or 'auto', got {text!r}") from None
    return value  # a non-finite angle is refused by run(), as every number option is


def _method(text: str) -> str:
    from visnav.features import resolve_method

    if text == "best":
        return text
    try:
        return resolve_method(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_parser(sub) -> argparse.ArgumentParser:
    from visnav.features import BEST_METHOD, METHODS
    from visnav.image import MAX_IMAGE_PIXELS

    from visnav.features import BEST_CLASSICAL, IMAGES

    p = sub.add_parser("match", help="match features between two images",
                       description="Detect and match features between two images (SIFT and binary "
                                   "descriptors with Lowe's ratio test, or a learned matcher), on "
                                   "grayscale, colour or invariant images.",
                       epilog="methods: " + "; ".join(f"{k}: {v}" for k, v in METHODS.items())
                              + f"; any <matcher>@<image> with image one of {', '.join(IMAGES)}. "
                              f"best = {BEST_METHOD} (recommended across lighting; {BEST_CLASSICAL} "
                              "without the match-learned extra).\n\n"
                              f"size limits: input images up to {MAX_IMAGE_PIXELS:,} pixels; "
                              f"features are detected on at most {MAX_FEATURE_PIXELS:,} pixels "
                              f"(--working-size, or each image with --full-size).\n\n{EXIT_STATUSES}",
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("image1", metavar="IMAGE1", help="first image file")
    p.add_argument("image2", metavar="IMAGE2", help="second image file")
    p.add_argument("--space", type=_method, default="best", metavar="METHOD",
                   help="method: best (the recommended method across lighting, now "
                        f"{BEST_METHOD}; {BEST_CLASSICAL} without the match-learned extra), "
                        + ", ".join(METHODS) + " or <matcher>@<image> (default: best)")
    p.add_argument("--theta", type=_theta, default=43.58, metavar="DEG|auto",
                   help="invariant direction for the chromaticity methods, degrees, or auto: "
                        "calibrated on the two inputs by least entropy (default: 43.58, which "
                        "beat the entropy calibration on the training scenes)")
    p.add_argument("--mask-path", action="store_true",
                   help="keep only keypoints on the detected path (ground plane)")
    p.add_argument("--ratio", type=float, default=0.8, help="Lowe's ratio (default: 0.8)")
    p.add_argument("--mutual", action="store_true", help="also require a mutual best match")
    p.add_argument("--window", type=float, default=None, metavar="PX",
                   help="search only this many working-size pixels around the same position")
    size = p.add_mutually_exclusive_group()
    size.add_argument("--working-size", type=_size, default=None, metavar="ROWSxCOLS",
                      help="size features are detected at (default: 240x320; full size for best)")
    size.add_argument("--full-size", action="store_true",
                      help="detect at each input's own size")
    p.add_argument("--json", action="store_true", help="print the matches as JSON")
    p.add_argument("--draw", default=None, metavar="OUT.png",
                   help="also write the matches drawn on the two images side by side (PNG)")
    return p


def _prepare(path: str, args, method: str):
    """The working-size RGB frame of one input, its path mask (or None) and the factors
    from working-size pixels back to the input's pixels."""
    import numpy as np

    from visnav.image import load_gray, load_rgb, resize_to_working

    try:
        rgb = load_rgb(path)
    except ValueError as exc:
        # A gray file is fine for grayscale matchers (not for the chromaticity images or the
        # path detector, which need color): the original error stands otherwise.
        if not _gray_ok(method) or args.mask_path:
            raise
        try:
            g = load_gray(path)
        except ValueError:
            raise exc from None
        rgb = np.dstack([g, g, g])
    h, w = rgb.shape[:2]
    if _full_size(args) and h * w > MAX_FEATURE_PIXELS:
        from visnav._checks import SizeLimitError

        raise SizeLimitError(f"features at full size: image {path} is {h} x {w} = {h * w:,} pixels, more "
                             f"than the limit of {MAX_FEATURE_PIXELS:,}; give --working-size ROWSxCOLS")
    work = rgb if _full_size(args) else resize_to_working(rgb, args.working_size or (240, 320))
    mask = None
    if args.mask_path:
        import warnings

        from visnav.segment import detect_path

        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            mask = detect_path(work).mask
        for warning in caught:
            print(f"visnav match: note: {path}: {warning.message}", file=sys.stderr)
    return work, mask, w / work.shape[1], h / work.shape[0]


def _gray_ok(method: str) -> bool:
    """Whether a method needs only the gray image (so a gray input file is fine)."""
    from visnav.features import split_method

    base, image = split_method(method)
    return image in ("gray", "clahe") or method in ("gray", "clahe", "rootsift", "clahe_rootsift")


def _draw(path: str, rgb1, rgb2, x1, y1, x2, y2) -> None:
    """Write the two frames side by side (heights matched) with a line per match, atomically."""
    import cv2
    import numpy as np

    from visnav._io import atomic_path

    h = max(rgb1.shape[0], rgb2.shape[0])
    canvas = np.zeros((h, rgb1.shape[1] + rgb2.shape[1], 3), np.uint8)
    canvas[:rgb1.shape[0], :rgb1.shape[1]] = rgb1
    canvas[:rgb2.shape[0], rgb1.shape[1]:] = rgb2
    # Every match's ends are marked; lines for at most DRAWN_LINES of them, evenly taken and
    # blended at half strength, so that a dense set of matches does not cover the frames.
    ends = canvas.copy()
    lines = canvas.copy()
    width = max(1, int(round(h / 800)))
    for k in range(len(x1)):
        cv2.circle(ends, (int(round(x1[k])), int(round(y1[k]))), 2 * width, (255, 210, 0), -1, cv2.LINE_AA)
        cv2.circle(ends, (int(round(x2[k])) + rgb1.shape[1], int(round(y2[k]))), 2 * width, (255, 210, 0),
                   -1, cv2.LINE_AA)
    for k in np.unique(np.linspace(0, len(x1) - 1, min(len(x1), DRAWN_LINES)).round().astype(int)) if len(x1) else []:
        cv2.line(lines, (int(round(x1[k])), int(round(y1[k]))),
                 (int(round(x2[k])) + rgb1.shape[1], int(round(y2[k]))), (60, 220, 60), width, cv2.LINE_AA)
    canvas = cv2.addWeighted(cv2.addWeighted(canvas, 0.5, lines, 0.5, 0), 0.6, ends, 0.4, 0)
    with atomic_path(path, suffix=".png") as tmp:
        if not cv2.imwrite(str(tmp), cv2.cvtColor(canvas, cv2.COLOR_RGB2BGR)):
            raise OSError(f"could not write the drawing {path}")


def _full_size(args) -> bool:
    """Whether features are detected at the inputs' own size (``best`` chooses it)."""
    return bool(args.full_size or (args.space == "best" and args.working_size is None))


def run(args) -> int:
    import numpy as np

    from visnav import features
    from visnav._io import check_input, check_outputs

    check_input(args.image1, "IMAGE1")
    check_input(args.image2, "IMAGE2")
    check_outputs({"--draw": args.draw}, {"IMAGE1": args.image1, "IMAGE2": args.image2})
    if not 0 < args.ratio <= 1:
        raise ValueError(f"--ratio must be in (0, 1], got {args.ratio}")
    if args.window is not None and not args.window > 0:
        raise ValueError(f"--window must be > 0 pixels, got {args.window}")
    if args.theta == "auto":
        from visnav.color import calibrate_angle
        from visnav.image import load_rgb

        est = calibrate_angle([load_rgb(args.image1), load_rgb(args.image2)], n_bootstrap=0, rng=0)
        args.theta = est.theta_deg
        print(f"visnav match: note: invariant direction calibrated on the inputs: "
              f"{est.theta_deg:.1f} degrees", file=sys.stderr)
    name, note = features.best_method() if args.space == "best" else (args.space, "")
    why = features.method_unavailable(name)
    if why:
        from visnav.cli import CommandError

        raise CommandError(f"--space {args.space}: {why}")
    work1, mask1, sx1, sy1 = _prepare(args.image1, args, name)
    work2, mask2, sx2, sy2 = _prepare(args.image2, args, name)
    found = features.match_images(work1, work2, name, mask1=mask1, mask2=mask2, ratio=args.ratio,
                                  mutual=args.mutual, window=args.window, theta_deg=args.theta)
    kp1, kp2, m = found.kp1, found.kp2, found.matches
    if note and name != features.BEST_METHOD:  # said once the inputs have been read: an error stays one line
        print(f"visnav match: note: {note}", file=sys.stderr)
    for path, kp in ((args.image1, kp1), (args.image2, kp2)):
        if len(kp) == 0:
            where = " on the detected path" if args.mask_path else ""
            print(f"visnav match: note: no keypoints found{where} in {path}; 0 matches",
                  file=sys.stderr)
    x1 = (m.xy1[:, 0] + 0.5) * sx1 - 0.5
    y1 = (m.xy1[:, 1] + 0.5) * sy1 - 0.5
    x2 = (m.xy2[:, 0] + 0.5) * sx2 - 0.5
    y2 = (m.xy2[:, 1] + 0.5) * sy2 - 0.5
    if args.draw:
        from visnav.image import load_gray, load_rgb

        def full(path):
            try:
                return load_rgb(path)
            except ValueError:  # a gray input (already read once as gray above)
                return np.repeat(load_gray(path)[:, :, None], 3, axis=2)
        _draw(args.draw, full(args.image1), full(args.image2), x1, y1, x2, y2)
    if args.json:
        out = {
            "keypoints": [len(kp1), len(kp2)],
            "matches": [
                {"x1": round(float(a), 3), "y1": round(float(b), 3), "x2": round(float(c), 3),
                 "y2": round(float(d), 3), "distance": round(float(e), 3)}
                for a, b, c, d, e in zip(x1, y1, x2, y2, m.distances)
            ],
        }
        print(json.dumps(out))
        return 0
    size = "full size" if _full_size(args) else "x".join(map(str, args.working_size or (240, 320)))
    label = f"best ({name})" if args.space == "best" else name
    print(f"{label} at {size}{', path only' if args.mask_path else ''}: "
          f"{len(kp1)} and {len(kp2)} keypoints, {len(m)} matches (ratio {args.ratio})")
    if len(m):
        print(f"median descriptor distance {float(np.median(m.distances)):.1f}")
    return 0
