"""``visnav odometry``: a trajectory (and optionally a view map) from a folder, video or bag.

SOURCE is a folder of frames (its images in name order, or those of ``SOURCE/frames``
when that folder exists, the layout ``visnav synth`` writes), a video file, or a ROS 1 /
ROS 2 bag (``--topic`` names its image topic; see :mod:`visnav.io`). The camera comes
from ``--camera`` or ``SOURCE/camera.json``; for a bag with a ``sensor_msgs/CameraInfo``
topic, from its intrinsics with ``--height-m`` and ``--pitch-deg``. Poses are written as
CSV with the header ``frame,x,y,theta`` (frame index, metres, radians; x forward and y
left at the first frame), with ``--tum`` in the TUM format ``timestamp tx ty tz qx qy qz
qw`` that ``evo`` reads (the source's timestamps: a video's presentation time, a bag's
header stamps, a folder's frame index), or with ``--kitti`` as KITTI's 12 numbers a line.
Without ``--out`` the poses go to standard output. ``--map FILE.png`` also writes the
binary view map (thesis 4.5.2) of the path masks: ``SOURCE/masks`` when it holds one mask
per frame (``*_path.png`` when there are such files, as ``visnav synth`` writes them),
else the masks the project's recommended detector (``visnav detect --method best``) finds
in each RGB frame at the working size (240 x 320, resized back), else (gray frames, which
that colour detector cannot read) the fixed trapezoid prior. The PNG is drawn by
:func:`visnav.mapping.render_map`: the cells, the estimated track, its start and end,
and a scale bar in metres; ``--map-cells FILE.png`` writes the bare cells (255 path,
one pixel a cell), the mask ``visnav plan`` reads, and ``FILE.png.json`` beside it (the
world position of the centre of cell (0, 0) and the metres per cell), with which ``visnav
plan --start-from POSES`` puts the drive's last pose on the map.

All outputs are checked before any frame is read: none may be one of the inputs (a frame,
a mask, the camera or truth file, under any name), two may not name one file, and none may
be a symbolic link. The camera's ``width`` and ``height``, when given, must be those of
frame 0. The files are written only once everything has succeeded (the poses, the score
against the truth, the maps, the plot) and replace the earlier ones together.
"""

from __future__ import annotations

import argparse
import re
import sys
from collections import Counter
import warnings
from pathlib import Path

import numpy as np

from visnav.cli._sources import add_source_arguments, open_from_args, progress
from visnav.io import TimedPoses, associate, format_trajectory, read_trajectory
from visnav.se2 import transform_points_unchecked
from visnav.cli import EXIT_STATUSES

#: Largest view map, in cells (8192 x 8192 float32 sums and counts: 512 MiB).
MAX_MAP_CELLS = 8192 * 8192

__all__ = [
    "CAMERA_KEYS",
    "MAP_MASKS",
    "add_parser",
    "run",
    "summary",
]

#: Where ``--map`` takes its path masks from, as the summary line names it.
MAP_MASKS = {"files": "masks from SOURCE/masks", "best": "masks by the best detector",
             "trapezoid": "gray frames: masks are the fixed trapezoid prior"}

#: Keys of a camera.json (pitch_deg, width, height and height_m may be left out).
CAMERA_KEYS = ("fx", "fy", "cx", "cy", "height_m", "pitch_deg", "width", "height")


