"""Report helpers: thesis numbers, the claim verdicts, number formatting, prose, tables."""

import math

import pandas as pd
import pytest

from visnav import thesis
from visnav.experiments import claims, figure, fmt, paragraph, table_html
from visnav.metrics import bootstrap_mean_interval, clopper_pearson_interval, wilson_interval


def test_thesis_numbers_match_their_tables():
    assert thesis.value("theta_deg") == 43.58
    assert thesis.value("color_stage_ms") == pytest.approx(thesis.value("color_stage_s") * 1000)
    t2 = thesis.value("table2_matches")
    assert thesis.value("table2_gray_total") == 202 and thesis.value("table2_invariant_total") == 177
    assert thesis.value("table2_meets_or_exceeds") == pytest.approx(4 / 7)
    assert len(t2) == 7
    inv, col = thesis.value("table1_sad_invariant"), thesis.value("table1_sad_color")
    assert sum(a < b for a, b in zip(inv, col)) == thesis.value("table1_rows_invariant_below_color") == 9
    for n in thesis.NUMBERS.values():
        assert n.where and n.quote, n.key
    with pytest.raises(KeyError, match="no thesis number named 'nope'"):
        thesis.value("nope")


def test_every_claim_has_a_test_and_a_quote():
    for c in thesis.CLAIMS:
        assert c.quote and c.where and c.notebook.isdigit()
        assert claims.assess(c.key, {}).verdict == "not run"
    with pytest.raises(KeyError):
        claims.assess("no_such_claim", {})


def _f(**values):
    return {k: figure(v) for k, v in values.items()}


def test_claim_verdicts_follow_the_numbers():
    # The headline multilateration run is shown but not counted: only real visual odometry decides.
    head = _f(pose_gain_m=0.2, pose_gain_ci95_m=0.03, pose_rmse_filter_m=0.05, pose_rmse_odometry_m=0.25)
    assert claims.assess("filter_beats_odometry", {"06": head}).verdict == "not run"
    vo = {**head, **_f(vo_n_seeds=10, vo_sift_vo_pose_gain_m=0.05, vo_sift_vo_pose_gain_ci95_m=0.02,
                       vo_sift_vo_pose_rmse_filter_m=0.1, vo_sift_vo_pose_rmse_odometry_m=0.15,
                       keypoints_vo_pose_gain_m=-0.008, keypoints_vo_pose_gain_ci95_m=0.003,
                       keypoints_vo_pose_rmse_filter_m=0.0225, keypoints_vo_pose_rmse_odometry_m=0.0145)}
    f = claims.assess("filter_beats_odometry", {"06": vo})
    assert f.verdict == "partly" and "not counted" in f.measured and "10 seeds" in f.n
    # 13/20 vs 11/20, paired: not distinguishable.
    nav = {"08": _f(n_worlds=20, success_rate_invariant=0.65, success_rate_color=0.55,
                    discordant_invariant_only=4, discordant_color_only=2)}
    f = claims.assess("navigation_improves", nav)
    assert f.verdict == "not distinguishable" and "McNemar" in f.interval and f.n == "20 worlds"


@pytest.mark.parametrize("value, text", [(3102.333333, "3,102"), (0.046767, "0.0468"), (12, "12"),
                                         (None, ""), (float("nan"), ""), (-0.0, "0"), (1.0, "1"),
                                         (0.5396, "0.54"), (43.58, "43.6"), (2.5e-7, "2.5e-07"),
                                         ("flow (gray)", "flow (gray)"), (True, "yes")])
def test_fmt(value, text):
    assert fmt(value) == text


def test_table_html_blanks_missing_values_and_collapses_long_tables():
    df = pd.DataFrame({"a": [1.23456, math.nan], "thesis": [None, 5.0], "note": ["a long note " * 20, ""]})
    html = table_html(df, "caption")
    assert "None" not in html and "nan" not in html.lower() and "1.23" in html and "1.23456" not in html
    assert "a long note " * 20 in html.replace("&#x27;", "'")  # notes are never cut
    assert html.count('class="note"') == 2  # notes wrap
    labels = table_html(pd.DataFrame({"sequence": ["synthetic (seed 0)", "x" * 60]}))
    assert '<td class="short">synthetic (seed 0)</td>' in labels  # short labels stay on one line
    assert "<td>" + "x" * 60 + "</td>" in labels  # long text may wrap
    long = pd.DataFrame({"x": range(40)})
    html = table_html(long, "long", max_rows=10, summary=long.describe())
    assert "<details>" in html and "show all 40 rows" in html and "summary" in html


def test_paragraph_renders_figures_and_refuses_typed_numbers():
    figs = {"gain_m": figure(0.2241, "m"), "rate": figure(0.65)}
    p = paragraph("Gain {gain_m} m, success {rate:pct}; the claim {verdict}.", figs, verdict="holds")
    assert str(p) == "Gain 0.224 m, success 65 %; the claim holds."
    data, meta = p._repr_mimebundle_()
    assert meta["visnav_prose"]["values"]["gain_m:"]["text"] == "0.224"
    with pytest.raises(ValueError, match="contains a number"):
        paragraph("{w}", figs, w="3 of 4")
    with pytest.raises(ValueError, match="neither a key figure nor a word"):
        paragraph("{missing}", figs)


