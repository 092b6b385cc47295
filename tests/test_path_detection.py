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
         "iou_invariant": 0.4, "iou_random_walker": 0.3},
        {"set": "synth", "split": "held out", "frames": 4, "iou_best": 0.9, "iou_trapezoid": 0.5,
         "iou_invariant": 0.85, "iou_random_walker": 0.6},
    ]).set_index("set")


def test_results_paragraph_verdicts_follow_the_numbers():
    for v, word in ((0.9, "met"), (0.6, "not met")):
        m = _margins(v)
        figs = {"iou_best_real_held_out": {"value": v}}
        text = exp.results_paragraph(m, figs)
        assert f"target of 0.80 is **{word}**" in text
        assert f"best {v:.3f}" in text and "at least the thesis detector's 0.850" in text


def test_invariance_verdict_from_the_ablation():
    ab = pd.DataFrame([{"set": "a", "camera_theta_deg": 40.0, "and_43.58": 0.7, "l2_only": 0.6,
                        "chroma_only_43.58": 0.5, "and_camera": 0.65, "chroma_only_camera": 0.4,
                        "and_swept": 0.7, "rgb (no invariance)": 0.5, "trapezoid": 0.6, "verdict": "helped"}]
                      ).set_index("set")
    text = exp.invariance_paragraph(ab)
    assert "helped the thesis's procedure on 1 of 1 sets" in text and "**helped**" in text
