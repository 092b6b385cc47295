"""Sequences and sets of frames: driving along the path, times of day, independent scenes."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any, Sequence as Seq

import numpy as np

from visnav._checks import check_int, check_positive
from visnav.geometry import Camera, GroundGrid, GroundRaster, default_camera
from visnav.se2 import inverse, relative, transform_points
from visnav.synth.lighting import WEATHERS, Lighting
from visnav.synth.render import Capture, Frame, render_frame
from visnav.synth.spectra import Sensor
from visnav.synth.world import LAYOUTS, World, _arclength, make_world

__all__ = ["Sequence", "sequence_world", "trajectory", "render_sequence", "render_times_of_day", "render_scenes",
           "path_map"]

_LOOKAHEAD_M = 8.0  # ground the camera needs to see ahead of its last pose


@dataclass(frozen=True, eq=False)
class Sequence:
    """Frames rendered along a trajectory, with the truth to score against.

    Attributes
    ----------
    frames : tuple of Frame
    poses : (T, 3) float64
        World poses of the frames (x, y metres; theta radians).
    camera : Camera
    world : World
    lighting : Lighting
    sensor : Sensor
    capture : Capture
    seed : int
    """

    frames: tuple
    poses: np.ndarray
    camera: Camera
    world: World
    lighting: Lighting
    sensor: Sensor
    capture: Capture
    seed: int

    def __len__(self) -> int:
        """Number of frames."""
        return len(self.frames)

    @property
    def relative_poses(self) -> np.ndarray:
        """(T, 3) poses in the first pose's frame (x forward, y left of the start)."""
        return relative(self.poses[0], self.poses)

    @property
    def increments(self) -> np.ndarray:
        """(T - 1, 3) true motion from frame k to k + 1, in frame k's frame."""
        return relative(self.poses[:-1], self.poses[1:])

    @property
    def world_map(self) -> GroundRaster:
        """The world's truth path raster in the WORLD frame (``world.grid`` layout)."""
        w = self.world
        return GroundRaster(data=w.path, valid=np.ones(w.grid.shape, bool), grid=w.grid)

    def path_map(self, extent_m: tuple[float, float, float, float] | None = None,
                 m_per_cell: float = 0.05) -> GroundRaster:
        """The world's truth path map in the START pose's frame (see :func:`path_map`)."""
        return path_map(self.world, self.poses[0], extent_m, m_per_cell)


def path_map(world: World, frame_pose: Any, extent_m: tuple[float, float, float, float] | None = None,
             m_per_cell: float = 0.05) -> GroundRaster:
    """Rasterise the world's truth path in the frame of a pose, for map scoring.

    Parameters
    ----------
    world : World
    frame_pose : (3,) array_like
        The pose whose frame the map is expressed in (x forward, y left, origin at the pose).
    extent_m : (x_min, x_max, y_min, y_max), optional
        Area to cover; by default the whole world seen from the pose.
    m_per_cell : float
        Cell size of the output, metres.

    Returns
    -------
    GroundRaster
        ``data`` bool path map (on the :class:`~visnav.geometry.GroundGrid` layout: row 0
        farthest forward, column 0 farthest left); ``valid`` True inside the world.
    """
    pose = np.asarray(frame_pose, dtype=np.float64)
    if pose.shape != (3,):
        raise ValueError(f"frame_pose must have shape (3,), got {pose.shape}")
    if extent_m is None:
        h = world.size_m / 2.0
        corners = np.array([[-h, -h], [-h, h], [h, -h], [h, h]])
        local = transform_points(inverse(pose), corners)
        extent_m = (float(local[:, 0].min()), float(local[:, 0].max()),
                    float(local[:, 1].min()), float(local[:, 1].max()))
    grid = GroundGrid(tuple(extent_m), m_per_cell)  # type: ignore[arg-type]
    x, y = grid.centres()
    pts = transform_points(pose, np.column_stack([x.ravel(), y.ravel()]))
    h = world.size_m / 2.0
    inside = (np.abs(pts[:, 0]) < h) & (np.abs(pts[:, 1]) < h)
    data = world.sample_path(pts)
    return GroundRaster(data=data.reshape(grid.shape), valid=inside.reshape(grid.shape), grid=grid)


