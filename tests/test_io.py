"""Tests for visnav.io: frame sources (folders, videos, ROS bags) and trajectory files.

A short synthetic drive is rendered once (``visnav synth``), then written as an MP4 with
OpenCV and as ROS 1 / ROS 2 bags with ``rosbags``; every source must give back the
drive's frames, and the trajectory formats must agree with ``evo`` on the same files.
"""

from __future__ import annotations

import copy
import json

import numpy as np
import pytest

from visnav import io
from visnav.cli import main
from visnav.image import list_images, load_rgb

N_FRAMES = 10


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """A folder as ``visnav synth`` writes it, plus drive.mp4 and a ROS 2 bag of it."""
    root = tmp_path_factory.mktemp("drive")
    assert main(["synth", "--out", str(root / "seq"), "--frames", str(N_FRAMES), "--seed", "3"]) == 0
    frames = [load_rgb(f) for f in list_images(root / "seq" / "frames")]
    cam = json.loads((root / "seq" / "camera.json").read_text())
    from visnav.geometry import Camera

    camera = Camera.from_dict(cam)
    io.write_video(root / "drive.mp4", frames, fps=10.0)
    io.write_bag(root / "drive_bag", frames, fps=10.0, intrinsics=camera)
    return {"root": root, "seq": root / "seq", "frames": np.array(frames), "camera": camera,
            "mp4": root / "drive.mp4", "bag": root / "drive_bag"}


# --------------------------------------------------------------------------- sources


def test_folder_source_reads_frames_in_order(drive):
    src = io.open_source(drive["seq"])
    got = list(src)
    assert src.kind == "folder" and len(src) == N_FRAMES == len(got)
    assert [f.index for f in got] == list(range(N_FRAMES)) and got[3].time_s == 3.0
    np.testing.assert_array_equal(got[4].image, drive["frames"][4])
    gray = next(iter(io.open_source(drive["seq"], gray=True))).image
    assert gray.shape == drive["frames"].shape[1:3] and gray.dtype == np.uint8


def test_video_source_matches_the_png_frames_within_codec_noise(drive):
    src = io.open_source(drive["mp4"])
    got = list(src)
    assert src.kind == "video" and len(src) == N_FRAMES == len(got)
    assert "320x240, 10 fps, 10 frames" in src.describe()
    np.testing.assert_allclose([f.time_s for f in got], np.arange(N_FRAMES) / 10.0, atol=1e-6)
    err = np.abs(np.array([f.image for f in got], int) - drive["frames"].astype(int))
    assert err.mean() < 6.0  # mp4v at OpenCV's default quality: a few grey levels
    assert np.corrcoef(got[5].image.ravel(), drive["frames"][5].ravel())[0, 1] > 0.97


def test_video_source_stride_and_time_range(drive):
    src = io.open_source(drive["mp4"], stride=2, start_s=0.25, end_s=0.75)
    got = list(src)
    assert [f.index for f in got] == [3, 5, 7]
    assert len(src) == 3
    np.testing.assert_allclose([f.time_s for f in got], [0.3, 0.5, 0.7], atol=1e-6)
    assert [f.index for f in io.open_source(drive["mp4"], end_s=0.2)] == [0, 1, 2]


def test_ros2_bag_source_is_exact_and_carries_the_camera(drive):
    src = io.open_source(drive["bag"])  # one image topic: no --topic needed
    got = list(src)
    assert src.kind == "bag" and src.topic == "/camera/image_raw" and len(src) == N_FRAMES
    np.testing.assert_array_equal(np.array([f.image for f in got]), drive["frames"])
    np.testing.assert_allclose(np.diff([f.time_s for f in got]), 0.1, atol=1e-6)
    k = src.intrinsics
    cam = drive["camera"]
    assert (k.fx, k.fy, k.cx, k.cy, k.width, k.height) == (cam.fx, cam.fy, cam.cx, cam.cy, cam.width, cam.height)
    assert [f.index for f in io.open_source(drive["bag"], stride=3)] == [0, 3, 6, 9]


