"""Synthetic-world rendering benchmarks.

The renderer integrates spectra once per material and lighting, then samples rasters per
frame. The same-run baseline renders the same frame the direct way: it integrates
reflectance x illuminant x sensitivity over 301 wavelengths for every pixel of every
frame (nearest-cell sampling, no mip-map), which is what the precomputation saves.
"""

from __future__ import annotations

import math

import numpy as np

from visnav.bench import Case
from visnav.geometry import default_camera
from visnav.synth import Lighting, Sensor, make_world, reflectance, render_frame, render_sequence, trajectory
from visnav.synth.render import camera_rays, world_cells

__all__ = [
    "per_pixel_spectral",
    "cases",
]


def per_pixel_spectral(world, pose, camera, lighting, sensor, chunk: int = 8192) -> np.ndarray:
    """Direct spectral rendering of the ground pixels: the slow reference, (H, W, 3) float32."""
    rays = camera_rays(camera)
    r, c = world_cells(rays, np.asarray(pose, dtype=np.float64), world)
    ground = rays["ground"]
    ri = np.clip(np.floor(r + 0.5).astype(np.int64), 0, world.grid.shape[0] - 1)[ground]
    ci = np.clip(np.floor(c + 0.5).astype(np.int64), 0, world.grid.shape[1] - 1)[ground]
    spectra = np.array([[reflectance(m, v) for v in (0, 1)] for m in world.materials], np.float32)
    sky = lighting.sky_spectrum().astype(np.float32)
    sun = lighting.sun_spectrum().astype(np.float32)
    vis = world.sun_visibility(lighting)
    curves = sensor.curves.T.astype(np.float32)
    out = np.zeros(camera.shape + (3,), np.float32)
    vals = np.zeros((len(ri), 3), np.float32)
    for a in range(0, len(ri), chunk):
        rr, cc = ri[a:a + chunk], ci[a:a + chunk]
        mat = world.material[rr, cc]
        mix = world.mix[rr, cc][:, None]
        refl = (1 - mix) * spectra[mat, 0] + mix * spectra[mat, 1]
        irr = sky[None, :] + vis[rr, cc][:, None] * sun[None, :]
        vals[a:a + chunk] = (world.albedo[rr, cc][:, None] * refl * irr) @ curves
    out[ground] = vals
    return out


def cases(quick: bool = False) -> list[Case]:
    """One frame beside the per-pixel spectral baseline, and a whole 200-frame drive."""
    camera = default_camera()
    size, res, n_seq = (18.0, 0.05, 5) if quick else (30.0, 0.03, 200)
    world = make_world(0, "curved", size_m=size, m_per_cell=res)
    pose = trajectory(world, 1, start_m=2.0)[0]
    lighting = Lighting.at(10.0, "clear")
    sensor = Sensor.broadband()
    render_frame(world, pose, camera, lighting, sensor, rng=0)  # precompute once, outside the timing

    def sequence():
        w = make_world(1, "curved", size_m=math.ceil(max(size, 0.1 * n_seq + 17.0)), m_per_cell=res)
        return render_sequence(w, n_frames=n_seq, lighting=lighting, sensor=sensor, seed=1)

    return [
        Case("synth", "render_frame 240x320 (precomputed responses)",
             lambda: render_frame(world, pose, camera, lighting, sensor, rng=0),
             lambda: per_pixel_spectral(world, pose, camera, lighting, sensor),
             "per-pixel spectral integration",
             target_ms=None if quick else 60.0, target_speedup=None if quick else 2.0),
        Case("synth", f"render_sequence {n_seq} frames incl. world generation",
             sequence, target_ms=None if quick else 30000.0),
    ]
