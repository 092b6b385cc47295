"""The README's five-minute quick start: the camera template and the command chain."""

from __future__ import annotations

import math
import re
import shlex
import shutil
from pathlib import Path

import pytest

from visnav.cli import main
from visnav.cli.odometry import CAMERA_KEYS, _read_camera_file
from visnav.geometry import Camera

ROOT = Path(__file__).resolve().parents[1]
TEMPLATE = ROOT / "docs" / "camera_template.json"


def _section() -> str:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    return text.split("## Your robot in five minutes", 1)[1].split("\n## ", 1)[0]


def test_camera_template_loads_as_a_camera_and_as_the_odometry_reads_it():
    cam = Camera.from_json(TEMPLATE)
    d = _read_camera_file(TEMPLATE)
    assert set(d) == set(CAMERA_KEYS)  # every key, none the odometry would refuse
    assert Camera.from_dict(d) == cam
    # The numbers are the ones the README describes: 60 deg horizontal field of view,
    # principal point at the centre, 0.30 m up, 15 deg down. fx is written to 0.1 px.
    assert math.degrees(2 * math.atan(cam.width / 2 / cam.fx)) == pytest.approx(60.0, abs=0.02)
    assert (cam.cx, cam.cy) == ((cam.width - 1) / 2, (cam.height - 1) / 2)
    assert (cam.height_m, cam.pitch_deg) == (0.30, 15.0)
    section = _section()
    assert "docs/camera_template.json" in section
    for key in CAMERA_KEYS:
        assert f"`{key}`" in section, key  # each key is explained


def test_quick_start_commands_run_on_a_synthetic_video(tmp_path, monkeypatch, capsys):
    """The section's commands as written, on a rendered drive: the video and its camera
    stand in for the reader's (the template's 640 x 480 camera is not this drive's)."""
    from visnav import io
    from visnav.image import list_images, load_rgb

    blocks = re.findall(r"```bash\n(.*?)```", _section(), flags=re.S)
    lines = [ln.strip() for b in blocks for ln in b.splitlines() if ln.strip()]
    assert [shlex.split(ln)[0] for ln in lines] == ["cp", "visnav"]
    monkeypatch.chdir(tmp_path)
    assert main(["synth", "--out", "drive", "--frames", "12", "--seed", "3"]) == 0
    cp = shlex.split(lines[0])
    shutil.copyfile(ROOT / cp[1], cp[2])
    Camera.from_json(cp[2])  # the copy is a valid camera before it is edited
    shutil.copyfile("drive/camera.json", cp[2])  # "edit it": this drive's camera
    argv = shlex.split(lines[1])
    io.write_video(argv[2], [load_rgb(f) for f in list_images("drive/frames")], fps=10)
    capsys.readouterr()
    assert main(argv[1:]) == 0
    said = capsys.readouterr()
    summary = said.out + said.err
    rows = Path(argv[argv.index("--out") + 1]).read_text().splitlines()
    assert rows[0] == "frame,x,y,theta" and len(rows) == 13
    truth = io.read_trajectory("drive/poses.csv")
    x_end = float(rows[-1].split(",")[1])
    assert x_end == pytest.approx(truth.poses[-1, 0], abs=0.2)  # forward as far as the truth drove
    for opt in ("--plot", "--map"):
        png = Path(argv[argv.index(opt) + 1])
        assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", opt
    assert "12 frames" in summary
