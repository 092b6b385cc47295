"""``visnav navigate``: what the closed loop's robot would have done on a recorded drive.

SOURCE is a folder of RGB frames (or of ``SOURCE/frames``), a video file or a ROS bag, as
for ``visnav odometry``; the camera comes from ``--camera`` or ``SOURCE/camera.json`` and
must give its pitch. Each frame goes through the loop's perception and mapping
(:mod:`visnav.navigation`): the project's recommended detector (``visnav detect --method
best``) finds the path, the block matcher measures the motion since the previous frame
on the ground inside the path (checked against the motion of the step before, as the
loop checks it against its command, and its heading against the map), the mask is
painted into the cost view map at the estimated pose, and D* Lite plans from there to
the goal. ``--goal X Y`` is the goal in metres in the first frame's frame (x forward, y
left); by default it is where the drive ends.

Outputs: ``--map PNG`` the cost view map with the estimated track, start and end and a
scale bar (:func:`visnav.mapping.render_map`) with the last plan drawn in orange;
``--plan CSV`` that plan, ``x,y`` in metres from the last pose to the goal; ``--steps
CSV`` per frame ``frame,x,y,theta,camera,distance_m,turn_deg,recovering``: the estimated
pose, whether its motion came from the camera, and the command the robot would have
given there (a turn in place while it recovers).
"""

from __future__ import annotations

import argparse
import math
import sys
import warnings
from pathlib import Path

import numpy as np

from visnav.cli import EXIT_STATUSES
from visnav.cli._sources import add_source_arguments, open_from_args, progress

