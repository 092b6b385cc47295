"""Tests of visnav.synth: spectra, the renderer's physics, truth, determinism, the CLI."""

from __future__ import annotations

import csv
import dataclasses
import json
import math

import numpy as np
import pytest

from visnav import geometry as g
from visnav import se2
from visnav import synth
from visnav.color import THESIS_THETA_DEG, angle_from_peaks, log_chroma
from visnav.image import load_mask, load_rgb

NARROW = synth.Sensor.narrowband()
BROAD = synth.Sensor.broadband()
NO_NOISE = synth.Capture(noise=False)


@pytest.fixture(scope="module")
def world():
    return synth.make_world(seed=3, layout="curved", size_m=20.0)


def _chi(resp: np.ndarray) -> np.ndarray:
    """(N, 3) linear responses -> (N, 2) log-chromaticity (ln R/G, ln B/G)."""
    return np.column_stack([np.log(resp[:, 0] / resp[:, 1]), np.log(resp[:, 2] / resp[:, 1])])


def _inv(resp: np.ndarray, theta_deg: float) -> np.ndarray:
    t = math.radians(theta_deg)
    chi = _chi(resp.reshape(-1, 3))
    return math.cos(t) * chi[:, 0] + math.sin(t) * chi[:, 1]


# --------------------------------------------------------------------------- spectra


def test_planck_is_normalised_and_follows_wien_ratio():
    lam = synth.WAVELENGTHS_NM
    e = synth.planck(5000.0)
    from visnav.synth.spectra import cie_xyz_cmf

    assert np.sum(e * cie_xyz_cmf(lam)[1]) == pytest.approx(1.0)
    # Ratio of two wavelengths at low T: Wien's approximation is within 0.1 %.
    T = 3000.0
    raw = synth.planck(T, normalise=False)
    i, j = 50, 250  # 450 nm, 650 nm
    wien = (lam[j] / lam[i]) ** 5 * math.exp(-1.438777e7 / T * (1 / lam[i] - 1 / lam[j]))
    assert raw[i] / raw[j] == pytest.approx(wien, rel=1e-3)
    # Hotter is bluer.
    assert synth.planck(10000.0)[0] > synth.planck(3000.0)[0]


@pytest.mark.parametrize("name", list(synth.MATERIALS))
def test_material_spectra_are_smooth_bounded_and_reproduce_their_colour(name):
    from visnav.synth.spectra import _XYZ_TO_SRGB, cie_xyz_cmf, linear_to_srgb

    m = synth.MATERIALS[name]
    for variant, target in ((0, m.srgb), (1, m.srgb_alt)):
        r = synth.reflectance(name, variant)
        assert r.shape == synth.WAVELENGTHS_NM.shape
        assert r.min() >= 0.01 - 1e-9 and r.max() <= 0.95 + 1e-9
        assert np.abs(np.diff(r, 2)).max() < 0.002  # smooth: tiny curvature per nm
        e = synth.planck(6504.0)
        cmf = cie_xyz_cmf()
        srgb = linear_to_srgb(_XYZ_TO_SRGB @ (cmf * e * r).sum(axis=1) / (cmf[1] * e).sum()) * 255
        np.testing.assert_allclose(srgb, target, atol=2.0)


def test_sensor_delta_reads_the_spectrum_at_its_peak():
    spec = np.linspace(0.0, 1.0, len(synth.WAVELENGTHS_NM))
    np.testing.assert_allclose(NARROW.response(spec), [210 / 300, 140 / 300, 50 / 300], atol=1e-12)
    assert BROAD.curves.sum(axis=1) == pytest.approx([1, 1, 1])


@pytest.mark.parametrize("kwargs, match", [
    ({"peaks_nm": (800.0, 540.0, 450.0), "widths_nm": (0, 0, 0)}, "400..700"),
    ({"peaks_nm": (610.0, 540.0, 450.0), "widths_nm": (-1, 0, 0)}, "widths_nm"),
])
def test_sensor_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        synth.Sensor.gaussian(**kwargs)


