"""The held-out, ablation and adaptation tables of the road network (notebook 02)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from visnav import segment as sg
from visnav.experiments import path_detection as exp
from visnav.experiments import road_study as rs


def test_heldout_table_scores_every_real_held_out_set_with_intervals():
    t = rs.heldout_table()
    assert list(t.index) == ["kitti_road", "diplodoc"]
    held = exp.real_items(split="test")
    for s, r in t.iterrows():
        assert r["frames"] == sum(it.set == s for it in held)
        for m in ("best", "trained_trapezoid", "fixed_trapezoid"):
            assert r[f"{m}_lo95"] <= r[f"iou_{m}"] <= r[f"{m}_hi95"]
        strong = max(r["iou_trained_trapezoid"], r["iou_fixed_trapezoid"])
        assert abs(r["best_minus_stronger_trapezoid"] - (r["iou_best"] - strong)) < 1e-12
        assert r["meets_iou_target"] == (r["iou_best"] >= rs.TARGET_IOU)
        assert r["meets_margin_target"] == (r["best_minus_stronger_trapezoid"] >= rs.TARGET_MARGIN)
    # The fixed trapezoid is the prior shape at its defaults, whatever the image.
    rgb = np.zeros((240, 320, 3), np.uint8)
    np.testing.assert_array_equal(rs.fixed_trapezoid(rgb).mask, sg.trapezoid_mask(rgb.shape))


def _adaptation(before, after):
    n = len(before)
    return pd.DataFrame({"set": ["x"] * n, "frame": [f"f{i}" for i in range(n)], "iou_before": before,
                         "iou_after": after, "iou_trapezoid": [0.5] * n})


def test_adaptation_verdicts_follow_the_interval_and_the_paragraph_quotes_figures():
    up = rs.adaptation_summary(_adaptation([0.5, 0.6, 0.55, 0.52], [0.7, 0.75, 0.72, 0.71]))
    assert up.loc["x", "verdict"] == "better" and up.loc["x", "change_lo95"] > 0
    mixed = rs.adaptation_summary(_adaptation([0.5, 0.6, 0.55, 0.52], [0.7, 0.4, 0.72, 0.31]))
    assert mixed.loc["x", "verdict"] == "not distinguishable"
    down = rs.adaptation_summary(_adaptation([0.7, 0.75, 0.72, 0.71], [0.5, 0.6, 0.55, 0.52]))
    assert down.loc["x", "verdict"] == "worse"
    held = pd.DataFrame([{"set": "kitti_road", "frames": 2, "iou_best": 0.9, "best_lo95": 0.88, "best_hi95": 0.92,
                          "iou_trained_trapezoid": 0.6, "iou_fixed_trapezoid": 0.7,
                          "best_minus_stronger_trapezoid": 0.2, "meets_iou_target": True,
                          "meets_margin_target": True}]).set_index("set")
    abl = pd.DataFrame([{"variant": "v", "held_out_sequence": "0016E5", "frames": 3, "iou_best": 0.8}])
    figs = rs.key_figures(held, abl, up)
    assert figs["heldout_kitti_road_iou_best"]["value"] == 0.9
    assert figs["cnn_ablation_v_0016E5_iou_best"]["value"] == 0.8
    text = str(rs.targets_paragraph(held, up, figs))
    assert "**meets** the 0.85 target" in text and "**better**" in text


def test_cross_sequence_table_refuses_a_network_of_the_wrong_fold():
    net = sg.default_road_net()
    with pytest.raises(ValueError, match="was not trained without it"):
        rs.cross_sequence_table({"v": {q: net for q in exp.TRAIN_CAMVID_SEQUENCES}}, fast=True)


def test_records_are_written_atomically_and_a_missing_one_is_named(tmp_path):
    t = pd.DataFrame({"a": [1.0, 2.0]})
    rs.write_record(t, tmp_path / "r.csv")
    assert rs.load_record(tmp_path / "r.csv")["a"].tolist() == [1.0, 2.0] and not list(tmp_path.glob("*.tmp"))
    with pytest.raises(FileNotFoundError, match="write it with python -m visnav.experiments.road_study"):
        rs.load_record(tmp_path / "none.csv")


def test_the_committed_records_hold_both_sequences_of_each_variant():
    abl = rs.load_record(rs.ABLATION_RECORD)
    for _, g in abl.groupby("variant"):
        assert sorted(g["held_out_sequence"]) == sorted(exp.TRAIN_CAMVID_SEQUENCES)
    frames = dict(zip(abl["held_out_sequence"], abl["frames"]))
    cam = exp.camvid_train_items()
    assert frames == {q: sum(it.set == f"camvid_{q}" for it in cam) for q in exp.TRAIN_CAMVID_SEQUENCES}
    ad = rs.load_record(rs.ADAPTATION_RECORD)
    assert set(ad["set"]) == {"kitti_road", "synth_new_camera"}
    assert ((ad[["iou_before", "iou_after"]] >= 0) & (ad[["iou_before", "iou_after"]] <= 1)).all().all()


def test_ablation_verdicts_need_intervals_apart():
    rows = [{"variant": "frames_77", "held_out_sequence": "A", "frames": 3, "iou_best": 0.7, "best_lo95": 0.68,
             "best_hi95": 0.72},
            {"variant": "more", "held_out_sequence": "A", "frames": 3, "iou_best": 0.8, "best_lo95": 0.78,
             "best_hi95": 0.82},
            {"variant": "close", "held_out_sequence": "A", "frames": 3, "iou_best": 0.71, "best_lo95": 0.69,
             "best_hi95": 0.73}]
    abl = pd.DataFrame(rows)
    empty = pd.DataFrame(columns=["frames"])
    figs = rs.key_figures(empty, abl, empty)
    text = str(rs.ablation_paragraph(abl, figs))
    assert "`more` scores 0.800 on A against 0.700 (**higher**)" in text or "(**higher**)" in text
    assert "`close`" in text and "(**not distinguishable**)" in text