def add_parser(sub) -> argparse.ArgumentParser:
    from visnav.motion import METHODS, SPACES

    from visnav.image import MAX_IMAGE_PIXELS

    p = sub.add_parser(
        "odometry", help="visual odometry of a ground camera from frames, a video or a ROS bag",
        description="Visual odometry of a ground camera. The camera file is a camera.json with "
        "the keys " + ", ".join(CAMERA_KEYS) + " (pitch_deg optional: absent, the epipolar method "
        "estimates the pitch from the frames; width and height optional: the frames' size; "
        "height_m optional when --height-m is given), or a KITTI calib.txt (fx, fy, cx, cy from "
        "P0; give --height-m).",
        epilog=f"size limits: frames up to {MAX_IMAGE_PIXELS:,} pixels; --map up to "
               f"{MAX_MAP_CELLS:,} cells (the drive's extent over --m-per-cell squared; one "
               f"frame's footprint is checked before any work when the pitch is given, the "
               f"whole map before any file is written).\n\n{EXIT_STATUSES}",
        formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("frames_dir", metavar="SOURCE",
                   help="folder of frames (or of frames/), a video file, or a ROS bag")
    p.add_argument("--method", default="epipolar", choices=list(METHODS),
                   help="epipolar-ground odometry (default: rotation and heading from the essential "
                   "matrix, scale and pitch from the ground), or the thesis's top-down block matching, "
                   "phase correlation, dense flow or SIFT features (these need a given pitch)")
    p.add_argument("--space", default="gray", choices=list(SPACES),
                   help="image the motion is measured on: gray, or invariant (the invariant image "
                        "of eq 2, not the detector of that name) (default gray)")
    p.add_argument("--camera", metavar="FILE",
                   help="camera.json or KITTI calib.txt (default SOURCE/camera.json)")
    p.add_argument("--height-m", type=float, metavar="M",
                   help="camera height above the ground, metres (overrides the camera file's height_m)")
    p.add_argument("--pitch-deg", type=float, metavar="DEG",
                   help="camera pitch below the horizon, degrees (overrides the camera file's; "
                   "without either the epipolar method estimates it)")
    p.add_argument("--plot", metavar="PNG",
                   help="draw the trajectory to this PNG (with --truth: the truth too, ATE and drift in the title)")
    p.add_argument("--out", metavar="FILE", help="poses file (default: standard output)")
    fmt = p.add_mutually_exclusive_group()
    fmt.add_argument("--tum", action="store_true", help="write the TUM format instead of CSV")
    fmt.add_argument("--kitti", action="store_true", help="write the KITTI format (12 numbers a line)")
    p.add_argument("--truth", metavar="FILE",
                   help="score the poses against a TUM, KITTI or CSV trajectory (ATE, RPE, drift on stderr)")
    p.add_argument("--map", metavar="PNG",
                   help="also write the binary view map (path white, seen gray, unseen dark) with the "
                   "track, start, end and a scale bar; its masks come from SOURCE/masks, else the "
                   "best detector (visnav detect --method best) on RGB frames, else (gray frames) the fixed trapezoid prior of "
                   "visnav.segment.detect_path_trapezoid")
    p.add_argument("--map-cells", metavar="PNG",
                   help="also write the bare view map, one pixel a cell (255 path, 0 not path or unseen; "
                   "row 0 at +y), as visnav plan reads a mask")
    p.add_argument("--m-per-cell", type=float, default=0.05, metavar="M",
                   help="view-map resolution in metres per cell (default 0.05)")
    add_source_arguments(p)
    return p


def run(args) -> int:
    from visnav.image import load_mask
    from visnav.motion import estimate_trajectory

    from visnav._io import check_input

    # Checked under the options' own names (the camera's keys are height_m and pitch_deg).
    if args.height_m is not None and not (np.isfinite(args.height_m) and args.height_m > 0):
        raise ValueError(f"--height-m must be a finite number of metres > 0, got {args.height_m}")
    if args.pitch_deg is not None and not (0 <= args.pitch_deg < 90):
        raise ValueError(f"--pitch-deg must be a number of degrees in [0, 90), got {args.pitch_deg}")
    root = check_input(args.frames_dir, "source", folder=None)
    for name, value in (("--camera", args.camera), ("--truth", args.truth)):
        if value is not None:
            check_input(value, name)
    _check_outputs(args)
    want_map = args.map or args.map_cells
    source = open_from_args(root, args, gray=True)
    if len(source) == 0:
        raise ValueError(f"source {root} holds no frames")
    _check_outputs_against_inputs(args, root, source)
    camera, pitch_given = _camera(args, root, source)
    if args.method != "epipolar" and not pitch_given:
        raise ValueError(f"--method {args.method} needs the camera's pitch (pitch_deg in the camera "
                         "file or --pitch-deg); only the epipolar method estimates it")
    if want_map and pitch_given:
        _map_cells(camera, args.m_per_cell, np.zeros((1, 3)))  # one frame's footprint

    mask_files = _mask_files(root, source) if want_map else []
    use_mask_files = bool(mask_files)
    detector = None  # how --map gets its masks: None (mask files), "best" or "trapezoid"
    if want_map and not use_mask_files:
        detector = "best"
    if args.space == "invariant" or detector:
        rgb_source = open_from_args(root, args, gray=False)
        try:
            next(iter(rgb_source))
            source = rgb_source
        except ValueError as exc:
            if args.space == "invariant":
                raise ValueError(f"--space invariant needs RGB frames, but {exc}") from None
            # Frames that read as gray but not as RGB: the colour detector cannot run, the
            # fixed trapezoid prior (which ignores the pixels) can.
            detector = "trapezoid"

    truth = read_trajectory(args.truth) if args.truth else None
    masks: list[np.ndarray] = []
    stamps: list[float] = []
    indices: list[int] = []

    def frames():
        for f in progress(source, len(source), "visnav odometry"):
            if want_map:
                masks.append(load_mask(mask_files[f.index]) if use_mask_files else _detect(f.image, detector))
            stamps.append(f.time_s)
            indices.append(f.index)
            yield f.image

    options = {"estimate_pitch": not pitch_given} if args.method == "epipolar" else {}
    traj = estimate_trajectory(frames(), camera, method=args.method, space=args.space, **options)
    if len(traj.poses) == 0:
        raise ValueError(f"source {root} yields no frames" + (" in the --start/--end range"
                         if args.start is not None or args.end is not None else ""))
    if want_map:
        _map_cells(camera, args.m_per_cell, traj.poses)  # the whole drive, before any file
    fmt = "tum" if args.tum else "kitti" if args.kitti else "csv"
    text = format_trajectory(traj.poses, fmt, stamps=stamps)
    # Everything that can fail on the data comes before the first file is replaced: the
    # score against the truth, the map. Then all files are renamed into place together.
    paired = score = None
    if truth is not None:
        est = TimedPoses(traj.poses, np.array(stamps), fmt, np.array(indices))
        score = _score_line(est, truth, args.truth)
        paired = associate(est, truth)
    vm = _build_map(args, camera, masks, traj.poses) if want_map else None
    from visnav._io import OutputSet

    with OutputSet() as files:
        if args.out:
            files.path(args.out).write_text(text, encoding="utf-8")
        if vm is not None:
            _write_maps(args, vm, traj.poses, files)
        if args.plot:
            _plot(traj, paired, files.path(args.plot), args.method)
    if not args.out:
        sys.stdout.write(text)
    if score is not None:
        print(score, file=sys.stderr)
    print(summary(traj, pitch_given, args.out or "stdout")
          + (f", map ({MAP_MASKS[detector or 'files']}) -> "
             + " and ".join(t for t in (args.map, args.map_cells) if t) if want_map else "")
          + (f", plot -> {args.plot}" if args.plot else ""), file=sys.stderr)
    return 0


def _outputs(args) -> dict[str, str | None]:
    out = {"--out": args.out, "--map": args.map, "--map-cells": args.map_cells, "--plot": args.plot}
    if args.map_cells:
        out["--map-cells placement"] = f"{args.map_cells}.json"
    return out


def _check_outputs(args) -> None:
    """Every output file can be written and is named as what it holds, before any work."""
    if args.out and Path(args.out).is_dir():
        raise IsADirectoryError(f"--out {args.out} is a folder; give a file name")
    from visnav._io import check_outputs

    inputs = {"SOURCE": args.frames_dir, "--camera": args.camera, "--truth": args.truth}
    check_outputs(_outputs(args), inputs)
    for name, target in (("--map", args.map), ("--map-cells", args.map_cells)):
        if target and not target.lower().endswith(".png"):
            raise ValueError(f"{name} writes a PNG image, so its name must end in .png, got {target!r}")
    if args.plot and not args.plot.lower().endswith(".png"):
        raise ValueError(f"--plot must name a .png file, got {args.plot}")


def _check_outputs_against_inputs(args, root: Path, source) -> None:
    """No output may replace a file the run reads: a frame, a mask, the camera file."""
    from visnav.image import list_images
    from visnav._io import check_outputs

    inputs: dict[str, object] = {"--camera": args.camera, "--truth": args.truth}
    if source.kind == "folder":
        inputs["camera file"] = root / "camera.json"
        for i, f in enumerate(source.files):
            inputs[f"frame {i}"] = f
        if (root / "masks").is_dir():
            for f in list_images(root / "masks"):
                inputs[f"mask {f.name}"] = f
    else:
        inputs["SOURCE"] = root
    check_outputs(_outputs(args), inputs)


def _mask_files(root: Path, source) -> list[Path]:
    """The path masks of a frame folder (``masks/``, one per frame; ``<frame>_path.png``
    where ``visnav synth`` wrote path and shadow masks side by side), or [] when there
    is not one per frame."""
    from visnav.image import list_images

    masks_dir = root / "masks"
    mask_files = list_images(masks_dir) if source.kind == "folder" and masks_dir.is_dir() else []
    path_files = [f for f in mask_files if f.stem.endswith("_path")]
    mask_files = path_files or mask_files
    return mask_files if len(mask_files) == len(source) else []


def _build_map(args, camera, masks: list[np.ndarray], poses: np.ndarray):
    """The view map of the drive's masks (a :class:`visnav.mapping.ViewMap`)."""
    from visnav.mapping import ViewMap

    vm = ViewMap(camera, m_per_cell=args.m_per_cell)
    for mask, pose in zip(masks, poses):
        if mask.shape != camera.shape:
            raise ValueError(f"mask shape {mask.shape} does not match the camera {camera.shape}")
        vm.add(mask, pose)
    return vm


def _write_maps(args, vm, poses: np.ndarray, files) -> None:
    """``--map`` drawn with its track; ``--map-cells`` bare, with ``MAP.png.json`` beside
    it placing the cells in the world (the centre of cell (0, 0) and metres per cell)."""
    import json

    from visnav.image import save_png
    from visnav.mapping import render_map

    if args.map:
        save_png(files.path(args.map), render_map(vm, poses))
    if args.map_cells:
        vm.to_png(files.path(args.map_cells))
        placement = {"origin_xy_m": [float(v) for v in vm.origin], "m_per_cell": float(vm.m_per_cell),
                     "shape": [int(v) for v in vm.shape],
                     "note": "world (x, y) in metres of the centre of cell (row 0, col 0); "
                             "row grows towards -y, col towards +x"}
        files.path(f"{args.map_cells}.json").write_text(json.dumps(placement, indent=2) + "\n", encoding="utf-8")


def _score_line(est, truth, name: str) -> str:
    """One line of trajectory scores of ``est`` against the truth file ``name``."""
    from visnav.metrics.trajectory import trajectory_errors

    e, t = associate(est, truth)
    if len(e) < 2:
        raise ValueError(f"only {len(e)} pose(s) of the estimate pair with the truth {name}; need 2 or more")
    s = trajectory_errors(e, t)
    return (f"against {name} ({len(e)} poses paired, {s.length_m:.2f} m): ATE {s.ate_m:.3f} m, "
            f"RPE {s.rpe_m:.4f} m and {s.rpe_deg:.3f} deg per step ({100 * s.rpe_per_m:.2f}% of the distance), "
            f"end-point drift {s.drift_pct:.2f}%, KITTI relative error {s.kitti_t_pct:.2f}% and "
            f"{s.kitti_r_deg_per_m:.4f} deg/m")


def summary(traj, pitch_given: bool, dest: str) -> str:
    """One line: frames, distance, held steps and the pitch (estimated or given)."""
    from visnav.metrics.trajectory import path_length

    held = [e.reason for e in traj.estimates if not e.ok]
    parts = [f"{len(traj.poses)} frames", f"{path_length(traj.poses):.2f} m", f"{len(held)} steps held the pose"]
    if held:
        # The reasons by kind ("standing still", "blank frame", ...), numbers left out.
        kinds = Counter(re.sub(r"\s*\(.*\)|\d+(\.\d+)?\s*", "", r).strip() for r in held)
        parts[-1] += " (" + ", ".join(f"{n} {k}" for k, n in kinds.most_common()) + ")"
    if np.isfinite(traj.pitch_deg):
        parts.append(f"pitch {traj.pitch_deg:.2f} deg ({'given' if pitch_given else 'estimated'}), "
                     f"roll {traj.roll_deg:.2f} deg")
    elif traj.method == "epipolar":
        parts.append("pitch not estimated (no frame pair moved enough)")
    return ", ".join(parts) + f"; poses -> {dest}"


def _plot(traj, paired, path, method: str) -> None:
    """The trajectory (and, with ``paired`` (estimate, truth) poses, the truth) as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from visnav.metrics.trajectory import trajectory_errors

    fig, ax = plt.subplots(figsize=(6, 6))
    p = traj.poses
    title = f"visnav odometry ({method}): {len(p)} frames"
    if paired is not None and len(paired[0]) >= 2:
        e = trajectory_errors(*paired)
        t = paired[1]
        ax.plot(t[:, 0], t[:, 1], "-", color="0.5", lw=2, label="truth")
        title += f"\nATE {e.ate_m:.3f} m, end-point drift {e.drift_pct:.2f} % of {e.length_m:.1f} m"
    ax.plot(p[:, 0], p[:, 1], "-", color="tab:blue", lw=1.5, label="estimate")
    ax.plot(*p[0, :2], "o", color="limegreen", label="start")
    ax.plot(*p[-1, :2], "o", color="red", label="end")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (m, forward at the start)")
    ax.set_ylabel("y (m, left)")
    ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8)
    fig.tight_layout()
    try:
        fig.savefig(path, format="png", dpi=110)
    finally:
        plt.close(fig)


def _camera(args, root: Path, source):
    """(camera, pitch given?) from --camera, SOURCE/camera.json or a bag's CameraInfo.

    The pitch of the returned camera is the given one, or 0 as the starting guess of an
    estimate; --height-m and --pitch-deg override the file's values.
    """
    from visnav.geometry import Camera

    d: dict = {}
    if args.camera or source.kind == "folder":
        cam_path = Path(args.camera) if args.camera else root / "camera.json"
        if not cam_path.exists():
            where = f"--camera {cam_path}" if args.camera else f"{cam_path} (or give --camera)"
            raise FileNotFoundError(f"camera file not found: {where}")
        d = _read_camera_file(cam_path)
        what = f"camera file {cam_path}"
    elif source.intrinsics is None:
        found = "a video carries no calibration" if source.kind == "video" else \
            f"bag {root} has no sensor_msgs/CameraInfo topic"
        raise ValueError(f"give the camera with --camera JSON: {found} (a KITTI calib.txt also does)")
    else:
        k = source.intrinsics
        d = dict(fx=k.fx, fy=k.fy, cx=k.cx, cy=k.cy, width=k.width, height=k.height)
        what = f"the intrinsics of {source.info_topic}"
    if args.height_m is not None:
        d["height_m"] = args.height_m
    if args.pitch_deg is not None:
        d["pitch_deg"] = args.pitch_deg
    if "height_m" not in d:
        if source.kind != "folder" and not args.camera:
            raise ValueError(f"the intrinsics come from {source.info_topic}; give the mounting with --height-m "
                             "and --pitch-deg (the epipolar method estimates the pitch when it is left out)")
        raise ValueError(f"{what} gives no height_m; give the camera's height with --height-m")
    first = next(iter(source)).image
    h, w = first.shape[:2]
    for key in ("width", "height"):
        v = d.get(key)
        if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))
                              or not float(v).is_integer() or v < 1):
            raise ValueError(f"{what}: {key} must be a whole number of pixels >= 1, got {v!r}")
    if ("width" in d and int(d["width"]) != w) or ("height" in d and int(d["height"]) != h):
        raise ValueError(f"frame 0 is {h}x{w} (rows x columns) but {what} says height "
                         f"{d.get('height', h):g} and width {d.get('width', w):g}; the camera must "
                         "describe these frames (leave width and height out to take the frames' size)")
    d.setdefault("width", int(w))
    d.setdefault("height", int(h))
    pitch_given = "pitch_deg" in d
    d.setdefault("pitch_deg", 0.0)
    return Camera.from_dict(d), pitch_given


def _read_camera_file(path: Path) -> dict:
    """A camera.json as a dict, or a KITTI calib.txt as fx, fy, cx, cy of its P0."""
    import json

    text = path.read_text(encoding="utf-8", errors="replace")
    if text.lstrip().startswith("{"):
        try:
            d = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"camera file {path} is not valid JSON: {exc.msg}") from None
        if not isinstance(d, dict):
            raise ValueError(f"camera file {path} must hold a JSON object, got {type(d).__name__}")
        unknown = sorted(set(d) - set(CAMERA_KEYS))
        if unknown:
            raise ValueError(f"camera file {path} has unknown key {unknown[0]!r}; "
                             f"the keys are {', '.join(CAMERA_KEYS)}")
        missing = [k for k in ("fx", "fy", "cx", "cy") if k not in d]
        if missing:
            raise ValueError(f"camera file {path} is missing key {missing[0]!r}")
        return dict(d)
    from visnav.datasets import read_kitti_calib

    try:
        P0 = read_kitti_calib(path)["P0"]
    except ValueError as exc:
        raise ValueError(f"camera file {path} is neither a camera.json nor a KITTI calib.txt ({exc})") from None
    return dict(fx=float(P0[0, 0]), fy=float(P0[1, 1]), cx=float(P0[0, 2]), cy=float(P0[1, 2]))


def _map_cells(camera, m_per_cell: float, poses: np.ndarray) -> tuple[int, int]:
    """Rows and columns of the view map of ``poses``, refused over :data:`MAX_MAP_CELLS`."""
    from visnav._checks import check_cells, check_positive
    from visnav.mapping import view_extent

    m = check_positive(m_per_cell, "--m-per-cell")
    x0, x1, y0, y1 = view_extent(camera)
    if m > min(x1 - x0, y1 - y0):
        raise ValueError(f"--m-per-cell {m_per_cell:g} is coarser than one frame's view of the ground "
                         f"({x1 - x0:.2f} x {y1 - y0:.2f} m); choose a smaller cell")
    corners = np.array([[x0, y0], [x0, y1], [x1, y0], [x1, y1]])
    world = transform_points_unchecked(poses[:, None, :], corners[None, :, :])
    wx, wy = world[..., 0], world[..., 1]
    rows = (wy.max() - wy.min()) / m + 3
    cols = (wx.max() - wx.min()) / m + 3
    return check_cells(rows, cols, MAX_MAP_CELLS, f"the view map at --m-per-cell {m_per_cell:g}")


def _detect(image: np.ndarray, detector: str) -> np.ndarray:
    """The path mask of one frame at its own size: the best detector (RGB, run at the
    working size) or the trapezoid prior (gray)."""
    from visnav.image import resize_mask, resize_to_working
    from visnav.segment import detect, detect_path_trapezoid

    if detector == "trapezoid":
        # The prior ignores the pixels, so the gray channel stands in for all three.
        return detect_path_trapezoid(np.broadcast_to(image[:, :, None], image.shape[:2] + (3,))).mask
    with warnings.catch_warnings():
        # A frame without a path gives an empty mask, which the map simply does not add.
        warnings.simplefilter("ignore")
        return resize_mask(detect(resize_to_working(image), "best").mask, image.shape[:2])