def test_sensor_named_error():
    with pytest.raises(ValueError, match="'narrow' or 'broad'"):
        synth.Sensor.named("infrared")


# --------------------------------------------------------------------------- physics


TEMPS = np.linspace(2500.0, 10000.0, 25)


@pytest.mark.parametrize("name", ["dirt", "grass", "brick", "asphalt"])
def test_narrowband_log_chroma_moves_along_one_straight_line(name):
    r = synth.reflectance(name)
    resp = np.array([NARROW.response(r * synth.planck(t)) for t in TEMPS])
    chi = _chi(resp)
    centred = chi - chi.mean(axis=0)
    _, sv, vt = np.linalg.svd(centred, full_matrices=False)
    residual = np.abs(centred @ vt[1])
    extent = np.ptp(centred @ vt[0])
    # Planck (not Wien) bends the line very slightly: < 0.4 % of its length.
    assert extent > 1.0
    assert residual.max() < 0.004 * extent
    # The line's direction is Wien's prediction, (1/lg - 1/lr, 1/lg - 1/lb), within 1 deg.
    lr, lgr, lb = NARROW.peaks_nm
    pred = np.array([1 / lgr - 1 / lr, 1 / lgr - 1 / lb])
    cosang = abs(vt[0] @ pred) / np.linalg.norm(pred)
    assert math.degrees(math.acos(min(cosang, 1.0))) < 1.0


def test_all_surfaces_share_the_same_direction():
    dirs = []
    for name in synth.MATERIALS:
        resp = np.array([NARROW.response(synth.reflectance(name) * synth.planck(t)) for t in TEMPS])
        c = _chi(resp)
        _, _, vt = np.linalg.svd(c - c.mean(axis=0))
        dirs.append(vt[0] * np.sign(vt[0][0]))
    dirs = np.array(dirs)
    np.testing.assert_allclose(dirs, np.broadcast_to(dirs[0], dirs.shape), atol=1e-6)


def test_invariant_angle_is_wien_angle_and_removes_temperature():
    theta = synth.invariant_angle(NARROW)
    assert theta == pytest.approx(angle_from_peaks(450.0, 540.0, 610.0))
    assert theta == pytest.approx(29.846, abs=0.01)
    # The numerical fit on Planck's law agrees within 0.5 deg.
    assert synth.invariant_angle(NARROW, "fit") == pytest.approx(theta, abs=0.5)
    for name in ("dirt", "grass"):
        resp = np.array([NARROW.response(synth.reflectance(name) * synth.planck(t)) for t in TEMPS])
        rgb = (resp / resp.max()).reshape(1, -1, 3).astype(np.float32)
        inv = log_chroma(rgb, theta)
        off = log_chroma(rgb, THESIS_THETA_DEG + 30.0)
        # 2500..10000 K moves the raw chromaticity by > 1.0; the invariant by < 0.01.
        assert np.ptp(inv) < 0.01
        assert np.ptp(off) > 0.3


def test_invariant_angle_errors():
    with pytest.raises(ValueError, match="method"):
        synth.invariant_angle(NARROW, "guess")


@pytest.mark.parametrize("time_of_day, weather, tol", [
    (9.0, "clear", 0.013), (12.0, "clear", 0.011), (16.0, "clear", 0.018),
    (12.0, "hazy", 0.009), (7.0, "clear", 0.04),
])
def test_invariant_same_in_sun_and_shadow_for_every_material(time_of_day, weather, tol):
    # Lit = sun + sky (a mix of two Planckians, not itself Planckian), shadow = sky.
    # Stated tolerance on |inv(lit) - inv(shadow)| over all materials: 0.011 at noon,
    # 0.013 at 09:00, 0.018 at 16:00 and 0.04 at 07:00 (a 4400 K sun against a
    # 10600 K sky, where the mix is farthest from any Planckian), while the raw
    # log-chromaticity shifts by more than 0.1 (0.4 when clear).
    lt = synth.Lighting.at(time_of_day, weather)
    R = synth.material_responses(tuple(synth.MATERIALS), lt, NARROW)
    lit, shade = (R[:, :, 0] + R[:, :, 1]).reshape(-1, 3), R[:, :, 0].reshape(-1, 3)
    theta = synth.invariant_angle(NARROW)
    assert np.abs(_inv(lit, theta) - _inv(shade, theta)).max() < tol
    shift = np.linalg.norm(_chi(lit) - _chi(shade), axis=1)
    assert shift.min() > 0.1


