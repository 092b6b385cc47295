"""Frame sources and trajectory files: robot data in, standard formats out.

Frame sources
-------------
:func:`open_source` opens any of

* a **folder of images** (read in name order through :mod:`visnav.image`; a folder with
  a ``frames/`` sub-folder, as ``visnav synth`` writes it, is read from there);
* a **video file** (anything OpenCV's ``VideoCapture`` decodes: MP4, AVI, MKV, ...);
* a **ROS 1 bag** (``.bag``) or a **ROS 2 bag** (a folder with ``metadata.yaml``, or its
  ``.db3`` / ``.mcap`` file), read with the pure-Python ``rosbags`` package (the optional
  extra ``visnav[ros]``; no ROS install). Frames come from one topic of type
  ``sensor_msgs/Image`` or ``sensor_msgs/CompressedImage``; the camera's intrinsics from a
  ``sensor_msgs/CameraInfo`` topic when the bag has one.

and yields :class:`Frame` objects one at a time: a long video or bag is streamed, never
held in memory. Every source takes the same selection: ``stride`` (every n-th frame) and
a time range ``start_s`` / ``end_s`` in seconds from the source's first frame.

Trajectory files
----------------
Poses are ``(x, y, theta)`` on the ground plane (metres, radians; x forward, y left,
theta counter-clockwise). Three formats are written and read:

``csv``
    ``frame,x,y,theta`` with a header line (this project's own format).
``tum``
    ``timestamp tx ty tz qx qy qz qw`` per line (the TUM RGB-D benchmark's format, read
    by ``evo``): z = 0 and a rotation about z; lines starting with ``#`` are comments.
``kitti``
    12 numbers per line, the row-major 3x4 camera-to-world ``[R|t]`` in the KITTI
    camera convention (z forward, x right, y down): ``t = (-y, 0, x)`` and ``R`` the
    rotation by ``-theta`` about the camera's y axis.

On reading, a 3-D pose is projected on the ground: TUM keeps ``tx, ty`` and the yaw about
z; KITTI keeps ``(t_z, -t_x)`` and the heading of the optical axis seen from above.
"""

from __future__ import annotations

import errno
import io as _stdio
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable, Iterator

import cv2
import numpy as np

from visnav._io import write_text
from visnav.image import IMAGE_SUFFIXES, decode_image, from_bgr, list_images, load_gray, load_rgb, to_uint8

__all__ = [
    "BAG_SUFFIXES",
    "TRAJECTORY_FORMATS",
    "Frame",
    "FrameSource",
    "TimedPoses",
    "associate",
    "format_trajectory",
    "kitti_from_poses",
    "open_source",
    "poses_from_kitti",
    "read_trajectory",
    "source_kind",
    "write_bag",
    "write_trajectory",
    "write_video",
]

#: File endings read as ROS bags (``.bag`` is ROS 1; the others are ROS 2 storage files).
BAG_SUFFIXES = (".bag", ".db3", ".mcap")

#: Trajectory file formats :func:`read_trajectory` and :func:`write_trajectory` know.
TRAJECTORY_FORMATS = ("csv", "tum", "kitti")

# FFmpeg prints its own complaint about a file it cannot open; the ValueError says it once.
os.environ.setdefault("OPENCV_FFMPEG_LOGLEVEL", "-8")

_IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
_INFO_TYPE = "sensor_msgs/msg/CameraInfo"


# --------------------------------------------------------------------------- frames


@dataclass(frozen=True, eq=False)
class Frame:
    """One frame of a source.

    Attributes
    ----------
    index : int
        Position of the frame in the source (0 = its first frame), before any stride or
        time selection.
    time_s : float
        When the frame was taken, seconds: a video's presentation time from its start, a
        bag message's header stamp (epoch seconds; the bag's record time when the stamp
        is zero), a folder's frame index (a folder has no clock).
    image : (H, W, 3) or (H, W) uint8 ndarray
        RGB, or one gray channel when the source was opened with ``gray=True``.
    """

    index: int
    time_s: float
    image: np.ndarray