def trajectory(world: World, n_frames: int, step_m: float = 0.1, start_m: float = 1.0,
               wobble_m: float = 0.12, wobble_period_m: float = 7.0,
               rng: np.random.Generator | int | None = None,
               lookahead_m: float = _LOOKAHEAD_M) -> np.ndarray:
    """Poses that follow the main path's centre line with a smooth lateral wobble.

    Parameters
    ----------
    world : World
    n_frames : int
        Number of poses.
    step_m : float
        Distance along the centre line between frames, metres (speed / frame rate).
    start_m : float
        Arc length of the first pose along the centre line.
    wobble_m : float
        Amplitude of the sideways offset from the centre line, metres.
    wobble_period_m : float
        Nominal period of the wobble along the path, metres.
    rng : Generator or int, optional
        Chooses the wobble's phases.
    lookahead_m : float
        Path that must remain beyond the last pose (for the camera to see), metres.

    Returns
    -------
    (n_frames, 3) float64 world poses; headings follow the wobbling track's tangent.
    """
    rng = np.random.default_rng(rng)
    n = check_int(n_frames, "n_frames", minimum=1)
    step = check_positive(step_m, "step_m")
    check_positive(start_m, "start_m", allow_zero=True)
    check_positive(wobble_m, "wobble_m", allow_zero=True)
    check_positive(wobble_period_m, "wobble_period_m")
    look = check_positive(lookahead_m, "lookahead_m", allow_zero=True)
    line = world.centreline
    sl = _arclength(line)
    need = start_m + (n - 1) * step + look
    if need > sl[-1]:
        raise ValueError(
            f"n_frames = {n} at step_m = {step} needs {need:.1f} m of path (with {look:.0f} m to see ahead) "
            f"but the world's path is {sl[-1]:.1f} m long; make a larger world (size_m) or take fewer frames")
    # Fine samples along the track, then the poses at the frame arc lengths.
    s = np.arange(start_m - 0.5, start_m + (n - 1) * step + 0.5 + 1e-9, 0.02)
    s = np.clip(s, 0, sl[-1])
    cx, cy = np.interp(s, sl, line[:, 0]), np.interp(s, sl, line[:, 1])
    tx, ty = np.gradient(cx), np.gradient(cy)
    tn = np.hypot(tx, ty)
    tx, ty = tx / tn, ty / tn
    ph = rng.uniform(0, 2 * math.pi, 2)
    k = 2 * math.pi / wobble_period_m
    off = wobble_m * (0.7 * np.sin(k * s + ph[0]) + 0.3 * np.sin(2.3 * k * s + ph[1]))
    off -= off[np.searchsorted(s, start_m)]  # the robot starts on the centre line
    px, py = cx - ty * off, cy + tx * off
    hx, hy = np.gradient(px), np.gradient(py)
    heading = np.unwrap(np.arctan2(hy, hx))
    sf = start_m + step * np.arange(n)
    x = np.interp(sf, s, px)
    y = np.interp(sf, s, py)
    th = np.interp(sf, s, heading)
    th = (th + np.pi) % (2 * np.pi) - np.pi
    return np.column_stack([x, y, th])


def _resolve(camera: Camera | None, sensor: Sensor | str | None, capture: Capture | None):
    camera = camera or default_camera()
    if sensor is None:
        sensor = Sensor.broadband()
    elif isinstance(sensor, str):
        sensor = Sensor.named(sensor)
    elif not isinstance(sensor, Sensor):
        raise ValueError(f"sensor must be a Sensor, 'narrow' or 'broad', got {type(sensor).__name__}")
    return camera, sensor, capture or Capture()


def sequence_world(seed: int, n_frames: int, step_m: float, layout: str = "curved") -> World:
    """A world just large enough to drive ``n_frames`` frames ``step_m`` apart along its path.

    The centre line is at least as long as the span it crosses (the world's side less
    6 m), so the side is chosen as drive + look-ahead + margins. Cells are 3 cm, coarser
    for long drives so the world stays within 2000 x 2000 cells (~0.5 GB of rasters).

    Raises
    ------
    ValueError
        When the drive would need a world larger than 200 m.
    """
    n = check_int(n_frames, "n_frames", minimum=1)
    step = check_positive(step_m, "step_m")
    drive = (n - 1) * step
    size = math.ceil(max(24.0, 1.0 + drive + _LOOKAHEAD_M + 2 * 3.0 + 2.0))
    if size > 200:
        raise ValueError(f"a drive of {drive:.0f} m ({n} frames, {step} m apart) needs a world wider than 200 m; "
                         "take fewer frames or a smaller step (drives up to ~180 m are supported)")
    return make_world(seed, layout, size_m=size, m_per_cell=min(max(0.03, size / 2000.0), 0.1))  # type: ignore[arg-type]


