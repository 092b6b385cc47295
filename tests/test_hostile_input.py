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


def visnav(*argv, **kw) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    return subprocess.run([*VISNAV, *map(str, argv)], capture_output=True, text=True, timeout=300,
                          env=env, **kw)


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
    grid.write_text("parameters:\n  x: " + "[" * 5000 + "]" * 5000 + "\n")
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
