"""Damaged notebooks, damaged key figures and damaged records in reproduce and sweep."""

from __future__ import annotations

import json
import warnings

import pytest

from visnav import reproduce as rp
from visnav import sweep
from visnav._io import write_json
from visnav.cli import main

from conftest import write_notebook as _nb


def _strict(text: str):
    """json.loads that refuses NaN / Infinity, as browsers and jq do."""
    def bad(token):
        raise ValueError(f"not JSON: {token}")
    return json.loads(text, parse_constant=bad)


_GOOD = ("from visnav.experiments import figure, write_figures\n"
         "write_figures('{name}', {{}}, {{'n': figure(1, thesis=2)}}, figures_path or None)\n")


def _raw(text: str) -> str:
    return f"open(figures_path, 'w').write({text!r})\n"


@pytest.mark.slow
def test_damaged_key_figures_fail_their_notebook_only(tmp_path, monkeypatch, capsys):
    nbs = tmp_path / "nbs"
    nbs.mkdir()
    _nb(nbs / "a_good.ipynb", _GOOD.format(name="a_good"))
    _nb(nbs / "b_not_json.ipynb", _raw("{not json"))
    _nb(nbs / "c_list.ipynb", _raw("[1, 2]"))
    _nb(nbs / "d_figures_list.ipynb", _raw('{"figures": [1]}'))
    _nb(nbs / "e_bare_string.ipynb", _raw('{"figures": {"x": "text"}}'))
    _nb(nbs / "f_nan.ipynb", _raw('{"figures": {"x": {"value": NaN}}}'))
    (nbs / "g_corrupt.ipynb").write_text("{ this is not a notebook")
    monkeypatch.setenv("VISNAV_NOTEBOOKS", str(nbs))
    out = tmp_path / "reports"
    assert main(["reproduce", "--out", str(out)]) == 1
    err = capsys.readouterr().err
    runs = {r["name"]: r for r in _strict((out / "runs.json").read_text())["runs"]}
    assert runs["a_good"]["status"] == "ok" and runs["a_good"]["figures"]["n"]["thesis"] == 2
    for name, words in [("b_not_json", "not valid JSON"), ("c_list", "must be an object"),
                        ("d_figures_list", "'figures' as list"), ("e_bare_string", "must be an object with a 'value'"),
                        ("f_nan", "not finite"), ("g_corrupt", "cannot be read")]:
        assert runs[name]["status"] == "failed" and words in runs[name]["error"], (name, runs[name])
        assert not (out / f"{name}.json").exists()  # a damaged record is not published
        assert name in err
    for name in ("b_not_json", "c_list"):  # the report of a failed notebook is still there
        assert "did not finish" in (out / f"{name}.html").read_text()
    index = (out / "index.html").read_text()
    assert index.count('class="failed"') == 6 and index.count('class="ok"') == 1
    # A second run into the same folder is not poisoned by any of it.
    assert main(["reproduce", "a_good", "--out", str(out)]) == 0
    assert len(_strict((out / "runs.json").read_text())["runs"]) == 7


@pytest.mark.slow
def test_damaged_records_in_out_cannot_stop_a_run(tmp_path, monkeypatch, capsys):
    nbs = tmp_path / "nbs"
    nbs.mkdir()
    _nb(nbs / "a_good.ipynb", _GOOD.format(name="a_good"))
    monkeypatch.setenv("VISNAV_NOTEBOOKS", str(nbs))
    out = tmp_path / "reports"
    out.mkdir()
    (out / "runs.json").write_text('{"runs": [["not", "a", "record"]]}')  # never read
    (out / "x_old.run.json").write_text('{"name": "x_old", "status": "ok", "figures": ["bad"]}')
    (out / "y_old.run.json").write_text("{truncated")
    with warnings.catch_warnings():
        warnings.simplefilter("default")  # as outside the test suite: a warning is a line on stderr
        assert main(["reproduce", "--out", str(out)]) == 0
    warned = [line for line in capsys.readouterr().err.splitlines() if "warning:" in line]
    runs = {r["name"]: r for r in _strict((out / "runs.json").read_text())["runs"]}
    assert runs["a_good"]["status"] == "ok"
    assert runs["x_old"]["status"] == "failed" and "damaged" in runs["x_old"]["error"]
    assert runs["y_old"]["status"] == "failed" and "damaged" in runs["y_old"]["error"]
    assert len(warned) == 2 and "x_old.run.json is damaged" in warned[0] and "y_old" in warned[1]
    assert "x_old" in (out / "index.html").read_text()