def render_sequence(world: World | None = None, n_frames: int = 200, step_m: float = 0.1,
                    camera: Camera | None = None, lighting: Lighting | None = None,
                    sensor: Sensor | str | None = None, capture: Capture | None = None,
                    seed: int = 0, wobble_m: float = 0.12, keep_linear: bool = False) -> Sequence:
    """Drive the camera along the world's path and render every frame.

    Parameters
    ----------
    world : World, optional
        Defaults to :func:`sequence_world` ``(seed, n_frames, step_m)``: a curved path
        just long enough for the drive.
    n_frames : int
        Frames to render (>= 1).
    step_m : float
        Distance travelled between frames, metres (e.g. 1 m/s at 10 frames/s = 0.1).
    camera, lighting, sensor, capture :
        As for :func:`visnav.synth.render.render_frame` (sensor also by name).
    seed : int
        Seeds the world (when made here), the trajectory's wobble and the sensor noise.
    wobble_m : float
        Sideways wobble about the centre line, metres.
    keep_linear : bool
        Keep each frame's linear image (memory: 0.9 MB per 320 x 240 frame).

    Returns
    -------
    Sequence
    """
    seed = check_int(seed, "seed", minimum=0)
    n = check_int(n_frames, "n_frames", minimum=1)
    step = check_positive(step_m, "step_m")
    camera, sensor, capture = _resolve(camera, sensor, capture)
    lighting = lighting or Lighting.at(10.0, "clear")
    if world is None:
        world = sequence_world(seed, n, step)
    ss = np.random.SeedSequence([seed, 7])
    r_traj, r_noise = (np.random.default_rng(s) for s in ss.spawn(2))
    poses = trajectory(world, n, step_m=step, wobble_m=wobble_m, rng=r_traj)
    noise_seeds = r_noise.integers(0, 2 ** 63, size=n)
    frames = tuple(
        render_frame(world, poses[i], camera, lighting, sensor, capture, rng=int(noise_seeds[i]),
                     start_pose=poses[0], keep_linear=keep_linear)
        for i in range(n)
    )
    return Sequence(frames=frames, poses=poses, camera=camera, world=world, lighting=lighting,
                    sensor=sensor, capture=capture, seed=seed)


def render_times_of_day(world: World | None = None, pose: Any = None,
                        times: Seq[float] = (7.0, 9.0, 12.0, 15.0, 17.0), weather: str = "clear",
                        camera: Camera | None = None, sensor: Sensor | str | None = None,
                        capture: Capture | None = None, seed: int = 0,
                        keep_linear: bool = False) -> list[Frame]:
    """The same scene from the same pose at several times of day (for matching).

    Parameters
    ----------
    world : World, optional
        Defaults to ``make_world(seed, "curved", 30.0)``.
    pose : (3,) array_like, optional
        Defaults to the pose 3 m along the world's path.
    times : sequence of float
        Hours, each strictly between 6 and 18.
    weather : {"clear", "hazy", "overcast"}
    camera, sensor, capture, seed, keep_linear :
        As for :func:`render_sequence`.

    Returns
    -------
    list of Frame, one per time, all with the same pose.
    """
    seed = check_int(seed, "seed", minimum=0)
    camera, sensor, capture = _resolve(camera, sensor, capture)
    times = list(times)
    if not times:
        raise ValueError("times must hold at least one time of day, got an empty sequence")
    lightings = [Lighting.at(t, weather) for t in times]
    if world is None:
        world = make_world(seed, "curved", size_m=30.0)
    if pose is None:
        pose = trajectory(world, 1, start_m=3.0, wobble_m=0.0)[0]
    noise = np.random.default_rng(np.random.SeedSequence([seed, 11])).integers(0, 2 ** 63, size=len(times))
    return [render_frame(world, pose, camera, lt, sensor, capture, rng=int(noise[i]), keep_linear=keep_linear)
            for i, lt in enumerate(lightings)]


