"""Reading, validating, resizing and writing images: the one place that touches image files.

Every reader returns arrays in RGB order (never OpenCV's BGR) and 8 bits per channel:
16-bit files are scaled to 8 bits, an alpha channel is dropped. A file's size is read
from its header before it is decoded, and one of more than :data:`MAX_IMAGE_PIXELS`
pixels is refused (:class:`visnav._checks.SizeLimitError`) before any memory is spent on
it. Every writer is atomic (temporary name, then rename), so a failed write leaves
nothing half-written behind.
"""

from __future__ import annotations

import os
import re
import sys
import tempfile
import threading
import warnings
from pathlib import Path

import cv2
import numpy as np

from visnav._checks import SizeLimitError, check_cells, check_gray, check_rgb
from visnav._io import write_bytes

__all__ = [
    "IMAGE_SUFFIXES",
    "MAX_IMAGE_PIXELS",
    "WORKING_SIZE",
    "decode_image",
    "from_bgr",
    "list_images",
    "load_gray",
    "load_mask",
    "load_rgb",
    "resize_mask",
    "resize_to_working",
    "save_png",
    "to_uint8",
]

#: (rows, cols) at which the thesis processes every frame.
WORKING_SIZE: tuple[int, int] = (240, 320)

#: File endings read as images (case-insensitive).
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".ppm", ".pgm", ".pnm", ".tif", ".tiff", ".bmp")


#: Largest image file read, in pixels (8192 x 8192); larger files are refused unread.
MAX_IMAGE_PIXELS = 8192 * 8192

_STDERR_LOCK = threading.Lock()


def _header_shape(p: Path) -> tuple[int, int, str, int] | None:
    """(rows, cols, Pillow mode, EXIF orientation) from the file's header without decoding it; None if unknown."""
    from PIL import Image

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # Pillow's own decompression-bomb warning
            with Image.open(p) as im:
                cols, rows = im.size
                mode = im.mode
                orientation = int(im.getexif().get(0x0112, 1) or 1)
    except Image.DecompressionBombError as exc:
        found = re.search(r"\((\d+) pixels\)", str(exc))
        n = f"{int(found.group(1)):,} pixels" if found else "too many pixels"
        raise SizeLimitError(f"image file {p} holds {n}, more than the limit of "
                             f"{MAX_IMAGE_PIXELS:,} pixels") from None
    except Exception:  # noqa: BLE001 - not a format Pillow knows: OpenCV decides below
        return None
    return rows, cols, mode, orientation


def _orient(img: np.ndarray, orientation: int) -> np.ndarray:
    """``img`` (rows, cols[, channels]) turned upright by its EXIF orientation tag (1-8).

    The same turns as Pillow's ``ImageOps.exif_transpose``; 1 or an unknown value leaves
    the image as stored.
    """
    turn = {
        2: lambda a: a[:, ::-1],
        3: lambda a: a[::-1, ::-1],
        4: lambda a: a[::-1],
        5: lambda a: np.swapaxes(a, 0, 1),
        6: lambda a: np.rot90(a, -1),
        7: lambda a: np.swapaxes(a, 0, 1)[::-1, ::-1],
        8: lambda a: np.rot90(a, 1),
    }.get(orientation)
    return img if turn is None else np.ascontiguousarray(turn(img))


def _decode_quietly(data: np.ndarray, flags: int) -> tuple[np.ndarray | None, str]:
    """``cv2.imdecode`` with the codecs' own stderr lines (libpng, libjpeg) captured.

    Returns the image (None when it cannot be decoded) and the captured text, so the
    codec's complaint about a damaged file becomes part of one error message instead of
    stray lines on the terminal.
    """
    try:
        fd = sys.stderr.fileno()
    except (AttributeError, OSError, ValueError):
        fd = None
    if fd is None:
        return cv2.imdecode(data, flags), ""
    with _STDERR_LOCK, tempfile.TemporaryFile() as sink:
        sys.stderr.flush()
        saved = os.dup(fd)
        os.dup2(sink.fileno(), fd)
        try:
            img = cv2.imdecode(data, flags)
        except cv2.error:
            img = None
        finally:
            os.dup2(saved, fd)
            os.close(saved)
        sink.seek(0)
        text = sink.read().decode("utf-8", "replace")
    # OpenCV's own log prefix ("[ WARN:0@0.2] global grfmt_png.cpp:793 readFrom...") says
    # nothing to a user; the codec's sentence after it does.
    text = re.sub(r"\[\s*\w+:[\d@.]+\]\s*global\s+\S+:\d+\s+\w+\s*", "", text)
    return img, " ".join(text.split())


#: Pillow modes of files that hold one gray channel (with or without alpha).
_GRAY_MODES = ("1", "L", "LA", "La", "I", "I;16", "I;16B", "I;16L", "F")


