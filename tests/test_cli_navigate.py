"""``visnav navigate``: the closed loop's perception, map and plan on a recorded drive."""

from __future__ import annotations

import numpy as np
import pytest

from visnav.cli import main
from visnav.image import load_rgb
from visnav.mapping import RENDER_COLORS


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    root = tmp_path_factory.mktemp("navdrive")
    assert main(["synth", "--out", str(root / "d"), "--frames", "8", "--seed", "3"]) == 0
    return root / "d"


def test_navigate_writes_map_plan_and_steps(drive, tmp_path, capsys):
    png, plan, steps = tmp_path / "map.png", tmp_path / "plan.csv", tmp_path / "steps.csv"
    assert main(["navigate", str(drive), "--goal", "6", "0", "--map", str(png), "--plan", str(plan),
                 "--steps", str(steps)]) == 0
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "8 frames" in err and "plan of" in err
    rows = np.loadtxt(plan, delimiter=",", skiprows=1)
    assert rows.shape[0] > 10 and np.hypot(*(rows[-1] - [6.0, 0.0])) < 0.15  # the plan ends at the goal
    s = np.loadtxt(steps, delimiter=",", skiprows=1)
    assert s.shape == (8, 8) and s[1:, 4].sum() >= 1  # some motion came from the camera
    assert s[-1, 1] > 0.2  # the drive went forward
    img = load_rgb(png)
    assert (np.abs(img.astype(int) - RENDER_COLORS["plan"]).sum(axis=2) < 60).sum() > 30
    assert np.all(img == RENDER_COLORS["start"], axis=2).any()


@pytest.mark.parametrize("extra, match", [
    ([], "give at least one output"),
    (["--map", "x.jpg"], "must end in .png"),
    (["--plan", "a.csv", "--steps", "a.csv"], "same file"),
])
def test_navigate_refuses_bad_options(drive, tmp_path, monkeypatch, capsys, extra, match):
    monkeypatch.chdir(tmp_path)
    assert main(["navigate", str(drive), *extra]) == 1
    err = capsys.readouterr().err.strip()
    assert match in err and len(err.splitlines()) == 1 and "Traceback" not in err
