"""Hostile input on the command line and in the library: each case ends in one clear line.

Every command-line case checks the exit status, that stderr is one line naming what was
wrong (never a traceback), and that nothing half-written is left behind.
"""

from __future__ import annotations

import errno
import json
import math
import os
import stat
import struct
import subprocess
import sys
import zlib
from pathlib import Path

import cv2
import numpy as np
import pytest

from visnav import cli, planning, segment, slam
from visnav._checks import SizeLimitError
from visnav._io import write_bytes, write_json, write_text
from visnav.geometry import Camera, default_camera
from visnav.image import MAX_IMAGE_PIXELS, load_gray, load_rgb

EXIT = {"input": cli.EXIT_INPUT, "none": cli.EXIT_NO_RESULT, "large": cli.EXIT_TOO_LARGE,
        "system": cli.EXIT_SYSTEM, "pipe": cli.EXIT_BROKEN_PIPE}


def run(capsys, *argv: str) -> tuple[int, str, str]:
    status = cli.main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return status, out, err


def one_line(err: str) -> str:
    """The single stderr line (asserting there is exactly one and no traceback)."""
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err and len(lines) == 1, err
    return lines[0]


def chunk(kind: bytes, data: bytes) -> bytes:
    return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))


def bilevel_png(path: Path, width: int, height: int) -> Path:
    """A valid 1-bit gray PNG of any size, a few kilobytes on disk (all black)."""
    row = b"\0" * (1 + (width + 7) // 8)
    z = zlib.compressobj(9)
    data = b"".join(z.compress(row) for _ in range(height)) + z.flush()
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", width, height, 1, 0, 0, 0, 0))
                     + chunk(b"IDAT", data) + chunk(b"IEND", b""))
    return path


@pytest.fixture
def frames(tmp_path):
    """A few small colour frames (a brown path on green) and a free map."""
    h, w = 60, 80
    yy, xx = np.mgrid[0:h, 0:w]
    path = np.abs(xx - w / 2) <= 10 + 20 * yy / h
    rgb = np.where(path[..., None], [150, 120, 90], [60, 140, 50]).astype(np.uint8)
    out = {}
    for name in ("a", "b", "c"):
        out[name] = tmp_path / f"{name}.png"
        cv2.imwrite(str(out[name]), rgb[:, :, ::-1])
    out["free"] = tmp_path / "free.png"
    cv2.imwrite(str(out["free"]), np.full((40, 50), 255, np.uint8))
    out["black"] = tmp_path / "black.png"
    cv2.imwrite(str(out["black"]), np.zeros((60, 80, 3), np.uint8))
    return out


# --------------------------------------------------------------- match --mask-path


def test_match_mask_path_on_black_images_keeps_the_image_width(frames, capsys):
    status, out, err = run(capsys, "match", frames["black"], frames["black"], "--mask-path", "--json")
    assert status == 0 and "Traceback" not in err
    assert json.loads(out)["matches"] == []


# --------------------------------------------------------------- oversized images


def test_image_over_the_pixel_limit_is_refused_from_its_header(tmp_path):
    huge = bilevel_png(tmp_path / "huge.png", 40000, 40000)  # over OpenCV's own limit too
    assert huge.stat().st_size < 500_000
    with pytest.raises(SizeLimitError, match=r"huge\.png.*1,600,000,000 pixels"):
        load_gray(huge)
    side = math.isqrt(MAX_IMAGE_PIXELS) + 8
    with pytest.raises(SizeLimitError, match=rf"{side} x {side}"):
        load_rgb(bilevel_png(tmp_path / "big.png", side, side))


def test_detect_goes_on_past_an_oversized_image(frames, tmp_path, capsys):
    huge = bilevel_png(tmp_path / "huge.png", 40000, 40000)
    out = tmp_path / "out"
    status, stdout, err = run(capsys, "detect", frames["a"], huge, frames["b"], "--out", out)
    assert status == EXIT["large"]
    assert (out / "a_mask.png").exists() and (out / "b_mask.png").exists()
    assert not (out / "huge_mask.png").exists()
    lines = err.splitlines()
    assert "Traceback" not in err and len(lines) == 2
    assert "huge.png" in lines[0] and "limit" in lines[0]
    assert lines[1].endswith("1 of 3 input(s) failed: " + str(huge))


