"""Adapting the road network to a new camera from one drive of it, without a labelled frame.

:func:`adapt_road_net` fine-tunes :func:`visnav.segment.default_road_net` (or any
:class:`visnav.segment.RoadNet`) on the self-supervised labels of one drive
(:func:`visnav.drive_labels.drive_label_maps`: the future footprint is road, the sky and
what the network itself is sure is not road are not), every pass also replaying as many
frames of the labelled training split, so that what the training split teaches about the
rest of the frame is kept. ``visnav adapt`` (:mod:`visnav.cli.adapt`) runs it on a user's
frames and poses.

Two measurements of what it does, neither of which uses a held-out truth to choose
anything (the settings below were fixed before either was run):

* :func:`kitti_adaptation`: adapt on the bundled KITTI odometry drive (sequence 06,
  51 gray frames with poses, camera 1.65 m above the road), score before / after on the
  KITTI road frames (another drive of the same camera family, colour, with truth);
* :func:`synthetic_adaptation`: a rendered camera unlike the training scenes' (wide lens,
  mounted high and nearly level): adapt on one drive, score before / after on another
  drive of the same camera in another world, against the rendered truth.

Command: ``python -m visnav.experiments.road_adapt`` (prints both tables; minutes).
"""

from __future__ import annotations

import sys
from typing import Sequence

import numpy as np
import pandas as pd

from visnav import drive_labels, segment
from visnav.geometry import Camera, default_camera
from visnav.image import WORKING_SIZE, resize_to_working

__all__ = [
    "ADAPT_COMMAND",
    "ADAPT_EPOCHS",
    "ADAPT_LR",
    "ADAPT_REPLAY",
    "KITTI_CAMERA_HEIGHT_M",
    "SYNTH_ADAPT_CAMERA",
    "SYNTH_ADAPT_SEEDS",
    "adapt_road_net",
    "drive_items",
    "kitti_adaptation",
    "kitti_drive",
    "synthetic_adaptation",
]

#: The command a user adapts the network with.
ADAPT_COMMAND = "visnav adapt"
#: Passes over the drive's labelled frames (each with as many replayed training frames).
ADAPT_EPOCHS = 8
#: Adam's starting learning rate when fine-tuning (a third of the training's).
ADAPT_LR = 1e-3
#: Training-split frames replayed per drive frame in each pass.
ADAPT_REPLAY = 1.0
#: Height of KITTI's cameras above the road (the KITTI set-up: 1.65 m), metres.
KITTI_CAMERA_HEIGHT_M = 1.65
#: The rendered camera of :func:`synthetic_adaptation`: 90 degrees wide, 1.5 m up,
#: pitched 6 degrees down (the training scenes' camera: 60 degrees, 1 m, 20 degrees).
SYNTH_ADAPT_CAMERA: dict = {"hfov_deg": 90.0, "height_m": 1.5, "pitch_deg": 6.0}
#: World seeds of its adaptation drive and its scoring drive (none of the training
#: worlds, which stay below 100, nor the closed loop's held-out worlds 100-119).
SYNTH_ADAPT_SEEDS = (7001, 7002)


def drive_items(frames: Sequence[np.ndarray], poses: np.ndarray, camera: Camera,
                net: segment.RoadNet | None = None, name: str = "drive") -> list:
    """The labelled frames of a drive as training items at the working size.

    Parameters
    ----------
    frames : sequence of (H, W, 3) uint8 or (H, W) uint8 arrays
        The drive's frames in order (gray frames are repeated to three channels).
    poses : (T, 3) float array
        One SE(2) pose per frame.
    camera : Camera
        The frames' camera (resampled here to the working size).
    net : RoadNet, optional
        The network whose confident non-road labels the rest (default: the shipped one).

    Returns
    -------
    list of :class:`visnav.experiments.path_detection.Item`
        Set ``name`` (which must start with ``drive``), one per labelled frame.
    """
    from visnav.experiments.path_detection import Item

    if not name.startswith("drive"):
        raise ValueError(f"name must start with 'drive', got {name!r}")
    if len(frames) != len(poses):
        raise ValueError(f"frames and poses must be as many, got {len(frames)} frames and {len(poses)} poses")
    h, w = WORKING_SIZE
    cam = camera.with_size(w, h)
    rgbs = []
    for f in frames:
        a = np.asarray(f)
        if a.ndim == 2:
            a = np.repeat(a[..., None], 3, axis=2)
        rgbs.append(resize_to_working(a, WORKING_SIZE))
    model = net if net is not None else segment.default_road_net()
    prior = [segment.road_net_probability(x, model=model) for x in rgbs]
    labels = drive_labels.drive_label_maps(np.asarray(poses, float), cam, prior=prior)
    return [Item(name, f"{name}_{i:05d}", rgbs[i], lab[0], lab[1], "train")
            for i, lab in enumerate(labels) if lab is not None]


