"""``visnav adapt``: fine-tune the road network to a camera from one drive of it, unlabelled.

SOURCE is a folder of frames, a video or a ROS bag (as for ``visnav odometry``); POSES is
its trajectory, one pose a frame (the CSV, TUM or KITTI file ``visnav odometry --out``
writes, or a KITTI ``poses.txt``); the camera comes from ``--camera`` (a camera.json or a
KITTI calib.txt) or ``SOURCE/camera.json``, with ``--height-m`` and ``--pitch-deg``: the
footprint projection needs the mounting. The ground the vehicle drives over in the next
metres is projected into each earlier frame and labelled road; the sky and what the
network is already sure is not road are labelled not road
(:mod:`visnav.drive_labels`); the network is fine-tuned on those frames, replaying frames
of its training split (:func:`visnav.experiments.road_adapt.adapt_road_net`). The adapted
network is written to ``--out`` (a ``.npz``), for
``visnav.segment.detect_path_cnn(rgb, model=visnav.segment.RoadNet.load(path))``.
Needs PyTorch (the ``train`` extra).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from visnav.cli import EXIT_STATUSES, CommandError
from visnav.cli._sources import add_source_arguments, open_from_args

__all__ = ["add_parser", "run"]


def add_parser(sub) -> argparse.ArgumentParser:
    from visnav.experiments.road_adapt import ADAPT_EPOCHS

    p = sub.add_parser(
        "adapt", help="fine-tune the road network to a camera from one unlabelled drive with poses",
        description="Fine-tune the road network (visnav detect --method cnn) on one drive of a new "
        "camera: the future footprint of the vehicle, projected into earlier frames, is the road "
        "label. Writes the adapted network as .npz.",
        epilog=EXIT_STATUSES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("frames_dir", metavar="SOURCE", help="folder of frames (or of frames/), a video file, or a ROS bag")
    p.add_argument("--poses", required=True, metavar="FILE",
                   help="the drive's trajectory, one pose a frame (CSV frame,x,y,theta; TUM; KITTI)")
    p.add_argument("--camera", metavar="FILE", help="camera.json or KITTI calib.txt (default SOURCE/camera.json)")
    p.add_argument("--height-m", type=float, metavar="M", help="camera height above the ground (overrides the file)")
    p.add_argument("--pitch-deg", type=float, metavar="DEG", help="camera pitch, degrees down (overrides the file)")
    p.add_argument("--out", required=True, metavar="FILE.npz", help="adapted network to write")
    p.add_argument("--model", metavar="FILE.npz", help="network to start from (default: the shipped one)")
    p.add_argument("--epochs", type=int, default=ADAPT_EPOCHS, metavar="N", help="passes over the drive")
    p.add_argument("--seed", type=int, default=0)
    add_source_arguments(p)
    return p


def _frames(root: Path, args) -> list[np.ndarray]:
    try:
        source = open_from_args(root, args, gray=False)
        return [f.image for f in source]
    except ValueError:  # gray frames: repeated to three channels by the network's input
        source = open_from_args(root, args, gray=True)
        return [f.image for f in source]


def run(args) -> int:
    from visnav import segment
    from visnav.cli.odometry import _camera
    from visnav.io import read_trajectory

    root = Path(args.frames_dir)
    if not root.exists():
        raise FileNotFoundError(f"source {root} does not exist")
    out = Path(args.out)
    if out.suffix != ".npz":
        raise ValueError(f"--out must name a .npz file, got {args.out!r}")
    if not out.parent.is_dir():
        raise FileNotFoundError(f"--out {out}: folder {out.parent} does not exist")
    if args.epochs < 1:
        raise ValueError(f"--epochs must be >= 1, got {args.epochs}")
    try:
        import torch  # noqa: F401
    except ImportError:
        raise CommandError("visnav adapt trains with PyTorch: pip install 'visnav[train]'", 1) from None
    start = segment.RoadNet.load(args.model) if args.model else segment.default_road_net()
    poses = read_trajectory(args.poses).poses
    frames = _frames(root, args)
    if len(frames) != len(poses):
        raise ValueError(f"source {root} has {len(frames)} frames but {args.poses} holds {len(poses)} poses; "
                         "give one pose a frame")
    camera, pitch_given = _camera(args, root, open_from_args(root, args, gray=True))
    if not pitch_given:
        raise ValueError("the footprint projection needs the camera's pitch: give --pitch-deg "
                         "(or pitch_deg in the camera file)")
    from visnav.experiments.road_adapt import adapt_road_net

    net = adapt_road_net(frames, np.asarray(poses, float), camera, net=start, epochs=args.epochs, seed=args.seed)
    net.save(out)
    print(f"adapted on {net.info['labelled_frames']} labelled frames of {len(frames)} "
          f"({net.info['epochs']} passes) -> {out}")
    return 0