def _read_raw(path: str | os.PathLike) -> np.ndarray:
    """Decode ``path`` with OpenCV, unchanged depth and channels (BGR order).

    A gray file with an alpha channel, which OpenCV expands to four channels, comes back
    as one channel, like any other gray file.
    """
    p = Path(path)
    if not p.exists():
        raise FileNotFoundError(f"image file {p} does not exist")
    if p.is_dir():
        raise ValueError(f"image path {p} is a directory, not an image file")
    header = _header_shape(p)
    if header is not None:
        check_cells(header[0], header[1], MAX_IMAGE_PIXELS, f"image file {p}", unit="pixels")
    img = _decode(np.fromfile(str(p), dtype=np.uint8), f"image file {p}")
    if header is not None and header[2] in _GRAY_MODES and img.ndim == 3 and img.shape[2] == 4:
        img = img[:, :, 0]  # gray + alpha: the three colour channels are equal copies
    if header is not None and header[3] != 1:
        img = _orient(img, header[3])  # a photo taken with the camera turned: upright, as shown
    return img


def _decode(data: np.ndarray, what: str) -> np.ndarray:
    """Decode encoded bytes (unchanged depth and channels, BGR order) or raise ValueError."""
    if data.size == 0:
        raise ValueError(f"{what} is empty (0 bytes)")
    img, said = _decode_quietly(data, cv2.IMREAD_UNCHANGED | cv2.IMREAD_IGNORE_ORIENTATION)
    if img is None:
        raise ValueError(
            f"{what} could not be decoded as PNG, JPEG, PPM or TIFF ({data.size} bytes)"
            + (f": {said}" if said else "")
        )
    # A decoded file's codec notes (an odd colour profile, say) do not change its pixels.
    check_cells(img.shape[0], img.shape[1], MAX_IMAGE_PIXELS, what, unit="pixels")
    if img.size == 0 or img.shape[0] == 0 or img.shape[1] == 0:
        raise ValueError(f"{what} holds a zero-sized image, shape {img.shape}")
    return img


