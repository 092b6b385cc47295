"""The BLAS-configuration check: tolerance rules and the figure-by-figure comparison."""

from __future__ import annotations

import pytest

from visnav import stability as st


def test_every_figure_finds_a_rule_and_timings_are_not_judged():
    assert st.tolerance_for("01_color_invariance/time_per_frame_ms").compare is False
    assert st.tolerance_for("02_path_detection/ms_per_frame_best").compare is False
    assert st.tolerance_for("07_path_planning/replan_speedup").compare is False
    assert st.tolerance_for("02_path_detection/sad_best_mean").abs == 2.0
    assert st.tolerance_for("08_closed_loop/success_rate_best").pattern.startswith("^08")
    assert st.tolerance_for("02_path_detection/iou_best_kitti").pattern == ""
    with pytest.raises(ValueError, match="no tolerance rule"):
        st.tolerance_for("x", [st.Tolerance("^y", 0, 0, "")])


def test_comparison_separates_identical_within_beyond_and_missing():
    a = {"02_x/iou": 0.5, "02_x/n": 10, "02_x/name": "cnn", "02_x/only_a": 1.0,
         "02_x/near": 1.0, "02_x/time_ms": 3.0, "08_closed_loop/success_rate_best": 0.80}
    b = {"02_x/iou": 0.5, "02_x/n": 11, "02_x/name": "cnn", "02_x/near": 1.0 + 1e-9,
         "02_x/time_ms": 9.0, "08_closed_loop/success_rate_best": 0.70}
    rows = {r.key: r for r in st.compare_figures(a, b)}
    assert rows["02_x/iou"].status == "identical"
    assert rows["02_x/name"].status == "identical"
    assert rows["02_x/near"].status == "within"  # 1e-9 < 1e-6 relative
    assert rows["02_x/n"].status == "beyond"  # counts move by whole units
    assert rows["02_x/only_a"].status == "missing"
    assert rows["02_x/time_ms"].status == "not compared"
    assert rows["08_closed_loop/success_rate_best"].status == "within"  # 0.10 <= 0.15
    order = [r.status for r in st.compare_figures(a, b)]
    assert order.index("beyond") < order.index("within") < order.index("identical")


def test_strings_and_bools_must_agree_exactly():
    rows = st.compare_figures({"00_a/v": "holds", "00_a/b": True}, {"00_a/v": "partly", "00_a/b": False})
    assert {r.status for r in rows} == {"beyond"}


def test_markdown_table_lists_what_moved_and_counts_the_rest():
    rows = st.compare_figures({"02_x/a": 1.0, "02_x/b": 2.0, "03_y/c": 3.0},
                              {"02_x/a": 1.0, "02_x/b": 2.5, "03_y/c": 3.0})
    text = st.markdown_table(rows, st.CONFIGURATIONS[:2], {"A": "Haswell, 1 thread(s)"}, "# t")
    assert "`02_x/b`" in text and "beyond" in text
    assert "`02_x/a`" not in text  # identical figures are only counted
    assert "| 02_x | 1 | 0 | 1 |" in text and "| 03_y | 1 | 0 | 0 |" in text
    assert "Haswell, 1 thread(s)" in text


def test_configuration_sets_and_unsets_variables():
    c = st.Configuration("X", "", {"OPENBLAS_CORETYPE": None, "OPENBLAS_NUM_THREADS": "1"})
    env = c.environment({"OPENBLAS_CORETYPE": "Haswell", "PATH": "/bin"})
    assert env == {"PATH": "/bin", "OPENBLAS_NUM_THREADS": "1"}