def test_override_of_the_wrong_type_runs_nothing(tmp_path, monkeypatch):
    nbs = tmp_path / "nbs"
    nbs.mkdir()
    _nb(nbs / "p.ipynb", _GOOD.format(name="p"), params="fast = False\nfigures_path = ''\nk = 1\nx = 0.5\n")
    monkeypatch.setenv("VISNAV_NOTEBOOKS", str(nbs))
    out = tmp_path / "reports"
    for key, value, words in [("k", 1.5, "needs an integer, got 1.5"), ("k", True, "needs an integer"),
                              ("x", "abc", "needs a number"), ("fast", 1, "needs true or false"),
                              ("x", float("nan"), "finite")]:
        with pytest.raises(ValueError, match=words):
            rp.reproduce(["p"], out, {key: value})
    assert not out.exists()
    assert rp.parse_value("1.5") == 1.5


def test_json_files_are_always_valid_json(tmp_path):
    import numpy as np

    p = write_json(tmp_path / "x.json", {"a": float("nan"), "b": [np.float32("inf"), 1.0], "c": np.nan})
    assert _strict(p.read_text()) == {"a": None, "b": [None, 1.0], "c": None}


def test_read_figures_names_the_file_and_the_problem(tmp_path):
    p = tmp_path / "k.json"
    p.write_text('{"figures": {"x": {"value": [1, 2]}}}')
    with pytest.raises(ValueError, match=r"key figure 'x' in k\.json: 'value' must be a number"):
        rp.read_figures(p)
    p.write_text('{"figures": {"x": {"value": 1.5, "unit": "m", "thesis": null, "note": "n"}}}')
    assert rp.read_figures(p)["x"]["value"] == 1.5


@pytest.mark.slow
def test_sweep_point_with_damaged_figures_keeps_its_report(tmp_path):
    nb = _nb(tmp_path / "bad.ipynb", _raw('{"figures": [1]}'))
    target = sweep.resolve_target(str(nb))
    folder = tmp_path / "points" / "p1"
    st = sweep.run_point(target, {}, str(folder))
    assert st["status"] == "failed" and "'figures' as list" in st["error"]
    assert (folder / "bad.ipynb").exists() and (folder / "bad.html").exists()
    assert st["report"] == "bad.html"


def test_a_point_that_finished_before_its_worker_died_keeps_its_record(tmp_path):
    target = sweep.resolve_target("visnav.sweep:demo_point")
    folder = tmp_path / "points" / "p"
    done = sweep.run_point(target, {"x": 1.0}, str(folder))
    assert done["status"] == "ok" and done["attempts"] == 1
    # The worker died after the record was written: this attempt's record stands.
    assert sweep._record_lost(folder, target, {"x": 1.0}, False, None, attempts_before=0)
    assert sweep.read_status(folder)["status"] == "ok"
    assert (folder / "result.json").exists()
    # A record from an earlier attempt does not count for this one.
    assert not sweep._record_lost(folder, target, {"x": 1.0}, False, None, attempts_before=1)
    assert sweep.read_status(folder)["status"] == "failed"


def test_a_point_left_running_shows_as_interrupted(tmp_path):
    points = [{"x": 1.0}, {"x": 2.0}]
    folder = tmp_path / "points" / sweep.point_id(points[0])
    folder.mkdir(parents=True)
    write_json(folder / "status.json", {"status": "running", "attempts": 1, "figures": {}})
    table = sweep.sweep_table(tmp_path, points)
    assert list(table["status"]) == ["interrupted", "pending"]
    assert "running" not in (tmp_path / "sweep.csv").read_text()