def test_detect_goes_on_past_a_video_it_cannot_read(frames, tmp_path, capsys):
    bad = tmp_path / "bad.mp4"
    bad.write_text("garbage")
    out = tmp_path / "out"
    status, _, err = run(capsys, "detect", bad, frames["a"], "--out", out)
    assert status == EXIT["input"] and (out / "a_mask.png").exists()
    lines = err.splitlines()
    assert len(lines) == 2 and lines[0].startswith(f"visnav detect: stopped {bad}")
    assert lines[1].endswith(f"1 of 2 input(s) failed: {bad}")


@pytest.mark.parametrize("command", ["plan", "match"])
def test_plan_and_match_refuse_an_oversized_image_in_one_line(command, frames, tmp_path, capsys):
    huge = bilevel_png(tmp_path / "huge.png", 40000, 40000)
    argv = (["plan", huge, "--start", "0,0", "--goal", "1,1"] if command == "plan"
            else ["match", huge, frames["a"]])
    status, _, err = run(capsys, *argv)
    assert status == EXIT["large"] and "huge.png" in one_line(err)


# --------------------------------------------------------------- operating-system errors


def test_out_that_is_a_file_is_one_line(frames, capsys):
    for argv in (["detect", frames["a"], "--out", frames["b"]],
                 ["synth", "--out", frames["b"], "--frames", "1"],
                 ["plan", frames["free"], "--start", "0,0", "--goal", "1,1", "--out",
                  frames["b"] / "x.png"]):
        status, _, err = run(capsys, *argv)
        assert status == EXIT["input"] and str(frames["b"]) in one_line(err)


def test_detect_goes_on_past_a_failed_write(frames, tmp_path, capsys):
    out = tmp_path / "out"
    (out / "b_mask.png").mkdir(parents=True)  # the write of b's mask must fail
    status, stdout, err = run(capsys, "detect", frames["a"], frames["b"], frames["c"], "--out", out)
    assert status != 0
    assert (out / "a_mask.png").is_file() and (out / "c_mask.png").is_file()
    assert "b_mask.png" in err.splitlines()[0] and "1 of 3" in err.splitlines()[-1]
    assert not [p for p in out.iterdir() if p.name.startswith(".")]  # no temporary left


def test_bench_json_to_an_unwritable_path_fails_before_timing(frames, capsys):
    status, out, err = run(capsys, "bench", "color", "--quick", "--repeats", "1",
                           "--json", frames["a"] / "bench.json")
    assert status == EXIT["input"] and "timing" not in err and out == ""
    assert "a.png" in one_line(err)


@pytest.mark.parametrize("exc, status, named", [
    (PermissionError(errno.EACCES, "Permission denied", "/r/x.png"), EXIT["system"], "/r/x.png: permission denied"),
    (OSError(errno.EROFS, "Read-only file system", "/r/x.png"), EXIT["system"], "/r/x.png: read-only file system"),
    (OSError(errno.ENOSPC, "No space left on device", "/f/x.png"), EXIT["system"], "/f/x.png: no space left on device"),
    (IsADirectoryError(errno.EISDIR, "Is a directory", "/d"), EXIT["system"], "/d: is a directory"),
    (NotADirectoryError(errno.ENOTDIR, "Not a directory", "/f/x"), EXIT["system"], "/f/x: not a directory"),
    (BrokenPipeError(errno.EPIPE, "Broken pipe"), EXIT["pipe"], "broken pipe"),
    (MemoryError("Unable to allocate 21.0 GiB for an array"), EXIT["large"], "21.0 GiB"),
    (SizeLimitError("map is 5000 x 5000 cells"), EXIT["large"], "5000 x 5000"),
    (cv2.error("OpenCV(4.10) error: (-215:Assertion failed) ok in function 'f'\n"), EXIT["input"], "-215"),
])
def test_every_error_kind_has_its_status_and_names_the_file(exc, status, named):
    got = cli.describe_error(exc)
    assert got is not None and got[0] == status and named in got[1] and "\n" not in got[1]