def test_ros1_compressed_bag_source(drive, tmp_path):
    path = io.write_bag(tmp_path / "run.bag", drive["frames"][:3], ros1=True, compressed=True,
                        intrinsics=drive["camera"])
    src = io.open_source(path, topic="/camera/image_raw/compressed")
    got = np.array([f.image for f in src])
    np.testing.assert_array_equal(got, drive["frames"][:3])  # PNG inside: lossless
    assert src.intrinsics.fx == drive["camera"].fx and src.msgtype.endswith("CompressedImage")
    gray = [f.image for f in io.open_source(path, gray=True)]
    assert gray[0].shape == (240, 320)


def _raw_bag(path, topics: dict[str, str], n: int = 2):
    """A ROS 2 bag with messages of the given types (Image as mono8, String, Imu)."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    h = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=5, nanosec=0), frame_id="c")
    with Writer(path, version=9) as w:
        for topic, kind in topics.items():
            c = w.add_connection(topic, kind, typestore=ts)
            if kind == "std_msgs/msg/String":
                msg = T[kind](data="hello")
            else:
                msg = T[kind](header=h, height=4, width=6, encoding="mono8", is_bigendian=0, step=8,
                              data=np.arange(32, dtype=np.uint8))
            for i in range(n):
                w.write(c, 5 * 10**9 + i, ts.serialize_cdr(msg, kind))
    return path


def test_mono_bag_reads_gray_with_row_padding(tmp_path):
    path = _raw_bag(tmp_path / "mono", {"/cam/mono": "sensor_msgs/msg/Image"})
    img = next(iter(io.open_source(path, gray=True))).image
    np.testing.assert_array_equal(img, np.arange(32, dtype=np.uint8).reshape(4, 8)[:, :6])
    with pytest.raises(ValueError, match=r"single-channel \(mono8\) image; an RGB image is needed"):
        list(io.open_source(path))


def test_source_error_bag_without_the_topic(drive):
    with pytest.raises(ValueError, match=r"has no topic /front/image; its topics are "
                                         r"/camera/camera_info \(sensor_msgs/msg/CameraInfo\), "
                                         r"/camera/image_raw \(sensor_msgs/msg/Image\)"):
        io.open_source(drive["bag"], topic="/front/image")


def test_source_error_topic_not_an_image(drive, tmp_path):
    with pytest.raises(ValueError, match=r"topic /camera/camera_info of bag .* is sensor_msgs/msg/CameraInfo, "
                                         r"not an image .*; its image topics are /camera/image_raw"):
        io.open_source(drive["bag"], topic="/camera/camera_info")
    path = _raw_bag(tmp_path / "chat", {"/chatter": "std_msgs/msg/String"})
    with pytest.raises(ValueError, match=r"image topics found: none; its topics are /chatter \(std_msgs/msg/String\)"):
        io.open_source(path)


def test_source_error_two_image_topics_need_a_topic(tmp_path):
    path = _raw_bag(tmp_path / "two", {"/a/image": "sensor_msgs/msg/Image", "/b/image": "sensor_msgs/msg/Image"})
    with pytest.raises(ValueError, match="needs --topic to pick an image topic: image topics found: /a/image, /b/image"):
        io.open_source(path)


@pytest.mark.parametrize("content, found", [
    (b"frame,x,y\n1,2,3\n", "text (16 bytes, starting 'frame,x,y')"),
    (b"\x89PNG\r\n\x1a\n" + bytes(40), "a PNG image (48 bytes)"),
    (b"", "nothing (0 bytes)"),
    (bytes(range(256)) * 4, "1024 bytes of unrecognised binary data"),
])
def test_source_error_not_a_video_names_what_it_holds(tmp_path, content, found):
    p = tmp_path / "drive.mp4"
    p.write_bytes(content)
    with pytest.raises(ValueError) as info:
        io.open_source(p)
    assert str(info.value) == f"{p} is not a video OpenCV can decode: it holds {found}"


def test_source_error_fake_bag_and_other_inputs(tmp_path, drive):
    fake = tmp_path / "run.bag"
    fake.write_text("not a bag\n")
    with pytest.raises(ValueError, match=r"is not a ROS 1 bag: it holds text \(10 bytes"):
        io.open_source(fake)
    with pytest.raises(FileNotFoundError, match="does not exist"):
        io.open_source(tmp_path / "missing.mp4")
    with pytest.raises(ValueError, match="is a single image file"):
        io.open_source(list_images(drive["seq"] / "frames")[0])
    with pytest.raises(ValueError, match="not a ROS bag"):
        io.open_source(drive["mp4"], topic="/camera/image_raw")
    with pytest.raises(ValueError, match="stride must be an integer >= 1, got 0"):
        io.open_source(drive["mp4"], stride=0)
    with pytest.raises(ValueError, match=r"end_s \(1.0\) must not be before start_s \(2.0\)"):
        io.open_source(drive["mp4"], start_s=2.0, end_s=1.0)
    with pytest.raises(ValueError, match="no images"):
        io.open_source(tmp_path)


def test_write_video_errors(tmp_path):
    with pytest.raises(ValueError, match="at least one frame"):
        io.write_video(tmp_path / "a.mp4", [])
    assert not (tmp_path / "a.mp4").exists() and not list(tmp_path.iterdir())
    a, b = np.zeros((8, 8, 3), np.uint8), np.zeros((8, 10, 3), np.uint8)
    with pytest.raises(ValueError, match="frame 1 is 8x10, the first was 8x8"):
        io.write_video(tmp_path / "a.mp4", [a, b])
    assert not list(tmp_path.iterdir())


# --------------------------------------------------------------------------- trajectory files


def _drive_poses(n: int = 40, seed: int = 0) -> np.ndarray:
    from visnav.se2 import integrate

    rng = np.random.default_rng(seed)
    inc = np.stack([0.1 + 0.02 * rng.standard_normal(n - 1), 0.01 * rng.standard_normal(n - 1),
                    0.05 * np.sin(np.arange(n - 1) / 5.0) + 0.01 * rng.standard_normal(n - 1)], axis=1)
    return integrate(inc)


@pytest.mark.parametrize("fmt", io.TRAJECTORY_FORMATS)
def test_trajectory_roundtrip(tmp_path, fmt):
    poses = _drive_poses()
    stamps = 1.7e9 + np.arange(len(poses)) / 30.0
    path = io.write_trajectory(tmp_path / f"t.{fmt}", poses, fmt, stamps=stamps)
    back = io.read_trajectory(path)  # format told from the content
    assert back.fmt == fmt
    np.testing.assert_allclose(back.poses, np.round(poses, 6), atol=2e-6)
    if fmt == "tum":
        np.testing.assert_allclose(back.stamps, stamps, atol=1e-6)
    else:
        assert back.stamps is None
    assert io.read_trajectory(path, fmt=fmt).fmt == fmt


def test_kitti_layout_matches_the_dataset_reader(tmp_path):
    from visnav.datasets import kitti_poses_to_se2, read_kitti_poses

    poses = _drive_poses(12)
    path = io.write_trajectory(tmp_path / "poses.txt", poses, "kitti")
    mats = read_kitti_poses(path)
    assert mats.shape == (12, 3, 4)
    np.testing.assert_allclose(mats[:, :, :3] @ mats[:, :, :3].transpose(0, 2, 1), np.broadcast_to(np.eye(3), (12, 3, 3)), atol=1e-8)
    np.testing.assert_allclose(kitti_poses_to_se2(mats), poses, atol=1e-6)
    # A straight drive is along the camera's z axis, a left turn moves x negative.
    m = io.kitti_from_poses([[2.0, 0.5, 0.0]])[0]
    np.testing.assert_allclose(m[:, 3], [-0.5, 0.0, 2.0])


def test_read_trajectory_csv_with_time_column(tmp_path):
    p = tmp_path / "t.csv"
    p.write_text("t,x,y,theta,frame\n0.5,1,2,0.1,0\n0.6,1.5,2,0.2,1\n")
    got = io.read_trajectory(p)
    np.testing.assert_allclose(got.poses, [[1, 2, 0.1], [1.5, 2, 0.2]])
    np.testing.assert_allclose(got.stamps, [0.5, 0.6])


@pytest.mark.parametrize("text, match", [
    ("1 2 3 4 5\n", r"is not TUM \(8 numbers a line\), KITTI \(12\) or CSV .* line 1 holds '1 2 3 4 5'"),
    ("# only a comment\n", "holds no poses"),
    ("0 1 2 3 4 5 6 7\n1 2 3\n", "line 2 must hold 8 finite numbers, got 3"),
    ("frame,x,y,theta\n0,1,a,3\n", "line 2 does not hold numbers"),
    ("frame,x,y,theta\n", "holds a header but no poses"),
])
def test_read_trajectory_errors(tmp_path, text, match):
    p = tmp_path / "t.txt"
    p.write_text(text)
    with pytest.raises(ValueError, match=match):
        io.read_trajectory(p)


def test_associate_by_stamps_and_by_rows():
    poses = _drive_poses(20)
    truth = io.TimedPoses(poses, 100.0 + np.arange(20) * 0.1, "tum")
    # The estimate has every other frame, stamped 3 ms late, and one stamp far off.
    stamps = truth.stamps[::2] + 0.003
    stamps[4] += 0.05
    est = io.TimedPoses(poses[::2] + 0.01, stamps, "tum")
    e, t = io.associate(est, truth)
    assert len(e) == 9
    np.testing.assert_allclose(e - t, 0.01)
    with pytest.raises(ValueError, match="without timestamps on both they must pair row by row"):
        io.associate(io.TimedPoses(poses[:5], None, "csv"), truth)
    with pytest.raises(ValueError, match="no estimate stamp lies within"):
        io.associate(io.TimedPoses(poses, truth.stamps + 5, "tum"), truth)


def test_metrics_module_reads_trajectories(tmp_path):
    from visnav.metrics import trajectory as tm

    poses = _drive_poses(15)
    io.write_trajectory(tmp_path / "truth.txt", poses, "kitti")
    io.write_trajectory(tmp_path / "est.csv", poses + [0.02, 0.0, 0.0], "csv")
    est, truth = tm.read_trajectory(tmp_path / "est.csv"), tm.read_trajectory(tmp_path / "truth.txt")
    assert tm.absolute_trajectory_error(*tm.associate(est, truth)) < 1e-5  # a shift aligns away


# --------------------------------------------------------------------------- agreement with evo


def _evo_pair(tmp_path, fmt: str):
    from visnav.se2 import integrate

    truth = _drive_poses(60, seed=1)
    rng = np.random.default_rng(2)
    inc = np.diff(truth, axis=0)  # noisy re-integration: drift as odometry has it
    rel = np.array([[np.cos(a), np.sin(a)] for a in truth[:-1, 2]])
    body = np.stack([rel[:, 0] * inc[:, 0] + rel[:, 1] * inc[:, 1],
                     -rel[:, 1] * inc[:, 0] + rel[:, 0] * inc[:, 1], inc[:, 2]], axis=1)
    est = integrate(body * (1 + 0.05 * rng.standard_normal(body.shape)) + 0.002 * rng.standard_normal(body.shape))
    stamps = 50.0 + np.arange(60) / 10.0
    pe = io.write_trajectory(tmp_path / f"est.{fmt}", est, fmt, stamps=stamps)
    pt = io.write_trajectory(tmp_path / f"truth.{fmt}", truth, fmt, stamps=stamps)
    return pe, pt


@pytest.mark.parametrize("fmt", ["tum", "kitti"])
def test_ate_and_rpe_equal_evo(tmp_path, fmt):
    """evo's ape (SE(3) Umeyama alignment, no scale) and rpe (delta in frames) on our files."""
    pytest.importorskip("evo")
    from evo.core import metrics, sync
    from evo.core.units import Unit
    from evo.tools import file_interface

    from visnav.metrics import trajectory as tm

    pe, pt = _evo_pair(tmp_path, fmt)
    if fmt == "tum":
        ref, est = file_interface.read_tum_trajectory_file(str(pt)), file_interface.read_tum_trajectory_file(str(pe))
        ref, est = sync.associate_trajectories(ref, est)
    else:
        ref, est = file_interface.read_kitti_poses_file(str(pt)), file_interface.read_kitti_poses_file(str(pe))
    ours_est, ours_truth = tm.associate(tm.read_trajectory(pe), tm.read_trajectory(pt))

    aligned = copy.deepcopy(est)
    aligned.align(ref, correct_scale=False)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, aligned))
    ate = tm.absolute_trajectory_error(ours_est, ours_truth)
    assert ate > 0.01  # a real error, not a trivial zero
    assert ate == pytest.approx(ape.get_statistic(metrics.StatisticsType.rmse), rel=1e-6)

    for delta, all_pairs in ((1, False), (5, True)):
        rpe_t = metrics.RPE(metrics.PoseRelation.translation_part, delta=delta,
                            delta_unit=Unit.frames, all_pairs=all_pairs)
        rpe_t.process_data((ref, est))
        rpe_r = metrics.RPE(metrics.PoseRelation.rotation_angle_deg, delta=delta,
                            delta_unit=Unit.frames, all_pairs=all_pairs)
        rpe_r.process_data((ref, est))
        rpe_m, rpe_deg, _ = tm.relative_pose_error(ours_est, ours_truth, delta=delta)
        assert rpe_m == pytest.approx(rpe_t.get_statistic(metrics.StatisticsType.rmse), rel=1e-6)
        assert rpe_deg == pytest.approx(rpe_r.get_statistic(metrics.StatisticsType.rmse), rel=1e-5)