def _record_01(value) -> dict:
    """A reference run record of notebook 01 whose shadow-contrast figure holds ``value``."""
    return {"name": "01_color_invariance", "status": "ok", "seconds": 1.0, "overrides": {},
            "figures": {"shadow_contrast_grayscale": {"value": value, "unit": "", "thesis": None, "note": ""},
                        "shadow_contrast_l2": {"value": 0.5, "unit": "", "thesis": None, "note": ""},
                        "shadow_contrast_log_chroma": {"value": 0.5, "unit": "", "thesis": None, "note": ""},
                        # what the L2-shadow claim reads first, so that it reaches the photo figures
                        "synth_shadow_scenes": {"value": 14, "unit": "", "thesis": None, "note": ""},
                        "synth_shadow_contrast_l2_minus_grayscale": {"value": -1.0, "unit": "", "thesis": None, "note": ""},
                        "synth_shadow_contrast_l2_minus_grayscale_lo95": {"value": -1.4, "unit": "", "thesis": None, "note": ""},
                        "synth_shadow_contrast_l2_minus_grayscale_hi95": {"value": -0.6, "unit": "", "thesis": None, "note": ""}}}


@pytest.mark.parametrize("value", ["abc", [1, 2], {"a": 1}])
def test_a_record_with_a_figure_that_is_not_a_number_costs_its_row_not_the_index(tmp_path, value):
    out = tmp_path / "reports"
    out.mkdir()
    write_json(out / "01_color_invariance.run.json", _record_01(value))
    write_json(out / "02_path_detection.run.json", {"name": "02_path_detection", "status": "ok", "seconds": 2.0})
    with pytest.warns(UserWarning, match=r"01_color_invariance\.run\.json is damaged") as caught:
        runs = rp._load_records(out)
    assert len(caught) == 1 and "\n" not in str(caught[0].message)
    rows = {r["name"]: r for r in runs}
    assert rows["01_color_invariance"]["status"] == "failed" and "damaged" in rows["01_color_invariance"]["error"]
    assert rows["02_path_detection"]["status"] == "ok"
    index = rp.build_index(out, runs).read_text()
    assert "01_color_invariance.run.json is damaged" in index and "02_path_detection" in index
    # The same record checked again in one run is not named twice.
    warned: set = set()
    with pytest.warns(UserWarning):
        rp._load_records(out, warned)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        rp._load_records(out, warned)


def test_a_record_whose_figures_are_numbers_passes_the_claims_check(tmp_path):
    out = tmp_path / "reports"
    out.mkdir()
    write_json(out / "01_color_invariance.run.json", _record_01(2.0))
    runs = rp._load_records(out)
    assert runs[0]["status"] == "ok" and runs[0]["figures"]["shadow_contrast_grayscale"]["value"] == 2.0


@pytest.mark.slow
def test_a_record_with_a_text_figure_does_not_stop_later_runs(tmp_path, monkeypatch, capsys):
    nbs = tmp_path / "nbs"
    nbs.mkdir()
    _nb(nbs / "a_good.ipynb", _GOOD.format(name="a_good"))
    monkeypatch.setenv("VISNAV_NOTEBOOKS", str(nbs))
    out = tmp_path / "reports"
    out.mkdir()
    write_json(out / "01_color_invariance.run.json", _record_01("abc"))
    with warnings.catch_warnings():
        warnings.simplefilter("default")  # as outside the test suite: a warning is a line on stderr
        assert main(["reproduce", "--out", str(out)]) == 0
    warned = [line for line in capsys.readouterr().err.splitlines() if "warning:" in line]
    runs = {r["name"]: r for r in _strict((out / "runs.json").read_text())["runs"]}
    assert runs["a_good"]["status"] == "ok" and runs["01_color_invariance"]["status"] == "failed"
    index = (out / "index.html").read_text()
    assert "a_good" in index and "01_color_invariance.run.json is damaged" in index
    assert len(warned) == 1 and "claims table" in warned[0]