def test_rendered_frame_invariant_agrees_in_shadow_and_sun(world):
    # A building beside the start of the path throws its shadow across the path at noon.
    pose = synth.trajectory(world, 1, start_m=1.0, wobble_m=0.0)[0]
    lt = synth.Lighting.at(12.0, "clear")
    ahead = se2.transform_points(pose, [3.0, 0.0])
    d = lt.shadow_direction()
    base = ahead - d * 4.0 + np.array([0.0, 0.0])
    b = synth.Caster("building", float(base[0]), float(base[1]), height_m=6.0, radius_m=1.0,
                     canopy_m=1.0, angle=0.0)
    w = dataclasses.replace(world, casters=(b,), _cache={})
    f = synth.render_frame(w, pose, lighting=lt, sensor=NARROW, capture=NO_NOISE, rng=0)
    assert f.linear is not None
    shadow = f.shadow_mask & f.path_mask
    lit = ~f.shadow_mask & f.path_mask
    assert shadow.sum() > 500 and lit.sum() > 500
    lin = f.linear / f.linear.max()
    theta = synth.invariant_angle(NARROW)
    inv = log_chroma(lin, theta)
    raw = log_chroma(lin, theta + 90.0)  # the illuminant direction itself
    # Texture varies chromaticity a little: compare medians over the two regions.
    d_inv = abs(np.median(inv[shadow]) - np.median(inv[lit]))
    d_raw = abs(np.median(raw[shadow]) - np.median(raw[lit]))
    assert d_inv < 0.02
    assert d_raw > 0.2
    # The brightness really drops in shadow (sky only): by more than half.
    assert lin[shadow].mean() < 0.5 * lin[lit].mean()


# --------------------------------------------------------------------------- lighting


def test_lighting_by_time_of_day():
    dawn, noon = synth.Lighting.at(7.0), synth.Lighting.at(12.0)
    assert noon.sun_elevation_deg == pytest.approx(60.0)
    assert dawn.sun_temperature_k < 5000.0 < noon.sun_temperature_k < 6500.0
    assert 8000.0 <= noon.sky_temperature_k <= 20000.0
    assert noon.sun_irradiance > dawn.sun_irradiance
    oc = synth.Lighting.at(12.0, "overcast")
    assert not oc.has_sun and oc.sun_irradiance == 0.0
    np.testing.assert_allclose(noon.shadow_direction(), [0.0, 1.0], atol=1e-12)  # sun south


@pytest.mark.parametrize("args, match", [((5.0,), "between 6 and 18"), ((12.0, "foggy"), "weather")])
def test_lighting_errors(args, match):
    with pytest.raises(ValueError, match=match):
        synth.Lighting.at(*args)


# --------------------------------------------------------------------------- world and frames


def test_world_rasters(world):
    assert world.path.dtype == bool and world.path.shape == world.grid.shape
    assert 0.02 < world.path.mean() < 0.3
    assert not (world.path & world.obstacle).any()
    assert world.path_material in synth.PATH_MATERIALS
    # The centre line is on the path.
    assert world.sample_path(world.centreline[::20]).mean() > 0.9


@pytest.mark.parametrize("layout", synth.LAYOUTS)
def test_every_layout_builds(layout):
    w = synth.make_world(seed=1, layout=layout, size_m=16.0, m_per_cell=0.05)
    assert w.path.any() and w.path_length_m > 9.0
    if layout == "fork":
        assert len(w.branches) == 1


