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
    train = exp.train_items(more=exp.CNN_MORE_CAMVID)
    for name, net in shipped.items():
        assert net.widths == exp.CNN_WIDTHS == built["full"].widths
        assert net.params.keys() == built["full"].params.keys()
        # Networks built since the torch version and the frame set were recorded carry both.
        assert set(built["full"].info) - set(net.info) <= {"torch", "camvid_more"} <= set(built["full"].info)
        assert set(net.info) <= set(built["full"].info)
        assert net.info["command"] == exp.CNN_COMMAND and net.info["epochs"] == exp.CNN_EPOCHS
        opts = exp.training_options(exp.CNN_HOLE_WEIGHT, exp.TRAIN_OBSTACLE_SCENES, exp.TRAIN_OBSTACLE_PER_PASS)
        assert all(net.info.get(k) == v for k, v in opts.items())
        assert net.info["held_out_sequence"] == (None if name == "full" else name)
        assert net.info.get("camvid_more", False) is exp.CNN_MORE_CAMVID
        want = train if name == "full" else [it for it in train if it.set != f"camvid_{name}"]
        assert net.info["train_frames"] == len(want)
        pool = {"synth_obstacle"} if exp.TRAIN_OBSTACLE_PER_PASS else set()
        assert net.info["train_sets"] == sorted({i.set for i in want} | pool)
    assert built["0001TP"].info["train_sets"] == sorted({"camvid_0016E5", "synth_train"} | pool)
    total = sum(p.stat().st_size for p in sg.ROAD_NET_PATH.parent.glob("road_cnn*.npz"))
    assert total < 1_500_000


def test_training_worlds_are_none_of_the_held_out_worlds():
    from visnav.experiments import closed_loop as cl

    seeds = exp.training_world_seeds()
    assert len(seeds) == len(set(seeds)) == exp.TRAIN_SYNTH_SCENES + exp.TRAIN_OBSTACLE_SCENES
    assert max(seeds) < exp.TRAIN_WORLD_SEED_LIMIT <= cl.HELD_OUT_WORLDS[0]
    lo, n = cl.HELD_OUT_WORLDS
    assert not set(seeds) & set(range(lo, lo + n))
    # Held-out synthetic scenes of any other seed s use worlds 100003 * s + i (notebook 02: s = 1).
    assert not set(seeds) & {100003 * s + i for s in (1, 2, 3) for i in range(1000)}
    assert min(exp.obstacle_world_seeds()) == exp.TRAIN_SYNTH_SCENES  # they go on from the plain scenes
    with pytest.raises(ValueError, match="stays below 100"):
        exp.obstacle_world_seeds(exp.TRAIN_WORLD_SEED_LIMIT)


def test_obstacle_pose_looks_at_an_obstacle_from_the_path():
    from visnav import synth
    from visnav.experiments import closed_loop as cl

    world = synth.make_world(exp.obstacle_world_seeds(1)[0], "straight", size_m=24.0,
                             obstacles_per_10m=exp.TRAIN_OBSTACLE_DENSITY)
    rng = np.random.default_rng(0)
    seen = []
    for _ in range(4):
        pose = exp.obstacle_pose(world, rng)
        f = synth.render_frame(world, pose, rng=0, keep_linear=False)
        obst = cl.obstacle_mask(world, pose, f.camera)
        assert not (obst & f.path_mask).any()  # the truth excludes obstacles
        seen.append(int(obst.sum()))
    assert min(seen) > 0
    items = exp.obstacle_items(2)
    again = exp.obstacle_items(2)
    assert [it.split for it in items] == ["train", "train"] and exp.split_of("synth_obstacle") == "train"
    assert all(np.array_equal(a.rgb, b.rgb) and np.array_equal(a.truth, b.truth) for a, b in zip(items, again))


def test_hole_weight_weighs_non_road_between_road_of_a_row():
    truth = np.zeros((240, 320), bool)
    truth[120:, 40:280] = True
    truth[150:180, 140:180] = False  # a puddle on the road
    truth[200:, 40:60] = False  # verge at the road's edge: not between road pixels
    rgb = np.full((240, 320, 3), 128, np.uint8)
    item = exp.Item("toy", "hole", rgb, truth, None, "train")
    _, y, plain = exp._net_arrays([item])
    _, y2, weighted = exp._net_arrays([item], hole_weight=3.0)
    np.testing.assert_array_equal(y, y2)
    assert set(np.unique(plain)) == {1.0}
    hole = weighted[0] == 3.0
    rows, cols = np.nonzero(hole)
    assert hole.any() and rows.min() >= 150 // 2 - 1 and rows.max() < 180 // 2 + 1
    assert cols.min() >= 140 // 2 - 1 and cols.max() < 180 // 2 + 1
    assert set(np.unique(weighted[0][~hole])) == {1.0}
    with pytest.raises(ValueError, match="hole_weight must be a positive number, got 0"):
        exp.fit_road_net([item], hole_weight=0.0)


def test_pool_frames_join_each_pass_a_few_at_a_time():
    pytest.importorskip("torch")
    items = _tiny_items()
    kw = dict(epochs=2, batch=2, widths=(4, 8, 8, 4), seed=1)
    a = exp.fit_road_net(items[:1], pool=items[1:], pool_per_pass=1, **kw)
    b = exp.fit_road_net(items[:1], pool=items[1:], pool_per_pass=1, **kw)
    assert a.info["train_frames"] == 1 and a.info["pool_frames"] == 2 and a.info["pool_per_pass"] == 1
    assert exp.training_options(1.0, 2, 0) == {} and exp.training_options(2.0, 2, 0) == {"hole_weight": 2.0}
    assert all(v.tobytes() == b.params[k].tobytes() for k, v in a.params.items())
    alone = exp.fit_road_net(items[:1], **kw)
    assert not np.array_equal(alone.params["e1.weight"], a.params["e1.weight"])
    with pytest.raises(ValueError, match=r"pool_per_pass must be in \[0, 2\]"):
        exp.fit_road_net(items[:1], pool=items[1:], pool_per_pass=3)