def test_binomial_intervals():
    lo, hi = wilson_interval(13, 20)
    assert lo < 0.65 < hi and hi - lo > 0.35  # 20 worlds: about +-0.2
    clo, chi = clopper_pearson_interval(13, 20)
    assert clo < lo and chi > hi  # the exact interval is the wider one
    assert clopper_pearson_interval(0, 10)[0] == 0.0 and clopper_pearson_interval(10, 10)[1] == 1.0
    with pytest.raises(ValueError, match="need 0 <= k <= n"):
        wilson_interval(5, 3)  # more successes than trials


def test_bench_help_lists_every_group(capsys):
    from visnav.benchmarks import SUITES
    from visnav.cli import main

    with pytest.raises(SystemExit):
        main(["bench", "--help"])
    out = capsys.readouterr().out
    for g in SUITES:
        assert f"\n  {g} " in out


def test_bootstrap_mean_interval_is_seeded_and_brackets_the_mean():
    d = [0.05, 0.2, -0.1, 0.3, 0.15, 0.0, 0.25]
    lo, hi = bootstrap_mean_interval(d, seed=3)
    assert lo < sum(d) / len(d) < hi and (lo, hi) == bootstrap_mean_interval(d, seed=3)
    assert min(d) <= lo and hi <= max(d)
    assert bootstrap_mean_interval([0.4]) == (0.4, 0.4)
    with pytest.raises(ValueError, match="finite"):
        bootstrap_mean_interval([0.1, math.nan])


def test_index_claim_table_gives_no_verdict_for_a_fast_run():
    from visnav.report_index import index_page

    figs = {k: figure(v) for k, v in dict(and_scenes=3, and_iou_and=0.7, and_iou_l2=0.6, and_iou_log_chroma=0.6,
                                           and_iou_gain_vs_l2=0.1, and_iou_gain_vs_l2_lo95=0.05,
                                           and_iou_gain_vs_l2_hi95=0.15, and_iou_gain_vs_log_chroma=0.1,
                                           and_iou_gain_vs_log_chroma_lo95=0.05,
                                           and_iou_gain_vs_log_chroma_hi95=0.15).items()}
    run = {"name": "01_color_invariance", "status": "ok", "overrides": {}, "figures": figs}
    fast = index_page([{**run, "parameters": {"fast": True}}])
    table = fast[fast.index("Thesis claim"):fast.index("<h2>Notebooks")]
    assert "fast setting: no verdict" in table and ">holds<" not in table
    assert "“The value of θ was chosen to be 43.58°" in table  # the quote verbatim, its maths shown
    full = index_page([{**run, "parameters": {"fast": False}}])
    table = full[full.index("Thesis claim"):full.index("<h2>Notebooks")]
    assert ">holds<" in table and "3 synthetic scenes" in table and "95 % paired bootstrap" in table


# ------------------------------------------------------------------ prose checks

#: Notebooks whose Markdown cells are checked for typed numbers (the lead extends this list
#: as the other notebooks are cleaned).
MARKDOWN_CHECKED = ("00_datasets", "01_color_invariance", "06_particle_filter", "07_path_planning")


def _nb(*cells):
    import nbformat

    nb = nbformat.v4.new_notebook()
    nb.cells = list(cells)
    return nb


def test_stray_numbers_keeps_references_and_catches_measurements():
    from visnav.experiments._report import number_words, stray_numbers

    text = ("On notebooks 04 and 05 (thesis 4.1.3, Table 2, Figures 17–19, eq 6) KITTI 06 frames 0-50 at "
            "240×320 and the thesis's 43.58° gave 0.86 % in 5 of 7 frames, 95 % interval.")
    assert stray_numbers(text) == ["0.86", "5", "7"]
    assert stray_numbers(text, allowed={"0.86 %", "5", "7"}) == []
    assert stray_numbers("`1 + gain * cost` and $r^{6/5}$") == []  # code and maths are not prose
    assert number_words("D* Lite is twice as fast, half as costly") == ["twice", "half as"]


