import math

import numpy as np
import pytest

from visnav import color

# Second radiation constant (m K) and Wien's approximation to Planck's law.
C2 = 1.4388e-2


def wien(lam_nm, temp_k):
    lam = np.asarray(lam_nm, dtype=float) * 1e-9
    return lam**-5 * np.exp(-C2 / (lam * temp_k))


def narrowband_rgb(reflectance_rgb, temp_k, intensity, peaks=(610.0, 540.0, 450.0)):
    """Linear RGB of a surface under a Planckian (Wien) light seen by delta sensors."""
    e = wien(peaks, temp_k)
    rgb = intensity * np.asarray(reflectance_rgb) * e / e.max()
    return rgb


@pytest.fixture
def frame():
    return np.random.default_rng(3).integers(0, 256, (24, 32, 3), dtype=np.uint8)


@pytest.mark.parametrize("fn", [color.l2_normalize, color.log_chroma, color.invariant_image, color.grayscale])
def test_finite_on_zeros_and_extremes(fn):
    img = np.zeros((3, 4, 3), np.uint8)
    img[0, 0] = (255, 0, 0)
    img[0, 1] = (0, 0, 255)
    img[1, 1] = (255, 255, 255)
    out = np.asarray(fn(img), dtype=float)
    assert np.all(np.isfinite(out))


def test_zero_channel_convention():
    black = np.zeros((1, 1, 3), np.uint8)
    np.testing.assert_allclose(color.l2_normalize(black)[0, 0], [1 / math.sqrt(3)] * 3, rtol=1e-6)
    assert abs(color.log_chroma(black)[0, 0]) < 1e-5
    # A zero green channel is floored at half a level: ln(r / 0.5).
    px = np.array([[[100, 0, 100]]], np.uint8)
    c, s = math.cos(math.radians(43.58)), math.sin(math.radians(43.58))
    expected = (c + s) * math.log(100 / 0.5)
    assert color.log_chroma(px)[0, 0] == pytest.approx(expected, rel=1e-5)


def test_l2_unit_norm_and_scale_invariance(frame):
    out = color.l2_normalize(frame)
    assert out.dtype == np.float32 and out.shape == frame.shape
    np.testing.assert_allclose(np.linalg.norm(out, axis=-1), 1.0, rtol=1e-5)
    f = np.clip(frame.astype(np.float64), 8, 255) / 255.0
    np.testing.assert_allclose(color.l2_normalize(f * 0.25), color.l2_normalize(f), atol=1e-6)


def test_log_chroma_known_value():
    px = np.array([[[200, 100, 50]]], np.uint8)
    c, s = math.cos(math.radians(30)), math.sin(math.radians(30))
    assert color.log_chroma(px, 30)[0, 0] == pytest.approx(c * math.log(2) + s * math.log(0.5), rel=1e-5)


@pytest.mark.parametrize("dtype", [np.uint8, np.uint16, np.float32, np.float64])
def test_fast_and_float_paths_agree(frame, dtype):
    # Zero channels are floored at half of each dtype's own step, so leave them out here.
    frame = np.maximum(frame, 1)
    scale = {np.uint8: 1, np.uint16: 257}.get(dtype)
    img = (frame.astype(np.uint32) * scale).astype(dtype) if scale else (frame / 255.0).astype(dtype)
    np.testing.assert_allclose(color.log_chroma(img), color.log_chroma(frame), atol=2e-4)
    np.testing.assert_allclose(color.l2_normalize(img), color.l2_normalize(frame), atol=1e-5)


def test_color_stage_matches_separate_calls(frame):
    st = color.color_stage(frame, 40.0)
    np.testing.assert_allclose(st.l2, color.l2_normalize(frame), atol=1e-6)
    np.testing.assert_allclose(st.chroma, color.log_chroma(frame, 40.0), atol=1e-6)
    # The compiled path equals the reference float path (exp, scale, OpenCV equalisation).
    ref = color.equalize(color.log_chroma(frame, 40.0))
    assert np.mean(st.invariant != ref) < 0.01
    assert np.abs(st.invariant.astype(int) - ref).max() <= 1