@pytest.mark.parametrize("kwargs, match", [
    ({"layout": "spiral"}, "layout"), ({"size_m": 5.0}, "at least 12"),
    ({"m_per_cell": 0.5}, "m_per_cell"), ({"path_material": "grass"}, "path_material"),
])
def test_make_world_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        synth.make_world(0, **kwargs)


def test_frame_fields_and_types(world):
    pose = synth.trajectory(world, 1, start_m=2.0)[0]
    f = synth.render_frame(world, pose, rng=0)
    assert f.rgb.shape == (240, 320, 3) and f.rgb.dtype == np.uint8
    assert f.path_mask.dtype == bool and f.shadow_mask.dtype == bool
    assert f.linear.dtype == np.float32 and np.isfinite(f.linear).all()
    np.testing.assert_allclose(f.homography, g.ground_homography(f.camera))
    assert f.world is world
    np.testing.assert_allclose(f.relative_pose, 0.0, atol=1e-12)
    hz = g.horizon_row(f.camera)
    assert not f.path_mask[: int(hz)].any() and not f.ground_mask[: int(hz)].any()
    # The robot stands on the path: the bottom centre is path.
    assert f.path_mask[-20:, 150:170].all()


def test_path_mask_agrees_with_homography_and_world_map(world):
    pose = synth.trajectory(world, 5, start_m=2.0, rng=1)[-1]
    f = synth.render_frame(world, pose, rng=0)
    H, W = f.camera.shape
    u, v = np.meshgrid(np.arange(W, dtype=float), np.arange(H, dtype=float))
    sel = f.ground_mask
    uv = np.column_stack([u[sel], v[sel]])
    xy_robot, _ = g.apply_homography(f.homography, uv)
    on_path = world.sample_path(se2.transform_points(f.pose, xy_robot))
    agree = (on_path == f.path_mask[sel]).mean()
    assert agree > 0.999
    assert f.path_mask[sel].sum() > 1000


def test_shadow_mask_follows_lighting(world):
    pose = synth.trajectory(world, 1, start_m=2.0)[0]
    lt = synth.Lighting.at(8.0, "clear")
    f = synth.render_frame(world, pose, lighting=lt, rng=0)
    vis = world.sun_visibility(lt)
    assert vis.min() < 0.5  # some shadow in this world
    oc = synth.render_frame(world, pose, lighting=synth.Lighting.at(8.0, "overcast"), rng=0)
    assert not oc.shadow_mask.any()
    assert not (f.shadow_mask & ~f.ground_mask).any()


def test_world_pickles_without_its_caches(world):
    import pickle

    world.sun_visibility(synth.Lighting.at(9.0))
    assert world._cache
    back = pickle.loads(pickle.dumps(world))
    assert back._cache == {} and np.array_equal(back.path, world.path)
    assert back.casters == world.casters


def test_same_seed_same_frames_bit_for_bit(world):
    a = synth.render_sequence(world, n_frames=3, seed=4, capture=synth.Capture(jpeg_quality=80))
    b = synth.render_sequence(world, n_frames=3, seed=4, capture=synth.Capture(jpeg_quality=80))
    for fa, fb in zip(a.frames, b.frames):
        assert np.array_equal(fa.rgb, fb.rgb) and np.array_equal(fa.path_mask, fb.path_mask)
    np.testing.assert_array_equal(a.poses, b.poses)
    c = synth.render_sequence(world, n_frames=3, seed=5)
    assert not np.array_equal(a.frames[0].rgb, c.frames[0].rgb)
    # Worlds too.
    w1, w2 = synth.make_world(9, size_m=14.0), synth.make_world(9, size_m=14.0)
    assert np.array_equal(w1.albedo, w2.albedo) and np.array_equal(w1.path, w2.path)


def test_noise_and_jpeg_change_pixels_a_little(world):
    pose = synth.trajectory(world, 1, start_m=2.0)[0]
    clean = synth.render_frame(world, pose, capture=NO_NOISE, rng=0).rgb.astype(int)
    noisy = synth.render_frame(world, pose, rng=0).rgb.astype(int)
    jpeg = synth.render_frame(world, pose, capture=synth.Capture(noise=False, jpeg_quality=50), rng=0).rgb.astype(int)
    for other in (noisy, jpeg):
        d = np.abs(other - clean)
        assert 0.2 < d.mean() < 6.0


