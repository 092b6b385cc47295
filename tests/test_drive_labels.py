"""Road labels from a drive's poses, the bundled camvid_more frames, the road network's runtimes
and the adaptation command."""

from __future__ import annotations

import numpy as np
import pytest

from visnav import drive_labels as dl
from visnav import segment as sg
from visnav.geometry import default_camera, horizon_row


def _straight(n=30, step=0.5):
    return np.column_stack([np.arange(n) * step, np.zeros(n), np.zeros(n)])


def test_footprint_of_a_straight_drive_is_a_centred_strip_narrowing_to_the_horizon():
    cam = default_camera()
    fp = dl.footprint_mask(_straight(), 0, cam)
    rows = np.flatnonzero(fp.any(axis=1))
    assert fp.shape == (240, 320) and rows.size > 50
    assert rows.min() > horizon_row(cam)  # never above the horizon
    widths = fp.sum(axis=1)
    assert widths[rows.max()] > widths[rows.min()]  # wider near the camera
    # 5 m ahead: centred on a straight drive, as wide as the vehicle at that depth.
    p = np.radians(cam.pitch_deg)
    row = int(round(cam.cy + cam.fy * (cam.height_m * np.cos(p) - 5.0 * np.sin(p))
                    / (5.0 * np.cos(p) + cam.height_m * np.sin(p))))
    cols = np.flatnonzero(fp[row])
    assert abs(cols.mean() - cam.cx) < 2
    want = cam.fx * dl.VEHICLE_WIDTH_M / (5.0 * np.cos(p) + cam.height_m * np.sin(p))
    assert abs(len(cols) - want) <= 3


def test_footprint_follows_a_left_turn_and_frames_near_the_end_are_not_labelled():
    cam = default_camera()
    th = np.linspace(0, 0.8, 30)
    r = 8.0
    poses = np.column_stack([r * np.sin(th), r * (1 - np.cos(th)), th])  # turning left
    fp = dl.footprint_mask(poses, 0, cam)
    top = np.flatnonzero(fp.any(axis=1)).min()
    assert np.flatnonzero(fp[top]).mean() < cam.cx - 10  # the far end bends to the left
    labels = dl.drive_label_maps(_straight(20, 1.0), cam)
    assert labels[0] is not None and labels[-1] is None and labels[-5] is None  # < 6 m left
    truth, valid = labels[0]
    assert (truth <= valid).all() and valid[0].all() and not truth[0].any()  # sky: labelled not road
    # The prior's confident non-road joins the labels, off the footprint only.
    prior = [np.zeros((240, 320), np.float32)] * 20
    _, valid2 = dl.drive_label_maps(_straight(20, 1.0), cam, prior=prior)[0]
    assert valid2.sum() > valid.sum() and (valid2 | truth).sum() == valid2.sum()


def test_a_standing_vehicle_and_bad_input():
    cam = default_camera()
    still = np.zeros((10, 3))
    assert not dl.footprint_mask(still, 0, cam).any()
    assert all(lab is None for lab in dl.drive_label_maps(still, cam))
    with pytest.raises(ValueError, match=r"poses must be a \(T, 3\) array"):
        dl.footprint_mask(np.zeros((5, 2)), 0, cam)
    with pytest.raises(ValueError, match="finite"):
        dl.footprint_mask(np.full((5, 3), np.nan), 0, cam)
    with pytest.raises(ValueError, match=r"index must be in \[0, 4\]"):
        dl.future_track(np.zeros((5, 3)), 7)
    with pytest.raises(ValueError, match="one probability map per pose"):
        dl.drive_label_maps(_straight(), cam, prior=[np.zeros((240, 320))])


def test_camvid_more_frames_are_the_other_frames_of_the_training_sequences():
    from visnav.experiments import path_detection as exp
    from visnav.experiments import road_data

    frames = road_data.camvid_more_frames()
    names = [f[0] for f in frames]
    assert len(frames) == 352 and len(set(names)) == 352
    assert {f[1] for f in frames} == set(exp.TRAIN_CAMVID_SEQUENCES)
    bundled = {it.name for it in exp.real_items(split="train")}
    assert not bundled & set(names)  # none of camvid_train's or camvid_shadows' frames
    name, seq, rgb, truth, valid = frames[0]
    assert rgb.shape == (240, 320, 3) and rgb.dtype == np.uint8 and truth.shape == valid.shape == (240, 320)
    assert 0.05 < truth.mean() < 0.6 and valid.mean() > 0.8
    # Road lies in the lower part of a forward-looking frame.
    assert truth[120:].mean() > truth[:120].mean()
    items = exp.camvid_train_items()
    assert len(items) == 429 and all(it.split == "train" for it in items)


