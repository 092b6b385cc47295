"""``visnav detect``: path masks (and cost maps) for images or folders of images.

For each input image ``<stem>.<ext>`` it writes ``<stem>_mask.png`` (0 = not path,
255 = path, the input's size) and, with ``--cost``, ``<stem>_cost.png`` (uint8,
255 = highest cost). Detection runs at the working size; the mask is resized back with
nearest-neighbour sampling, the cost map with bilinear sampling.

A video file or a ROS bag (``--topic``, ``--stride``, ``--start``, ``--end`` as for
``visnav odometry``) is read frame by frame: each frame ``i`` gets
``<stem>_<i:06d>_mask.png`` (and ``_cost.png``) in ``--out``, or, with ``--overlay
FILE.mp4``, the frames with the path tinted blue and the rest red go into one video
instead.

Overlays of still images: ``--overlay FILE.png`` with one image input writes that image
tinted the same way (a PNG); with ``--out DIR``, ``--overlays`` writes ``<stem>_overlay.png``
beside every mask (for images and for every frame of a video or bag).

Before any work, the inputs are checked so that no output can overwrite another or an
input: two inputs with one stem (``img.jpg``, ``img.png``) are refused, and so is an
input that is itself one of the outputs (``x_mask.png`` beside ``x.png`` with
``--out .``). A folder given as input skips the ``*_mask.png`` / ``*_cost.png`` files this
command writes when it is also the ``--out`` folder; there the command records what it
wrote (``.visnav-detect.json``: name, size and time of each file) and refuses to replace a
file it did not write, such as a hand-labelled ``x_mask.png`` beside ``x.png``. An image
named like a video's frame (``x_000005.png`` beside ``x.mp4``) is refused for the same
reason: both would write ``x_000005_mask.png``.

An input image that cannot be read, decoded, detected or written is reported on stderr
(one line naming it) and skipped; once every other image is done a last line lists the
failed ones and the exit status is that of the failure (see ``visnav --help``). A frame
where no path is found still gets its (empty) mask, a warning line on stderr, and exit
status 0.

``--method best`` (the default) is an alias of the project's recommended detector,
currently ``cnn`` (:func:`visnav.segment.detect_path_cnn`, a convolutional road network
learned on the training split of notebook 02, its probabilities refined by the frame's road
geometry; ``--method learned`` is the road MLP before it); ``--method invariant`` is the thesis's detector
(``--method thesis`` is the same detector under a name that cannot be mistaken for the
invariant image of ``visnav match`` / ``visnav odometry --space invariant``).
"""

from __future__ import annotations

import argparse
import itertools
import os
import re
import sys
import warnings
from pathlib import Path

import cv2
import numpy as np

# The detector names come from the table segment runs them by (segment itself loads numba,
# so it is imported only when a detection runs: --help stays quick).
from visnav._detectors import BEST_METHOD, METHODS, THETA_METHODS, resolve
from visnav._io import check_input
from visnav.cli import EXIT_STATUSES, CommandError, describe_error
from visnav.cli._sources import add_source_arguments, open_from_args, progress

__all__ = [
    "BEST_METHOD",
    "METHODS",
    "add_parser",
    "run",
]

#: Largest --working-size, in pixels (2048 x 2048): detection memory grows with it.
MAX_WORKING_PIXELS = 2048 * 2048

_OUTPUT_SUFFIXES = ("_mask", "_cost", "_overlay")


