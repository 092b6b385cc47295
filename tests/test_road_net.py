"""Tests of the convolutional road detector: the numpy forward pass, its training, the shipped networks."""

from __future__ import annotations

import numpy as np
import pytest

from visnav import _road_net, segment as sg
from visnav.experiments import path_detection as exp


def _random_params(widths, seed=0):
    rng = np.random.default_rng(seed)
    return {f"{n}.{k}": (rng.normal(0, 0.3, s if k == "weight" else s[:1])).astype(np.float32)
            for n, s in _road_net.layer_shapes(widths).items() for k in ("weight", "bias")}


def test_numpy_forward_equals_the_torch_forward_on_random_weights():
    torch = pytest.importorskip("torch")
    widths = (6, 8, 10, 4)
    net = exp._torch_net(widths)
    params = _random_params(widths)
    with torch.no_grad():
        for name, c in net.convs.items():
            c.weight.copy_(torch.from_numpy(params[name + ".weight"]))
            c.bias.copy_(torch.from_numpy(params[name + ".bias"]))
        x = np.random.default_rng(1).normal(size=(2, _road_net.IN_CHANNELS, 40, 56)).astype(np.float32)
        want = net(torch.from_numpy(x)).numpy()
    assert net.params().keys() == params.keys()
    for i in range(2):
        got = _road_net.forward(params, np.ascontiguousarray(x[i].transpose(1, 2, 0)))
        assert got.shape == (10, 14) == want[i].shape
        assert np.allclose(got, want[i], rtol=1e-4, atol=1e-4 * np.abs(want[i]).max())


def test_conv2d_strides_and_dilations_match_a_direct_sum():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(9, 11, 3)).astype(np.float32)
    w = rng.normal(size=(2, 3, 3, 3)).astype(np.float32)
    b = np.array([0.5, -1.0], np.float32)
    for stride, dil in ((1, 1), (2, 1), (1, 3)):
        got = _road_net.conv2d(x, w, b, stride, dil)
        xp = np.pad(x, ((dil, dil), (dil, dil), (0, 0)))
        ho, wo = (9 - 1) // stride + 1, (11 - 1) // stride + 1
        want = np.zeros((ho, wo, 2))
        for r in range(ho):
            for c in range(wo):
                for dy in range(3):
                    for dx in range(3):
                        want[r, c] += xp[r * stride + dy * dil, c * stride + dx * dil] @ w[:, :, dy, dx].T
        assert got.shape == want.shape and np.allclose(got, want + b, atol=1e-4)