def test_statuses_are_distinct_and_listed_in_help(capsys):
    assert len(set(EXIT.values())) == len(EXIT)
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    text = capsys.readouterr().out
    for code in EXIT.values():
        assert f"\n  {code} " in text


def test_a_bug_still_shows_its_traceback():
    assert cli.describe_error(KeyError("x")) is None


# --------------------------------------------------------------- detect output names


def test_detect_refuses_two_inputs_with_one_stem(frames, tmp_path, capsys):
    jpg = tmp_path / "a.jpg"
    cv2.imwrite(str(jpg), cv2.imread(str(frames["a"])))
    status, _, err = run(capsys, "detect", frames["a"], jpg, "--out", tmp_path / "out")
    assert status == EXIT["input"] and "a_mask.png" in one_line(err)
    assert not (tmp_path / "out").exists()


def test_detect_never_overwrites_an_input(frames, tmp_path, capsys, monkeypatch):
    mask_input = tmp_path / "a_mask.png"
    cv2.imwrite(str(mask_input), cv2.imread(str(frames["a"])))
    before = mask_input.read_bytes()
    monkeypatch.chdir(tmp_path)
    status, _, err = run(capsys, "detect", "a.png", "a_mask.png", "--out", ".")
    assert status == EXIT["input"] and "overwrite" in one_line(err)
    assert mask_input.read_bytes() == before


def test_detect_folder_into_itself_twice_skips_its_own_masks(frames, tmp_path, capsys):
    d = tmp_path / "d"
    d.mkdir()
    cv2.imwrite(str(d / "x.png"), cv2.imread(str(frames["a"])))
    for _ in range(2):
        status, out, _ = run(capsys, "detect", d, "--out", d, "--cost")
        assert status == 0 and len(out.splitlines()) == 1
    assert sorted(p.name for p in d.iterdir() if not p.name.startswith(".")) == ["x.png", "x_cost.png", "x_mask.png"]


# --------------------------------------------------------------- non-finite numbers


@pytest.mark.parametrize("value, status", [("nan", "input"), ("inf", "input"), ("1e308", "input"),
                                           ("1e-9", "large")])
def test_odometry_map_resolution_is_checked_before_any_file(value, status, tmp_path, capsys):
    seq = tmp_path / "seq"
    assert run(capsys, "synth", "--out", seq, "--frames", "2")[0] == 0
    poses = tmp_path / "p.csv"
    code, _, err = run(capsys, "odometry", seq, "--method", "block", "--map", tmp_path / "m.png",
                       "--m-per-cell", value, "--out", poses)
    assert code == EXIT[status] and "--m-per-cell" in one_line(err)
    assert not poses.exists() and not (tmp_path / "m.png").exists()


@pytest.mark.parametrize("argv", [["reproduce", "--timeout", "nan", "01"],
                                  ["sweep", "x:y", "g.yaml", "--timeout", "nan"],
                                  ["synth", "--out", "never", "--step", "nan"],
                                  ["plan", "m.png", "--start", "0,0", "--goal", "1,1", "--inflate", "nan"]])
