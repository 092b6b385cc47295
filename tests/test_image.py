import cv2
import numpy as np
import pytest

from visnav import image


def _write_bgr(path, arr):
    assert cv2.imwrite(str(path), arr)
    return path


@pytest.fixture
def rgb():
    rng = np.random.default_rng(1)
    return rng.integers(0, 256, (12, 16, 3), dtype=np.uint8)


@pytest.mark.parametrize("suffix", [".png", ".ppm", ".tif", ".bmp"])
def test_load_rgb_lossless_formats_round_trip(tmp_path, rgb, suffix):
    p = _write_bgr(tmp_path / f"a{suffix}", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    out = image.load_rgb(p)
    assert out.dtype == np.uint8 and out.shape == rgb.shape
    np.testing.assert_array_equal(out, rgb)  # RGB order: BGR never leaks out


def test_load_rgb_jpeg_is_rgb_order(tmp_path):
    red = np.zeros((16, 16, 3), np.uint8)
    red[..., 0] = 255
    p = _write_bgr(tmp_path / "red.jpg", cv2.cvtColor(red, cv2.COLOR_RGB2BGR))
    out = image.load_rgb(p)
    assert out[..., 0].mean() > 240 and out[..., 2].mean() < 15


def test_load_rgb_16bit_scaled(tmp_path):
    arr = np.full((4, 4, 3), 65535, np.uint16)
    arr[0, 0] = (0, 32896, 65535)  # BGR
    p = _write_bgr(tmp_path / "deep.png", arr)
    out = image.load_rgb(p)
    assert out.dtype == np.uint8
    assert tuple(out[0, 0]) == (255, 128, 0)
    assert out[1, 1].tolist() == [255, 255, 255]


def test_load_rgb_drops_alpha(tmp_path, rgb):
    bgra = np.dstack([cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), np.full(rgb.shape[:2], 7, np.uint8)])
    p = _write_bgr(tmp_path / "alpha.png", bgra)
    np.testing.assert_array_equal(image.load_rgb(p), rgb)


def test_load_rgb_error_gray(tmp_path):
    p = _write_bgr(tmp_path / "gray.png", np.zeros((5, 5), np.uint8))
    with pytest.raises(ValueError, match=r"gray\.png.*single-channel"):
        image.load_rgb(p)


def test_load_rgb_error_missing(tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.png"):
        image.load_rgb(tmp_path / "nope.png")


def test_load_rgb_error_unreadable(tmp_path):
    p = tmp_path / "bad.png"
    p.write_bytes(b"this is not an image")
    with pytest.raises(ValueError, match=r"bad\.png.*could not be decoded"):
        image.load_rgb(p)


def test_load_rgb_error_empty_file(tmp_path):
    p = tmp_path / "empty.png"
    p.write_bytes(b"")
    with pytest.raises(ValueError, match="empty"):
        image.load_rgb(p)


def test_load_gray_and_mask(tmp_path, rgb):
    p = _write_bgr(tmp_path / "c.png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    g = image.load_gray(p)
    assert g.shape == rgb.shape[:2] and g.dtype == np.uint8
    m = np.zeros((6, 6), np.uint8)
    m[2:4, 2:4] = 255
    mp = _write_bgr(tmp_path / "m.png", m)
    mask = image.load_mask(mp)
    assert mask.dtype == bool and mask.sum() == 4


def test_resize_to_working_area(rgb):
    big = np.repeat(np.repeat(rgb, 20, axis=0), 20, axis=1)  # 240 x 320 blocks
    out = image.resize_to_working(big, (12, 16))
    np.testing.assert_array_equal(out, rgb)  # area interpolation averages each block
    assert image.resize_to_working(rgb, (24, 32)).shape == (24, 32, 3)


def test_resize_error_size(rgb):
    with pytest.raises(ValueError, match="size must be positive"):
        image.resize_to_working(rgb, (0, 10))


def test_save_png_atomic_and_bool(tmp_path, rgb):
    p = image.save_png(tmp_path / "sub" / "x.png", rgb)
    np.testing.assert_array_equal(image.load_rgb(p), rgb)
    m = np.eye(5, dtype=bool)
    q = image.save_png(tmp_path / "m.png", m)
    assert set(np.unique(image.load_gray(q))) == {0, 255}
    assert not [f for f in tmp_path.rglob(".*")]  # no temporary files left


def test_save_png_failure_keeps_old_file(tmp_path, rgb):
    p = image.save_png(tmp_path / "keep.png", rgb)
    before = p.read_bytes()
    with pytest.raises(ValueError, match="must be uint8"):
        image.save_png(p, rgb.astype(np.float32))
    assert p.read_bytes() == before


def test_list_images_sorted(tmp_path, rgb):
    for n in ("b.png", "a.jpg", "c.txt"):
        (tmp_path / n).write_bytes(b"x")
    assert [p.name for p in image.list_images(tmp_path)] == ["a.jpg", "b.png"]
    with pytest.raises(FileNotFoundError):
        image.list_images(tmp_path / "missing")


@pytest.mark.parametrize("orientation", range(1, 9))
def test_exif_orientation_is_applied_as_pillow_applies_it(tmp_path, orientation):
    from PIL import Image, ImageOps

    rgb = np.random.default_rng(orientation).integers(0, 256, (12, 20, 3), dtype=np.uint8)
    im = Image.fromarray(rgb)
    exif = im.getexif()
    exif[0x0112] = orientation
    path = tmp_path / f"o{orientation}.png"  # PNG: lossless, so pixels compare exactly
    im.save(path, exif=exif)
    with Image.open(path) as back:
        want = np.asarray(ImageOps.exif_transpose(back).convert("RGB"))
    got = image.load_rgb(path)
    assert got.shape == want.shape and np.array_equal(got, want)
