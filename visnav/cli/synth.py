"""``visnav synth``: write synthetic frames, truth masks, poses and the camera to a folder.

Output layout::

    DIR/frames/000000.png         the camera's sRGB frames
    DIR/masks/000000_path.png     truth path mask, 0 / 255
    DIR/masks/000000_shadow.png   truth cast-shadow mask, 0 / 255
    DIR/poses.csv                 frame,x,y,theta (metres, radians; x forward and y left
                                  of the START pose; for --kind scenes each frame's own
                                  pose in its own world)
    DIR/camera.json               fx, fy, cx, cy, height_m, pitch_deg, width, height
    DIR/meta.json                 seed, kind, lighting, sensor, capture, world(s)
"""

from __future__ import annotations

import argparse
import math
import os
import re
from pathlib import Path

import numpy as np

from visnav._io import check_writable, write_json, write_text

# The files a run writes into frames/ and masks/ (see the layout above).
_OWN_FILES = {"frames": re.compile(r"\d{6}\.png"), "masks": re.compile(r"\d{6}_(path|shadow)\.png")}


def _remove_old_run(out: Path) -> int:
    """Remove the frames and masks an earlier run wrote into ``out``; returns how many."""
    n = 0
    for sub, pattern in _OWN_FILES.items():
        d = out / sub
        if d.is_dir():
            for f in d.iterdir():
                if f.is_file() and pattern.fullmatch(f.name):
                    f.unlink()
                    n += 1
    return n

__all__ = [
    "add_parser",
    "run",
]


def add_parser(sub) -> argparse.ArgumentParser:
    """Register ``visnav synth`` and its options."""
    p = sub.add_parser("synth", help="render a synthetic sequence, scene set or times of day with ground truth")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (must be empty or absent)")
    p.add_argument("--kind", choices=("scenes", "sequence", "times"), default="sequence",
                   help="a drive along a path, independent scenes, or one view at several times of day")
    p.add_argument("--frames", type=int, default=None,
                   help="frames to render (default: 200 for a sequence, 20 scenes, 5 times)")
    p.add_argument("--seed", type=int, default=0, help="random seed (same seed, same files)")
    p.add_argument("--sensor", choices=("narrow", "broad"), default="broad",
                   help="camera spectral sensitivities")
    p.add_argument("--jpeg", type=int, default=None, metavar="Q", help="JPEG-compress frames at quality Q (1..100)")
    p.add_argument("--time", type=float, default=10.0, help="time of day in hours for --kind sequence")
    p.add_argument("--weather", choices=("clear", "hazy", "overcast"), default="clear",
                   help="weather for --kind sequence and times")
    p.add_argument("--layout", choices=("straight", "curved", "winding", "fork"), default="curved",
                   help="path layout for --kind sequence and times")
    p.add_argument("--step", type=float, default=0.1, help="metres travelled per frame (--kind sequence)")
    p.add_argument("--force", action="store_true",
                   help="write into a non-empty DIR; the frames and masks of an earlier run "
                        "there are removed first, so none outlives the new set")
    return p


def run(args) -> int:
    """Render the requested frames and write them with their truth; returns 0."""
    from visnav import synth
    from visnav.image import save_png

    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} exists and is not a folder")
    if out.is_dir() and any(out.iterdir()) and not args.force:
        raise ValueError(f"--out {out} is not empty; pass --force to write into it")
    if args.frames is not None and args.frames < 1:
        raise ValueError(f"--frames must be >= 1, got {args.frames}")
    if args.seed < 0:
        raise ValueError(f"--seed must be >= 0, got {args.seed}")
    if args.jpeg is not None and not (1 <= args.jpeg <= 100):
        raise ValueError(f"--jpeg must be within 1..100, got {args.jpeg}")
    if not (args.step > 0 and math.isfinite(args.step)):
        raise ValueError(f"--step must be a finite number of metres > 0, got {args.step}")
    if not (0.0 <= args.time <= 24.0):
        raise ValueError(f"--time must be an hour of the day within 0..24, got {args.time}")
    check_writable(out, folder=True)

    sensor = synth.Sensor.named(args.sensor)
    capture = synth.Capture(jpeg_quality=args.jpeg)
    camera = None
    meta: dict = {"seed": args.seed, "kind": args.kind, "sensor": {"name": sensor.name,
                  "peaks_nm": list(sensor.peaks_nm), "widths_nm": list(sensor.widths_nm),
                  "invariant_angle_deg": synth.invariant_angle(sensor, "wien" if sensor.name == "narrow" else "fit")},
                  "capture": capture.describe()}
    if args.kind == "sequence":
        n = args.frames or 200
        lighting = synth.Lighting.at(args.time, args.weather)
        world = synth.sequence_world(args.seed, n, args.step, layout=args.layout)
        seq = synth.render_sequence(world, n, step_m=args.step, lighting=lighting, sensor=sensor,
                                    capture=capture, seed=args.seed)
        frames = list(seq.frames)
        poses = seq.relative_poses
        camera = seq.camera
        meta["lighting"] = lighting.describe()
        meta["world"] = _world_meta(world)
        meta["start_pose_world"] = seq.poses[0].tolist()
        meta["step_m"] = args.step
    elif args.kind == "times":
        n = args.frames or 5
        times = np.linspace(7.0, 17.0, n) if n > 1 else np.array([args.time])
        world = synth.make_world(args.seed, args.layout, size_m=30.0)
        frames = synth.render_times_of_day(world, times=[float(t) for t in times], weather=args.weather,
                                           sensor=sensor, capture=capture, seed=args.seed)
        poses = np.zeros((len(frames), 3))
        camera = frames[0].camera
        meta["lighting"] = [f.lighting.describe() for f in frames]
        meta["world"] = _world_meta(world)
        meta["start_pose_world"] = frames[0].pose.tolist()
    else:
        n = args.frames or 20
        frames = synth.render_scenes(n, seed=args.seed, sensor=sensor, capture=capture)
        poses = np.array([f.pose for f in frames])
        camera = frames[0].camera
        meta["lighting"] = [f.lighting.describe() for f in frames]
        meta["poses_note"] = "each scene's pose in its own world frame"

    out.mkdir(parents=True, exist_ok=True)
    _remove_old_run(out)  # only reached with --force when out held files
    for i, f in enumerate(frames):
        save_png(out / "frames" / f"{i:06d}.png", f.rgb)
        save_png(out / "masks" / f"{i:06d}_path.png", f.path_mask)
        save_png(out / "masks" / f"{i:06d}_shadow.png", f.shadow_mask)
    # Round first so that -1e-17 is written as 0.000000, not -0.000000.
    rounded = np.round(np.asarray(poses, dtype=np.float64), 6) + 0.0
    lines = ["frame,x,y,theta"] + [f"{i},{p[0]:.6f},{p[1]:.6f},{p[2]:.6f}" for i, p in enumerate(rounded)]
    write_text(out / "poses.csv", "\n".join(lines) + "\n")
    write_json(out / "camera.json", camera.to_dict())
    meta["frames"] = len(frames)
    write_json(out / "meta.json", meta)
    print(f"wrote {len(frames)} frames to {os.fspath(out)}")
    return 0


def _world_meta(world) -> dict:
    return {"seed": world.seed, "layout": world.layout, "size_m": world.size_m,
            "m_per_cell": world.m_per_cell, "path_material": world.path_material,
            "verge_material": world.verge_material, "path_width_m": round(world.path_width_m, 4),
            "casters": len(world.casters)}