class FrameSource:
    """A stream of :class:`Frame` from a folder, a video or a bag (see :func:`open_source`).

    Attributes
    ----------
    path : Path
    kind : {"folder", "video", "bag"}
    intrinsics : visnav.datasets.Intrinsics or None
        The camera's pinhole intrinsics when the source carries them (a bag's CameraInfo).
    topic : str or None
        The image topic of a bag.
    """

    kind = ""

    def __init__(self, path: Path, gray: bool, stride: int, start_s: float | None, end_s: float | None):
        self.path = path
        self.gray = gray
        self.stride = stride
        self.start_s = start_s
        self.end_s = end_s
        self.intrinsics = None
        self.topic: str | None = None

    def _raw(self) -> Iterator[tuple[float, Any]]:
        """(time_s, undecoded frame) for every frame of the source, in order."""
        raise NotImplementedError

    def _decode(self, raw: Any, index: int) -> np.ndarray:
        raise NotImplementedError

    def _count(self) -> int | None:
        """Frames in the whole source (None when not known without reading it)."""
        return None

    def __iter__(self) -> Iterator[Frame]:
        t0 = None
        kept = 0
        for index, (t, raw) in enumerate(self._raw()):
            t0 = t if t0 is None else t0
            rel = t - t0
            if self.start_s is not None and rel < self.start_s - 1e-9:
                continue
            if self.end_s is not None and rel > self.end_s + 1e-9:
                break
            kept += 1
            if (kept - 1) % self.stride:
                continue
            yield Frame(index=index, time_s=float(t), image=self._decode(raw, index))

    def __len__(self) -> int:
        """Frames the selection yields, as far as the source's header tells (for progress bars)."""
        n = self._count()
        if n is None:
            return 0
        fps = self._fps()
        if fps and (self.start_s is not None or self.end_s is not None):
            first = int(np.ceil((self.start_s or 0.0) * fps - 1e-6))
            last = n - 1 if self.end_s is None else min(n - 1, int(np.floor(self.end_s * fps + 1e-6)))
            n = max(0, last - max(first, 0) + 1)
        return -(-n // self.stride)

    def _fps(self) -> float | None:
        return None

    def describe(self) -> str:
        """One line naming the source, e.g. ``"video drive.mp4 (320x240, 30 fps, 300 frames)"``."""
        return f"{self.kind} {self.path}"


class _FolderSource(FrameSource):
    kind = "folder"

    def __init__(self, path: Path, **kw):
        super().__init__(path, **kw)
        sub = path / "frames"
        self.folder = sub if sub.is_dir() else path
        self.files = list_images(self.folder)
        if not self.files:
            raise ValueError(f"no images ({', '.join(s[1:] for s in IMAGE_SUFFIXES[:4])}, ...) in folder {self.folder}")

    def _raw(self):
        return ((float(i), f) for i, f in enumerate(self.files))

    def _decode(self, raw, index):
        return load_gray(raw) if self.gray else load_rgb(raw)

    def _count(self):
        return len(self.files)

    def _fps(self):
        return 1.0

    def describe(self):
        return f"folder {self.folder} ({len(self.files)} images)"


class _VideoSource(FrameSource):
    kind = "video"

    def __init__(self, path: Path, **kw):
        super().__init__(path, **kw)
        found, maybe_video = _sniff(path)
        if not maybe_video:  # say what it is rather than let FFmpeg guess at it
            raise ValueError(f"{path} is not a video OpenCV can decode: it holds {found}")
        cap = cv2.VideoCapture(str(path))
        try:
            ok, frame = cap.read() if cap.isOpened() else (False, None)
            if not ok or frame is None:
                raise ValueError(f"{path} is not a video OpenCV can decode: it holds {found}")
            self.shape = frame.shape[:2]
            self.fps = float(cap.get(cv2.CAP_PROP_FPS) or 0.0)
            self.frames = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
        finally:
            cap.release()

    def _raw(self):
        cap = cv2.VideoCapture(str(self.path))
        try:
            i = 0
            while True:
                # grab() without retrieve() skips the colour conversion of frames not kept.
                if not cap.grab():
                    if self.frames and i < self.frames - _frame_count_slack(self.frames):
                        raise ValueError(f"video {self.path} ends after {i} of the {self.frames} frames "
                                         "its header announces: the file is truncated or corrupt")
                    return
                t = cap.get(cv2.CAP_PROP_POS_MSEC) / 1e3
                if self.fps > 0 and (t <= 0 and i > 0):
                    t = i / self.fps  # containers without timestamps: constant frame rate
                yield t, cap
                i += 1
        finally:
            cap.release()

    def _decode(self, cap, index):
        ok, frame = cap.retrieve()
        if not ok or frame is None:
            raise ValueError(f"frame {index} of video {self.path} could not be decoded")
        return from_bgr(frame, f"frame {index} of video {self.path}", self.gray)

    def _count(self):
        return self.frames or None

    def _fps(self):
        return self.fps or None

    def describe(self):
        h, w = self.shape
        return f"video {self.path} ({w}x{h}, {self.fps:g} fps, {self.frames} frames)"


def _frame_count_slack(frames: int) -> int:
    """Frames a video may fall short of its header's count and still count as complete.

    A container without a frame index gives its count from duration x rate, which may be
    a frame or two high; a cut file falls short by far more.
    """
    return max(1, frames // 100)


class _BagSource(FrameSource):
    kind = "bag"

    def __init__(self, path: Path, topic: str | None = None, **kw):
        super().__init__(path, **kw)
        self.reader_path = path
        with _bag_reader(path) as reader:
            topics = {c.topic: c.msgtype for c in reader.connections}
            counts: dict[str, int] = {}
            for c in reader.connections:
                counts[c.topic] = counts.get(c.topic, 0) + c.msgcount
            images = sorted(t for t, m in topics.items() if m in _IMAGE_TYPES)
            if topic is None:
                if len(images) != 1:
                    found = ", ".join(images) if images else f"none; its topics are {_list_topics(topics)}"
                    raise ValueError(f"bag {path} needs --topic to pick an image topic: image topics found: {found}")
                topic = images[0]
            if topic not in topics:
                raise ValueError(f"bag {path} has no topic {topic}; its topics are {_list_topics(topics)}")
            if topics[topic] not in _IMAGE_TYPES:
                others = f"its image topics are {', '.join(images)}" if images else "it has no image topic"
                raise ValueError(f"topic {topic} of bag {path} is {topics[topic]}, not an image "
                                 f"(sensor_msgs/Image or CompressedImage); {others}")
            self.topic = topic
            self.msgtype = topics[topic]
            self.frames = counts[topic]
            self.info_topic = _info_topic(topic, [t for t, m in topics.items() if m == _INFO_TYPE])
            self._info_error: ValueError | None = None
            if self.info_topic is not None:
                try:
                    self.intrinsics = _read_camera_info(reader, self.info_topic, path)
                except ValueError as exc:  # raised when the camera is asked for, not before
                    self._info_error = exc

    @property
    def intrinsics(self):
        """The bag's CameraInfo intrinsics (None without one); an invalid CameraInfo raises
        its ValueError here, so a reader that needs no camera (``visnav detect``) is not refused."""
        if getattr(self, "_info_error", None) is not None:
            raise self._info_error
        return getattr(self, "_intrinsics", None)

    @intrinsics.setter
    def intrinsics(self, value):
        self._intrinsics = value

    def _raw(self):
        with _bag_reader(self.reader_path) as reader:
            conns = [c for c in reader.connections if c.topic == self.topic]
            for conn, t_ns, data in reader.messages(connections=conns):
                msg = reader.deserialize(data, conn.msgtype)
                stamp = msg.header.stamp
                t = stamp.sec + stamp.nanosec * 1e-9
                yield (t if t > 0 else t_ns * 1e-9), msg

    def _decode(self, msg, index):
        what = f"message {index} of {self.topic} in bag {self.path}"
        if self.msgtype.endswith("CompressedImage"):
            if "compressedDepth" in msg.format:
                raise ValueError(f"{what} is a compressed depth image ({msg.format!r}), not a camera image")
            return decode_image(msg.data.tobytes(), what, self.gray)
        return _decode_raw_image(msg, what, self.gray)

    def _count(self):
        return self.frames

    def describe(self):
        extra = f", camera from {self.info_topic}" if self.intrinsics is not None else ""
        return f"bag {self.path} topic {self.topic} ({self.frames} {self.msgtype.rsplit('/', 1)[-1]} messages{extra})"


def open_source(
    path: str | os.PathLike,
    *,
    topic: str | None = None,
    gray: bool = False,
    stride: int = 1,
    start_s: float | None = None,
    end_s: float | None = None,
) -> FrameSource:
    """Open a folder of images, a video file or a ROS bag as a stream of frames.

    Parameters
    ----------
    path : path-like
        A folder of images (or of ``frames/``), a video file, a ROS 1 ``.bag`` file or a
        ROS 2 bag folder (or its ``.db3`` / ``.mcap`` file).
    topic : str, optional
        The image topic of a bag; may be left out when the bag has exactly one.
    gray : bool
        Yield (H, W) gray frames instead of (H, W, 3) RGB.
    stride : int
        Keep every ``stride``-th frame of the selected time range (>= 1).
    start_s, end_s : float, optional
        Keep the frames from ``start_s`` to ``end_s`` seconds after the source's first
        frame (both ends included).

    Returns
    -------
    FrameSource
        Iterate it for :class:`Frame` objects; it can be iterated more than once.

    Raises
    ------
    FileNotFoundError
        When ``path`` does not exist.
    ValueError
        When ``path`` is none of the above (the message names what it holds), a bag lacks
        the topic or the topic is not an image, or an option is out of range.
    """
    p = Path(path)
    if isinstance(stride, bool) or not isinstance(stride, (int, np.integer)) or stride < 1:
        raise ValueError(f"stride must be an integer >= 1, got {stride!r}")
    for name, v in (("start_s", start_s), ("end_s", end_s)):
        if v is not None and not (np.isfinite(v) and v >= 0):
            raise ValueError(f"{name} must be a finite number of seconds >= 0, got {v}")
    if start_s is not None and end_s is not None and end_s < start_s:
        raise ValueError(f"end_s ({end_s}) must not be before start_s ({start_s})")
    if not p.exists():
        raise FileNotFoundError(f"source {p} does not exist")
    kw = dict(gray=gray, stride=int(stride), start_s=start_s, end_s=end_s)
    kind = source_kind(p)
    if topic is not None and kind != "bag":
        raise ValueError(f"a topic ({topic}) was given but {p} is not a ROS bag")
    if kind == "image":
        raise ValueError(f"{p} is a single image file, not a video, bag or folder of frames")
    if kind == "bag":
        return _BagSource(p, topic=topic, **kw)
    return _FolderSource(p, **kw) if kind == "folder" else _VideoSource(p, **kw)


def source_kind(path: str | os.PathLike) -> str:
    """What :func:`open_source` would read ``path`` as, from its name and type alone.

    Returns
    -------
    {"bag", "folder", "image", "video"}
        ``"image"`` for a single image file (not a source); ``"video"`` for any other file.
    """
    p = Path(path)
    if p.is_dir():
        return "bag" if (p / "metadata.yaml").is_file() else "folder"
    if p.suffix.lower() in BAG_SUFFIXES:
        return "bag"
    return "image" if p.suffix.lower() in IMAGE_SUFFIXES else "video"


def _sniff(path: Path) -> tuple[str, bool]:
    """What a file holds, in a few words, and whether it may be a video at all."""
    size = path.stat().st_size
    if size == 0:
        return "nothing (0 bytes)", False
    with open(path, "rb") as f:
        head = f.read(512)
    known = [
        (b"\x89PNG", "a PNG image"), (b"\xff\xd8\xff", "a JPEG image"), (b"GIF8", "a GIF image"),
        (b"%PDF", "a PDF document"), (b"PK\x03\x04", "a ZIP archive"), (b"\x1f\x8b", "gzip data"),
        (b"SQLite format 3", "an SQLite database"), (b"#ROSBAG", "a ROS 1 bag"),
        (b"\x89MCAP", "an MCAP file"), (b"II*\x00", "a TIFF image"), (b"MM\x00*", "a TIFF image"),
    ]
    for magic, what in known:
        if head.startswith(magic):
            return f"{what} ({size} bytes)", False
    if head[4:8] == b"ftyp":
        return f"an MP4/MOV container without a readable video track ({size} bytes)", True
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        return f"{size} bytes of unrecognised binary data", True
    first = text.strip().splitlines()[0][:40] if text.strip() else ""
    return f"text ({size} bytes, starting {first!r})", False


# --------------------------------------------------------------------------- ROS bags


def _bag_reader(path: Path):
    """An unopened-context ``rosbags`` AnyReader for a ROS 1 file or ROS 2 folder."""
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise ValueError("reading ROS bags needs the optional package rosbags: "
                         "pip install 'visnav[ros]' (or pip install rosbags)") from None
    target = path
    if path.is_file() and path.suffix.lower() in (".db3", ".mcap"):
        if not (path.parent / "metadata.yaml").is_file():
            raise ValueError(f"{path} is a ROS 2 storage file without the metadata.yaml of its bag folder")
        target = path.parent
    if path.is_file() and path.suffix.lower() == ".bag":
        with open(path, "rb") as f:
            if not f.read(13).startswith(b"#ROSBAG V2.0"):
                raise ValueError(f"{path} is not a ROS 1 bag: it holds {_sniff(path)[0]}")

    class _Reader:
        def __enter__(self):
            # Bags written without message definitions fall back on the ROS 2 Humble types.
            self.r = AnyReader([target], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
            try:
                self.r.open()
            except Exception as exc:  # rosbags raises its own error classes per format
                raise ValueError(f"{path} could not be read as a ROS bag: {exc}") from None
            return self.r

        def __exit__(self, *exc):
            self.r.close()
            return False

    return _Reader()


def _list_topics(topics: dict[str, str]) -> str:
    if not topics:
        return "none (the bag is empty)"
    return ", ".join(f"{t} ({m})" for t, m in sorted(topics.items()))


def _info_topic(image_topic: str, infos: list[str]) -> str | None:
    """The CameraInfo topic that goes with an image topic: the nearest namespace up
    (``/cam/image_raw/compressed`` -> ``/cam/image_raw/camera_info``, ``/cam/camera_info``),
    else the bag's only one."""
    ns = image_topic
    while ns:
        ns = ns.rsplit("/", 1)[0]
        same = sorted(t for t in infos if t.rsplit("/", 1)[0] == ns)
        if same:
            return same[0]
    return infos[0] if len(infos) == 1 else None


def _read_camera_info(reader, topic: str, path: Path):
    from visnav.datasets import Intrinsics

    conns = [c for c in reader.connections if c.topic == topic]
    for conn, _, data in reader.messages(connections=conns):
        msg = reader.deserialize(data, conn.msgtype)
        k = np.asarray(msg.k if hasattr(msg, "k") else msg.K, dtype=float)  # ROS 2 / ROS 1 names
        if k.size != 9 or k[0] <= 0 or k[4] <= 0 or msg.width == 0 or msg.height == 0:
            raise ValueError(f"camera info on {topic} of bag {path} holds no calibration "
                             f"(K = {k.tolist()}, {msg.width}x{msg.height})")
        return Intrinsics(fx=float(k[0]), fy=float(k[4]), cx=float(k[2]), cy=float(k[5]),
                          width=int(msg.width), height=int(msg.height))
    return None


# ROS image encoding -> (channels, dtype, channel order given to from_bgr)
_ENCODINGS = {
    "rgb8": (3, np.uint8, "rgb"), "bgr8": (3, np.uint8, "bgr"), "rgba8": (4, np.uint8, "rgb"),
    "bgra8": (4, np.uint8, "bgr"), "mono8": (1, np.uint8, "mono"), "8UC1": (1, np.uint8, "mono"),
    "8UC3": (3, np.uint8, "bgr"), "mono16": (1, np.uint16, "mono"), "16UC1": (1, np.uint16, "mono"),
    "rgb16": (3, np.uint16, "rgb"), "bgr16": (3, np.uint16, "bgr"),
}


def _decode_raw_image(msg, what: str, gray: bool) -> np.ndarray:
    """A ``sensor_msgs/Image`` as RGB or gray uint8."""
    enc = msg.encoding
    if enc not in _ENCODINGS:
        raise ValueError(f"{what} has image encoding {enc!r}; readable encodings are {', '.join(_ENCODINGS)}")
    ch, dtype, order = _ENCODINGS[enc]
    h, w, step = int(msg.height), int(msg.width), int(msg.step)
    item = np.dtype(dtype).itemsize
    buf = np.asarray(msg.data, dtype=np.uint8)
    if h == 0 or w == 0 or step < w * ch * item or buf.size < h * step:
        raise ValueError(f"{what} holds {buf.size} bytes, too few for {w}x{h} {enc} with step {step}")
    rows = buf[: h * step].reshape(h, step)[:, : w * ch * item]
    px = np.ascontiguousarray(rows).view(np.dtype(dtype).newbyteorder(">" if msg.is_bigendian else "<"))
    img = px.astype(dtype).reshape(h, w, ch) if ch > 1 else px.astype(dtype).reshape(h, w)
    if order == "mono":
        if not gray:
            raise ValueError(f"{what} is a single-channel ({enc}) image; an RGB image is needed")
        return np.ascontiguousarray(to_uint8(img, what))
    if order == "rgb":
        img = img[:, :, [2, 1, 0] + ([3] if ch == 4 else [])]
    return from_bgr(img, what, gray)


# --------------------------------------------------------------------------- writers


def write_video(path: str | os.PathLike, frames: Iterable[np.ndarray], fps: float = 10.0,
                fourcc: str = "mp4v") -> Path:
    """Write RGB frames as a video file (atomically), e.g. to turn a folder into an MP4.

    Parameters
    ----------
    path : path-like
        Target file; its ending picks the container (``.mp4``, ``.avi``, ...).
    frames : iterable of (H, W, 3) uint8 RGB ndarray
        All of one size; streamed, not held.
    fps : float
        Frames per second (> 0).
    fourcc : str
        Four-character codec code (``"mp4v"`` for MP4, ``"MJPG"`` for AVI).

    Returns
    -------
    Path
    """
    from visnav._checks import check_rgb
    from visnav._io import atomic_path

    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be > 0, got {fps}")
    if len(fourcc) != 4:
        raise ValueError(f"fourcc must be four characters, got {fourcc!r}")
    n = 0
    with atomic_path(path) as tmp:
        writer = None
        try:
            for rgb in frames:
                check_rgb(rgb, f"frame {n}")
                h, w = rgb.shape[:2]
                if writer is None:
                    writer = cv2.VideoWriter(str(tmp), cv2.VideoWriter_fourcc(*fourcc), float(fps), (w, h))
                    if not writer.isOpened():
                        _check_space(Path(path), tmp.parent)
                        raise ValueError(f"OpenCV cannot write {Path(path).suffix or 'this'} video with codec {fourcc!r}")
                    size = (h, w)
                elif (h, w) != size:
                    raise ValueError(f"frame {n} is {h}x{w}, the first was {size[0]}x{size[1]}; a video needs one size")
                writer.write(cv2.cvtColor(np.asarray(rgb, dtype=np.uint8), cv2.COLOR_RGB2BGR))
                n += 1
        finally:
            if writer is not None:
                writer.release()
        if n == 0:
            raise ValueError("frames must hold at least one frame, got none")
        # VideoWriter reports no failed write (a full disk leaves an MP4 without its index):
        # read the file back before it replaces anything.
        found = _readable_frames(tmp)
        if found != n:
            _check_space(Path(path), tmp.parent)
            raise OSError(errno.EIO, f"the video written holds {found} readable frames of the {n} "
                                     "given (the disk may be full or the codec failed)", str(path))
    return Path(path)


def _readable_frames(path: Path) -> int:
    """Frames a video file's header announces, 0 unless its first frame also decodes."""
    cap = cv2.VideoCapture(str(path))
    try:
        if not cap.isOpened() or not cap.read()[0]:
            return 0
        return int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
    finally:
        cap.release()


def _check_space(target: Path, folder: Path, probe_bytes: int = 64 * 1024) -> None:
    """Raise the error a write into ``folder`` meets now (no space left, ...), naming ``target``."""
    import tempfile

    try:
        with tempfile.TemporaryFile(dir=folder) as fh:
            fh.write(b"\0" * probe_bytes)
            fh.flush()
            os.fsync(fh.fileno())
    except OSError as exc:
        if exc.errno is None:
            raise
        raise OSError(exc.errno, exc.strerror, str(target)) from None


def write_bag(path: str | os.PathLike, frames: Iterable[np.ndarray], *, fps: float = 10.0,
              topic: str = "/camera/image_raw", intrinsics: Any = None, compressed: bool = False,
              ros1: bool = False, start_s: float = 1.0e9) -> Path:
    """Write RGB frames as a ROS 2 bag folder (or a ROS 1 ``.bag`` file) with ``rosbags``.

    Parameters
    ----------
    path : path-like
        The bag folder (ROS 2) or file (ROS 1) to create; it must not exist.
    frames : iterable of (H, W, 3) uint8 RGB ndarray
    fps : float
        Frame rate; frame ``i`` is stamped ``start_s + i / fps`` seconds.
    topic : str
        The image topic; a CameraInfo topic ``<namespace>/camera_info`` goes beside it
        when ``intrinsics`` is given.
    intrinsics : object with fx, fy, cx, cy, width, height, optional
        E.g. :class:`visnav.datasets.Intrinsics` or :class:`visnav.geometry.Camera`.
    compressed : bool
        Write ``sensor_msgs/CompressedImage`` (PNG, lossless) on ``<topic>/compressed``
        instead of raw ``rgb8`` images.
    ros1 : bool
        Write a ROS 1 bag instead of a ROS 2 one.
    start_s : float
        Stamp of the first frame, epoch seconds.

    Returns
    -------
    Path
    """
    from rosbags.typesys import Stores, get_typestore

    from visnav._checks import check_rgb

    target = Path(path)
    if target.exists():
        raise ValueError(f"bag {target} exists already; give a new name")
    if not (np.isfinite(fps) and fps > 0):
        raise ValueError(f"fps must be > 0, got {fps}")
    ts = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    kind = "sensor_msgs/msg/CompressedImage" if compressed else "sensor_msgs/msg/Image"
    ser = ts.serialize_ros1 if ros1 else ts.serialize_cdr
    # The writer names a ROS 2 bag's data file after its folder, so the bag is written under
    # its own name inside a hidden staging folder and moved out complete.
    staging = target.with_name(f".{target.name}.partial-{os.getpid()}")
    _remove_partial(staging)
    _remove_dead_stagings(target)
    staging.mkdir(parents=True)
    tmp = staging / target.name

    def header(i: int):
        ns = int(round((start_s + i / fps) * 1e9))
        h = dict(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id="camera")
        return Header(seq=i, **h) if ros1 else Header(**h), ns

    if ros1:
        from rosbags.rosbag1 import Writer

        writer = Writer(tmp)
    else:
        from rosbags.rosbag2 import Writer

        writer = Writer(tmp, version=9)
    n = 0
    try:
        with writer as w:
            conn = w.add_connection(topic + ("/compressed" if compressed else ""), kind, typestore=ts)
            info = None
            if intrinsics is not None:
                info = w.add_connection(topic.rsplit("/", 1)[0] + "/camera_info",
                                        _INFO_TYPE, typestore=ts)
            for rgb in frames:
                check_rgb(rgb, f"frame {n}")
                h, ns = header(n)
                w.write(conn, ns, ser(_image_msg(T[kind], h, rgb, compressed), kind))
                if info is not None:
                    w.write(info, ns, ser(_camera_info_msg(T, h, intrinsics, ros1), _INFO_TYPE))
                n += 1
        if n == 0:
            raise ValueError("frames must hold at least one frame, got none")
        os.replace(tmp, target)
    finally:
        _remove_partial(staging)
    return target


def _remove_dead_stagings(target: Path) -> None:
    """Remove the staging folders of ``target`` that a killed writer left (its pid is gone)."""
    from visnav._io import _pid_alive

    prefix = f".{target.name}.partial-"
    try:
        names = os.listdir(target.parent)
    except OSError:
        return
    for name in names:
        pid = name[len(prefix):]
        if name.startswith(prefix) and pid.isdigit() and not _pid_alive(int(pid)):
            _remove_partial(target.parent / name)


def _remove_partial(tmp: Path) -> None:
    """Remove a half-written bag (a ROS 2 bag is a folder, a ROS 1 bag a file), if any."""
    if tmp.exists():
        import shutil

        shutil.rmtree(tmp) if tmp.is_dir() else tmp.unlink()


def _image_msg(msg_type, header, rgb: np.ndarray, compressed: bool):
    """A ``sensor_msgs`` Image (raw rgb8) or CompressedImage (PNG) message of one frame."""
    if compressed:
        ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        return msg_type(header=header, format="rgb8; png compressed bgr8", data=buf.ravel())
    rows, cols = rgb.shape[:2]
    return msg_type(header=header, height=rows, width=cols, encoding="rgb8", is_bigendian=0,
                    step=cols * 3, data=np.ascontiguousarray(rgb, dtype=np.uint8).ravel())


def _camera_info_msg(T, header, cam, ros1: bool):
    k = np.array([cam.fx, 0.0, cam.cx, 0.0, cam.fy, cam.cy, 0.0, 0.0, 1.0])
    p = np.array([cam.fx, 0.0, cam.cx, 0.0, 0.0, cam.fy, cam.cy, 0.0, 0.0, 0.0, 1.0, 0.0])
    mats = dict(D=np.zeros(5), K=k, R=np.eye(3).ravel(), P=p)
    if not ros1:
        mats = {key.lower(): v for key, v in mats.items()}
    roi = T["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False)
    return T[_INFO_TYPE](header=header, height=int(cam.height), width=int(cam.width),
                         distortion_model="plumb_bob", binning_x=0, binning_y=0, roi=roi, **mats)


# --------------------------------------------------------------------------- trajectories


@dataclass(frozen=True, eq=False)
class TimedPoses:
    """Poses read from a trajectory file.

    Attributes
    ----------
    poses : (T, 3) float64 ndarray
        ``(x, y, theta)``, metres and radians.
    stamps : (T,) float64 ndarray or None
        Seconds (TUM files), or None when the file holds no times (CSV, KITTI).
    fmt : {"csv", "tum", "kitti"}
        The format the file was read as.
    frames : (T,) int64 ndarray or None
        Frame numbers (a CSV ``frame`` column), or None.
    """

    poses: np.ndarray
    stamps: np.ndarray | None
    fmt: str
    frames: np.ndarray | None = None


def kitti_from_poses(poses: Any) -> np.ndarray:
    """Ground poses (T, 3) as KITTI camera-to-world matrices (T, 3, 4).

    Camera axes: z forward (= x), x right (= -y), y down; the camera stays at height 0.
    """
    p = _check_poses(poses)
    c, s = np.cos(p[:, 2]), np.sin(p[:, 2])
    out = np.zeros((len(p), 3, 4))
    out[:, 0, 0], out[:, 0, 2] = c, -s
    out[:, 1, 1] = 1.0
    out[:, 2, 0], out[:, 2, 2] = s, c
    out[:, 0, 3], out[:, 2, 3] = -p[:, 1], p[:, 0]
    return out


def poses_from_kitti(mats: Any) -> np.ndarray:
    """KITTI camera-to-world matrices (T, 3, 4) or (T, 4, 4) as ground poses (T, 3).

    ``x = t_z``, ``y = -t_x`` and theta the heading of the optical axis seen from above,
    ``atan2(-R[0, 2], R[2, 2])``; height, roll and pitch are dropped. The inverse of
    :func:`kitti_from_poses` for planar motion.
    """
    P = np.asarray(mats, dtype=np.float64)
    if P.ndim != 3 or P.shape[1:] not in ((3, 4), (4, 4)) or P.shape[0] == 0:
        raise ValueError(f"KITTI poses must have shape (T, 3, 4) or (T, 4, 4), got {P.shape}")
    if not np.all(np.isfinite(P)):
        raise ValueError("KITTI poses must hold finite numbers, got NaN or inf")
    return np.stack([P[:, 2, 3], -P[:, 0, 3], np.arctan2(-P[:, 0, 2], P[:, 2, 2])], axis=1)


def _check_poses(poses: Any) -> np.ndarray:
    arr = np.asarray(poses, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] < 1:
        raise ValueError(f"poses must be a (T, 3) array of (x, y, theta) with T >= 1, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("poses must hold finite values, got a NaN or inf")
    return arr


def format_trajectory(poses: Any, fmt: str = "csv", stamps: Any = None) -> str:
    """Poses (T, 3) as the text of a trajectory file.

    Parameters
    ----------
    poses : (T, 3) array_like
        ``(x, y, theta)``, metres and radians.
    fmt : {"csv", "tum", "kitti"}
    stamps : (T,) array_like, optional
        Seconds of each pose, written by ``tum`` (default: the frame index).

    Returns
    -------
    str
    """
    p = _check_poses(poses)
    if fmt not in TRAJECTORY_FORMATS:
        raise ValueError(f"fmt must be one of {', '.join(TRAJECTORY_FORMATS)}, got {fmt!r}")
    buf = _stdio.StringIO()
    # Round first so that -1e-17 is written as 0.000000, not -0.000000.
    r = np.round(p, 6) + 0.0
    if fmt == "csv":
        buf.write("frame,x,y,theta\n")
        for i, (x, y, th) in enumerate(r):
            buf.write(f"{i},{x:.6f},{y:.6f},{th:.6f}\n")
    elif fmt == "tum":
        t = np.arange(len(p), dtype=float) if stamps is None else np.asarray(stamps, dtype=float)
        if t.shape != (len(p),) or not np.all(np.isfinite(t)):
            raise ValueError(f"stamps must be {len(p)} finite seconds, got shape {t.shape}")
        for ti, (x, y, _), th in zip(t, r, p[:, 2]):
            buf.write(f"{ti:.9f} {x:.6f} {y:.6f} 0.000000 0.000000 0.000000 "
                      f"{np.sin(th / 2) + 0.0:.9f} {np.cos(th / 2):.9f}\n")
    else:
        for m in kitti_from_poses(p):
            buf.write(" ".join(f"{v + 0.0:.9e}" for v in m.ravel()) + "\n")
    return buf.getvalue()


def write_trajectory(path: str | os.PathLike, poses: Any, fmt: str = "csv", stamps: Any = None) -> Path:
    """Write poses as a trajectory file (atomically); see :func:`format_trajectory`."""
    return write_text(path, format_trajectory(poses, fmt, stamps))


def read_trajectory(path: str | os.PathLike, fmt: str | None = None) -> TimedPoses:
    """Read a TUM, KITTI or CSV trajectory file as ground poses.

    Parameters
    ----------
    path : path-like
    fmt : {"csv", "tum", "kitti"}, optional
        The format; by default told from the content: a header naming ``x``, ``y`` and
        ``theta`` is CSV, 8 numbers a line TUM, 12 numbers KITTI.

    Returns
    -------
    TimedPoses

    Raises
    ------
    FileNotFoundError
        When the file does not exist.
    ValueError
        When it is none of the formats (the message says what its first line holds), or
        a line is malformed (the message gives the line number).
    """
    from visnav._io import check_input

    p = Path(path)
    if not p.exists() and not p.is_symlink():
        raise FileNotFoundError(f"trajectory file {p} does not exist")
    if p.is_dir():
        raise ValueError(f"trajectory file {p} is a folder")
    check_input(p, "trajectory file")
    if fmt is not None and fmt not in TRAJECTORY_FORMATS:
        raise ValueError(f"fmt must be one of {', '.join(TRAJECTORY_FORMATS)}, got {fmt!r}")
    try:
        text = p.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise ValueError(f"trajectory file {p} is not text ({p.stat().st_size} bytes)") from None
    lines = [(i, ln.strip()) for i, ln in enumerate(text.splitlines(), start=1)
             if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise ValueError(f"trajectory file {p} holds no poses")
    first = lines[0][1]
    if fmt is None:
        head = [h.strip().lower() for h in first.split(",")]
        n = len(first.replace(",", " ").split())
        if {"x", "y", "theta"} <= set(head):
            fmt = "csv"
        elif n in (8, 12) and "," not in first:
            fmt = "tum" if n == 8 else "kitti"
        else:
            raise ValueError(f"trajectory file {p} is not TUM (8 numbers a line), KITTI (12) or CSV "
                             f"(header frame,x,y,theta): line {lines[0][0]} holds {first[:60]!r}")
    if fmt == "csv":
        return _read_csv(p, lines)
    rows = _numbers(p, lines, 8 if fmt == "tum" else 12)
    if fmt == "kitti":
        return TimedPoses(poses_from_kitti(rows.reshape(-1, 3, 4)), None, "kitti")
    _no_repeats(p, rows[:, 0], lines[0:], "timestamp")
    norm = np.sqrt(np.sum(rows[:, 4:8] ** 2, axis=1))
    bad = np.flatnonzero(np.abs(norm - 1.0) > _QUATERNION_TOLERANCE)
    if bad.size:
        raise ValueError(f"trajectory file {p} line {lines[bad[0]][0]} holds a quaternion of length "
                         f"{norm[bad[0]]:.4g}, not a rotation (length 1)")
    qx, qy, qz, qw = rows[:, 4], rows[:, 5], rows[:, 6], rows[:, 7]
    yaw = np.arctan2(2 * (qw * qz + qx * qy), 1 - 2 * (qy**2 + qz**2))
    return TimedPoses(np.stack([rows[:, 1], rows[:, 2], yaw], axis=1), rows[:, 0].copy(), "tum")


#: How far from 1 a TUM quaternion's length may be (files round it to 4-9 decimals).
_QUATERNION_TOLERANCE = 1e-2


def _no_repeats(p: Path, values: np.ndarray, lines: list[tuple[int, str]], what: str) -> None:
    """Refuse a trajectory whose ``what`` (frame, timestamp) occurs twice: no pose pairs then."""
    _, first, counts = np.unique(values, return_index=True, return_counts=True)
    if np.any(counts > 1):
        k = int(np.flatnonzero(counts > 1)[0])
        v = values[first[k]]
        again = [ln for (ln, _), x in zip(lines, values) if x == v]
        raise ValueError(f"trajectory file {p} repeats the {what} {v:g} (lines {again[0]} and {again[1]}); "
                         f"each pose needs its own {what}")


def _numbers(p: Path, lines: list[tuple[int, str]], n: int) -> np.ndarray:
    out = np.empty((len(lines), n))
    for k, (i, ln) in enumerate(lines):
        try:
            v = np.array(ln.split(), dtype=float)
        except ValueError:
            raise ValueError(f"trajectory file {p} line {i} does not hold numbers: {ln[:60]!r}") from None
        if v.size != n or not np.all(np.isfinite(v)):
            raise ValueError(f"trajectory file {p} line {i} must hold {n} finite numbers, got {v.size}")
        out[k] = v
    return out


def _read_csv(p: Path, lines: list[tuple[int, str]]) -> TimedPoses:
    head = [h.strip().lower() for h in lines[0][1].split(",")]
    if not {"x", "y", "theta"} <= set(head):
        raise ValueError(f"CSV trajectory file {p} needs a header with x, y and theta, got {lines[0][1][:60]!r}")
    cols = [head.index(c) for c in ("x", "y", "theta")]
    tcol = next((head.index(c) for c in ("t", "time", "timestamp") if c in head), None)
    rows = _numbers(p, [(i, ln.replace(",", " ")) for i, ln in lines[1:]], len(head)) if len(lines) > 1 else None
    if rows is None:
        raise ValueError(f"CSV trajectory file {p} holds a header but no poses")
    frames = None
    if "frame" in head:
        f = rows[:, head.index("frame")]
        if not np.array_equal(f, np.round(f)):
            raise ValueError(f"CSV trajectory file {p} has a frame column that is not whole numbers")
        frames = f.astype(np.int64)
        _no_repeats(p, f, lines[1:], "frame")
    return TimedPoses(rows[:, cols].copy(), None if tcol is None else rows[:, tcol].copy(), "csv", frames)


def associate(est: TimedPoses, truth: TimedPoses, max_dt: float = 0.01) -> tuple[np.ndarray, np.ndarray]:
    """Pair the poses of an estimate with those of the truth taken at the same instant.

    With stamps on both sides, each estimate pose is paired with the truth pose nearest in
    time when they are at most ``max_dt`` seconds apart (each truth pose used once, as
    ``evo`` associates TUM files); else, with frame numbers on both sides, poses of the
    same frame are paired; otherwise pose ``i`` goes with pose ``i`` and the two must be
    equally long.

    Returns
    -------
    est_poses, truth_poses : (N, 3) float64 ndarray
        The paired poses, row by row.
    """
    if (est.stamps is None or truth.stamps is None) and est.frames is not None and truth.frames is not None:
        common, ei, ti = np.intersect1d(est.frames, truth.frames, return_indices=True)
        if len(common) == 0:
            raise ValueError(f"the estimate's frames {est.frames.min()}..{est.frames.max()} and the truth's "
                             f"{truth.frames.min()}..{truth.frames.max()} have none in common")
        return est.poses[ei], truth.poses[ti]
    if est.stamps is None or truth.stamps is None:
        if len(est.poses) != len(truth.poses):
            raise ValueError(f"the estimate has {len(est.poses)} poses and the truth {len(truth.poses)}; "
                             "without timestamps on both they must pair row by row")
        return est.poses, truth.poses
    if not (np.isfinite(max_dt) and max_dt >= 0):
        raise ValueError(f"max_dt must be a finite number of seconds >= 0, got {max_dt}")
    order = np.argsort(truth.stamps, kind="stable")
    ts = truth.stamps[order]
    j = np.clip(np.searchsorted(ts, est.stamps), 1, max(len(ts) - 1, 1))
    left = np.clip(j - 1, 0, len(ts) - 1)
    j = np.clip(j, 0, len(ts) - 1)
    near = np.where(np.abs(ts[left] - est.stamps) <= np.abs(ts[j] - est.stamps), left, j)
    ok = np.abs(ts[near] - est.stamps) <= max_dt
    _, first = np.unique(near[ok], return_index=True)
    ei = np.flatnonzero(ok)[first]
    if len(ei) == 0:
        raise ValueError(f"no estimate stamp lies within {max_dt} s of a truth stamp (estimate "
                         f"{est.stamps[0]:.3f}..{est.stamps[-1]:.3f} s, truth {ts[0]:.3f}..{ts[-1]:.3f} s)")
    return est.poses[ei], truth.poses[order[near[ei]]]