def test_prose_problems_reads_markdown_cells_and_outputs():
    import nbformat

    from visnav.experiments._report import markdown_cell_problems, prose_problems

    p = paragraph("Gain {g} m.", {"g": figure(0.2241)})
    data, meta = p._repr_mimebundle_()
    good = nbformat.v4.new_output("display_data", data=data, metadata=meta)
    typed = nbformat.v4.new_output("display_data", data={"text/markdown": "The filter wins in 7 of 9 runs."})
    words = nbformat.v4.new_output("display_data", data=paragraph("It is twice as fast: {g}.", {"g": figure(2.0)})
                                   ._repr_mimebundle_()[0], metadata={"visnav_prose": {"values": {}}})
    code = nbformat.v4.new_code_cell("x")
    code.outputs = [good, typed, words]
    nb = _nb(nbformat.v4.new_markdown_cell("## Method (thesis 5.4)\n\nOnly 2-3 keypoints, ~50-100 matches."), code)
    assert markdown_cell_problems(nb) == ["Markdown cell 0: typed numbers ['2', '3', '50', '100']"]
    problems = prose_problems(nb, {"g": figure(0.2241)})
    assert any("7" in x and "not rendered from figures" in x for x in problems)
    assert any("number words" in x for x in problems)
    assert not any("'0.224'" in x for x in problems)  # the rendered figure is fine
    assert any("cell 1: numbers typed into the prose ['2']" == x for x in problems)  # no record of its 2
    wrong = prose_problems(_nb(code), {"g": figure(0.9)})
    assert any("not as the JSON has it" in x for x in wrong)


@pytest.mark.parametrize("name", MARKDOWN_CHECKED)
def test_committed_markdown_types_no_measured_number(name):
    import nbformat

    from visnav.experiments._report import markdown_cell_problems

    root = __import__("pathlib").Path(__file__).resolve().parents[1]
    nb = nbformat.read(str(root / "notebooks" / f"{name}.ipynb"), as_version=4)
    assert markdown_cell_problems(nb) == []


def _executed_reports():
    import os
    from pathlib import Path

    folder = os.environ.get("VISNAV_PROSE_REPORTS", "")
    return Path(folder) if folder and Path(folder).is_dir() else None


@pytest.mark.skipif(_executed_reports() is None,
                    reason="set VISNAV_PROSE_REPORTS to a folder of executed reports (fast or full setting)")
@pytest.mark.parametrize("name", MARKDOWN_CHECKED)
def test_executed_prose_quotes_only_its_figures(name):
    import json

    import nbformat

    from visnav.experiments._report import prose_problems

    folder = _executed_reports()
    path = folder / f"{name}.ipynb"
    if not path.exists():
        pytest.skip(f"{name} is not in {folder}")
    figures = json.loads((folder / f"{name}.json").read_text())["figures"]
    assert prose_problems(nbformat.read(str(path), as_version=4), figures) == []


def test_paired_tests_and_interval_words():
    from visnav.metrics.stats import (binomial_test, interval_verdict, mcnemar_exact, paired_bootstrap_interval,
                                      sign_test)

    a, b = [0.8, 0.7, 0.9, 0.6, 0.75], [0.6, 0.65, 0.7, 0.55, 0.7]
    d, lo, hi = paired_bootstrap_interval(a, b, seed=1)
    assert lo <= d <= hi and lo > 0 and d == pytest.approx(0.11)  # every pair favours a
    assert paired_bootstrap_interval(a, b, seed=1) == (d, lo, hi)  # seeded
    with pytest.raises(ValueError, match="as many values"):
        paired_bootstrap_interval(a, b[:3])
    assert mcnemar_exact(0, 0) == 1.0 and mcnemar_exact(10, 0) == pytest.approx(2 * 0.5**10)
    assert mcnemar_exact(3, 5) == mcnemar_exact(5, 3) > 0.05  # symmetric, undecided
    assert sign_test(9, 0) < 0.01 and binomial_test(4, 7) == pytest.approx(1.0)
    assert interval_verdict(0.1, 0.3) == "higher" and interval_verdict(-0.3, -0.1) == "lower"
    assert interval_verdict(-0.1, 0.1) == "not distinguishable"
    with pytest.raises(ValueError, match="low <= high"):
        interval_verdict(0.3, 0.1)


def test_and_interval_figures_pair_the_scenes():
    from visnav.experiments import color_invariance as ci

    rows = []
    for s in range(6):
        for m, iou in (("l2", 0.6 + 0.01 * s), ("log_chroma", 0.5), ("and", 0.7 + 0.01 * s)):
            rows.append({"scene": s, "model": m, "iou": iou, "false_path_share": 0.1, "path_recall": 0.9, "blobs": 3})
    figs = ci.and_interval_figures(pd.DataFrame(rows))
    assert figs["and_iou_gain_vs_l2"]["value"] == pytest.approx(0.1)
    # the same gain on every scene: the paired interval is that gain exactly (up to float rounding)
    assert figs["and_iou_gain_vs_l2_lo95"]["value"] == pytest.approx(0.1)
    assert figs["and_iou_gain_vs_log_chroma_lo95"]["value"] > 0.1


def test_truth_goal_lies_on_the_true_path_whatever_the_detector():
    import numpy as np

    from visnav.experiments import planning as pe

    truth = np.zeros((40, 30), bool)
    truth[10:, 12:18] = True
    r, c = pe.truth_goal(truth)
    assert truth[r, c] and 10 <= r < 40 and 12 <= c < 18
    assert pe.truth_goal(np.zeros((5, 5), bool)) is None
