"""Hostile input on the command line: each case ends in one line, a documented status, and
nothing the user had is lost.

The inputs are tiny: a six-frame ``visnav synth`` drive, a few 48 x 64 videos and images
made in ``tmp_path``, so the whole module runs in seconds.
"""

from __future__ import annotations

import errno
import os
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from visnav import cli

VISNAV = [sys.executable, "-m", "visnav.cli"]


def run(capsys, *argv) -> tuple[int, str, str]:
    status = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


def one_line(err: str) -> str:
    """The single stderr line (asserting there is exactly one and no traceback)."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err and len(lines) == 1, err
    return lines[0]


def visnav(*argv, env=None) -> subprocess.CompletedProcess:
    env = dict(os.environ if env is None else env, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    return subprocess.run([*VISNAV, *map(str, argv)], capture_output=True, text=True, timeout=300, env=env)


def path_frame(h: int = 48, w: int = 64, shift: int = 0) -> np.ndarray:
    """An RGB frame: a brown path on green grass, with a little texture."""
    yy, xx = np.mgrid[0:h, 0:w]
    path = np.abs(xx - w / 2 - shift) <= 6 + 14 * yy / h
    rgb = np.where(path[..., None], [150, 120, 90], [60, 140, 50]).astype(np.int16)
    rgb += ((xx * 7 + yy * 13 + shift * 5) % 17 - 8)[..., None].astype(np.int16)
    return np.clip(rgb, 0, 255).astype(np.uint8)


def write_avi(path: Path, n: int = 12, h: int = 48, w: int = 64) -> Path:
    vw = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 10.0, (w, h))
    assert vw.isOpened()
    for i in range(n):
        vw.write(path_frame(h, w, i)[:, :, ::-1])
    vw.release()
    return path


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    """A six-frame ``visnav synth`` drive (frames/, masks/, camera.json, poses.csv)."""
    root = tmp_path_factory.mktemp("drive") / "seq"
    assert cli.main(["synth", "--out", str(root), "--frames", "6"]) == 0
    return root


@pytest.fixture
def copy_drive(drive, tmp_path):
    """A private copy of the drive that a test may try to damage."""
    import shutil

    dst = tmp_path / "seq"
    shutil.copytree(drive, dst)
    return dst


def snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


# ----------------------------------------------------------------- 1: an overlay on a full disk


def test_overlay_that_the_codec_silently_drops_is_refused_and_the_old_one_kept(tmp_path, capsys, monkeypatch):
    video = write_avi(tmp_path / "v.avi", n=4)
    overlay = tmp_path / "o.avi"
    assert run(capsys, "detect", video, "--overlay", overlay, "--method", "thesis")[0] == 0
    good = overlay.read_bytes()

    real = cv2.VideoWriter

    class Dropping:  # what a full disk does: write() succeeds, nothing lands
        def __init__(self, *args):
            self.writer = real(*args)

        def isOpened(self):
            return self.writer.isOpened()

        def write(self, image):
            return None

        def release(self):
            self.writer.release()

    monkeypatch.setattr(cv2, "VideoWriter", Dropping)
    status, _, err = run(capsys, "detect", video, "--overlay", overlay, "--method", "thesis")
    assert status == cli.EXIT_SYSTEM
    assert "video" in one_line(err) and str(overlay) in err
    assert overlay.read_bytes() == good
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []


def test_overlay_on_a_disk_that_fills_up_keeps_the_old_one(tmp_path):
    from test_faults import _mount_tmpfs

    where = tmp_path / "mnt"
    _mount_tmpfs(where, "size=256k,mode=0777")
    try:
        video = write_avi(tmp_path / "v.avi", n=3)
        overlay = where / "o.avi"
        assert visnav("detect", video, "--overlay", overlay, "--method", "thesis").returncode == 0
        good = overlay.read_bytes()
        with open(where / "filler", "wb", buffering=0) as fh:  # leave about one frame free
            try:
                while True:
                    fh.write(b"\0" * 1024)
            except OSError:
                pass
        os.truncate(where / "filler", max(0, (where / "filler").stat().st_size - 6 * 1024))
        long = write_avi(tmp_path / "long.avi", n=40, h=96, w=128)
        proc = visnav("detect", long, "--overlay", overlay, "--method", "thesis")
        assert proc.returncode == cli.EXIT_SYSTEM, proc.stderr
        assert "no space left on device" in one_line(proc.stderr)
        assert overlay.read_bytes() == good
        assert not [p.name for p in where.iterdir() if p.name.startswith(".o.avi")]
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True, timeout=30)


# ----------------------------------------------------------------- 3: outputs onto inputs


@pytest.mark.parametrize("option, target", [
    ("--out", "camera.json"), ("--out", "poses.csv"), ("--plot", "frames/000000.png"),
    ("--map-cells", "masks/000000_path.png"), ("--map", "frames/000001.png")])
def test_odometry_refuses_to_overwrite_its_inputs(copy_drive, capsys, option, target):
    before = snapshot(copy_drive)
    argv = ["odometry", copy_drive, "--method", "block", "--truth", copy_drive / "poses.csv",
            option, copy_drive / target]
    if option != "--out":
        argv += ["--out", copy_drive.parent / "est.csv"]
    status, _, err = run(capsys, *argv)
    assert status == cli.EXIT_INPUT
    assert "would overwrite the input" in one_line(err) and option in err
    assert snapshot(copy_drive) == before
    assert not (copy_drive.parent / "est.csv").exists()


def test_odometry_refuses_an_input_reached_by_another_name(copy_drive, capsys):
    os.link(copy_drive / "camera.json", copy_drive.parent / "hard.json")
    status, _, err = run(capsys, "odometry", copy_drive, "--method", "block",
                         "--out", copy_drive / "frames" / ".." / "camera.json")
    assert status == cli.EXIT_INPUT and "would overwrite the input" in one_line(err)
    status, _, err = run(capsys, "odometry", copy_drive, "--method", "block",
                         "--out", copy_drive.parent / "hard.json")
    assert status == cli.EXIT_INPUT and "would overwrite the input" in one_line(err)


def test_plan_refuses_to_draw_onto_its_map(tmp_path, capsys):
    m = tmp_path / "map.png"
    cv2.imwrite(str(m), np.full((20, 30), 255, np.uint8))
    before = m.read_bytes()
    status, _, err = run(capsys, "plan", m, "--start", "19,15", "--goal", "0,15", "--out", m)
    assert status == cli.EXIT_INPUT and "would overwrite the input" in one_line(err)
    assert m.read_bytes() == before


def test_detect_refuses_an_overlay_onto_its_video(tmp_path, capsys):
    video = write_avi(tmp_path / "v.avi", n=3)
    before = video.read_bytes()
    status, _, err = run(capsys, "detect", video, "--overlay", video)
    assert status == cli.EXIT_INPUT and "would overwrite the input" in one_line(err)
    assert video.read_bytes() == before


# ----------------------------------------------------------------- 4: standard output closed


@pytest.mark.parametrize("argv", [["reproduce", "--list"], ["plan", "MAP", "--start", "9,5", "--goal", "0,5"]])
def test_closed_stdout_is_one_line_and_status_141(tmp_path, capsys, monkeypatch, argv):
    m = tmp_path / "map.png"
    cv2.imwrite(str(m), np.full((10, 10), 255, np.uint8))
    monkeypatch.setattr(sys, "stdout", None)
    status = cli.main([str(m) if a == "MAP" else a for a in argv])
    err = capsys.readouterr().err
    assert status == cli.EXIT_BROKEN_PIPE
    assert "standard output is closed" in one_line(err)


def test_closed_stdout_in_a_real_shell_writes_nothing(tmp_path):
    m = tmp_path / "map.png"
    cv2.imwrite(str(m), np.full((10, 10), 255, np.uint8))
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    cmd = " ".join([sys.executable, "-m", "visnav.cli", "plan", str(m), "--start", "9,5", "--goal", "0,5",
                    "--out", str(tmp_path / "drawn.png"), ">&-"])
    proc = subprocess.run(["sh", "-c", cmd], capture_output=True, text=True, timeout=120, env=env)
    assert proc.returncode == cli.EXIT_BROKEN_PIPE
    assert "standard output is closed" in one_line(proc.stderr)
    assert not (tmp_path / "drawn.png").exists()


# ----------------------------------------------------------------- 5: symbolic link loops


@pytest.mark.parametrize("argv", [["detect", "LOOP", "--out", "OUT"],
                                  ["plan", "LOOP", "--start", "0,0", "--goal", "1,1"],
                                  ["match", "LOOP", "LOOP"],
                                  ["odometry", "LOOP"]])
def test_a_symlink_loop_is_named_as_one(tmp_path, capsys, argv):
    loop = tmp_path / "loop.png"
    loop.symlink_to(loop)
    argv = [str(loop) if a == "LOOP" else str(tmp_path / "out") if a == "OUT" else a for a in argv]
    status, _, err = run(capsys, *argv)
    assert status == cli.EXIT_INPUT
    assert "symbolic link loop" in one_line(err) and str(loop) in err


# ----------------------------------------------------------------- 6: a deeply nested grid


def test_a_deeply_nested_grid_is_one_line(tmp_path, capsys):
    from visnav import sweep

    grid = tmp_path / "deep.yaml"
    grid.write_text("parameters:\n  x: " + "[" * 2000 + "]" * 2000 + "\n")  # past the recursion limit
    with pytest.raises(ValueError, match="nested"):
        sweep.load_grid(grid)
    status, _, err = run(capsys, "sweep", "visnav.sweep:demo_point", grid, "--out", tmp_path / "o")
    assert status == cli.EXIT_INPUT and "nested" in one_line(err)


# ----------------------------------------------------------------- 7: a truncated video


@pytest.fixture
def truncated(tmp_path):
    """A 12-frame MJPG AVI cut after about five frames (its header still says 12)."""
    full = write_avi(tmp_path / "full.avi", n=12)
    data = full.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: int(len(data) * 0.45)])
    cap = cv2.VideoCapture(str(cut))
    assert cap.isOpened() and int(cap.get(cv2.CAP_PROP_FRAME_COUNT)) == 12
    cap.release()
    return cut


def test_a_truncated_video_is_an_error_not_a_shorter_drive(truncated, tmp_path, capsys):
    from visnav.io import open_source

    with pytest.raises(ValueError, match="truncated"):
        list(open_source(truncated))
    cam = tmp_path / "camera.json"
    cam.write_text('{"fx": 60, "fy": 60, "cx": 32, "cy": 24, "height_m": 0.5, "pitch_deg": 20}')
    out = tmp_path / "p.csv"
    status, _, err = run(capsys, "odometry", truncated, "--camera", cam, "--method", "block", "--out", out)
    assert status == cli.EXIT_INPUT and "truncated" in one_line(err)
    assert not out.exists()


def test_detect_says_a_video_is_truncated(truncated, tmp_path, capsys):
    status, _, err = run(capsys, "detect", truncated, "--overlay", tmp_path / "o.avi", "--method", "thesis")
    assert status == cli.EXIT_INPUT and "truncated" in one_line(err)
    assert not (tmp_path / "o.avi").exists()
    status, _, err = run(capsys, "detect", truncated, "--out", tmp_path / "d", "--method", "thesis")
    assert status == cli.EXIT_INPUT and "truncated" in err and "Traceback" not in err


# ----------------------------------------------------------------- 8: a run that fails late


def test_a_late_failure_keeps_every_earlier_output(copy_drive, tmp_path, capsys):
    out, cells, plot = tmp_path / "p.csv", tmp_path / "cells.png", tmp_path / "plot.png"
    for p in (out, cells, plot):
        p.write_bytes(b"an earlier run's " + p.name.encode())
    before = {p: p.read_bytes() for p in (out, cells, plot)}
    truth = tmp_path / "truth.csv"
    truth.write_text("frame,x,y,theta\n100,0,0,0\n101,1,0,0\n")
    status, _, err = run(capsys, "odometry", copy_drive, "--method", "block", "--out", out,
                         "--map-cells", cells, "--plot", plot, "--truth", truth)
    assert status == cli.EXIT_INPUT and "none in common" in err.splitlines()[-1]
    assert {p: p.read_bytes() for p in (out, cells, plot)} == before
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".")) == []


def test_a_map_that_cannot_be_written_keeps_the_poses(copy_drive, tmp_path, capsys, monkeypatch):
    out, cells = tmp_path / "p.csv", tmp_path / "cells.png"
    out.write_text("an earlier run's poses\n")
    from visnav.mapping import ViewMap

    def full(self, path):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))

    monkeypatch.setattr(ViewMap, "to_png", full)
    status, _, err = run(capsys, "odometry", copy_drive, "--method", "block", "--out", out, "--map-cells", cells)
    assert status == cli.EXIT_SYSTEM and "no space left" in err.splitlines()[-1]
    assert out.read_text() == "an earlier run's poses\n" and not cells.exists()


# ----------------------------------------------------------------- 9: a frame's mask onto an image's


def test_a_video_frame_cannot_overwrite_an_images_mask(tmp_path, capsys):
    video = write_avi(tmp_path / "x.avi", n=8)
    img = tmp_path / "x_000005.png"
    cv2.imwrite(str(img), path_frame()[:, :, ::-1])
    status, _, err = run(capsys, "detect", img, video, "--out", tmp_path / "d", "--method", "thesis")
    assert status == cli.EXIT_INPUT
    assert "x_000005_mask.png" in one_line(err) and "x.avi" in err
    assert not (tmp_path / "d").exists()


# ----------------------------------------------------------------- 10: an impossible camera size


@pytest.mark.parametrize("width, height", [(20000, 20000), (10**12, 10**12), (40000, 240), (0, 240),
                                           (320.5, 240)])
def test_a_camera_size_unlike_the_frames_is_refused_at_once(copy_drive, capsys, width, height):
    import json

    cam = json.loads((copy_drive / "camera.json").read_text())
    cam.update(width=width, height=height)
    (copy_drive / "camera.json").write_text(json.dumps(cam))
    status, _, err = run(capsys, "odometry", copy_drive, "--method", "block", "--out", copy_drive / "p.csv")
    assert status == cli.EXIT_INPUT
    line = one_line(err)
    assert "camera" in line and ("frame 0 is 240x320" in line or "whole number" in line), line
    assert not (copy_drive / "p.csv").exists()


# ----------------------------------------------------------------- 11: sweeps on Dask


def test_sweep_workers_are_capped_at_the_points_and_bounded(tmp_path, monkeypatch):
    pytest.importorskip("distributed")
    import distributed

    from visnav import sweep
    from visnav._checks import SizeLimitError

    with pytest.raises(SizeLimitError, match="per core"):
        sweep.run_sweep("visnav.sweep:demo_point", {"parameters": {"x": [1, 2]}}, tmp_path / "a", workers=1000)
    started = []

    class Refused(Exception):
        pass

    def cluster(**kw):
        started.append(kw["n_workers"])
        raise Refused

    monkeypatch.setattr(distributed, "LocalCluster", cluster)
    with pytest.raises(Refused):
        sweep.run_sweep("visnav.sweep:demo_point", {"parameters": {"x": [1, 2]}}, tmp_path / "b", workers=3)
    assert started == [2]


def test_sweep_grid_sizes_are_bounded(tmp_path, capsys):
    from visnav import sweep
    from visnav._checks import SizeLimitError

    big = tmp_path / "big.yaml"
    big.write_text("parameters:\n  x: [" + ", ".join(map(str, range(300))) + "]\n"
                   "  y: [" + ", ".join(map(str, range(300))) + "]\n")
    status, _, err = run(capsys, "sweep", "visnav.sweep:demo_point", big, "--out", tmp_path / "o")
    assert status == cli.EXIT_TOO_LARGE and "90,000 points" in one_line(err)
    # An alias bomb: nine levels of ten references each name 10**9 values in a few lines.
    lines = ["a0: &a0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]"]
    lines += [f"a{k}: &a{k} [" + ", ".join([f"*a{k - 1}"] * 10) + "]" for k in range(1, 9)]
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text("fixed:\n" + "".join(f"  {ln}\n" for ln in lines) + "parameters:\n  x: [*a8]\n")
    with pytest.raises(SizeLimitError, match="values"):
        sweep.load_grid(bomb)
    with pytest.raises(ValueError, match="characters"):
        sweep.load_grid({"parameters": {"x": ["a" * 20000]}})


def test_sweep_does_not_trust_a_forged_status(tmp_path):
    from visnav import sweep

    tgt = sweep.resolve_target("visnav.sweep:demo_point")
    p = {"x": 1}
    folder = tmp_path / sweep.point_id(p)
    folder.mkdir()
    good = {"status": "ok", "target_key": tgt.key, "fast": False, "id": sweep.point_id(p), "parameters": p,
            "figures": {"sum": 1}, "report": "result.json"}
    (folder / "result.json").write_text("{}")
    assert sweep._is_done(good, tgt, False, p, folder)
    assert not sweep._is_done({**good, "parameters": {"x": 2}}, tgt, False, p, folder)
    assert not sweep._is_done({**good, "figures": "abc"}, tgt, False, p, folder)
    (folder / "result.json").unlink()
    assert not sweep._is_done(good, tgt, False, p, folder)


def test_sigterm_on_a_long_sweep_is_one_line_and_prompt(tmp_path):
    pytest.importorskip("distributed")
    import json
    import signal
    import time

    mod = tmp_path / "quickpoint.py"
    mod.write_text("import time\n\ndef nap(i: int = 0):\n    time.sleep(0.02)\n    return {'i': i}\n")
    grid = tmp_path / "grid.yaml"
    grid.write_text("parameters:\n  i: [" + ", ".join(map(str, range(600))) + "]\n")
    out = tmp_path / "sweep"
    env = dict(os.environ, PYTHONPATH=f"{tmp_path}{os.pathsep}{Path(__file__).resolve().parents[1]}")
    proc = subprocess.Popen([*VISNAV, "sweep", "quickpoint:nap", str(grid), "--out", str(out), "--workers", "2",
                             "--no-progress"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env=env, start_new_session=True)
    try:
        t0 = time.monotonic()
        while sum(1 for _ in out.glob("points/*/status.json")) < 10:
            assert proc.poll() is None and time.monotonic() - t0 < 180, "the sweep did not start"
            time.sleep(0.2)
        proc.send_signal(signal.SIGTERM)
        t1 = time.monotonic()
        _, err = proc.communicate(timeout=120)
        took = time.monotonic() - t1
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate()
    assert proc.returncode == 143
    assert one_line(err) == "visnav sweep: terminated"  # no scheduler logs, no CommClosedError
    assert took < 30, took  # generous: a loaded 2-core machine; it was far longer with every point queued
    assert json.loads(next(out.glob("points/*/status.json")).read_text())["status"] in ("ok", "running", "interrupted")


# ----------------------------------------------------------------- 12: multi-line messages


def test_a_malformed_ros2_metadata_is_one_line(tmp_path, capsys):
    pytest.importorskip("rosbags")
    bag = tmp_path / "bag"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information:\n  version: [\n  - : :\n")
    status, _, err = run(capsys, "detect", bag, "--out", tmp_path / "d")
    assert status == cli.EXIT_INPUT and str(bag) in err.splitlines()[-1]
    assert all("Traceback" not in ln for ln in err.splitlines()) and len(err.strip().splitlines()) == 2


def test_grid_given_as_the_target_is_one_line(tmp_path, capsys):
    grid = tmp_path / "g.yaml"
    grid.write_text("parameters:\n  x: [1, 2]\n# a comment\n")
    status, _, err = run(capsys, "sweep", grid, grid, "--out", tmp_path / "o")
    assert status == cli.EXIT_INPUT and "is a YAML file" in one_line(err)


def test_every_error_message_is_printed_on_one_line(capsys):
    from visnav.cli import _say

    _say("detect", "first line\n  second line\n\nthird")
    assert capsys.readouterr().err == "visnav detect: first line second line third\n"


# ----------------------------------------------------------------- 13: file-system cases named


def test_a_folder_where_a_file_is_wanted_and_a_path_through_a_file(tmp_path, capsys):
    m = tmp_path / "map.png"
    cv2.imwrite(str(m), np.full((10, 10), 255, np.uint8))
    status, _, err = run(capsys, "plan", tmp_path, "--start", "0,0", "--goal", "1,1")
    assert status == cli.EXIT_INPUT and "is a folder; give a file" in one_line(err)
    status, _, err = run(capsys, "plan", m / "x.png", "--start", "0,0", "--goal", "1,1")
    assert status == cli.EXIT_INPUT and "goes through a file" in one_line(err)
    status, _, err = run(capsys, "match", m, tmp_path)
    assert status == cli.EXIT_INPUT and "IMAGE2" in one_line(err) and "folder" in err


# ----------------------------------------------------------------- 14: no frames, an unused camera


def test_detect_on_a_selection_without_frames_says_so(tmp_path, capsys):
    video = write_avi(tmp_path / "v.avi", n=4)
    status, _, err = run(capsys, "detect", video, "--out", tmp_path / "d", "--start", "100")
    assert status == cli.EXIT_INPUT and "yields no frames" in err and "--start 100" in err
    status, _, err = run(capsys, "detect", video, "--overlay", tmp_path / "o.avi", "--start", "100")
    assert status == cli.EXIT_INPUT and "yields no frames" in one_line(err)
    assert not (tmp_path / "o.avi").exists()


def test_detect_reads_a_bag_whose_camera_info_is_invalid(tmp_path, capsys):
    pytest.importorskip("rosbags")
    from types import SimpleNamespace

    from visnav.io import write_bag

    bad = SimpleNamespace(fx=0.0, fy=0.0, cx=0.0, cy=0.0, width=64, height=48)
    bag = write_bag(tmp_path / "bag", [path_frame(), path_frame(shift=2)], intrinsics=bad)
    status, _, err = run(capsys, "detect", bag, "--out", tmp_path / "d", "--method", "thesis")
    assert status == 0, err
    assert len(list((tmp_path / "d").glob("bag_*_mask.png"))) == 2
    status, _, err = run(capsys, "odometry", bag, "--height-m", "0.5", "--pitch-deg", "20", "--method", "block")
    assert status == cli.EXIT_INPUT and "holds no calibration" in one_line(err)


# ----------------------------------------------------------------- 15: FIFOs, devices, SIGHUP, --help


def test_a_fifo_or_a_device_as_input_is_refused_at_once(tmp_path, capsys, copy_drive):
    fifo = tmp_path / "fifo.png"
    os.mkfifo(fifo)
    status, _, err = run(capsys, "plan", fifo, "--start", "0,0", "--goal", "1,1")
    assert status == cli.EXIT_INPUT and "is a FIFO" in one_line(err)
    status, _, err = run(capsys, "odometry", copy_drive, "--camera", "/dev/zero", "--method", "block")
    assert status == cli.EXIT_INPUT and "character device" in one_line(err)
    status, _, err = run(capsys, "odometry", copy_drive, "--truth", fifo, "--method", "block")
    assert status == cli.EXIT_INPUT and "is a FIFO" in one_line(err)


def test_help_lists_every_status_and_fails_on_a_full_device(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    out = capsys.readouterr().out
    for status in ("129", "130", "141", "143", " 1 ", " 2 ", " 3 ", " 4 ", " 5 "):
        assert f"\n  {status.strip()} " in out, status
    if not os.path.exists("/dev/full"):
        pytest.skip("no /dev/full here")
    with open("/dev/full", "w") as full:
        env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
        proc = subprocess.run([*VISNAV, "--help"], stdout=full, stderr=subprocess.PIPE, text=True,
                              timeout=120, env=env)
    assert proc.returncode == cli.EXIT_SYSTEM and "no space left" in one_line(proc.stderr)


def test_sighup_ends_with_129(tmp_path):
    import signal
    import time

    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    # A command that says it is ready, then waits.
    code = ("import sys, time, types; from visnav import cli; "
            "cli.COMMANDS.append('x'); m = types.ModuleType('visnav.cli.x'); "
            "m.add_parser = lambda s: s.add_parser('x'); "
            "m.run = lambda a: (print('ready', flush=True), time.sleep(60)); "
            "sys.modules['visnav.cli.x'] = m; sys.exit(cli.main(['x']))")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=env)
    assert proc.stdout.readline().strip() == "ready"
    proc.send_signal(signal.SIGHUP)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == cli.EXIT_HANGUP and "hung up" in one_line(err)


# ----------------------------------------------------------------- 16: two outputs, links, empty names


def test_two_outputs_naming_one_file_are_refused(copy_drive, tmp_path, capsys):
    status, _, err = run(capsys, "odometry", copy_drive, "--method", "block", "--map", tmp_path / "x.png",
                         "--plot", tmp_path / "x.png")
    assert status == cli.EXIT_INPUT and "--map and --plot both name" in one_line(err)
    assert not (tmp_path / "x.png").exists()


def test_an_output_that_is_a_symlink_is_refused(tmp_path, capsys):
    m = tmp_path / "map.png"
    cv2.imwrite(str(m), np.full((10, 10), 255, np.uint8))
    real = tmp_path / "real.png"
    real.write_bytes(b"precious")
    link = tmp_path / "link.png"
    link.symlink_to(real)
    status, _, err = run(capsys, "plan", m, "--start", "9,5", "--goal", "0,5", "--out", link)
    assert status == cli.EXIT_INPUT and "symbolic link" in one_line(err)
    assert real.read_bytes() == b"precious" and link.is_symlink()


@pytest.mark.parametrize("argv", [["plan", "", "--start", "0,0", "--goal", "1,1"], ["odometry", ""],
                                  ["detect", "", "--out", "OUT"], ["plan", "MAP", "--start", "9,5",
                                                                   "--goal", "0,5", "--out", ""]])
def test_an_empty_name_is_not_the_current_folder(tmp_path, capsys, argv):
    m = tmp_path / "map.png"
    cv2.imwrite(str(m), np.full((10, 10), 255, np.uint8))
    argv = [str(m) if a == "MAP" else str(tmp_path / "o") if a == "OUT" else a for a in argv]
    status, _, err = run(capsys, *argv)
    assert status == cli.EXIT_INPUT and "empty file name" in one_line(err)


# ----------------------------------------------------------------- 17: a name the terminal cannot show


def test_a_unicode_name_on_an_ascii_terminal_is_escaped_not_an_error(tmp_path):
    img = tmp_path / "wegrand_ü.png"
    cv2.imwrite(str(img), path_frame()[:, :, ::-1])
    proc = visnav("detect", img, "--out", tmp_path / "d", "--method", "thesis",
                  env={**os.environ, "PYTHONIOENCODING": "ascii",
                       "PYTHONPATH": str(Path(__file__).resolve().parents[1])})
    assert proc.returncode == 0, proc.stderr
    assert "\\xfc" in proc.stdout and "Traceback" not in proc.stderr
    assert (tmp_path / "d" / "wegrand_ü_mask.png").exists()


# ----------------------------------------------------------------- 18: malformed truth values


@pytest.mark.parametrize("text, message", [
    ("frame,x,y,theta\n0,0,0,0\n0,1,0,0\n", "repeats the frame 0"),
    ("1.0 0 0 0 0 0 0 1\n1.0 1 0 0 0 0 0 1\n", "repeats the timestamp 1"),
    ("1.0 0 0 0 0 0 0 0\n2.0 1 0 0 0 0 0 1\n", "quaternion of length 0"),
    ("1.0 0 0 0 0 0 0 1 9\n", "not TUM"),
    ("frame,x,y,theta\n0,0,0,0,5\n", "must hold 4 finite numbers"),
])
def test_malformed_trajectory_values_are_refused(tmp_path, text, message):
    from visnav.io import read_trajectory

    f = tmp_path / "t.txt"
    f.write_text(text)
    with pytest.raises(ValueError, match=message):
        read_trajectory(f)


# ----------------------------------------------------------------- 19: leftovers of killed runs


def test_a_killed_writers_temporary_file_is_removed_by_the_next_write(tmp_path):
    from visnav._io import write_text

    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()  # a pid that no longer runs
    stale = tmp_path / f".o.avi.{proc.pid}-abc123.avi"
    stale.write_bytes(b"half a video")
    alive = tmp_path / f".o.avi.{os.getppid()}-def456.avi"  # a live writer's file stays
    alive.write_bytes(b"being written")
    from visnav.io import write_video

    write_video(tmp_path / "o.avi", [path_frame()] * 2, fourcc="MJPG")
    assert not stale.exists() and alive.exists()
    write_text(tmp_path / "x.txt", "x")


def test_write_bag_names_its_data_file_after_the_bag(tmp_path):
    pytest.importorskip("rosbags")
    from visnav.io import open_source, write_bag

    bag = write_bag(tmp_path / "drive", [path_frame(), path_frame(shift=1)])
    files = sorted(p.name for p in bag.iterdir())
    assert files == ["drive.db3", "metadata.yaml"], files
    assert len(list(open_source(bag))) == 2
    assert [p.name for p in tmp_path.iterdir()] == ["drive"]


# ----------------------------------------------------------------- command line: overlays, plans


def test_overlay_of_a_still_image(tmp_path, capsys):
    img = tmp_path / "a.png"
    cv2.imwrite(str(img), path_frame(96, 128)[:, :, ::-1])
    status, out, _ = run(capsys, "detect", img, "--overlay", tmp_path / "a_tinted.png", "--method", "thesis")
    assert status == 0 and "a_tinted.png" in out
    tinted = cv2.imread(str(tmp_path / "a_tinted.png"))[:, :, ::-1].astype(int)
    assert tinted.shape == (96, 128, 3)
    # The path (bottom centre) leans blue, the verge (bottom corners) red.
    assert tinted[80:, 56:72, 2].mean() > tinted[80:, 56:72, 0].mean()
    assert tinted[80:, :8, 0].mean() > tinted[80:, :8, 2].mean()
    status, _, err = run(capsys, "detect", img, "--overlay", tmp_path / "a.mp4")
    assert status == cli.EXIT_INPUT and "must end in .png" in one_line(err)


def test_overlays_beside_each_mask(tmp_path, capsys):
    for k in range(2):
        cv2.imwrite(str(tmp_path / f"i{k}.png"), path_frame(shift=k)[:, :, ::-1])
    video = write_avi(tmp_path / "v.avi", n=2)
    status, _, err = run(capsys, "detect", tmp_path / "i0.png", tmp_path / "i1.png", video, "--out",
                         tmp_path / "d", "--overlays", "--method", "thesis")
    assert status == 0, err
    names = sorted(p.name for p in (tmp_path / "d").iterdir())
    assert names == ["i0_mask.png", "i0_overlay.png", "i1_mask.png", "i1_overlay.png", "v_000000_mask.png",
                     "v_000000_overlay.png", "v_000001_mask.png", "v_000001_overlay.png"]


@pytest.fixture(scope="module")
def long_drive(tmp_path_factory):
    """A 30-frame drive of 2.9 m: the robot ends on ground that its earlier frames saw."""
    root = tmp_path_factory.mktemp("long") / "seq"
    assert cli.main(["synth", "--out", str(root), "--frames", "30", "--layout", "straight"]) == 0
    return root


def test_plan_starts_from_the_last_pose_of_an_odometry_run(long_drive, tmp_path, capsys):
    import json

    poses, cells = tmp_path / "p.csv", tmp_path / "cells.png"
    assert run(capsys, "odometry", long_drive, "--method", "block", "--out", poses, "--map-cells", cells)[0] == 0
    meta = json.loads(Path(f"{cells}.json").read_text())
    gray = cv2.imread(str(cells), cv2.IMREAD_GRAYSCALE)
    assert meta["shape"] == list(gray.shape) and meta["m_per_cell"] == 0.05
    status, out, err = run(capsys, "plan", cells, "--start-from", poses, "--goal", "auto", "--json")
    assert status == 0, err
    from visnav.io import read_trajectory

    x, y, _ = read_trajectory(poses).poses[-1]
    row = round((meta["origin_xy_m"][1] - y) / 0.05)
    col = round((x - meta["origin_xy_m"][0]) / 0.05)
    assert json.loads(out)["path"][0] == [row, col]  # the path starts where the drive ended
    # Without the placement file the pose cannot be put on the map: one line, status 1.
    Path(f"{cells}.json").unlink()
    status, _, err = run(capsys, "plan", cells, "--start-from", poses, "--goal", "auto")
    assert status == cli.EXIT_INPUT and "cells.png.json" in one_line(err)


def test_plan_markers_are_visible(tmp_path, capsys):
    from visnav.cli.plan import GOAL_COLOR, START_COLOR, marker_sizes

    m = tmp_path / "map.png"
    cv2.imwrite(str(m), np.full((240, 320), 255, np.uint8))
    drawn = tmp_path / "drawn.png"
    assert run(capsys, "plan", m, "--start", "230,160", "--goal", "10,160", "--out", drawn)[0] == 0
    rgb = cv2.imread(str(drawn))[:, :, ::-1]
    width, radius = marker_sizes((240, 320))
    assert width >= 2 and radius >= 8
    for color, (r, c) in ((START_COLOR, (230, 160)), (GOAL_COLOR, (10, 160))):
        disc = np.all(rgb == color, axis=2)
        assert disc.sum() > 150  # a disc of radius 8: about 200 pixels, not a 5 x 5 square
        assert disc[r, c]
    # Shown at a third of its size the path is still a line of its colour.
    small = cv2.resize(rgb, (107, 80), interpolation=cv2.INTER_AREA).astype(int)
    red = (small[:, :, 0] > 180) & (small[:, :, 1] < 120)
    assert red[:, 50:56].any(axis=1).sum() > 40


def test_detect_into_its_own_folder_keeps_a_users_mask(tmp_path, capsys):
    d = tmp_path / "d"
    d.mkdir()
    cv2.imwrite(str(d / "x.png"), path_frame()[:, :, ::-1])
    cv2.imwrite(str(d / "y.png"), path_frame(shift=3)[:, :, ::-1])
    hand = np.zeros((48, 64), np.uint8)
    hand[20:, 20:40] = 255
    cv2.imwrite(str(d / "x_mask.png"), hand)  # a hand-labelled truth mask
    before = (d / "x_mask.png").read_bytes()
    status, _, err = run(capsys, "detect", d, "--out", d, "--method", "thesis")
    assert status == cli.EXIT_INPUT and "x_mask.png exists and was not written by visnav detect" in one_line(err)
    assert (d / "x_mask.png").read_bytes() == before and not (d / "y_mask.png").exists()
    (d / "x_mask.png").unlink()
    for _ in range(2):  # its own masks it replaces, run after run
        assert run(capsys, "detect", d, "--out", d, "--method", "thesis")[0] == 0
    cv2.imwrite(str(d / "y_mask.png"), hand)  # a user replaced one: it is theirs now
    status, _, err = run(capsys, "detect", d, "--out", d, "--method", "thesis")
    assert status == cli.EXIT_INPUT and "y_mask.png" in one_line(err)


@pytest.mark.parametrize("option, value, message", [
    ("--height-m", "nan", "--height-m must be a finite number of metres > 0, got nan"),
    ("--height-m", "-1", "--height-m must be a finite number of metres > 0, got -1.0"),
    ("--pitch-deg", "inf", "--pitch-deg must be a number of degrees in [0, 90), got inf"),
])
def test_option_errors_name_the_option_not_an_internal_key(copy_drive, capsys, option, value, message):
    status, _, err = run(capsys, "odometry", copy_drive, "--method", "block", option, value)
    assert status == cli.EXIT_INPUT and message in one_line(err)


def test_a_signal_swallowed_by_a_gc_callback_still_ends_the_run(capsys, monkeypatch):
    import gc
    import signal
    import types

    from visnav import _interrupt

    def callback(phase, info):
        if phase == "start":
            gc.callbacks.remove(callback)
            os.kill(os.getpid(), signal.SIGTERM)  # its exception is raised here, and swallowed

    def run_x(args):
        gc.callbacks.append(callback)
        gc.collect()
        for _ in range(500):  # a long wait that checks, as the sweep's does
            _interrupt.raise_if_pending()
            import time

            time.sleep(0.01)
        return 0

    module = types.ModuleType("visnav.cli.x")
    module.add_parser = lambda sub: sub.add_parser("x")
    module.run = run_x
    monkeypatch.setitem(sys.modules, "visnav.cli.x", module)
    monkeypatch.setattr(cli, "COMMANDS", cli.COMMANDS + ["x"])
    status = cli.main(["x"])
    assert status == cli.EXIT_TERMINATED
    assert one_line(capsys.readouterr().err) == "visnav x: terminated"  # no "Exception ignored"
    assert _interrupt.pending() is not None
    cli.main(["reproduce", "--list", "00_no_such_notebook"])  # a new run starts clean
    assert _interrupt.pending() is None


def test_the_sweep_wait_sees_a_recorded_signal():
    import signal

    from visnav import _interrupt, sweep

    class Waiting:  # futures that never finish
        def is_empty(self):
            return False

        def has_ready(self):
            return False

    fake = types_namespace(as_completed=lambda futures: Waiting())
    _interrupt.note(signal.SIGTERM)
    try:
        with pytest.raises(KeyboardInterrupt) as caught:
            next(sweep._completed(fake, []))
    finally:
        _interrupt.clear()
    assert caught.value.signum == signal.SIGTERM


def types_namespace(**kw):
    from types import SimpleNamespace

    return SimpleNamespace(**kw)