__all__ = ["add_parser", "run", "navigate_frames"]


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser(
        "navigate", help="the closed loop's perception, map and plan on a recorded drive",
        description="Run the closed loop's perception and mapping on a recorded drive and write the "
        "map and the planned path (what the robot would have done).",
        epilog=EXIT_STATUSES, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("frames_dir", metavar="SOURCE", help="folder of frames (or of frames/), a video file, or a ROS bag")
    p.add_argument("--camera", metavar="FILE", help="camera.json or KITTI calib.txt (default SOURCE/camera.json)")
    p.add_argument("--height-m", type=float, metavar="M", help="camera height above the ground, metres")
    p.add_argument("--pitch-deg", type=float, metavar="DEG", help="camera pitch below the horizon, degrees")
    p.add_argument("--goal", type=float, nargs=2, metavar=("X", "Y"),
                   help="goal in metres in the first frame's frame (default: where the drive ends)")
    p.add_argument("--map", metavar="PNG", help="write the cost view map with the track and the last plan")
    p.add_argument("--plan", metavar="CSV", help="write the last plan (x,y metres, last pose to the goal)")
    p.add_argument("--steps", metavar="CSV", help="write the pose and the command at every frame")
    add_source_arguments(p)
    return p


def navigate_frames(frames, camera, goal_xy=None, config=None, detector=None):
    """The loop's perception, odometry, map and plan over recorded RGB frames.

    Parameters
    ----------
    frames : iterable of (H, W, 3) uint8
        RGB frames of ``camera``'s size, in driving order.
    camera : visnav.geometry.Camera
    goal_xy : (2,) float, optional
        Goal in the first frame's frame, metres (default: the last estimated position).
    config : visnav.navigation.LoopConfig, optional
    detector : callable (rgb -> (H, W) bool), optional
        The path detector (default: the recommended one at the working size).

    Returns
    -------
    poses : (T, 3) float ndarray
        Estimated poses, metres and radians.
    steps : list of dict
        Per frame: ``camera`` (motion from the camera), ``distance_m``, ``turn_deg``,
        ``recovering``.
    plan_xy : (K, 2) float ndarray
        The last plan, from the last pose to the goal (empty when there is none).
    navigator : visnav.navigation.Navigator
    """
    from dataclasses import replace

    from visnav import motion, se2
    from visnav.navigation import LoopConfig, Navigator, gate_odometry

    cfg = config or LoopConfig()
    detect = detector or _detect_best
    images, masks, incs, used = [], [], [np.zeros(3)], [False]
    prev, step_inc = None, None
    for rgb in frames:
        mask = detect(rgb)
        if prev is not None:
            est = motion.block_motion(prev[0], rgb, camera, space=cfg.odometry_space, mask_prev=prev[1],
                                      mask_curr=mask, max_turn_deg=8.0)
            if step_inc is None:  # no step before to check against: take the camera's if it has one
                inc, ok = (np.asarray(est.increment, float), True) if est.ok else (np.zeros(3), False)
            else:
                # The motion of the step before stands in for the command the loop checks against.
                dist = float(np.hypot(*step_inc[:2]))
                inc, ok = gate_odometry(est, (dist, float(step_inc[2])), cfg)
            step_inc = inc
            incs.append(inc)
            used.append(ok)
        prev = (rgb, mask)
        images.append(rgb)
        masks.append(mask)
    if not images:
        raise ValueError("the source holds no frames")
    dead = np.cumsum(np.stack(incs), axis=0)  # rough extent only, for the planning grid
    goal = np.asarray(goal_xy, float) if goal_xy is not None else None
    # The planning grid must hold the whole drive: its margin reaches every pose.
    reach = float(np.max(np.hypot(dead[:, 0], dead[:, 1]))) + 5.0
    nav_cfg = replace(cfg, margin_m=max(cfg.margin_m, reach))
    poses = [np.zeros(3)]
    for inc in incs[1:]:
        poses.append(se2.compose(poses[-1], inc))
    if goal is None:
        goal = poses[-1][:2].copy()
    nav = Navigator(camera, goal, nav_cfg)
    steps, plan = [], None
    est = np.zeros(3)
    for k, mask in enumerate(masks):
        obs = mask.astype(np.float32)
        if k:
            est = nav.align_heading(obs, se2.compose(est, incs[k]))
            poses[k] = est
        plan = nav.replan(obs, est)
        if plan.reached and len(plan.path) > 1:
            before = nav.recovery_steps
            dist, turn = nav.command(plan, est)
            recovering = nav.recovery_steps > before
        else:
            dist, turn, recovering = 0.0, 0.0, False
        steps.append({"camera": bool(used[k]), "distance_m": dist, "turn_deg": math.degrees(turn),
                      "recovering": recovering})
    nav.horizon = None
    full = nav.planner.plan() if plan is not None else None
    plan_xy = nav.costs.grid.xy(full.path) if full is not None and full.reached else np.zeros((0, 2))
    return np.asarray(poses), steps, plan_xy, nav


def _detect_best(rgb: np.ndarray) -> np.ndarray:
    """The recommended detector's path mask at the frame's size (run at the working size)."""
    from visnav.image import resize_mask, resize_to_working
    from visnav.segment import detect

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # a frame without a path gives an empty mask
        return resize_mask(detect(resize_to_working(rgb), "best").mask, rgb.shape[:2])


def run(args) -> int:
    from visnav._io import check_writable, write_text
    from visnav.cli.odometry import _camera

    root = Path(args.frames_dir)
    if not root.exists():
        raise FileNotFoundError(f"source {root} does not exist")
    if not (args.map or args.plan or args.steps):
        raise ValueError("give at least one output: --map PNG, --plan CSV or --steps CSV")
    for name, target, ext in (("--map", args.map, ".png"), ("--plan", args.plan, ".csv"),
                              ("--steps", args.steps, ".csv")):
        if target:
            if not target.lower().endswith(ext):
                raise ValueError(f"{name} writes a {ext[1:].upper()} file, so its name must end in {ext}, "
                                 f"got {target!r}")
            check_writable(target)
    targets = [t for t in (args.map, args.plan, args.steps) if t]
    if len({Path(t).resolve() for t in targets}) < len(targets):
        raise ValueError("two outputs name the same file; give each its own")
    if args.goal is not None and not all(math.isfinite(v) for v in args.goal):
        raise ValueError(f"--goal must be two finite numbers (metres), got {args.goal}")
    source = open_from_args(root, args, gray=False)
    if len(source) == 0:
        raise ValueError(f"source {root} holds no frames")
    camera, pitch_given = _camera(args, root, source)
    if not pitch_given:
        raise ValueError("navigate needs the camera's pitch (pitch_deg in the camera file or --pitch-deg)")

    def frames():
        for f in progress(source, len(source), "visnav navigate"):
            if f.image.shape[:2] != camera.shape:
                raise ValueError(f"frame {f.index} is {f.image.shape[0]}x{f.image.shape[1]} but the camera is "
                                 f"{camera.shape[0]}x{camera.shape[1]}")
            yield f.image

    poses, steps, plan_xy, nav = navigate_frames(frames(), camera, args.goal)
    # Every output is made in memory first, then written, so a failure leaves no half set.
    texts = {}
    if args.plan:
        texts[args.plan] = "x,y\n" + "".join(f"{x:.4f},{y:.4f}\n" for x, y in plan_xy)
    if args.steps:
        texts[args.steps] = "frame,x,y,theta,camera,distance_m,turn_deg,recovering\n" + "".join(
            f"{k},{p[0]:.4f},{p[1]:.4f},{p[2]:.6f},{int(s['camera'])},{s['distance_m']:.4f},"
            f"{s['turn_deg']:.3f},{int(s['recovering'])}\n" for k, (p, s) in enumerate(zip(poses, steps)))
    picture = _picture(nav, poses, plan_xy) if args.map else None
    for path, text in texts.items():
        write_text(path, text)
    if picture is not None:
        from visnav.image import save_png

        save_png(args.map, picture)
    recoveries = sum(int(s["recovering"]) for s in steps)
    print(f"{len(poses)} frames, {sum(int(s['camera']) for s in steps)} with the camera's motion, "
          f"{nav.heading_fixes} headings fixed by the map, {recoveries} recovery turns; "
          + (f"plan of {len(plan_xy)} cells to the goal" if len(plan_xy) else "no plan to the goal")
          + " -> " + ", ".join(targets), file=sys.stderr)
    return 0


def _picture(nav, poses: np.ndarray, plan_xy: np.ndarray) -> np.ndarray:
    """The view map with its track and the plan (:func:`visnav.mapping.render_map`)."""
    from visnav.mapping import render_map

    return render_map(nav.view_map, poses, plan_xy=plan_xy if len(plan_xy) > 1 else None)
