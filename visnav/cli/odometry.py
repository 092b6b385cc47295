"""``visnav odometry``: a trajectory (and optionally a view map) from a folder of frames.

The frames are the images of ``FRAMES_DIR`` in name order, or of ``FRAMES_DIR/frames``
when that folder exists (the layout ``visnav synth`` writes). The camera comes from
``--camera`` or ``FRAMES_DIR/camera.json``. Poses are written as CSV with the header
``frame,x,y,theta`` (frame index, metres, radians; x forward and y left at the first
frame), or with ``--tum`` in the TUM trajectory format ``timestamp tx ty tz qx qy qz qw``
(frame index as timestamp, z = 0) that ``evo`` reads. Without ``--out`` the poses go to
standard output. ``--map FILE.png`` also writes the binary view map (thesis 4.5.2) of the
path masks: ``FRAMES_DIR/masks`` when it holds one mask per frame (``*_path.png`` when
there are such files, as ``visnav synth`` writes them), else the masks the thesis's
detector finds in each (RGB) frame.
"""

from __future__ import annotations

import argparse
import io
import sys
import warnings
from pathlib import Path

import numpy as np

from visnav.cli import CommandError


def add_parser(sub) -> argparse.ArgumentParser:
    from visnav.motion import METHODS, SPACES

    p = sub.add_parser("odometry", help="visual odometry of a ground camera from a folder of frames")
    p.add_argument("frames_dir", metavar="FRAMES_DIR", help="folder of frames (or of frames/)")
    p.add_argument("--method", required=True, choices=list(METHODS),
                   help="block matching, phase correlation, dense flow or SIFT features")
    p.add_argument("--space", default="gray", choices=list(SPACES),
                   help="image space the motion is measured on (default gray)")
    p.add_argument("--camera", metavar="JSON", help="camera file (default FRAMES_DIR/camera.json)")
    p.add_argument("--out", metavar="FILE", help="poses file (default: standard output)")
    p.add_argument("--tum", action="store_true", help="write the TUM format instead of CSV")
    p.add_argument("--map", metavar="PNG", help="also write the binary view map")
    p.add_argument("--m-per-cell", type=float, default=0.05, metavar="M",
                   help="view-map resolution in metres per cell (default 0.05)")
    return p


def format_poses(poses: np.ndarray, tum: bool = False) -> str:
    """Poses (T, 3) as CSV ``frame,x,y,theta`` or TUM ``t tx ty tz qx qy qz qw`` text."""
    buf = io.StringIO()
    if tum:
        for i, (x, y, th) in enumerate(poses):
            buf.write(f"{i} {x:.6f} {y:.6f} 0.000000 0.000000 0.000000 "
                      f"{np.sin(th / 2):.9f} {np.cos(th / 2):.9f}\n")
    else:
        buf.write("frame,x,y,theta\n")
        for i, (x, y, th) in enumerate(poses):
            buf.write(f"{i},{x:.6f},{y:.6f},{th:.6f}\n")
    return buf.getvalue()


def _frames_folder(root: Path) -> Path:
    if not root.exists():
        raise FileNotFoundError(f"frames folder {root} does not exist")
    if not root.is_dir():
        raise NotADirectoryError(f"FRAMES_DIR {root} is not a folder")
    sub = root / "frames"
    return sub if sub.is_dir() else root


def run(args) -> int:
    from visnav.geometry import Camera
    from visnav.image import list_images, load_gray, load_mask, load_rgb
    from visnav.motion import estimate_trajectory

    root = Path(args.frames_dir)
    folder = _frames_folder(root)
    files = list_images(folder)
    if not files:
        raise CommandError(f"no images (png, jpg, ppm, tif) in {folder}")
    cam_path = Path(args.camera) if args.camera else root / "camera.json"
    if not cam_path.exists():
        where = f"--camera {cam_path}" if args.camera else f"{cam_path} (or give --camera)"
        raise FileNotFoundError(f"camera file not found: {where}")
    camera = Camera.from_json(cam_path)
    if args.m_per_cell <= 0:
        raise ValueError(f"--m-per-cell must be > 0, got {args.m_per_cell}")
    if args.out and Path(args.out).is_dir():
        raise IsADirectoryError(f"--out {args.out} is a folder; give a file name")

    masks_dir = root / "masks"
    mask_files = list_images(masks_dir) if masks_dir.is_dir() else []
    # ``visnav synth`` writes <frame>_path.png and <frame>_shadow.png side by side.
    path_files = [f for f in mask_files if f.stem.endswith("_path")]
    mask_files = path_files or mask_files
    use_mask_files = bool(args.map) and len(mask_files) == len(files)
    need_rgb = args.space == "invariant" or (bool(args.map) and not use_mask_files)
    load = load_rgb if need_rgb else load_gray
    if need_rgb:
        why = "--space invariant" if args.space == "invariant" else "detecting path masks for --map"
        try:
            load_rgb(files[0])
        except ValueError:
            raise ValueError(f"{why} needs RGB frames, but {files[0]} is a gray image") from None

    masks: list[np.ndarray] = []

    def frames():
        for i, f in enumerate(files):
            img = load(f)
            if args.map:
                masks.append(load_mask(mask_files[i]) if use_mask_files else _detect(img))
            yield img

    traj = estimate_trajectory(frames(), camera, method=args.method, space=args.space)
    text = format_poses(traj.poses, tum=args.tum)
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
    bad = len(traj.estimates) - sum(e.ok for e in traj.estimates)
    dest = args.out or "stdout"
    print(f"{len(files)} frames, {bad} steps held the pose; poses -> {dest}"
          + (f", map -> {args.map}" if args.map else ""), file=sys.stderr)
    return 0


def _detect(rgb: np.ndarray) -> np.ndarray:
    from visnav.segment import detect_path

    with warnings.catch_warnings():
        # A frame without a path gives an empty mask, which the map simply does not add.
        warnings.simplefilter("ignore")
        return detect_path(rgb).mask