def _tiny_items(n: int = 3, h: int = 120, w: int = 160) -> list[exp.Item]:
    """Gray roads narrowing towards a horizon on noisy grass, each frame its own width and noise."""
    rng = np.random.default_rng(0)
    yy, xx = np.mgrid[0:h, 0:w]
    out = []
    for i in range(n):
        truth = (yy >= h // 2) & (np.abs(xx - w / 2) <= (yy - h / 2) * (0.8 + 0.3 * i) + 2)
        rgb = np.where(truth[..., None], [120, 120, 125], [60, 140, 40]) + rng.normal(0, 8, (h, w, 3))
        out.append(exp.Item("toy", f"t{i}", np.clip(rgb, 0, 255).astype(np.uint8), truth, None, "train"))
    return out


def test_training_lowers_the_loss_and_is_deterministic():
    pytest.importorskip("torch")
    items = _tiny_items()
    logs = [[], []]
    # Frames as they are (no augmentation), so each pass sees the same data.
    nets = [exp.fit_road_net(items, epochs=6, batch=1, widths=(4, 8, 8, 4), plain_share=1.0, lr=2e-2, log=log,
                             seed=5) for log in logs]
    assert logs[0] == logs[1] and logs[0][-1] < 0.7 * logs[0][0]
    for k, v in nets[0].params.items():
        assert v.tobytes() == nets[1].params[k].tobytes(), k
    other = exp.fit_road_net(items, epochs=1, batch=3, widths=(4, 8, 8, 4), seed=6)
    assert not np.array_equal(other.params["e1.weight"], nets[0].params["e1.weight"])
    assert nets[0].info["command"] == exp.CNN_COMMAND and nets[0].info["train_frames"] == 3
    with pytest.raises(ValueError, match="items must be a non-empty list of frames with a truth, got 0 items"):
        exp.fit_road_net([])


def test_road_net_round_trip_and_bad_files(tmp_path):
    net = sg.RoadNet(_random_params((4, 8, 8, 4)), (4, 8, 8, 4), {"command": "x"})
    net.save(tmp_path / "n.npz")
    back = sg.RoadNet.load(tmp_path / "n.npz")
    assert back.widths == (4, 8, 8, 4) and back.info == {"command": "x"}
    assert all(np.array_equal(back.params[k], v) for k, v in net.params.items())
    with pytest.raises(FileNotFoundError, match="road network file .*nope.npz does not exist"):
        sg.RoadNet.load(tmp_path / "nope.npz")
    (tmp_path / "bad.npz").write_bytes(b"junk")
    with pytest.raises(ValueError, match="is not a visnav road network"):
        sg.RoadNet.load(tmp_path / "bad.npz")
    with pytest.raises(ValueError, match=r"road network parameter d1.weight must have shape \(4, 16, 3, 3\), "
                                         r"got \(4, 12, 3, 3\)"):
        sg.RoadNet({**net.params, "d1.weight": np.zeros((4, 12, 3, 3), np.float32)}, (4, 8, 8, 4), {})


def test_cnn_detector_shapes_dtypes_and_bad_input():
    rng = np.random.default_rng(0)
    for shape in ((240, 320, 3), (100, 330, 3)):
        rgb = rng.integers(0, 255, shape, dtype=np.uint8)
        rgb[-40:, :] = (90, 90, 95)  # a gray road at the bottom
        det = sg.detect_path_cnn(rgb)
        assert det.method == "cnn" and det.mask.shape == shape[:2] and det.mask.dtype == bool
        assert det.combined.shape == shape[:2]
    assert sg.detect(rgb.astype(np.float64) / 255.0, "cnn").mask.shape == rgb.shape[:2]
    geo = sg.detect_path_cnn(rgb, geometry=True)  # refined by the road geometry
    assert geo.method == "cnn" and geo.mask.shape == rgb.shape[:2] and geo.refined in (True, False)
    plain = sg.detect_path_cnn(rgb, geometry=False)
    assert plain.refined is None
    if not geo.refined:  # no vanishing point: the unrefined map, thresholded the same way
        assert np.array_equal(geo.mask, plain.mask)
    with pytest.warns(sg.PathNotFoundWarning, match="too dark"):
        assert not sg.detect_path_cnn(np.zeros((240, 320, 3), np.uint8)).mask.any()
    with pytest.raises(ValueError, match="threshold must be in \\(0, 1\\), got 1.0"):
        sg.detect_path_cnn(rgb, threshold=1.0)
    with pytest.raises(ValueError, match="model must be a RoadNet, got RoadModel"):
        sg.detect_path_cnn(rgb, model=sg.default_road_model())
    with pytest.raises(ValueError, match="rgb"):
        sg.detect_path_cnn(np.zeros((240, 320), np.uint8))


def test_cnn_finds_the_road_of_a_real_frame():
    from visnav import datasets
    from visnav.image import resize_mask, resize_to_working
    from visnav.metrics import mask_scores

    s = datasets.load("camvid_shadows")["0016E5_02070"]  # a training frame
    det = sg.detect_path_cnn(resize_to_working(s.rgb))
    assert mask_scores(det.mask, resize_mask(s.truth_mask, (240, 320)))["iou"] > 0.8


def test_shipped_road_nets_have_the_structure_the_train_command_builds():
    pytest.importorskip("torch")
    built = exp.build_road_nets(fast=True, which=("full", "0001TP"))  # the command's code path, small
    shipped = {"full": sg.default_road_net(),
               **{q: sg.RoadNet.load(exp.cnn_fold_path(q)) for q in exp.TRAIN_CAMVID_SEQUENCES}}
    train = exp.train_items()
    for name, net in shipped.items():
        assert net.widths == exp.CNN_WIDTHS == built["full"].widths
        assert net.params.keys() == built["full"].params.keys()
        assert set(built["full"].info) == set(net.info)
        assert net.info["command"] == exp.CNN_COMMAND and net.info["epochs"] == exp.CNN_EPOCHS
        assert net.info["held_out_sequence"] == (None if name == "full" else name)
        want = train if name == "full" else [it for it in train if it.set != f"camvid_{name}"]
        assert net.info["train_frames"] == len(want) and net.info["train_sets"] == sorted({i.set for i in want})
    assert built["0001TP"].info["train_sets"] == ["camvid_0016E5", "synth_train"]
    total = sum(p.stat().st_size for p in sg.ROAD_NET_PATH.parent.glob("road_cnn*.npz"))
    assert total < 1_500_000
