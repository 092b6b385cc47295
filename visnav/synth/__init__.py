"""A physically lit synthetic world: flat ground, a path, shadows, a camera.

The ground is a top-down map of materials with reflectance spectra (400..700 nm),
lit by a Planckian sun and a Planckian sky (sky alone in cast shadow), seen by a pinhole
camera at a known height and pitch through narrow- or broad-band spectral sensitivities,
then exposed, noised, white-balanced, sRGB-encoded and optionally JPEG-compressed. Every
frame carries its ground truth: path and shadow masks, the pose, the image-to-ground
homography; sequences carry the world's path map for scoring maps.

Quick start
-----------
>>> from visnav.synth import make_world, Lighting, Sensor, render_frame, trajectory
>>> world = make_world(seed=0, layout="curved", size_m=24.0)
>>> pose = trajectory(world, 1, start_m=2.0)[0]
>>> frame = render_frame(world, pose, lighting=Lighting.at(9.0, "clear"),
...                      sensor=Sensor.narrowband(), rng=0)
>>> frame.rgb.shape, frame.path_mask.dtype
((240, 320, 3), dtype('bool'))

Everything is deterministic given the seeds: the same seed gives the same frames, bit
for bit.

Model and its limits
--------------------
* Ground radiance per sensor channel is ``albedo x integral(reflectance x (sky + v sun)
  x sensitivity)`` with ``v`` the sun's visibility (0 in cast shadow, fractional under
  leaves and in penumbrae). Surfaces are Lambertian; no inter-reflection, no sky
  occlusion (a shadowed cell still sees the whole sky).
* The world is flat: trees, poles and buildings exist only through their shadows;
  rocks and puddles are flat patches of other materials (and are not path).
* Modules: :mod:`~visnav.synth.spectra` (Planck, reflectances, sensors),
  :mod:`~visnav.synth.lighting` (sun and sky by time and weather),
  :mod:`~visnav.synth.world` (maps, textures, casters, shadows),
  :mod:`~visnav.synth.render` (frames, camera pipeline, invariant angle),
  :mod:`~visnav.synth.sequence` (trajectories, sequences, scene sets).
"""

from visnav.synth.lighting import WEATHERS, Lighting
from visnav.synth.render import (Capture, Frame, ground_radiance, invariant_angle,
                                 material_responses, render_frame)
from visnav.synth.sequence import (Sequence, path_map, render_scenes, render_sequence,
                                   render_times_of_day, sequence_world, trajectory)
from visnav.synth.spectra import (MATERIALS, PATH_MATERIALS, VERGE_MATERIALS, WAVELENGTHS_NM,
                                  Material, Sensor, planck, reflectance)
from visnav.synth.world import LAYOUTS, Caster, World, make_world

__all__ = [
    "Capture", "Caster", "Frame", "LAYOUTS", "Lighting", "MATERIALS", "Material",
    "PATH_MATERIALS", "Sensor", "Sequence", "VERGE_MATERIALS", "WAVELENGTHS_NM", "WEATHERS",
    "World", "ground_radiance", "invariant_angle", "make_world", "material_responses",
    "path_map", "planck", "reflectance", "render_frame", "render_scenes", "render_sequence",
    "render_times_of_day", "sequence_world", "trajectory",
]