@pytest.mark.parametrize("kwargs, match", [
    ({"jpeg_quality": 0}, "jpeg_quality"), ({"exposure": -1.0}, "exposure"),
    ({"white_balance": "auto"}, "white_balance"),
])
def test_capture_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        synth.Capture(**kwargs)


def test_render_frame_errors(world):
    with pytest.raises(ValueError, match="pose"):
        synth.render_frame(world, [0.0, 0.0])
    with pytest.raises(ValueError, match="World"):
        synth.render_frame("world", [0.0, 0.0, 0.0])


# --------------------------------------------------------------------------- sequences


def test_sequence_follows_the_path_with_true_poses(world):
    seq = synth.render_sequence(world, n_frames=6, step_m=0.2, seed=1)
    assert len(seq) == 6 and seq.poses.shape == (6, 3)
    rel = seq.relative_poses
    np.testing.assert_allclose(rel[0], 0.0, atol=1e-12)
    steps = np.hypot(*np.diff(seq.poses[:, :2], axis=0).T)
    np.testing.assert_allclose(steps, 0.2, rtol=0.05)
    assert rel[-1, 0] > 0.9  # moving forward
    np.testing.assert_allclose(se2.integrate(seq.increments), rel, atol=1e-9)
    for i, f in enumerate(seq.frames):
        np.testing.assert_allclose(f.relative_pose, rel[i], atol=1e-9)
        assert f.linear is None  # not kept by default in sequences
    assert seq.world_map.data is world.path and seq.world_map.grid == world.grid
    pm = seq.path_map(extent_m=(0.0, 4.0, -2.0, 2.0), m_per_cell=0.05)
    cx, cy = pm.grid.centres()
    near = (np.abs(cx - 1.5) < 0.2) & (np.abs(cy) < 0.2)
    assert pm.data[near].all() and pm.valid.all()


def test_trajectory_too_long_for_world(world):
    with pytest.raises(ValueError, match="larger world"):
        synth.trajectory(world, 1000, step_m=0.1)


def test_sequence_world_fits_the_drive_and_refuses_huge_ones():
    w = synth.sequence_world(0, n_frames=40, step_m=0.25, layout="straight")
    assert synth.trajectory(w, 40, step_m=0.25).shape == (40, 3)
    with pytest.raises(ValueError, match="wider than 200 m"):
        synth.sequence_world(0, n_frames=5000, step_m=1.0)
    with pytest.raises(ValueError, match="at most 4000 x 4000"):
        synth.make_world(0, size_m=150.0, m_per_cell=0.02)


def test_times_of_day_same_pose_different_light(world):
    frames = synth.render_times_of_day(world, times=(8.0, 12.0, 16.0), seed=0)
    assert len(frames) == 3
    for f in frames[1:]:
        np.testing.assert_array_equal(f.pose, frames[0].pose)
        np.testing.assert_array_equal(f.path_mask, frames[0].path_mask)
        assert not np.array_equal(f.rgb, frames[0].rgb)
    assert [f.lighting.time_of_day for f in frames] == [8.0, 12.0, 16.0]
    with pytest.raises(ValueError, match="at least one"):
        synth.render_times_of_day(world, times=())


def test_render_scenes_are_independent_and_on_path():
    frames = synth.render_scenes(3, seed=2, size_m=14.0)
    assert len(frames) == 3
    assert len({f.rgb.tobytes() for f in frames}) == 3
    for f in frames:
        assert f.path_mask[-10:, 155:165].mean() > 0.9
        assert f.world is None  # worlds are not kept unless asked
    kept = synth.render_scenes(1, seed=2, size_m=14.0, keep_worlds=True)[0]
    assert np.array_equal(kept.rgb, frames[0].rgb) and kept.world is not None
    with pytest.raises(ValueError, match="layouts"):
        synth.render_scenes(1, layouts=("maze",))


