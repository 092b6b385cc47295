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
else the masks the thesis's detector finds in each (RGB) frame.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np

from visnav.cli._sources import add_source_arguments, open_from_args, progress
from visnav.io import TimedPoses, associate, format_trajectory, read_trajectory


def add_parser(sub) -> argparse.ArgumentParser:
    from visnav.motion import METHODS, SPACES

    p = sub.add_parser("odometry", help="visual odometry of a ground camera from frames, a video or a ROS bag")
    p.add_argument("frames_dir", metavar="SOURCE",
                   help="folder of frames (or of frames/), a video file, or a ROS bag")
    p.add_argument("--method", required=True, choices=list(METHODS),
                   help="block matching, phase correlation, dense flow or SIFT features")
    p.add_argument("--space", default="gray", choices=list(SPACES),
                   help="image space the motion is measured on (default gray)")
    p.add_argument("--camera", metavar="JSON", help="camera file (default SOURCE/camera.json)")
    p.add_argument("--height-m", type=float, metavar="M",
                   help="camera height above the ground, with a bag's CameraInfo intrinsics")
    p.add_argument("--pitch-deg", type=float, metavar="DEG",
                   help="camera pitch below the horizon, with a bag's CameraInfo intrinsics")
    p.add_argument("--out", metavar="FILE", help="poses file (default: standard output)")
    fmt = p.add_mutually_exclusive_group()
    fmt.add_argument("--tum", action="store_true", help="write the TUM format instead of CSV")
    fmt.add_argument("--kitti", action="store_true", help="write the KITTI format (12 numbers a line)")
    p.add_argument("--truth", metavar="FILE",
                   help="score the poses against a TUM, KITTI or CSV trajectory (ATE, RPE, drift on stderr)")
    p.add_argument("--map", metavar="PNG", help="also write the binary view map")
    p.add_argument("--m-per-cell", type=float, default=0.05, metavar="M",
                   help="view-map resolution in metres per cell (default 0.05)")
    add_source_arguments(p)
    return p


def run(args) -> int:
    from visnav.image import list_images, load_mask
    from visnav.motion import estimate_trajectory

    root = Path(args.frames_dir)
    if not root.exists():
        raise FileNotFoundError(f"source {root} does not exist")
    if args.m_per_cell <= 0:
        raise ValueError(f"--m-per-cell must be > 0, got {args.m_per_cell}")
    if args.out and Path(args.out).is_dir():
        raise IsADirectoryError(f"--out {args.out} is a folder; give a file name")
    source = open_from_args(root, args, gray=True)
    camera = _camera(args, root, source)

    masks_dir = root / "masks"
    mask_files = list_images(masks_dir) if source.kind == "folder" and masks_dir.is_dir() else []
    # ``visnav synth`` writes <frame>_path.png and <frame>_shadow.png side by side.
    path_files = [f for f in mask_files if f.stem.endswith("_path")]
    mask_files = path_files or mask_files
    use_mask_files = bool(args.map) and len(mask_files) == len(source)
    need_rgb = args.space == "invariant" or (bool(args.map) and not use_mask_files)
    if need_rgb:
        why = "--space invariant" if args.space == "invariant" else "detecting path masks for --map"
        source = open_from_args(root, args, gray=False)
        try:
            next(iter(source))
        except ValueError as exc:
            raise ValueError(f"{why} needs RGB frames, but {exc}") from None

    truth = read_trajectory(args.truth) if args.truth else None
    masks: list[np.ndarray] = []
    stamps: list[float] = []
    indices: list[int] = []

    def frames():
        for f in progress(source, len(source), "visnav odometry"):
            if args.map:
                masks.append(load_mask(mask_files[f.index]) if use_mask_files else _detect(f.image))
            stamps.append(f.time_s)
            indices.append(f.index)
            yield f.image

    traj = estimate_trajectory(frames(), camera, method=args.method, space=args.space)
    fmt = "tum" if args.tum else "kitti" if args.kitti else "csv"
    text = format_trajectory(traj.poses, fmt, stamps=stamps)
    if args.out:
        from visnav._io import write_text

        write_text(args.out, text)
    else:
        sys.stdout.write(text)
    if args.map:
        from visnav.mapping import ViewMap

        vm = ViewMap(camera, m_per_cell=args.m_per_cell)
        for mask, pose in zip(masks, traj.poses):
            if mask.shape != camera.shape:
                raise ValueError(f"mask shape {mask.shape} does not match the camera {camera.shape}")
            vm.add(mask, pose)
        vm.to_png(args.map)
    if truth is not None:
        est = TimedPoses(traj.poses, np.array(stamps), fmt, np.array(indices))
        print(_score_line(est, truth, args.truth), file=sys.stderr)
    bad = len(traj.estimates) - sum(e.ok for e in traj.estimates)
    dest = args.out or "stdout"
    print(f"{len(traj.poses)} frames, {bad} steps held the pose; poses -> {dest}"
          + (f", map -> {args.map}" if args.map else ""), file=sys.stderr)
    return 0


def _score_line(est, truth, name: str) -> str:
    """One line of trajectory scores of ``est`` against the truth file ``name``."""
    from visnav.metrics.trajectory import trajectory_errors

    e, t = associate(est, truth)
    if len(e) < 2:
        raise ValueError(f"only {len(e)} pose(s) of the estimate pair with the truth {name}; need 2 or more")
    s = trajectory_errors(e, t)
    return (f"against {name} ({len(e)} poses paired, {s.length_m:.2f} m): ATE {s.ate_m:.3f} m, "
            f"RPE {s.rpe_m:.4f} m and {s.rpe_deg:.3f} deg per step ({100 * s.rpe_per_m:.2f}% of the distance), "
            f"end-point drift {s.drift_pct:.2f}%")


def _camera(args, root: Path, source):
    """The camera from --camera, SOURCE/camera.json, or a bag's CameraInfo with the mounting."""
    from visnav.geometry import Camera

    if args.camera or source.kind == "folder":
        cam_path = Path(args.camera) if args.camera else root / "camera.json"
        if not cam_path.exists():
            where = f"--camera {cam_path}" if args.camera else f"{cam_path} (or give --camera)"
            raise FileNotFoundError(f"camera file not found: {where}")
        return Camera.from_json(cam_path)
    if source.intrinsics is None:
        found = "a video carries no calibration" if source.kind == "video" else \
            f"bag {root} has no sensor_msgs/CameraInfo topic"
        raise ValueError(f"give the camera with --camera JSON: {found}")
    if args.height_m is None or args.pitch_deg is None:
        raise ValueError(f"the intrinsics come from {source.info_topic}; give the mounting with "
                         "--height-m and --pitch-deg (or the whole camera with --camera)")
    return source.intrinsics.to_camera(height_m=args.height_m, pitch_deg=args.pitch_deg)


def _detect(rgb: np.ndarray) -> np.ndarray:
    from visnav.segment import detect_path

    with warnings.catch_warnings():
        # A frame without a path gives an empty mask, which the map simply does not add.
        warnings.simplefilter("ignore")
        return detect_path(rgb).mask