# --------------------------------------------------------------------------- benchmark


def test_bench_io_streams_the_same_frames_in_flat_memory(tmp_path):
    from visnav.bench import run_cases
    from visnav.benchmarks import io as bio

    path = io.write_video(tmp_path / "v.mp4", bio.moving_texture(20), fps=30.0)
    ours = [f.image for f in io.open_source(path)]
    base = bio.opencv_read_all(path)
    assert len(ours) == len(base) == 20 == bio.stream_count(path) == bio.opencv_count(path)
    np.testing.assert_array_equal(np.array(ours), np.array(base))

    cases = bio.cases(quick=True)
    table = run_cases(cases[1:], repeats=1)
    row = table.iloc[0]
    assert row["frames"] == 500 and row["frames_mb"] == pytest.approx(500 * 48 * 64 * 3 / 1e6, abs=0.01)
    assert row["rss_growth_mb"] < 16.0 and bool(row["meets_target"])


# --------------------------------------------------------------------------- command line

#: How far the poses from the MP4 may stray from those from its PNG frames (mp4v codec
#: noise, 10 frames, 0.9 m; about 2 mm and 0.001 rad measured): metres for x and y, radians.
VIDEO_POSE_TOL = (0.01, 0.01, 0.005)


def _odometry(args, out):
    assert main(["odometry", *map(str, args), "--method", "flow", "--tum", "--out", str(out)]) == 0
    return io.read_trajectory(out)