def test_nan_options_are_refused(argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    bilevel_png(tmp_path / "m.png", 8, 8)
    cv2.imwrite(str(tmp_path / "a.png"), np.zeros((20, 20, 3), np.uint8))
    status, _, err = run(capsys, *argv)
    assert status == EXIT["input"] and "nan" in one_line(err)
    assert not (tmp_path / "never").exists()


# --------------------------------------------------------------- synth --force


def test_synth_force_with_fewer_frames_leaves_no_old_frames(tmp_path, capsys):
    out = tmp_path / "seq"
    assert run(capsys, "synth", "--out", out, "--frames", "4")[0] == 0
    (out / "notes.txt").write_text("mine")
    assert run(capsys, "synth", "--out", out, "--frames", "2", "--force")[0] == 0
    assert len(list((out / "frames").iterdir())) == 2
    assert len(list((out / "masks").iterdir())) == 4
    assert (out / "notes.txt").read_text() == "mine"  # files it did not write stay
    status, _, err = run(capsys, "odometry", out, "--method", "block")
    assert status == 0 and err.startswith("2 frames")


# --------------------------------------------------------------- permissions


@pytest.mark.parametrize("mask", [0o022, 0o027, 0o002])
def test_files_are_written_with_the_umask(tmp_path, mask):
    old = os.umask(mask)
    try:
        paths = [write_text(tmp_path / "t.txt", "x"), write_bytes(tmp_path / "b.bin", b"x"),
                 write_json(tmp_path / "j.json", {"a": 1})]
    finally:
        os.umask(old)
    for p in paths:
        assert stat.S_IMODE(p.stat().st_mode) == 0o666 & ~mask


def test_detect_masks_are_readable_by_others(frames, tmp_path, capsys):
    old = os.umask(0o022)
    try:
        assert run(capsys, "detect", frames["a"], "--out", tmp_path / "o")[0] == 0
    finally:
        os.umask(old)
    assert stat.S_IMODE((tmp_path / "o" / "a_mask.png").stat().st_mode) == 0o644


# --------------------------------------------------------------- camera files


@pytest.mark.parametrize("change, words", [({"fx": None}, "'fx' must be a number"),
                                           ({"fx": "277"}, "'fx' must be a number"),
                                           ({"width": "320"}, "'width' must be a number"),
                                           ({"fy": True}, "'fy' must be a number"),
                                           ({"cx": 400.0}, "cx must lie inside the image"),
                                           ({"cy": -3.0}, "cy must lie inside the image")])
def test_camera_values_are_checked(change, words):
    d = default_camera().to_dict() | change
    with pytest.raises(ValueError, match=words):
        Camera.from_dict(d)


def test_camera_with_the_principal_point_off_the_image_is_one_line(tmp_path, capsys):
    seq = tmp_path / "seq"
    assert run(capsys, "synth", "--out", seq, "--frames", "2")[0] == 0
    cam = json.loads((seq / "camera.json").read_text()) | {"cx": 1000.0}
    (seq / "camera.json").write_text(json.dumps(cam))
    status, _, err = run(capsys, "odometry", seq, "--method", "block")
    assert status == EXIT["input"] and "cx must lie inside" in one_line(err)


# --------------------------------------------------------------- size limits


def test_size_limits_are_checked_before_work_and_stated_in_help(frames, tmp_path, capsys):
    status, _, err = run(capsys, "detect", frames["a"], "--working-size", "99999x99999",
                         "--out", tmp_path / "o")
    assert status == EXIT["large"] and "--working-size" in one_line(err)
    assert not (tmp_path / "o").exists()
    big = bilevel_png(tmp_path / "big.png", 3000, 3000)
    status, _, err = run(capsys, "match", big, big, "--full-size")
    assert status == EXIT["large"] and "big.png" in one_line(err)
    status, _, err = run(capsys, "plan", big, "--start", "0,0", "--goal", "1,1")
    assert status == EXIT["large"] and "9,000,000 cells" in one_line(err)
    for command in ("detect", "match", "plan", "odometry"):
        with pytest.raises(SystemExit):
            cli.main([command, "--help"])
        assert "size limit" in capsys.readouterr().out


# --------------------------------------------------------------- broken pipe


@pytest.mark.parametrize("argv", [["detect", "{a}", "{b}", "--out", "{out}"],
                                  ["plan", "{free}", "--start", "1,1", "--goal", "30,40", "--json"]])
def test_closed_stdout_is_one_line_and_its_own_status(argv, frames, tmp_path):
    names = {k: str(v) for k, v in frames.items()} | {"out": str(tmp_path / "o")}
    read, write = os.pipe()
    os.close(read)  # the reader is gone before the first line is written
    try:
        proc = subprocess.run([sys.executable, "-m", "visnav.cli", *[a.format(**names) for a in argv]],
                              stdout=write, stderr=subprocess.PIPE, text=True, timeout=120)
    finally:
        os.close(write)
    assert proc.returncode == EXIT["pipe"]
    assert "broken pipe" in one_line(proc.stderr)


# --------------------------------------------------------------- one line on stderr


def test_truncated_png_gives_one_line_without_codec_noise(frames, tmp_path):
    data = frames["a"].read_bytes()
    cut = tmp_path / "cut.png"
    cut.write_bytes(data[: len(data) // 2])
    proc = subprocess.run([sys.executable, "-m", "visnav.cli", "detect", str(cut), str(frames["a"]),
                           "--out", str(tmp_path / "o")], capture_output=True, text=True, timeout=120)
    lines = proc.stderr.splitlines()
    assert proc.returncode == EXIT["input"] and len(lines) == 2, proc.stderr
    assert lines[0].startswith(f"visnav detect: skipped {cut}") and "incomplete" in lines[0]
    assert not any(ln.startswith(("libpng", "[")) for ln in lines)


@pytest.mark.parametrize("option", ["--slope", "--gain"])
def test_huge_planner_factors_are_refused_not_overflowed(option, frames, capsys):
    extra = ["--algo", "field"] if option == "--slope" else ["--cost"]
    status, _, err = run(capsys, "plan", frames["free"], "--start", "1,1", "--goal", "30,40",
                         *extra, option, "1e308")
    assert status == EXIT["input"] and "at most" in one_line(err)


# --------------------------------------------------------------- silently wrong answers


def test_theta_with_the_color_method_is_refused(frames, tmp_path, capsys):
    status, _, err = run(capsys, "detect", frames["a"], "--method", "color", "--theta", "30",
                         "--out", tmp_path / "o")
    assert status == EXIT["input"] and "--theta" in one_line(err)


def test_gray_with_alpha_is_gray(tmp_path):
    from PIL import Image

    la = np.zeros((20, 30, 2), np.uint8)
    la[..., 0] = np.arange(30) * 5
    la[..., 1] = 255
    Image.fromarray(la, "LA").save(tmp_path / "la.png")
    with pytest.raises(ValueError, match="single-channel"):
        load_rgb(tmp_path / "la.png")
    np.testing.assert_array_equal(load_gray(tmp_path / "la.png"), la[..., 0])


def test_field_planner_says_unreachable_for_a_walled_goal(tmp_path, capsys):
    m = np.full((30, 40), 255, np.uint8)
    m[:, 19:21] = 0
    cv2.imwrite(str(tmp_path / "wall.png"), m)
    status, _, err = run(capsys, "plan", tmp_path / "wall.png", "--start", "15,2", "--goal", "15,38",
                         "--algo", "field")
    assert status == EXIT["none"] and "cannot be reached" in one_line(err)


def test_plan_out_must_be_png(frames, tmp_path, capsys):
    status, _, err = run(capsys, "plan", frames["free"], "--start", "1,1", "--goal", "30,40",
                         "--out", tmp_path / "x.jpg")
    assert status == EXIT["input"] and ".png" in one_line(err)
    assert not (tmp_path / "x.jpg").exists()


# --------------------------------------------------------------- library checks


def test_cost_map_of_an_empty_mask_is_a_value_error():
    for shape in ((0, 0), (0, 5)):
        with pytest.raises(ValueError, match="must not be empty"):
            segment.cost_map(np.zeros(shape, bool))


def test_particle_weights_refuse_nan():
    with pytest.raises(ValueError, match="NaN"):
        slam.normalize_log_weights([0.0, np.nan])
    with pytest.raises(ValueError, match="NaN"):
        slam.systematic_resample([0.0, np.nan, -1.0], rng=0)
    with pytest.raises(ValueError, match="at least one"):
        slam.systematic_resample([], rng=0)


def test_reachable_refuses_a_start_outside_the_grid():
    grid = planning.grid_from_mask(np.ones((5, 5), bool))
    with pytest.raises(ValueError, match="inside the 5x5 grid"):
        planning.reachable(grid, (7, 1))
    assert planning.reachable(grid, (0, 0)).all()


def test_a_library_warning_is_one_line(monkeypatch, capsys):
    import warnings

    import visnav.cli.synth

    def warn(args):
        warnings.warn("overflow encountered in multiply", RuntimeWarning)
        return 0

    monkeypatch.setattr(visnav.cli.synth, "run", warn)
    with warnings.catch_warnings():
        warnings.simplefilter("always")
        status, _, err = run(capsys, "synth", "--out", "unused")
    assert status == 0
    assert one_line(err) == "visnav synth: warning: overflow encountered in multiply (RuntimeWarning)"