def test_invariant_image_uses_the_full_range_despite_outliers():
    """A few extreme pixels must not squash everything else into a few levels."""
    rng = np.random.default_rng(4)
    img = rng.integers(90, 160, (60, 80, 3), dtype=np.uint8)
    img[0, :5] = (255, 1, 255)  # extreme log-chromaticities
    out = color.invariant_image(img)
    assert len(np.unique(out)) > 100
    assert abs(float(out.mean()) - 127.5) < 10  # equalised: roughly uniform


def test_equalize_is_rank_based():
    v = np.array([[0.0, 1.0, 1.0, 3.0]])
    np.testing.assert_array_equal(color.equalize(v, levels=4), [[0, 170, 170, 255]])
    # Any increasing transform of the values gives the same output at fine levels.
    rng = np.random.default_rng(0)
    w = rng.normal(size=(50, 50))
    np.testing.assert_array_equal(color.equalize(w, levels=64),
                                  color.equalize(3.0 * w + 7.0, levels=64))


def test_color_stage_reuses_buffers(frame):
    first = color.color_stage(frame)
    other = np.ascontiguousarray(frame[::-1])
    again = color.color_stage(other, out=first)
    assert again.l2 is first.l2 and again.invariant is first.invariant
    np.testing.assert_array_equal(again.invariant, color.invariant_image(other))
    np.testing.assert_allclose(again.chroma, color.log_chroma(other), atol=1e-6)
    small = color.color_stage(frame[:5, :7], out=first)  # another size: fresh arrays
    assert small.l2.shape == (5, 7, 3) and small.l2 is not first.l2


def test_invariant_image_uint8_and_constant_frame(frame):
    out = color.invariant_image(frame)
    assert out.dtype == np.uint8 and out.shape == frame.shape[:2]
    assert out.max() == 255  # equalised over the full range
    flat = np.full((5, 5, 3), 90, np.uint8)
    assert color.invariant_image(flat).max() == 0


def test_invariance_under_planckian_illuminants():
    """One surface under two Planckians (Wien, delta sensors): equal invariant at the
    matching angle, different at the thesis angle when the sensors do not match it."""
    peaks = (610.0, 540.0, 450.0)
    theta = color.angle_from_peaks(peaks[2], peaks[1], peaks[0])
    refl = np.array([[0.35, 0.30, 0.20], [0.10, 0.40, 0.15], [0.5, 0.5, 0.5]])
    sun = np.stack([narrowband_rgb(r, 5500, 1.0, peaks) for r in refl])[None]
    shade = np.stack([narrowband_rgb(r, 12000, 0.15, peaks) for r in refl])[None]
    inv_sun = color.log_chroma(sun / sun.max(), theta)
    inv_shade = color.log_chroma(shade / sun.max(), theta)
    np.testing.assert_allclose(inv_sun, inv_shade, atol=1e-5)
    # Different surfaces stay different.
    assert np.ptp(inv_sun) > 0.1
    # Plain log-chromaticity coordinates do move with the light.
    assert np.abs(color.log_chroma(sun / sun.max(), theta + 60) - color.log_chroma(shade / sun.max(), theta + 60)).max() > 0.05


def test_alpha_angle_round_trip_and_thesis_value():
    assert color.alpha_from_angle(43.58) == pytest.approx(0.4876, abs=1e-4)
    assert color.angle_from_alpha(0.4876) == pytest.approx(43.58, abs=0.01)
    for a in (0.1, 0.3, 0.5, 0.8):
        assert color.alpha_from_angle(color.angle_from_alpha(a)) == pytest.approx(a)