def test_cli_odometry_same_poses_from_png_mp4_and_bag(drive, tmp_path, capsys):
    cam = drive["camera"]
    png = _odometry([drive["seq"]], tmp_path / "png.txt")
    mp4 = _odometry([drive["mp4"], "--camera", drive["seq"] / "camera.json"], tmp_path / "mp4.txt")
    bag = _odometry([drive["bag"], "--topic", "/camera/image_raw", "--height-m", cam.height_m,
                     "--pitch-deg", cam.pitch_deg], tmp_path / "bag.txt")
    assert len(png.poses) == len(mp4.poses) == len(bag.poses) == N_FRAMES
    truth = io.read_trajectory(drive["seq"] / "poses.csv").poses
    assert np.hypot(*png.poses[-1, :2]) > 0.5  # the drive moved
    dev = np.abs(mp4.poses - png.poses).max(axis=0)
    assert np.all(dev <= VIDEO_POSE_TOL), dev
    # The codec moves the poses far less than the method's own error does.
    assert dev[:2].max() < 0.5 * np.abs(png.poses[:, :2] - truth[:, :2]).max() + 0.005
    np.testing.assert_allclose(bag.poses, png.poses, atol=2e-6)  # raw rgb8 in the bag: lossless
    # Timestamps come from each source: frame index, video time, bag header stamps.
    np.testing.assert_allclose(png.stamps, np.arange(N_FRAMES))
    np.testing.assert_allclose(mp4.stamps, np.arange(N_FRAMES) / 10.0, atol=1e-6)
    np.testing.assert_allclose(bag.stamps, 1e9 + np.arange(N_FRAMES) / 10.0, atol=1e-6)