def to_uint8(img: np.ndarray, name: str = "image") -> np.ndarray:
    """Scale an integer or float image to uint8.

    uint16 is scaled by 255/65535 (rounded); float must lie in [0, 1] and is scaled by 255.
    """
    if img.dtype == np.uint8:
        return img
    if img.dtype == np.uint16:
        return ((img.astype(np.uint32) * 255 + 32767) // 65535).astype(np.uint8)
    if np.issubdtype(img.dtype, np.floating):
        if not np.all(np.isfinite(img)):
            raise ValueError(f"{name} holds NaN or infinite values")
        lo, hi = float(img.min()), float(img.max())
        if lo < 0.0 or hi > 1.0:
            raise ValueError(f"{name} is floating point outside [0, 1] (range {lo:.3g} to {hi:.3g})")
        return np.round(img * 255.0).astype(np.uint8)
    raise ValueError(f"{name} has unsupported dtype {img.dtype}")


def _as_rgb(img: np.ndarray, what: str) -> np.ndarray:
    """A decoded BGR / BGRA image (8 or 16 bits) as contiguous uint8 RGB."""
    if img.ndim == 2 or (img.ndim == 3 and img.shape[2] == 1):
        raise ValueError(
            f"{what} is a single-channel (gray) image of shape {img.shape[:2]}; "
            "an RGB image is needed"
        )
    if img.ndim != 3 or img.shape[2] not in (3, 4):
        raise ValueError(f"{what} has an unsupported shape {img.shape}")
    code = cv2.COLOR_BGRA2RGB if img.shape[2] == 4 else cv2.COLOR_BGR2RGB
    return np.ascontiguousarray(cv2.cvtColor(to_uint8(img, name=what), code))


def _as_gray(img: np.ndarray, what: str) -> np.ndarray:
    """A decoded gray, BGR or BGRA image (8 or 16 bits) as contiguous uint8 luma."""
    img = to_uint8(img, name=what)
    if img.ndim == 3:
        if img.shape[2] == 1:
            img = img[:, :, 0]
        elif img.shape[2] == 4:
            img = cv2.cvtColor(img, cv2.COLOR_BGRA2GRAY)
        elif img.shape[2] == 3:
            img = cv2.cvtColor(img, cv2.COLOR_BGR2GRAY)
        else:
            raise ValueError(f"{what} has an unsupported shape {img.shape}")
    return np.ascontiguousarray(img)


def from_bgr(img: np.ndarray, what: str = "image", gray: bool = False) -> np.ndarray:
    """An image in OpenCV's channel order (as a video decoder returns it) as RGB or gray.

    Parameters
    ----------
    img : (H, W), (H, W, 3) or (H, W, 4) uint8 or uint16 ndarray
        Gray, BGR or BGRA.
    what : str
        What the image is, for error messages (e.g. ``"frame 12 of drive.mp4"``).
    gray : bool
        Return one luma channel instead of RGB.

    Returns
    -------
    (H, W, 3) or (H, W) uint8 ndarray
    """
    return _as_gray(img, what) if gray else _as_rgb(img, what)


def decode_image(data: bytes, what: str = "image data", gray: bool = False) -> np.ndarray:
    """Decode an encoded image held in memory (PNG, JPEG, ...) as RGB or gray.

    This is how a compressed image message of a ROS bag is read; files go through
    :func:`load_rgb` / :func:`load_gray`.

    Returns
    -------
    (H, W, 3) or (H, W) uint8 ndarray

    Raises
    ------
    ValueError
        When ``data`` is empty or not an image OpenCV can decode.
    """
    return from_bgr(_decode(np.frombuffer(bytes(data), dtype=np.uint8), what), what, gray)


def load_rgb(path: str | os.PathLike) -> np.ndarray:
    """Read a color image file as RGB.

    Parameters
    ----------
    path : path-like
        A PNG, JPEG, PPM or TIFF file with three or four channels, 8 or 16 bits.

    Returns
    -------
    rgb : (H, W, 3) uint8 ndarray
        Red, green, blue; 16-bit input scaled to 8 bits; alpha dropped.

    Raises
    ------
    FileNotFoundError
        When ``path`` does not exist.
    ValueError
        When the file cannot be decoded, is empty, or holds a single-channel (gray) image.
    """
    return _as_rgb(_read_raw(path), f"image file {path}")


def load_gray(path: str | os.PathLike) -> np.ndarray:
    """Read an image file as one 8-bit channel.

    A color file is converted to luma (ITU-R BT.601 weights, as OpenCV does); 16-bit
    files are scaled to 8 bits.

    Returns
    -------
    gray : (H, W) uint8 ndarray
    """
    return _as_gray(_read_raw(path), f"image file {path}")


def load_mask(path: str | os.PathLike, threshold: int = 127) -> np.ndarray:
    """Read a mask image: pixels brighter than ``threshold`` are True.

    Returns
    -------
    mask : (H, W) bool ndarray
    """
    return load_gray(path) > threshold


def list_images(folder: str | os.PathLike) -> list[Path]:
    """The image files directly inside ``folder``, in name order."""
    d = Path(folder)
    if not d.exists():
        raise FileNotFoundError(f"folder {d} does not exist")
    if not d.is_dir():
        raise NotADirectoryError(f"{d} is not a folder")
    return sorted(p for p in d.iterdir() if p.is_file() and p.suffix.lower() in IMAGE_SUFFIXES)


def resize_to_working(rgb: np.ndarray, size: tuple[int, int] = WORKING_SIZE) -> np.ndarray:
    """Resize an image to ``size`` = (rows, cols) with area interpolation.

    Area interpolation averages the source pixels under each target pixel, which is the
    right filter for shrinking (no aliasing); when enlarging it behaves like bilinear.

    Parameters
    ----------
    rgb : (H, W, 3) or (H, W) ndarray
    size : (rows, cols)

    Returns
    -------
    (rows, cols, 3) or (rows, cols) ndarray of the input's dtype.
    """
    arr = np.asarray(rgb)
    if arr.ndim == 3:
        check_rgb(arr, "rgb")
    else:
        check_gray(arr, "rgb")
    rows, cols = _check_size(size)
    if arr.shape[:2] == (rows, cols):
        return arr
    return cv2.resize(arr, (cols, rows), interpolation=cv2.INTER_AREA)


def resize_mask(mask: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resize a boolean mask to ``size`` = (rows, cols) with nearest-neighbour sampling."""
    m = np.asarray(mask)
    check_gray(m, "mask")
    rows, cols = _check_size(size)
    if m.shape == (rows, cols):
        return m.astype(bool, copy=False)
    out = cv2.resize(m.astype(np.uint8), (cols, rows), interpolation=cv2.INTER_NEAREST)
    return out.astype(bool)


def _check_size(size) -> tuple[int, int]:
    try:
        rows, cols = (int(s) for s in size)
    except (TypeError, ValueError):
        raise ValueError(f"size must be (rows, cols), got {size!r}") from None
    if rows <= 0 or cols <= 0:
        raise ValueError(f"size must be positive (rows, cols), got {size!r}")
    return rows, cols


def save_png(path: str | os.PathLike, image: np.ndarray) -> Path:
    """Write an image as PNG, atomically.

    Parameters
    ----------
    path : path-like
        Target file; its folder is created if needed.
    image : (H, W) bool, (H, W) uint8/uint16 or (H, W, 3) uint8 RGB ndarray
        Booleans are written as 0 / 255.

    Returns
    -------
    Path of the written file.
    """
    arr = np.asarray(image)
    if arr.dtype == bool:
        arr = arr.astype(np.uint8) * 255
    if arr.ndim == 3:
        check_rgb(arr, "image")
        if arr.dtype != np.uint8:
            raise ValueError(f"RGB image to save must be uint8, got {arr.dtype}")
        arr = cv2.cvtColor(arr, cv2.COLOR_RGB2BGR)
    else:
        check_gray(arr, "image")
        if arr.dtype not in (np.uint8, np.uint16):
            raise ValueError(f"single-channel image to save must be bool, uint8 or uint16, got {arr.dtype}")
    ok, buf = cv2.imencode(".png", arr)
    if not ok:  # pragma: no cover - OpenCV fails only on exotic input
        raise ValueError(f"could not encode image of shape {arr.shape} as PNG for {path}")
    return write_bytes(path, buf.tobytes())