def adapt_road_net(frames: Sequence[np.ndarray], poses: np.ndarray, camera: Camera, *,
                   net: segment.RoadNet | None = None, epochs: int = ADAPT_EPOCHS, lr: float = ADAPT_LR,
                   replay: float = ADAPT_REPLAY, seed: int = 0, fast: bool = False,
                   without: tuple[str, ...] = ()) -> segment.RoadNet:
    """Fine-tune the road network on one drive's self-supervised labels (:func:`drive_items`).

    Each pass sees every labelled drive frame (augmented in its own camera:
    :func:`visnav.experiments.path_detection.augment_in_camera`) and ``replay`` times as
    many frames drawn from the labelled training split (all 429 CamVid frames and the
    synthetic training scenes, augmented as in training), from
    ``net``'s weights (default :func:`visnav.segment.default_road_net`), deterministic for a
    ``seed``. ``without`` names training sets (``camvid_<sequence>``) left out of the replay,
    so that a network of the cross-sequence check never sees the sequence it is scored on.
    PyTorch (the ``train`` extra).

    Returns
    -------
    RoadNet
        Its info names the drive's labelled frames and the network it started from.

    Raises
    ------
    ValueError
        When no frame of the drive could be labelled (too short a drive, or a footprint that
        never enters the frame: check the camera's height and pitch).
    """
    from visnav.experiments import path_detection as pdx

    start = net if net is not None else segment.default_road_net()
    items = drive_items(frames, poses, camera, start)
    if not items:
        raise ValueError(f"no frame of the drive could be labelled: the drive must go on at least "
                         f"{drive_labels.MIN_AHEAD_M:g} m after a frame and its footprint must be in view")
    if not replay >= 0:
        raise ValueError(f"replay must be >= 0, got {replay!r}")
    pool = [it for it in pdx.train_items(n_synth=4 if fast else pdx.TRAIN_SYNTH_SCENES, fast=fast, more=True)
            if it.set not in without]
    k = min(len(pool), int(round(replay * len(items))))
    net = pdx.fit_road_net(items, seed=seed, epochs=1 if fast else int(epochs), lr=float(lr), init=start,
                           pool=pool if k else None, pool_per_pass=k,
                           info={"command": ADAPT_COMMAND, "adapted_on": items[0].set, "drive_frames": len(frames),
                                 "labelled_frames": len(items), "replayed_per_pass": k,
                                 "vehicle_width_m": drive_labels.VEHICLE_WIDTH_M,
                                 "ahead_m": drive_labels.AHEAD_M, "camera": camera.to_dict()})
    # The pool here is the training split replayed, not the obstacle scenes of train-cnn.
    info = {key: v for key, v in net.info.items() if key not in ("obstacle_density_per_10m", "pool_per_pass")}
    info.update(replay_without=list(without), held_out_sequence=start.info.get("held_out_sequence"))
    return segment.RoadNet(net.params, net.widths, info)


def kitti_drive() -> tuple[list[np.ndarray], np.ndarray, Camera]:
    """The bundled KITTI odometry drive: gray frames, SE(2) poses and the camera
    (P0 intrinsics, :data:`KITTI_CAMERA_HEIGHT_M` up, level)."""
    from visnav import datasets

    ds = datasets.load("kitti_odometry")
    return [s.image for s in ds], np.asarray(ds.poses, float), ds.camera.to_camera(KITTI_CAMERA_HEIGHT_M, 0.0)