def test_angle_from_peaks_matches_maddern_alpha():
    lb, lg, lr = 470.0, 540.0, 620.0
    alpha = color.alpha_from_peaks(lb, lg, lr)
    assert 1 / lg == pytest.approx(alpha / lb + (1 - alpha) / lr)
    assert color.angle_from_peaks(lb, lg, lr) == pytest.approx(color.angle_from_alpha(alpha))


def test_angle_from_peaks_error_order():
    with pytest.raises(ValueError, match="lambda_b < lambda_g < lambda_r"):
        color.angle_from_peaks(600, 540, 450)


def _shadow_scene(theta_peaks=(610.0, 540.0, 450.0), n=4000, seed=0):
    rng = np.random.default_rng(seed)
    refl = rng.uniform(0.05, 0.8, (12, 3))
    idx = rng.integers(0, 12, n)
    texture = rng.uniform(0.7, 1.0, n)[:, None]
    lit = np.stack([narrowband_rgb(refl[i], 5000, 1.0, theta_peaks) for i in idx]) * texture
    shade = np.stack([narrowband_rgb(refl[i], 15000, 0.2, theta_peaks) for i in idx]) * texture
    scale = max(lit.max(), shade.max())
    return lit / scale, shade / scale


def test_calibrate_angle_shadow_method_recovers_truth():
    peaks = (610.0, 540.0, 450.0)
    truth = color.angle_from_peaks(peaks[2], peaks[1], peaks[0])
    lit, shade = _shadow_scene(peaks)
    est = color.calibrate_angle(lit, method="shadow", shadow_pixels=shade, rng=0)
    assert est.theta_deg == pytest.approx(truth, abs=0.5)
    assert est.std_deg < 1.0 and 0 <= est.confidence <= 1


def test_calibrate_angle_entropy_recovers_truth():
    peaks = (610.0, 540.0, 450.0)
    truth = color.angle_from_peaks(peaks[2], peaks[1], peaks[0])
    lit, shade = _shadow_scene(peaks, n=3000)
    pixels = np.concatenate([lit, shade])
    est = color.calibrate_angle(pixels, method="entropy", n_bootstrap=5, rng=1)
    err = (est.theta_deg - truth + 90) % 180 - 90
    assert abs(err) <= 3.0
    assert est.angles_deg.shape == est.scores.shape
    assert est.confidence > 0.3


def test_calibrate_angle_errors():
    with pytest.raises(ValueError, match="method must be"):
        color.calibrate_angle(np.ones((4, 3)), method="magic")
    with pytest.raises(ValueError, match="needs shadow_pixels"):
        color.calibrate_angle(np.ones((4, 3)) * 0.5, method="shadow")
    with pytest.raises(ValueError, match="empty"):
        color.calibrate_angle([])


@pytest.mark.parametrize("bad, match", [
    (np.zeros((4, 4)), r"shape \(H, W, 3\), got shape \(4, 4\)"),
    (np.zeros((0, 4, 3), np.uint8), "must not be empty"),
    (np.full((2, 2, 3), 2.0), r"must lie in \[0, 1\]"),
    (np.full((2, 2, 3), np.nan), "NaN"),
])
def test_color_input_errors(bad, match):
    with pytest.raises(ValueError, match=match):
        color.log_chroma(bad)


def test_theta_error():
    with pytest.raises(ValueError, match="theta_deg"):
        color.log_chroma(np.zeros((2, 2, 3), np.uint8), float("nan"))


def test_importing_color_loads_no_compiler_and_first_use_compiles():
    import subprocess
    import sys

    code = (
        "import sys\n"
        "import visnav.color as color\n"
        "loaded = [m for m in ('numba', 'visnav._color_kernels') if m in sys.modules]\n"
        "import numpy as np\n"
        "color.color_stage(np.zeros((4, 5, 3), np.uint8))\n"
        "from visnav import _color_kernels as K\n"
        "print(loaded, bool(K.l2_u8.signatures), bool(K.chroma_u8.signatures))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[] True True"