# --------------------------------------------------------------------------- CLI


def test_cli_writes_sequence_files(tmp_path):
    from visnav.cli import main

    out = tmp_path / "seq"
    assert main(["synth", "--out", str(out), "--frames", "4", "--seed", "1", "--sensor", "narrow",
                 "--jpeg", "90"]) == 0
    assert sorted(p.name for p in (out / "frames").iterdir()) == [f"{i:06d}.png" for i in range(4)]
    assert (out / "masks" / "000003_path.png").exists() and (out / "masks" / "000003_shadow.png").exists()
    rgb = load_rgb(out / "frames" / "000000.png")
    assert rgb.shape == (240, 320, 3)
    mask = load_mask(out / "masks" / "000000_path.png")
    assert mask.shape == (240, 320) and mask[-10:, 150:170].all()
    raw = np.unique(__import__("cv2").imread(str(out / "masks" / "000000_path.png"), 0))
    assert set(raw.tolist()) <= {0, 255}
    with open(out / "poses.csv", newline="") as fh:
        rows = list(csv.reader(fh))
    assert rows[0] == ["frame", "x", "y", "theta"] and len(rows) == 5
    assert [float(v) for v in rows[1][1:]] == [0.0, 0.0, 0.0]
    assert float(rows[4][1]) > 0.25
    cam = json.loads((out / "camera.json").read_text())
    assert set(cam) == {"fx", "fy", "cx", "cy", "height_m", "pitch_deg", "width", "height"}
    assert g.Camera.from_json(out / "camera.json") == g.default_camera()
    meta = json.loads((out / "meta.json").read_text())
    assert meta["seed"] == 1 and meta["kind"] == "sequence" and meta["sensor"]["name"] == "narrow"
    assert "lighting" in meta and meta["frames"] == 4


@pytest.mark.parametrize("kind", ["scenes", "times"])
def test_cli_other_kinds(tmp_path, kind):
    from visnav.cli import main

    out = tmp_path / kind
    assert main(["synth", "--out", str(out), "--kind", kind, "--frames", "2"]) == 0
    assert len(list((out / "frames").iterdir())) == 2
    assert json.loads((out / "meta.json").read_text())["kind"] == kind


def test_cli_refuses_non_empty_folder(tmp_path, capsys):
    from visnav.cli import main

    (tmp_path / "keep.txt").write_text("x")
    assert main(["synth", "--out", str(tmp_path), "--frames", "1"]) == 1
    err = capsys.readouterr().err
    assert "not empty" in err and "--force" in err and "Traceback" not in err
    assert main(["synth", "--out", str(tmp_path), "--frames", "1", "--force"]) == 0
    assert main(["synth", "--out", str(tmp_path / "x"), "--frames", "1", "--jpeg", "0"]) == 1


def test_broadband_sensor_is_less_invariant_than_narrowband():
    # Broad overlapping channels break the delta-sensor model: at their own best angle
    # the sun/shadow residual is ~0.045 (narrow-band: ~0.01), still far below the
    # thesis angle's 0.13 for this sensor.
    lt = synth.Lighting.at(12.0)
    res = {}
    for s in (NARROW, BROAD):
        R = synth.material_responses(tuple(synth.MATERIALS), lt, s)
        lit, shade = (R[:, :, 0] + R[:, :, 1]).reshape(-1, 3), R[:, :, 0].reshape(-1, 3)
        theta = synth.invariant_angle(s, "fit")
        res[s.name] = np.abs(_inv(lit, theta) - _inv(shade, theta)).max()
        res[s.name + "_thesis"] = np.abs(_inv(lit, THESIS_THETA_DEG) - _inv(shade, THESIS_THETA_DEG)).max()
    assert res["narrow"] < 0.015 < res["broad"] < 0.06
    assert res["broad_thesis"] > 2 * res["broad"]
    assert synth.invariant_angle(BROAD, "fit") == pytest.approx(synth.invariant_angle(BROAD), abs=0.5)