def _scores(items: list, nets: dict[str, segment.RoadNet]) -> pd.DataFrame:
    from visnav.experiments.path_detection import _iou, _quiet

    recs = []
    for it in items:
        rec = {"set": it.set, "frame": it.name}
        for label, net in nets.items():
            rec[f"iou_{label}"] = _iou(_quiet(lambda x, n=net: segment.detect_path_cnn(x, model=n), it.rgb).mask, it)
        rec["iou_trapezoid"] = _iou(_quiet(segment.detect_path_trapezoid, it.rgb).mask, it)
        recs.append(rec)
    return pd.DataFrame(recs)


def kitti_adaptation(net: segment.RoadNet | None = None, fast: bool = False) -> tuple[pd.DataFrame, segment.RoadNet]:
    """Adapt on the KITTI odometry drive; IoU before / after on the KITTI road frames.

    Returns
    -------
    (DataFrame, RoadNet)
        Per KITTI road frame: ``iou_before``, ``iou_after`` (:func:`visnav.segment.detect_path_cnn`
        with the network before and after) and ``iou_trapezoid``; the adapted network.
    """
    from visnav.experiments.path_detection import real_items

    start = net if net is not None else segment.default_road_net()
    frames, poses, cam = kitti_drive()
    if fast:
        frames, poses = frames[:12], poses[:12]
    adapted = adapt_road_net(frames, poses, cam, net=start, fast=fast)
    held = [it for it in real_items(split="test") if it.set == "kitti_road"]
    return _scores(held, {"before": start, "after": adapted}), adapted


def _synth_drive(seed: int, n: int, step_m: float):
    from visnav import synth

    cam = default_camera(**SYNTH_ADAPT_CAMERA)
    return synth.render_sequence(n_frames=n, step_m=step_m, camera=cam, seed=seed)


def synthetic_adaptation(net: segment.RoadNet | None = None, fast: bool = False,
                         n_adapt: int = 40, n_score: int = 24) -> tuple[pd.DataFrame, segment.RoadNet]:
    """Adapt on one rendered drive of :data:`SYNTH_ADAPT_CAMERA`; IoU before / after on another.

    The adaptation drive (world :data:`SYNTH_ADAPT_SEEDS` [0], ``n_adapt`` frames 0.5 m
    apart) gives only its frames and true poses; the scoring drive (world
    :data:`SYNTH_ADAPT_SEEDS` [1], ``n_score`` frames 1 m apart) is scored against its
    rendered path masks.

    Returns
    -------
    (DataFrame, RoadNet)
        Per scoring frame ``iou_before``, ``iou_after``, ``iou_trapezoid``; the adapted network.
    """
    from visnav.experiments.path_detection import Item

    start = net if net is not None else segment.default_road_net()
    a = _synth_drive(SYNTH_ADAPT_SEEDS[0], 10 if fast else n_adapt, 0.5)
    adapted = adapt_road_net([f.rgb for f in a.frames], a.poses, a.camera, net=start, fast=fast)
    b = _synth_drive(SYNTH_ADAPT_SEEDS[1], 4 if fast else n_score, 1.0)
    held = [Item("synth_new_camera", f"drive{SYNTH_ADAPT_SEEDS[1]}_{i:03d}", f.rgb, f.path_mask, None, "test")
            for i, f in enumerate(b.frames)]
    return _scores(held, {"before": start, "after": adapted}), adapted


def _main(argv: list[str] | None = None) -> int:
    import argparse

    from visnav.metrics import bootstrap_mean_interval

    p = argparse.ArgumentParser(prog="python -m visnav.experiments.road_adapt",
                                description="adapt the road network on one drive; IoU before / after on "
                                            "other frames of the same camera")
    p.add_argument("--only", nargs="*", default=["kitti", "synth"], choices=["kitti", "synth"])
    p.add_argument("--out", default=None, help="CSV to write the per-frame scores to")
    a = p.parse_args(argv)
    tables = []
    for which in a.only:
        t, _ = kitti_adaptation() if which == "kitti" else synthetic_adaptation()
        tables.append(t)
        for col in ("iou_before", "iou_after", "iou_trapezoid"):
            lo, hi = bootstrap_mean_interval(t[col].to_numpy(), seed=0)
            print(f"{which}: {col} {t[col].mean():.3f} [{lo:.3f}, {hi:.3f}] (n={len(t)})")
    if a.out:
        from visnav._io import write_text

        write_text(a.out, pd.concat(tables).to_csv(index=False))
    return 0


if __name__ == "__main__":
    sys.exit(_main())