def add_parser(sub) -> argparse.ArgumentParser:
    from visnav.image import MAX_IMAGE_PIXELS

    p = sub.add_parser(
        "detect", help="detect the traversable path in images (thesis 4.1.3)",
        description="Detect the traversable path in images, videos or bags; writes "
                    "<stem>_mask.png (and <stem>_cost.png) per image into --out.",
        epilog=f"size limits: input images up to {MAX_IMAGE_PIXELS:,} pixels, "
               f"--working-size up to {MAX_WORKING_PIXELS:,} pixels.\n\n{EXIT_STATUSES}",
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("images", nargs="+", metavar="IMAGE",
                   help="image files, folders of images, video files or ROS bags")
    p.add_argument("--out", metavar="DIR", help="folder for <stem>_mask.png files")
    p.add_argument("--overlay", metavar="FILE",
                   help="for one video or bag input: write the frames with the path tinted as a video "
                        "(FILE.mp4, .avi); for one image input: the image with the path tinted (FILE.png)")
    p.add_argument("--overlays", action="store_true",
                   help="with --out: also write <stem>_overlay.png, the frame with the path tinted blue "
                        "and the rest red, beside each mask")
    p.add_argument("--method", default="best", choices=list(METHODS),
                   help="detector (default: best, the project's recommendation, now an alias of "
                        f"{BEST_METHOD}; invariant is the thesis's colour-invariant detector, also "
                        "named thesis)")
    p.add_argument("--theta", type=float, default=None, metavar="DEG",
                   help="log-chromaticity projection angle in degrees (default 43.58); "
                        f"only for --method {_or(THETA_METHODS)}")
    p.add_argument("--cost", action="store_true", help="also write <stem>_cost.png")
    p.add_argument("--working-size", default="240x320", metavar="RxC",
                   help="rows x columns at which to detect (default 240x320)")
    add_source_arguments(p)
    return p


def _or(names: tuple[str, ...]) -> str:
    """``"a, b or c"``."""
    return ", ".join(names[:-1]) + " or " + names[-1] if len(names) > 1 else names[0]


def _parse_size(text: str) -> tuple[int, int]:
    parts = text.lower().replace(",", "x").split("x")
    try:
        rows, cols = (int(v) for v in parts)
    except ValueError:
        raise ValueError(f"--working-size must look like 240x320 (rows x columns), got {text!r}") from None
    if rows < 8 or cols < 8:
        raise ValueError(f"--working-size must be at least 8x8, got {text!r}")
    from visnav._checks import check_cells

    return check_cells(rows, cols, MAX_WORKING_PIXELS, "--working-size", unit="pixels")


#: Where ``--out`` records the files this command wrote there (name -> size and mtime), so a
#: later run into a folder of inputs tells its own earlier masks from a user's files.
MANIFEST = ".visnav-detect.json"


def _read_manifest(out: Path) -> dict[str, list[int]]:
    import json

    try:
        data = json.loads((out / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _ours(target: Path, manifest: dict[str, list[int]]) -> bool:
    """Whether ``target`` is a file this command wrote and nobody changed since."""
    try:
        st = target.stat()
    except OSError:
        return False
    return manifest.get(target.name) == [st.st_size, st.st_mtime_ns]


def _check_users_files(plans: list[dict[str, Path]], paths: list[Path], out: Path) -> None:
    """In a folder of inputs that is also ``--out``, refuse to replace a file that is not
    one of this command's earlier outputs (a hand-made ``x_mask.png`` beside ``x.png``)."""
    folders = {_key(p.parent) for p in paths}
    if _key(out) not in folders:
        return
    manifest = _read_manifest(out)
    for plan in plans:
        for target in plan.values():
            if target.exists() and not _ours(target, manifest):
                raise ValueError(f"{target} exists and was not written by visnav detect (the folder "
                                 "holds the inputs too); move it or choose another --out")


def _record_outputs(out: Path, written: list[Path]) -> None:
    """Add ``written`` to ``out``'s manifest (see :data:`MANIFEST`)."""
    from visnav._io import write_json

    manifest = _read_manifest(out)
    for target in written:
        try:
            st = target.stat()
        except OSError:
            continue
        manifest[target.name] = [st.st_size, st.st_mtime_ns]
    write_json(out / MANIFEST, manifest)


def _inputs(items: list[str], out: Path) -> list[Path]:
    from visnav.image import list_images

    found_all: list[Path] = []
    for item in items:
        p = check_input(item, "input", folder=None)
        if p.is_dir():
            found = list_images(p)
            if _same_folder(p, out):  # our own outputs from an earlier run are not inputs
                found = [f for f in found if not f.stem.endswith(_OUTPUT_SUFFIXES)]
            if not found:
                raise ValueError(f"folder {p} holds no image files")
            found_all.extend(found)
        else:
            found_all.append(p)
    return found_all


def _same_folder(a: Path, b: Path) -> bool:
    try:
        return b.exists() and a.resolve() == b.resolve()
    except OSError:
        return False


def _outputs(paths: list[Path], out: Path, cost: bool, overlays: bool = False) -> list[dict[str, Path]]:
    """Each input's output files, after checking none collides with another or an input."""
    from visnav._io import check_outputs

    kinds = ("mask",) + (("cost",) if cost else ()) + (("overlay",) if overlays else ())
    plans = [{k: out / f"{p.stem}_{k}.png" for k in kinds} for p in paths]
    owner: dict[str, Path] = {}
    for src, plan in zip(paths, plans):
        for target in plan.values():
            k = _key(target)
            if k in owner and owner[k] != src:
                raise ValueError(f"{owner[k]} and {src} would both write {target}; "
                                 "rename one or run them separately")
            owner[k] = src
    # The check every writer shares: no output is an input (under any name) or a link.
    check_outputs({f"{src}'s {k}": t for src, plan in zip(paths, plans) for k, t in plan.items()},
                  {str(p): p for p in paths}, probe=False)
    return plans


def _key(p: Path) -> str:
    # realpath, unlike Path.resolve, leaves a symbolic link loop as it is instead of raising.
    return os.path.realpath(p) if p.parent.exists() else str(p.absolute())


def _frame_stems(images: list[Path], streams: list[Path], out: Path) -> None:
    """Refuse an image whose outputs a video's or bag's frame would also write.

    Frame ``i`` of ``x.mp4`` writes ``x_<i:06d>_mask.png``: so would an image
    ``x_000005.png``. The stream's length is not known before it is read, so any such name
    is refused.
    """
    for s in streams:
        pattern = re.compile(re.escape(s.stem) + r"_(\d{6})")
        for p in images:
            m = pattern.fullmatch(p.stem)
            if m:
                raise ValueError(f"{p} and frame {int(m.group(1))} of {s} would both write "
                                 f"{out / (p.stem + '_mask.png')}; rename one or run them separately")


def run(args) -> int:
    from visnav.image import load_rgb

    size = _parse_size(args.working_size)
    if args.theta is not None and not np.isfinite(args.theta):
        raise ValueError(f"--theta must be a finite angle in degrees, got {args.theta}")
    if args.theta is not None and resolve(args.method) not in THETA_METHODS:
        raise ValueError(f"--theta applies to --method {_or(THETA_METHODS)}, not {args.method}")
    for item in args.images:
        check_input(item, "input", folder=None)
    streams = [Path(i) for i in args.images if _is_stream(Path(i))]
    if args.overlay:
        if args.out or args.overlays or args.cost:
            raise ValueError("--overlay writes one file; drop --out, --overlays and --cost "
                             "(or drop --overlay and write masks with --out)")
        if len(args.images) != 1:
            raise ValueError(f"--overlay takes one input (a video, bag or image), got {len(args.images)}; "
                             "for several images give --out DIR --overlays")
        from visnav._io import check_outputs

        check_outputs({"--overlay": args.overlay}, {args.images[0]: args.images[0]})
        if not streams:
            return _still_overlay(args, Path(args.images[0]), size)
        return _run_overlay(args, streams[0], size)
    if not args.out:
        raise ValueError("give --out DIR for the masks (or --overlay FILE for one video, bag or image)")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise CommandError(f"--out {out} exists and is not a folder")
    paths = _inputs([i for i in args.images if not _is_stream(Path(i))], out)
    plans = _outputs(paths + [s.with_name(f"{s.stem}_000000{s.suffix}") for s in streams], out, args.cost,
                     args.overlays)
    _frame_stems(paths, streams, out)
    _check_users_files(plans[: len(paths)], paths, out)
    from visnav._io import check_writable

    check_writable(out, folder=True)

    failed: list[tuple[Path, int, str]] = []
    try:
        for path in paths:
            try:
                _detect_and_save(args, load_rgb(path), size, str(path), out, path.stem)
            except Exception as exc:  # noqa: BLE001 - one bad image must not stop the batch
                failed.append(_failed(path, exc, "skipped"))
        for path in streams:  # a video or bag is one item: it stops at its first bad frame
            try:
                source = open_from_args(path, args)
                n = 0
                for f in progress(source, len(source), f"visnav detect {path}"):
                    _detect_and_save(args, f.image, size, f"{path} frame {f.index}", out,
                                     f"{path.stem}_{f.index:06d}")
                    n += 1
                if n == 0:
                    raise ValueError(_no_frames(path, args))
            except Exception as exc:  # noqa: BLE001 - one bad input must not stop the others
                failed.append(_failed(path, exc, "stopped"))
    finally:  # also after Ctrl-C: a later run must know these files are its own
        written = [Path(k) for k in args.__dict__.get("_written", ())]
        if written and _key(out) in {_key(p.parent) for p in paths}:
            try:
                _record_outputs(out, written)
            except OSError:
                pass  # the next run then asks before replacing them: nothing is lost
    if failed:
        names = ", ".join(str(p) for p, _, _ in failed)
        raise CommandError(f"{len(failed)} of {len(paths) + len(streams)} input(s) failed: {names}",
                           max(s for _, s, _ in failed))
    return 0


def _no_frames(path: Path, args) -> str:
    """Why a video or bag gave no frame, for the error line."""
    chosen = [f"--{k} {getattr(args, k)}" for k in ("start", "end") if getattr(args, k) is not None]
    return f"{path} yields no frames" + (f" between {' and '.join(chosen)}" if chosen else "")


def _failed(path: Path, exc: Exception, verb: str) -> tuple[Path, int, str]:
    """Report one failed input in one line; a bug or a closed stdout goes on up."""
    described = describe_error(exc)
    if described is None or isinstance(exc, BrokenPipeError):
        raise exc
    print(f"visnav detect: {verb} {path}: {' '.join(described[1].split())}", file=sys.stderr)
    return (path, *described)


def _is_stream(p: Path) -> bool:
    """A video file or a ROS bag (anything but an image file or a plain folder of images)."""
    from visnav.io import source_kind

    kind = source_kind(p)
    return kind == "bag" or (kind == "video" and p.is_file())


def _detect_one(args, rgb: np.ndarray, size: tuple[int, int], name: str):
    """The detection of one frame at the working size, and its mask at the frame's size."""
    from visnav import segment
    from visnav.image import resize_mask, resize_to_working

    small = resize_to_working(rgb, size)
    kwargs = {} if args.theta is None else {"theta_deg": args.theta}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", segment.PathNotFoundWarning)
        det = segment.detect(small, args.method, **kwargs)
    for w in caught:
        if issubclass(w.category, segment.PathNotFoundWarning):
            print(f"visnav detect: warning: {name}: {w.message}", file=sys.stderr)
        else:  # pass other warnings on unchanged
            warnings.warn_explicit(w.message, w.category, w.filename, w.lineno)
    return det, resize_mask(det.mask, rgb.shape[:2])


def _detect_and_save(args, rgb: np.ndarray, size: tuple[int, int], name: str, out: Path, stem: str) -> None:
    from visnav import segment
    from visnav.image import save_png

    det, mask = _detect_one(args, rgb, size, name)
    images = {"mask": mask}
    if args.cost:  # every image is computed before any is written
        c = cv2.resize(segment.cost_map(det.mask), (rgb.shape[1], rgb.shape[0]), interpolation=cv2.INTER_LINEAR)
        images["cost"] = np.round(np.clip(c, 0, 1) * 255).astype(np.uint8)
    if getattr(args, "overlays", False):
        from visnav.plots import overlay_mask

        images["overlay"] = overlay_mask(rgb, mask)
    written = args.__dict__.setdefault("_written", set())
    targets = {k: out / f"{stem}_{k}.png" for k in images}
    for target in targets.values():
        if _key(target) in written:  # a check before the run should have caught it
            raise ValueError(f"{name} would overwrite {target}, written earlier in this run")
    from visnav._io import OutputSet

    with OutputSet() as files:
        for k, img in images.items():
            save_png(files.path(targets[k]), img)
    written.update(_key(t) for t in targets.values())
    print(f"{name}: {100.0 * det.fraction:.1f}% path -> {targets['mask']}")


def _still_overlay(args, path: Path, size: tuple[int, int]) -> int:
    """One image with its detected path tinted (thesis Fig 3 colours), to ``--overlay``."""
    from visnav.image import load_rgb, save_png
    from visnav.plots import overlay_mask

    target = Path(args.overlay)
    if target.suffix.lower() != ".png":
        raise ValueError(f"--overlay for an image input writes a PNG image, so its name must end in .png, "
                         f"got {args.overlay!r}")
    rgb = load_rgb(path)
    det, mask = _detect_one(args, rgb, size, str(path))
    save_png(target, overlay_mask(rgb, mask))
    print(f"{path}: {100.0 * det.fraction:.1f}% path -> {target}")
    return 0


def _run_overlay(args, path: Path, size: tuple[int, int]) -> int:
    """Write one video of the source's frames with the detected path tinted (thesis Fig 3)."""
    from visnav.image import IMAGE_SUFFIXES
    from visnav.io import write_video
    from visnav.plots import overlay_mask

    source = open_from_args(path, args)
    fractions: list[float] = []
    times: list[float] = []

    def tinted():
        for f in progress(source, len(source), f"visnav detect {path}"):
            det, mask = _detect_one(args, f.image, size, f"{path} frame {f.index}")
            fractions.append(det.fraction)
            times.append(f.time_s)
            yield overlay_mask(f.image, mask)

    fps = getattr(source, "fps", 0.0) / args.stride if source.kind == "video" else 0.0
    if not fps > 0:
        fps = 10.0  # a bag's or folder's frames carry stamps, not a rate
    if Path(args.overlay).suffix.lower() in IMAGE_SUFFIXES:
        raise ValueError(f"--overlay for a video or bag input writes a video (.mp4, .avi), got {args.overlay!r}")
    it = tinted()
    try:
        first = next(it)
    except StopIteration:
        raise ValueError(_no_frames(path, args)) from None
    write_video(args.overlay, itertools.chain([first], it), fps=fps)
    print(f"{path}: {len(fractions)} frames, {100.0 * float(np.mean(fractions)):.1f}% path on average "
          f"-> {args.overlay}")
    return 0
