"""``visnav odometry --map``: gray frames, and the drawn map."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from visnav.cli import main
from visnav.image import load_rgb
from visnav.mapping import RENDER_COLORS


@pytest.fixture(scope="module")
def gray_drive(tmp_path_factory):
    """A short ``visnav synth`` drive with its frames turned gray and no masks."""
    root = tmp_path_factory.mktemp("drive")
    assert main(["synth", "--out", str(root / "rgb"), "--frames", "6"]) == 0
    gray = root / "gray"
    (gray / "frames").mkdir(parents=True)
    (gray / "camera.json").write_text((root / "rgb" / "camera.json").read_text())
    for f in sorted((root / "rgb" / "frames").glob("*.png")):
        cv2.imwrite(str(gray / "frames" / f.name), cv2.imread(str(f), cv2.IMREAD_GRAYSCALE))
    return root


def test_gray_frames_give_a_map_from_the_trapezoid_prior(gray_drive, tmp_path, capsys):
    png, out = tmp_path / "map.png", tmp_path / "p.csv"
    assert main(["odometry", str(gray_drive / "gray"), "--method", "block", "--map", str(png),
                 "--out", str(out)]) == 0
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "gray frames" in err and "trapezoid" in err and str(png) in err
    img = load_rgb(png)
    assert np.all(img == RENDER_COLORS["path"], axis=2).sum() > 1000
    assert np.all(img == RENDER_COLORS["track"], axis=2).any()
    assert np.all(img == RENDER_COLORS["start"], axis=2).any() and np.all(img == RENDER_COLORS["end"], axis=2).any()


def test_rgb_frames_use_the_best_detector(gray_drive, tmp_path, capsys):
    rgb = tmp_path / "rgb"
    (rgb / "frames").mkdir(parents=True)
    (rgb / "camera.json").write_text((gray_drive / "rgb" / "camera.json").read_text())
    for f in sorted((gray_drive / "rgb" / "frames").glob("*.png")):
        (rgb / "frames" / f.name).write_bytes(f.read_bytes())
    png = tmp_path / "map.png"
    assert main(["odometry", str(rgb), "--method", "block", "--map", str(png), "--out", str(tmp_path / "p.csv")]) == 0
    err = capsys.readouterr().err.strip().splitlines()[-1]
    assert "best detector" in err and "trapezoid" not in err
    assert np.all(load_rgb(png) == RENDER_COLORS["path"], axis=2).any()


def test_map_masks_are_the_best_detectors_at_the_frames_size(gray_drive):
    from visnav import segment
    from visnav.cli.odometry import _detect

    frame = load_rgb(sorted((gray_drive / "rgb" / "frames").glob("*.png"))[0])
    assert frame.shape[:2] == (240, 320)
    np.testing.assert_array_equal(_detect(frame, "best"), segment.detect(frame, "best").mask)
    big = cv2.resize(frame, (640, 480), interpolation=cv2.INTER_NEAREST)
    mask = _detect(big, "best")
    assert mask.shape == (480, 640) and mask.dtype == bool
    small = cv2.resize(mask.view(np.uint8), (320, 240), interpolation=cv2.INTER_NEAREST).astype(bool)
    assert (small == segment.detect(frame, "best").mask).mean() > 0.97


def test_gray_frames_still_refused_for_the_invariant_space(gray_drive, tmp_path, capsys):
    assert main(["odometry", str(gray_drive / "gray"), "--method", "block", "--space", "invariant",
                 "--out", str(tmp_path / "p.csv")]) != 0
    err = capsys.readouterr().err
    assert "--space invariant needs RGB frames" in err and "Traceback" not in err
    assert not (tmp_path / "p.csv").exists()


def test_help_names_the_gray_fallback(capsys):
    with pytest.raises(SystemExit):
        main(["odometry", "--help"])
    assert "trapezoid" in capsys.readouterr().out


def test_map_cells_writes_the_bare_mask_alone(gray_drive, tmp_path, capsys):
    cells, out = tmp_path / "cells.png", tmp_path / "p.csv"
    assert main(["odometry", str(gray_drive / "gray"), "--method", "block", "--map-cells", str(cells),
                 "--out", str(out)]) == 0
    assert "trapezoid" in capsys.readouterr().err
    raw = cv2.imread(str(cells), cv2.IMREAD_UNCHANGED)
    assert raw.ndim == 2 and set(np.unique(raw)) == {0, 255}
    assert not (tmp_path / "map.png").exists()
    assert main(["odometry", str(gray_drive / "gray"), "--method", "block", "--map-cells", str(tmp_path / "c.jpg"),
                 "--out", str(out)]) != 0
    assert "--map-cells writes a PNG" in capsys.readouterr().err
