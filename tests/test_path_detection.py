"""Tests of experiment 02's split, truth rule, tuning guard and computed prose."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from visnav import datasets
from visnav.experiments import path_detection as exp


def test_split_is_by_sequence_and_defined_once():
    assert exp.split_of("camvid_0016E5") == "train" and exp.split_of("camvid_0001TP") == "train"
    assert exp.split_of("camvid_0006R0") == "test"
    assert exp.split_of("kitti_road") == exp.split_of("diplodoc") == exp.split_of("synth") == "test"
    assert exp.split_of("synth_train") == "train"
    items = exp.real_items(fast=True)
    assert {it.set for it in items if it.split == "train"} == {"camvid_0016E5", "camvid_0001TP"}
    assert {it.set for it in items if it.split == "test"} == {"kitti_road", "diplodoc"}
    table = exp.split_table(items)
    assert table.loc["kitti_road", "split"] == "held out" and table.loc["camvid_0016E5", "split"] == "train"


def test_one_truth_rule_leaves_camvid_unlabelled_out():
    s = datasets.load("camvid_shadows")["0001TP_008910"]
    valid = exp.truth_valid("camvid_shadows", s)
    unl = datasets.CAMVID_CLASSES.index("Unlabelled")
    assert np.array_equal(~valid, np.asarray(s.meta["labels"]) == unl) and (~valid).any()
    from visnav.experiments import sweeps

    rgb, truth, v = sweeps.truth_frames("camvid_shadows")[0]
    first = exp.real_items()[0]  # the same loader and rule at the working size
    assert v.shape == first.valid.shape


def test_tune_refuses_held_out_items():
    held = exp.real_items(split="test")[:1]
    with pytest.raises(ValueError, match="tune must only see training items; got held-out ones: "):
        exp.tune(held, which=("trapezoid",))


def test_tune_picks_the_best_grid_point_on_training_items():
    items = exp.real_items(fast=True, split="train")
    out = exp.tune(items, which=("invariant",))
    assert out.loc["invariant", "points"] == len(exp.TUNE_GRIDS["invariant"]["k"])
    assert out.loc["invariant", "chosen"]["k"] in exp.TUNE_GRIDS["invariant"]["k"]


def _margins(best_kitti: float) -> pd.DataFrame:
    return pd.DataFrame([
        {"set": "kitti_road", "split": "held out", "frames": 2, "iou_best": best_kitti, "iou_trapezoid": 0.5,
         "iou_invariant": 0.4, "iou_random_walker": 0.3, "best_minus_trapezoid": best_kitti - 0.5,
         "frames_best_better_than_trapezoid": 2, "best_minus_trapezoid_lo95": best_kitti - 0.6,
         "best_minus_trapezoid_hi95": best_kitti - 0.4},
        {"set": "synth", "split": "held out", "frames": 4, "iou_best": 0.9, "iou_trapezoid": 0.5,
         "iou_invariant": 0.85, "iou_random_walker": 0.6, "best_minus_trapezoid": 0.4,
         "frames_best_better_than_trapezoid": 4, "best_minus_trapezoid_lo95": 0.3, "best_minus_trapezoid_hi95": 0.5},
    ]).set_index("set")


def _holdout(best_b: float) -> pd.DataFrame:
    return pd.DataFrame([
        {"held_out_sequence": "A", "iou_best": 0.9, "iou_trapezoid": 0.7, "iou_wide_best": 0.5,
         "iou_wide_trapezoid": 0.4},
        {"held_out_sequence": "B", "iou_best": best_b, "iou_trapezoid": 0.55, "iou_wide_best": 0.5,
         "iou_wide_trapezoid": 0.4},
    ]).set_index("held_out_sequence")


def _quotes_only_figures(prose, figs) -> None:
    """Every field the paragraph printed is a figure, printed as render_value prints it."""
    from visnav.experiments._report import render_value

    assert prose.values
    for q in prose.values.values():
        assert render_value(figs[q["key"]]["value"], q["spec"]) == q["text"] and q["text"] in str(prose)


def test_results_paragraph_verdicts_follow_the_numbers():
    for v, word in ((0.9, "met"), (0.6, "not met")):
        m = _margins(v)
        figs = exp.margin_figures(m, synth_seed=1)
        prose = exp.results_paragraph(m, figs)
        text = str(prose)
        assert f"target of 0.8 is **{word}**" in text
        assert f"best {v:g}" in text and "at least the thesis detector's 0.85" in text
        assert f"{abs(v - 0.5):g} above the trapezoid (0.5; 95 % bootstrap interval" in text
        _quotes_only_figures(prose, figs)
    # The margin target: 0.9 - 0.5 clears 0.15 on the one real held-out set, 0.6 - 0.5 does not.
    assert "above the trapezoid on each real held-out set is **met**" in str(
        exp.results_paragraph(_margins(0.9), exp.margin_figures(_margins(0.9), 1)))
    assert "above the trapezoid on each real held-out set is **not met**" in str(
        exp.results_paragraph(_margins(0.6), exp.margin_figures(_margins(0.6), 1)))


def test_results_paragraph_states_the_cross_sequence_verdicts():
    figs = {**exp.margin_figures(_margins(0.9), 1), **exp.holdout_figures(_holdout(0.6))}
    prose = exp.results_paragraph(_margins(0.9), figs)
    text = str(prose)
    assert "camvid_A 0.9 (0.2 above the trapezoid's 0.7: margin target met)" in text
    assert "camvid_B 0.6 (0.05 above the trapezoid's 0.55: margin target not met)" in text
    assert "3.3:1 camera 0.5 against the trapezoid's 0.4" in text
    assert "Their mean, 0.75, is **below** the 0.8 target" in text
    _quotes_only_figures(prose, figs)
    figs.update(exp.holdout_figures(_holdout(0.8)))
    assert "Their mean, 0.85, is **at or above**" in str(exp.results_paragraph(_margins(0.9), figs))


def test_invariance_verdict_from_the_ablation():
    ab = pd.DataFrame([{"set": "a", "camera_theta_deg": 40.0, "and_43.58": 0.7, "l2_only": 0.6,
                        "chroma_only_43.58": 0.5, "and_camera": 0.65, "chroma_only_camera": 0.4,
                        "and_swept": 0.7, "rgb (no invariance)": 0.5, "trapezoid": 0.6, "verdict": "helped"}]
                      ).set_index("set")
    prose = exp.invariance_paragraph(ab)
    text = str(prose)
    assert "helped the thesis's procedure on 1 of 1 sets" in text and "**helped**" in text
    assert "margin 0.02 IoU" in text and "the thesis detector 0.7 against 0.5 on RGB" in text
    assert "the camera's angle (40 deg) gives 0.65" in text
    _quotes_only_figures(prose, exp.ablation_figures(ab))


def _toy_item(h: int = 60, w: int = 80) -> exp.Item:
    yy, xx = np.mgrid[0:h, 0:w]
    truth = (yy >= h // 2) & (np.abs(xx - w / 2) <= (yy - h / 2) * 1.2 + 2)
    rgb = np.where(truth[..., None], [120, 120, 120], [60, 140, 40]).astype(np.uint8)
    return exp.Item("toy", "t", rgb, truth, None, "train")


def test_camera_view_keeps_the_far_end_of_the_road_where_asked():
    it = _toy_item()
    wide = exp.camera_view(it, 3.3, horizon_at=0.45)
    assert wide.rgb.shape == it.rgb.shape and wide.truth.shape == it.truth.shape and wide.valid.all()
    top = np.flatnonzero(wide.truth.any(axis=1))[0]
    assert abs(top / it.truth.shape[0] - 0.45) < 0.06
    # Colour and truth move together: road pixels are road-gray (but for the blended edge).
    assert (wide.rgb[wide.truth] == 120).all(axis=1).mean() > 0.8
    assert (wide.rgb[~wide.truth] == 120).all(axis=1).mean() < 0.05
    m = exp.camera_view(it, 4 / 3, mirror=True, horizon_at=0.5)
    assert np.array_equal(m.truth, exp.camera_view(it, 4 / 3, horizon_at=0.5).truth[:, ::-1])
    with pytest.raises(ValueError, match="aspect must be in \\[1, 10\\]"):
        exp.camera_view(it, 0.5)


def test_augment_item_is_seeded_and_keeps_truth_and_colour_aligned():
    it = _toy_item()
    a = exp.augment_item(it, np.random.default_rng(3))
    b = exp.augment_item(it, np.random.default_rng(3))
    assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.truth, b.truth)
    outs = [exp.augment_item(it, np.random.default_rng(s)) for s in range(12)]
    assert len({o.rgb.tobytes() for o in outs}) == 12
    for o in outs:
        assert o.rgb.dtype == np.uint8 and o.truth.shape == it.truth.shape and o.valid.all()
        # Road and grass stay told apart by their green-minus-red (gains, gamma and shadows move both).
        gr = o.rgb[..., 1].astype(int) - o.rgb[..., 0].astype(int)
        assert np.median(gr[~o.truth]) > np.median(gr[o.truth]) + 20


def test_shipped_road_model_has_the_structure_the_train_command_builds():
    from visnav import segment as sg

    shipped = sg.default_road_model()
    built = exp.build_road_model(fast=True)  # the train command's code path on a small split
    assert shipped.features == built.features == sg.ROAD_FEATURES
    assert shipped.cell == built.cell and shipped.balanced is built.balanced is True
    assert [W.shape for W in shipped.weights] == [W.shape for W in built.weights]
    assert set(built.info) <= set(shipped.info)
    assert shipped.info["command"] == "python -m visnav.experiments.path_detection train"
    assert shipped.info["augmented_copies"] == exp.TRAIN_AUGMENTATIONS
    assert shipped.info["train_frames"] == len(exp.train_items())


def test_geometry_paragraph_verdicts_follow_the_numbers():
    b = exp.GEOMETRIC_BASE  # the map geometric refines: the road MLP, best or not
    m = _margins(0.6).assign(iou_geometric=[0.7, 0.85], **{f"geometric_minus_{b}": [0.1, -0.05],
                                                           f"frames_geometric_better_than_{b}": [2, 1]})
    h = _holdout(0.6).assign(iou_geometric=[0.95, 0.55], iou_wide_geometric=[0.45, 0.45])
    if b != "best":  # the MLP's columns, with best's numbers
        m = m.assign(**{f"iou_{b}": m["iou_best"]})
        h = h.assign(**{f"iou_{b}": h["iou_best"], f"iou_wide_{b}": h["iou_wide_best"]})
    figs = {**exp.margin_figures(m, 1), **exp.holdout_figures(h)}
    prose = exp.geometry_paragraph(m, figs)
    text = str(prose)
    assert f"on the frames themselves `geometric` scores 0.75 against `{b}`'s 0.75 (the geometry **changes nothing**)" in text
    assert f"on the KITTI-like view `geometric` scores 0.45 against `{b}`'s 0.5 (the geometry **costs**)" in text
    assert "kitti_road 0.7 against 0.6 (better)" in text and "synth 0.85 against 0.9 (worse)" in text
    _quotes_only_figures(prose, figs)
    h2 = h.assign(iou_geometric=[0.95, 0.65])
    assert "(the geometry **adds**)" in str(exp.geometry_paragraph(m, {**figs, **exp.holdout_figures(h2)}))


def test_geometry_paragraph_decides_the_network_by_every_protocol_number():
    ref, pla = exp.CNN_GEOMETRY_PAIR  # (refined, plain): one of them is best
    m = _margins(0.6).assign(**{f"iou_{exp.CNN_OTHER}": [0.65, 0.9],
                                f"{ref}_minus_{pla}": [0.05, 0.0] if ref == "best" else [-0.05, 0.0],
                                f"frames_{ref}_better_than_{pla}": [1, 0]})

    def run(refined, plain):
        h = _holdout(0.6)
        cols = {f"iou_{ref}": [refined[0], refined[1]], f"iou_wide_{ref}": [refined[2], refined[3]],
                f"iou_{pla}": [plain[0], plain[1]], f"iou_wide_{pla}": [plain[2], plain[3]]}
        h = h.assign(**cols)
        figs = {**exp.margin_figures(m, 1), **exp.holdout_figures(h)}
        prose = exp.geometry_paragraph(m, figs)
        _quotes_only_figures(prose, figs)
        return str(prose)

    # Better on three numbers, the same on the fourth, better on the mean: the rule holds.
    text = run([0.8, 0.7, 0.6, 0.5], [0.7, 0.7, 0.55, 0.45])
    assert "at least as good on 4 of the 4 numbers, with a mean of 0.65 against 0.6" in text
    assert "**holds**" in text and "camvid_A: on the frames themselves 0.8 against 0.7 (**adds** +0.1)" in text
    assert "on the KITTI-like view 0.6 against 0.55 (**adds** +0.05)" in text
    assert "camvid_B: on the frames themselves 0.7 against 0.7 (**changes nothing** 0)" in text
    assert ("as the rule asks" in text) is exp.CNN_REFINES
    # Much better on the mean, but it costs one number: the rule does not hold.
    text = run([0.9, 0.69, 0.7, 0.6], [0.7, 0.7, 0.55, 0.45])
    assert "at least as good on 3 of the 4 numbers" in text and "**does not hold**" in text
    assert "camvid_B: on the frames themselves 0.69 against 0.7 (**costs** -0.01)" in text
    assert ("as the rule asks" in text) is (not exp.CNN_REFINES)
    assert "kitti_road" in text and "(never used to choose anything)" in text


def test_geometry_grid_scores_are_the_detectors_masks():
    from visnav import segment as sg
    from visnav.metrics import mask_scores

    frames = exp.real_items(fast=True, split="train")[:3]
    held = {"a": [(it, sg.road_net_probability(it.rgb)) for it in frames]}
    grid = {"min_support": [0.0, 5.0], "edge_weight": [0.02], "level": [0.4, 0.6], "weight": [0.3]}
    table = exp.geometry_grid_scores(held, grid)
    assert len(table) == 4 and list(table.columns) == [*grid, "a"]
    for _, row in table.iterrows():
        p = {k: row[k] for k in grid}
        want = np.mean([mask_scores(sg.detect_path_cnn(it.rgb, geometry=True, **p).mask, it.truth, it.valid)["iou"]
                        for it in frames])
        assert row["a"] == pytest.approx(want, abs=1e-12)
    plain = exp.unrefined_scores(held)["a"]  # min_support 5: no frame's vanishing point is trusted
    assert (table.loc[table["min_support"] == 5.0, "a"] == plain).all()
    assert plain == pytest.approx(np.mean([mask_scores(sg.detect_path_cnn(it.rgb, geometry=False).mask, it.truth,
                                                       it.valid)["iou"] for it in frames]))
    with pytest.raises(ValueError, match="grid must vary exactly"):
        exp.geometry_grid_scores(held, {"weight": [0.2]})


def test_guarded_geometry_choice_never_costs_a_set():
    from visnav import segment as sg

    frames = exp.real_items(fast=True, split="train")
    held = {s: [(it, sg.road_net_probability(it.rgb)) for it in frames if it.set == s]
            for s in ("camvid_0016E5", "camvid_0001TP")}
    grid = {"min_support": [0.0], "edge_weight": [0.0, 0.05], "level": [0.3, 0.7], "weight": [0.2, 0.5]}
    out = exp._choose_geometry(held, grid, guarded=True)
    table = exp.geometry_grid_scores(held, grid)
    plain = out["unrefined_iou"]
    ok = (table[list(held)] >= pd.Series({s: plain[s] for s in held}) - 1e-12).all(axis=1)
    if ok.any():
        assert all(out["set_iou"][s] >= plain[s] - 1e-12 for s in held)
        assert out["iou"] == pytest.approx(table[ok][list(held)].mean(axis=1).max())
    assert out["adopted"] == (bool(ok.any()) and out["iou"] > plain["mean"] + 1e-12)
    assert set(out["chosen"]) == set(grid)


def test_synth_half_split_trains_on_the_other_half_and_round_trips(tmp_path):
    pytest.importorskip("torch")  # trains road networks: the train extra
    table = exp.synth_half_split(fast=True)  # 4 scenes, two passes: the command's code path, small
    assert list(table.index) == ["first", "second"] and list(table["scenes"]) == ["0-1", "2-3"]
    assert (table["frames"] == 2).all()
    cols = [c for c in table if c.startswith("iou_")]
    assert {"iou_best", "iou_learned", f"iou_{exp.CNN_OTHER}", "iou_trapezoid", "iou_invariant"} <= set(cols)
    assert ((table[cols] >= 0) & (table[cols] <= 1)).all().all()
    path = exp.write_half_split(table, tmp_path / "hs.csv", minutes=0.1)
    back, settings = exp.load_half_split(path)
    assert settings == exp.half_split_settings() and not list(tmp_path.glob("*.tmp"))
    assert np.allclose(back[cols].to_numpy(), table[cols].to_numpy(), atol=1e-6)
    with pytest.raises(FileNotFoundError, match="write it with python -m visnav.experiments.path_detection half-split"):
        exp.load_half_split(tmp_path / "none.csv")
    (tmp_path / "bad.csv").write_text("held_out_half,iou_best\nfirst,0.5\n")
    with pytest.raises(ValueError, match="has no '# settings: ' line"):
        exp.load_half_split(tmp_path / "bad.csv")
    (tmp_path / "one.csv").write_text('# settings: {}\nheld_out_half,iou_best\nfirst,0.5\n')
    with pytest.raises(ValueError, match="must hold two halves with an iou_best column, got 1 rows"):
        exp.load_half_split(tmp_path / "one.csv")


def test_the_recorded_half_split_is_of_the_current_settings():
    table, settings = exp.load_half_split()  # docs/synth_half_split.csv, written by its command
    assert settings == exp.half_split_settings(), f"stale record: rerun {exp.HALF_SPLIT_COMMAND}"
    assert list(table.index) == ["first", "second"]
    assert table["frames"].sum() == exp.TRAIN_SYNTH_SCENES
    assert ((table.filter(like="iou_") > 0) & (table.filter(like="iou_") <= 1)).all().all()


def test_half_split_paragraph_verdicts_follow_the_numbers():
    half = pd.DataFrame([{"held_out_half": "first", "frames": 12, "iou_best": 0.9, "iou_learned": 0.8,
                          f"iou_{exp.CNN_OTHER}": 0.95, "iou_trapezoid": 0.5, "iou_invariant": 0.7},
                         {"held_out_half": "second", "frames": 12, "iou_best": 0.7, "iou_learned": 0.8,
                          f"iou_{exp.CNN_OTHER}": 0.75, "iou_trapezoid": 0.5, "iou_invariant": 0.7}]
                        ).set_index("held_out_half")
    figs = exp.half_split_figures(half)
    prose = exp.half_split_paragraph(figs)
    text = str(prose)
    assert "`best` scores 0.9 and 0.7 on the two halves, a mean of 0.8" in text
    assert "`learned` 0.8 (`best` **level with**)" in text and "the trapezoid 0.5 (`best` **above**)" in text
    assert f"`{exp.CNN_OTHER}` 0.85 (`best` **below**)" in text and "seed-0 scenes" in text
    _quotes_only_figures(prose, figs)


def test_half_split_command_refuses_a_missing_folder_before_training(tmp_path, capsys):
    assert exp._main(["half-split", "--out", str(tmp_path / "no" / "hs.csv")]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "does not exist" in err and "Traceback" not in err