def test_cli_odometry_kitti_and_stride(drive, tmp_path):
    out = tmp_path / "poses.txt"
    assert main(["odometry", str(drive["mp4"]), "--camera", str(drive["seq"] / "camera.json"),
                 "--method", "flow", "--kitti", "--stride", "2", "--out", str(out)]) == 0
    rows = np.array([r.split() for r in out.read_text().splitlines()], float)
    assert rows.shape == (N_FRAMES // 2, 12)
    np.testing.assert_allclose(rows[0], [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0])
    assert io.read_trajectory(out).fmt == "kitti"


@pytest.mark.parametrize("case, message", [
    ("text", "not a video OpenCV can decode: it holds text (10 bytes, starting 'not frames')"),
    ("topic", "has no topic /front/image; its topics are /camera/camera_info (sensor_msgs/msg/CameraInfo), "
              "/camera/image_raw (sensor_msgs/msg/Image)"),
    ("not-image", "topic /camera/camera_info of bag"),
    ("no-mounting", "the intrinsics come from /camera/camera_info; give the mounting with --height-m and --pitch-deg"),
    ("video-camera", "give the camera with --camera JSON: a video carries no calibration"),
])
def test_cli_odometry_bad_source_one_line(drive, tmp_path, capsys, case, message):
    bad = tmp_path / "drive.mp4"
    bad.write_text("not frames")
    args = {"text": [bad, "--camera", drive["seq"] / "camera.json"],
            "topic": [drive["bag"], "--topic", "/front/image"],
            "not-image": [drive["bag"], "--topic", "/camera/camera_info"],
            "no-mounting": [drive["bag"]],
            "video-camera": [drive["mp4"]]}[case]
    assert main(["odometry", *map(str, args), "--method", "flow"]) == 1
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("visnav odometry: ") and message in lines[0], lines
    assert captured.out == ""


def test_progress_plain_lines_when_not_a_terminal():
    import io as stdio

    from visnav.cli._sources import progress

    buf = stdio.StringIO()
    assert list(progress(range(100), 100, "visnav odometry", stream=buf)) == list(range(100))
    lines = buf.getvalue().splitlines()
    assert len(lines) == 10 and lines[0] == "visnav odometry: 10/100 frames" and lines[-1].endswith("100/100 frames")
    buf = stdio.StringIO()
    assert list(progress(range(10), 10, "x", stream=buf)) == list(range(10)) and buf.getvalue() == ""


def test_cli_detect_video_writes_masks_per_frame(drive, tmp_path, capsys):
    from visnav.image import load_mask

    out = tmp_path / "masks"
    assert main(["detect", str(drive["mp4"]), "--out", str(out), "--stride", "4", "--cost"]) == 0
    names = sorted(f.name for f in out.iterdir())
    assert names == [f"drive_{i:06d}_{k}.png" for i in (0, 4, 8) for k in ("cost", "mask")]
    truth = load_mask(drive["seq"] / "masks" / "000004_path.png")
    got = load_mask(out / "drive_000004_mask.png")
    assert got.shape == truth.shape and (got & truth).sum() / max((got | truth).sum(), 1) > 0.5
    assert "drive.mp4 frame 8:" in capsys.readouterr().out


def test_cli_detect_overlay_video_from_a_bag(drive, tmp_path, capsys):
    out = tmp_path / "overlay.mp4"
    assert main(["detect", str(drive["bag"]), "--overlay", str(out), "--end", "0.45"]) == 0
    src = io.open_source(out)
    frames = [f.image for f in src]
    assert len(frames) == 5 and frames[0].shape == (240, 320, 3)
    # Tinted: the lower middle (path) leans blue, the top corners (verge or sky) red.
    f = frames[2].astype(int)
    assert f[200:, 140:180, 2].mean() > f[200:, 140:180, 0].mean()
    assert "5 frames" in capsys.readouterr().out


@pytest.mark.parametrize("args, message", [
    (["--overlay", "o.mp4"], "--overlay takes one input (a video, bag or image), got 2"),
    ([], "give --out DIR for the masks"),
])
def test_cli_detect_errors(drive, tmp_path, capsys, args, message):
    one_png = list_images(drive["seq"] / "frames")[0]
    assert main(["detect", str(drive["mp4"]), str(one_png), *args]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]


# --------------------------------------------------------------------------- README example


def _readme_blocks():
    """The fenced blocks of the README's section on one's own robot data, in order."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[1] / "README.md").read_text(encoding="utf-8")
    section = text.split("## Your own robot's data", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```(\w+)\n(.*?)```", section, flags=re.S)


def test_readme_robot_data_example_runs(tmp_path, monkeypatch, capsys):
    import os
    import shlex
    import subprocess
    import sys
    from pathlib import Path

    blocks = _readme_blocks()
    assert [lang for lang, _ in blocks] == ["bash", "python", "bash"]
    monkeypatch.chdir(tmp_path)
    evo_out = ""
    for lang, code in blocks:
        if lang == "python":
            exec(compile(code, "README.md", "exec"), {})
            continue
        for line in filter(None, (ln.strip() for ln in code.splitlines())):
            argv = shlex.split(line)
            if argv[0] == "visnav":
                assert main(argv[1:]) == 0, line
            else:
                assert argv[0] == "evo_ape", line
                exe = Path(sys.executable).parent / "evo_ape"
                if not exe.exists():
                    pytest.skip("evo's command line is not installed")
                env = dict(os.environ, HOME=str(tmp_path), MPLBACKEND="Agg")
                run = subprocess.run([str(exe), *argv[1:]], capture_output=True, text=True, env=env, timeout=120)
                assert run.returncode == 0, run.stderr
                evo_out = run.stdout
    assert len(list(io.open_source("drive_path.mp4"))) == 12
    ours = io.read_trajectory("video.tum")
    assert len(ours.poses) == 12 and ours.stamps[-1] == pytest.approx(1.1)
    # evo's printed rmse is our ATE on the same two files.
    import re

    from visnav.metrics import trajectory as tm

    rmse = float(re.search(r"rmse\s+([0-9.eE+-]+)", evo_out).group(1))
    est, truth = tm.associate(tm.read_trajectory("bag.kitti"), tm.read_trajectory("truth.kitti"))
    assert tm.absolute_trajectory_error(est, truth) == pytest.approx(rmse, rel=1e-4)


def test_cli_odometry_truth_pairs_by_frame_and_by_stamp(drive, tmp_path, capsys):
    from visnav.metrics import trajectory as tm

    truth_csv = drive["seq"] / "poses.csv"
    out = tmp_path / "p.tum"
    assert main(["odometry", str(drive["mp4"]), "--camera", str(drive["seq"] / "camera.json"), "--method", "flow",
                 "--stride", "3", "--tum", "--out", str(out), "--truth", str(truth_csv)]) == 0
    line = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("against")][0]
    assert "(4 poses paired" in line  # frames 0, 3, 6, 9 of the CSV's frame column
    est, truth = io.read_trajectory(out), io.read_trajectory(truth_csv)
    ate = tm.absolute_trajectory_error(est.poses, truth.poses[[0, 3, 6, 9]])
    assert f"ATE {ate:.3f} m" in line
    # A TUM truth stamped like the video pairs by time instead.
    io.write_trajectory(tmp_path / "truth.tum", truth.poses, "tum", stamps=np.arange(N_FRAMES) / 10.0)
    assert main(["odometry", str(drive["mp4"]), "--camera", str(drive["seq"] / "camera.json"), "--method", "flow",
                 "--start", "0.5", "--truth", str(tmp_path / "truth.tum")]) == 0
    assert "(5 poses paired" in capsys.readouterr().err
    bad = tmp_path / "bad.txt"
    bad.write_text("1 2 3\n")
    assert main(["odometry", str(drive["seq"]), "--method", "flow", "--truth", str(bad)]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "is not TUM (8 numbers a line), KITTI (12) or CSV" in err[0]