def render_scenes(n: int, seed: int = 0, camera: Camera | None = None,
                  sensor: Sensor | str | None = None, capture: Capture | None = None,
                  layouts: Seq[str] = LAYOUTS, weathers: Seq[str] = WEATHERS,
                  time_range: tuple[float, float] = (7.0, 17.0), size_m: float = 24.0,
                  keep_linear: bool = False, keep_worlds: bool = False) -> list[Frame]:
    """Independent scenes: a different world, pose and time of day for each frame.

    Each scene ``i`` is a new world (``make_world(seed * 100003 + i, layout)``), seen from
    a pose 1.5..(length - 9) m along its path, up to 0.2 m off the centre line and
    turned up to 10 deg from the path's direction (redrawn, up to 20 times, until the
    ground 1.1-1.6 m straight ahead -- the bottom centre of the image -- is path), at a random time in ``time_range``
    and a random weather (clear twice as likely as each of the others).

    Parameters
    ----------
    n : int
        Number of scenes (>= 1).
    seed : int
    camera, sensor, capture :
        As for :func:`render_sequence`.
    layouts, weathers : sequences of str
        Choices to draw from.
    time_range : (float, float)
        Hours, within (6, 18).
    size_m : float
        World size for each scene, metres (small keeps this fast).
    keep_linear : bool
        Keep each frame's linear image.
    keep_worlds : bool
        Keep each scene's world in :attr:`Frame.world` (tens of MB each); by default
        ``Frame.world`` is None so that the worlds can be freed.

    Returns
    -------
    list of Frame
    """
    n = check_int(n, "n", minimum=1)
    seed = check_int(seed, "seed", minimum=0)
    camera, sensor, capture = _resolve(camera, sensor, capture)
    layouts, weathers = list(layouts), list(weathers)
    for lay in layouts:
        if lay not in LAYOUTS:
            raise ValueError(f"layouts must be drawn from {', '.join(LAYOUTS)}, got {lay!r}")
    for w in weathers:
        if w not in WEATHERS:
            raise ValueError(f"weathers must be drawn from {', '.join(WEATHERS)}, got {w!r}")
    if not layouts or not weathers:
        raise ValueError("layouts and weathers must not be empty")
    t0, t1 = float(time_range[0]), float(time_range[1])
    if not (6.0 < t0 <= t1 < 18.0):
        raise ValueError(f"time_range must lie within (6, 18) hours with start <= end, got {time_range!r}")
    rng = np.random.default_rng(np.random.SeedSequence([seed, 13]))
    wprob = np.array([2.0 if w == "clear" else 1.0 for w in weathers])
    frames = []
    for i in range(n):
        lay = str(rng.choice(layouts))
        world = make_world(int(seed * 100003 + i), lay, size_m=size_m)
        length = world.path_length_m
        for _ in range(20):
            s = float(rng.uniform(1.5, max(length - 9.0, 1.6)))
            base = trajectory(world, 1, start_m=min(s, length - 2.0), wobble_m=0.0, lookahead_m=2.0)[0]
            pose = base + np.array([0.0, 0.0, math.radians(rng.uniform(-10.0, 10.0))])
            lateral = rng.uniform(-0.2, 0.2)
            pose[0] -= math.sin(base[2]) * lateral
            pose[1] += math.cos(base[2]) * lateral
            # The robot stands on the path: the ground seen at the bottom centre of the
            # image, and a little beyond, must be path.
            ahead = transform_points(pose, np.array([[1.1, 0.0], [1.6, 0.0], [1.3, 0.2], [1.3, -0.2]]))
            if world.sample_path(ahead).all():
                break
        lt = Lighting.at(float(rng.uniform(t0, t1)), str(rng.choice(weathers, p=wprob / wprob.sum())))
        f = render_frame(world, pose, camera, lt, sensor, capture,
                         rng=int(rng.integers(0, 2 ** 63)), keep_linear=keep_linear)
        frames.append(f if keep_worlds else dataclasses.replace(f, world=None))
    return frames