def test_onnxruntime_gives_the_numpy_masks():
    from visnav import _road_net_onnx

    with pytest.raises(ValueError, match="runtime must be one of auto, numpy, onnxruntime, got 'gpu'"):
        sg.road_net_runtime("gpu")
    assert sg.road_net_runtime("numpy") == "numpy"
    if not _road_net_onnx.available():
        assert sg.road_net_runtime("auto") == "numpy"
        with pytest.raises(ValueError, match="needs the packages onnx and onnxruntime"):
            sg.road_net_runtime("onnxruntime")
        pytest.skip("onnxruntime is not installed")
    from visnav.experiments import path_detection as exp

    assert sg.road_net_runtime("auto") == "onnxruntime"
    for it in exp.real_items(fast=True) + exp.real_items(split="test"):
        box = sg.SeedRegion().box(it.rgb.shape)
        a = sg.default_road_net().logits(it.rgb, box, "numpy")
        b = sg.default_road_net().logits(it.rgb, box, "onnxruntime")
        assert np.allclose(a, b, atol=1e-4)  # float32 sums in another order
        np.testing.assert_array_equal(sg.detect_path_cnn(it.rgb, runtime="numpy").mask,
                                      sg.detect_path_cnn(it.rgb, runtime="onnxruntime").mask)


def test_adapting_on_a_drive_is_deterministic_and_records_how(tmp_path):
    pytest.importorskip("torch")
    from visnav import synth
    from visnav.experiments import road_adapt as ra

    seq = synth.render_sequence(n_frames=8, step_m=1.0, seed=5)
    items = ra.drive_items([f.rgb for f in seq.frames], seq.poses, seq.camera)
    assert 0 < len(items) < 8 and all(it.set == "drive" for it in items)
    # The footprint lies on the rendered path.
    frames = {f"drive_{i:05d}": f for i, f in enumerate(seq.frames)}
    hit = np.mean([(it.truth & resize(frames[it.name].path_mask)).sum() / it.truth.sum() for it in items])
    assert hit > 0.9
    a = ra.adapt_road_net([f.rgb for f in seq.frames], seq.poses, seq.camera, fast=True)
    b = ra.adapt_road_net([f.rgb for f in seq.frames], seq.poses, seq.camera, fast=True)
    assert all(np.array_equal(v, b.params[k]) for k, v in a.params.items())
    assert a.info["command"] == ra.ADAPT_COMMAND and a.info["labelled_frames"] == len(items)
    assert a.info["torch"] and "obstacle_density_per_10m" not in a.info
    assert not np.array_equal(a.params["e1.weight"], sg.default_road_net().params["e1.weight"])
    with pytest.raises(ValueError, match="no frame of the drive could be labelled"):
        ra.adapt_road_net([f.rgb for f in seq.frames[:3]], np.zeros((3, 3)), seq.camera, fast=True)


def resize(mask):
    from visnav.image import resize_mask

    return resize_mask(mask, (240, 320))


def test_adapt_command_refuses_bad_input_in_one_line(tmp_path, capsys):
    pytest.importorskip("torch")
    from visnav.cli import main
    from visnav.image import save_png

    (tmp_path / "frames").mkdir()
    for i in range(3):
        save_png(tmp_path / "frames" / f"{i:03d}.png", np.full((24, 32, 3), 100, np.uint8))
    (tmp_path / "poses.csv").write_text("frame,x,y,theta\n0,0,0,0\n1,1,0,0\n")
    (tmp_path / "camera.json").write_text('{"fx": 30, "fy": 30, "cx": 15.5, "cy": 11.5, "height_m": 1.0, '
                                          '"pitch_deg": 10}')
    status = main(["adapt", str(tmp_path / "frames"), "--poses", str(tmp_path / "poses.csv"),
                   "--camera", str(tmp_path / "camera.json"), "--out", str(tmp_path / "a.npz")])
    err = capsys.readouterr().err
    assert status == 1 and "has 3 frames but" in err and "2 poses" in err and "Traceback" not in err
    status = main(["adapt", str(tmp_path / "frames"), "--poses", str(tmp_path / "poses.csv"),
                   "--out", str(tmp_path / "a.txt")])
    assert status == 1 and "--out must name a .npz file" in capsys.readouterr().err
    assert not list(tmp_path.glob("*.npz"))
