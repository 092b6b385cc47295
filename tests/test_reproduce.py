"""The notebook runner: every notebook in its fast setting, the reports and the index."""

import base64
import json
import re
from html.parser import HTMLParser
from pathlib import Path

import nbformat
import pytest

from visnav import reproduce as rp
from visnav.cli import main

from conftest import write_notebook as _write_nb

NOTEBOOKS = rp.find_notebooks()


class _Links(HTMLParser):
    def __init__(self):
        super().__init__()
        self.links: list[tuple[str, str]] = []

    def handle_starttag(self, tag, attrs):
        for k, v in attrs:
            if v and ((tag == "a" and k == "href") or (tag == "img" and k == "src")):
                self.links.append((tag, v))


def _check_links(page: Path) -> int:
    """Every local link and every image in ``page`` resolves; returns the image count."""
    parser = _Links()
    parser.feed(page.read_text(encoding="utf-8"))
    images = 0
    for tag, url in parser.links:
        if url.startswith("#") or re.match(r"^(https?|mailto):", url):
            assert tag != "img", f"{page.name}: image {url[:60]} is not embedded"
            continue
        if url.startswith("data:"):
            head, _, payload = url.partition(",")
            assert ";base64" in head, f"{page.name}: data URL without base64"
            raw = base64.b64decode(payload, validate=True)
            assert len(raw) > 100
            if "image/png" in head:
                assert raw[:8] == b"\x89PNG\r\n\x1a\n"
            images += tag == "img"
            continue
        target = (page.parent / url.split("#")[0]).resolve()
        assert target.exists(), f"{page.name}: link {url} does not resolve"
        images += tag == "img"
    return images


@pytest.fixture(scope="module")
def fast_reports(tmp_path_factory):
    out = tmp_path_factory.mktemp("reports")
    results = rp.reproduce(out_dir=out, fast=True, jobs=2)
    return out, {r.name: r for r in results}


def test_notebooks_are_clean_and_parametrised():
    for nb_path in NOTEBOOKS:
        nb = nbformat.read(str(nb_path), as_version=4)
        code = [c for c in nb.cells if c.cell_type == "code"]
        assert "parameters" in code[0].metadata.get("tags", []), nb_path.name
        assert all(not c.outputs and c.execution_count is None for c in code), (
            f"{nb_path.name} has outputs or execution counts; run `make strip` before committing")
        params = rp.notebook_parameters(nb_path)
        assert {"fast", "figures_path"} <= set(params), nb_path.name


@pytest.mark.slow
@pytest.mark.parametrize("nb_path", NOTEBOOKS, ids=[p.stem for p in NOTEBOOKS])
def test_notebook_runs_fast_and_writes_figures(fast_reports, nb_path):
    out, results = fast_reports
    r = results[nb_path.stem]
    assert r.status == "ok", r.error
    data = json.loads((out / f"{r.name}.json").read_text())
    assert data["name"] == r.name
    assert data["parameters"]["fast"] is True
    assert r.parameters == {k: v for k, v in data["parameters"].items() if k != "figures_path"}
    assert data["figures"], "no key figures"
    for key, fig in data["figures"].items():
        assert set(fig) >= {"value", "unit", "thesis", "note"}, key
        v = fig["value"]
        assert v is not None and (not isinstance(v, float) or v == v), f"{key} is not a number"
    html = out / f"{r.name}.html"
    assert _check_links(html) >= 1, "report has no figure"
    assert "<pre" not in html.read_text() or "Traceback" not in html.read_text()


@pytest.mark.slow
def test_index_links_resolve_and_lists_every_notebook(fast_reports):
    out, results = fast_reports
    index = out / "index.html"
    text = index.read_text()
    for name in results:
        assert f'href="{name}.html"' in text
    _check_links(index)
    assert not list(out.glob(".staging-*")), "staging folder left behind"


def test_unknown_parameter_is_an_error_and_runs_nothing(tmp_path):
    with pytest.raises(ValueError, match="unknown parameter 'no_such_knob'"):
        rp.reproduce(["01"], tmp_path, {"no_such_knob": 1})
    assert not list(tmp_path.iterdir())


def test_unknown_notebook_name(tmp_path):
    with pytest.raises(ValueError, match="no notebook named 'zz'"):
        rp.find_notebooks(["zz"])


@pytest.mark.parametrize("text, value", [("3", 3), ("2.5", 2.5), ("True", True), ("false", False),
                                         ("None", None), ("abc", "abc"), ("[1, 2]", [1, 2])])
def test_parse_value(text, value):
    assert rp.parse_value(text) == value


_GOOD = """
from visnav.experiments import figure, write_figures
write_figures('{name}', dict(fast=fast), {{'answer': figure(42, 'units', thesis=41)}}, figures_path or None)
"""


@pytest.mark.slow
def test_failing_and_timed_out_notebooks_do_not_stop_the_others(tmp_path, monkeypatch, capsys):
    nbs = tmp_path / "nbs"
    nbs.mkdir()
    _write_nb(nbs / "a_good.ipynb", _GOOD.format(name="a_good"))
    _write_nb(nbs / "b_bad.ipynb", "raise RuntimeError('deliberate failure')")
    _write_nb(nbs / "c_slow.ipynb", "import time\ntime.sleep(30)")
    _write_nb(nbs / "d_good.ipynb", _GOOD.format(name="d_good"))
    out = tmp_path / "reports"
    monkeypatch.setenv("VISNAV_NOTEBOOKS", str(nbs))
    status = main(["reproduce", "--out", str(out), "--timeout", "4"])
    err = capsys.readouterr().err
    assert status == 1
    assert "b_bad" in err and "c_slow" in err and "a_good" not in err.split("did not finish")[-1]
    runs = {r["name"]: r for r in json.loads((out / "runs.json").read_text())["runs"]}
    assert runs["a_good"]["status"] == "ok" and runs["d_good"]["status"] == "ok"
    assert runs["b_bad"]["status"] == "failed" and "deliberate failure" in runs["b_bad"]["error"]
    assert runs["c_slow"]["status"] == "timeout"
    # The failed reports still render, with the error shown.
    assert "deliberate failure" in (out / "b_bad.html").read_text()
    assert "did not finish" in (out / "c_slow.html").read_text()
    assert not (out / "b_bad.json").exists()
    index = (out / "index.html").read_text()
    assert index.count('class="failed"') == 1 and index.count('class="timeout"') == 1
    assert runs["a_good"]["figures"]["answer"]["thesis"] == 41
    _check_links(out / "index.html")
    assert not list(out.glob(".staging-*")) and not list(out.glob(".*.tmp"))


@pytest.mark.slow
def test_show_code_and_override(tmp_path, monkeypatch):
    nbs = tmp_path / "nbs"
    nbs.mkdir()
    _write_nb(nbs / "p.ipynb", "marker_value = k * 2\nprint('MARKER', marker_value)\n" + _GOOD.format(name="p"),
              params="fast = False\nfigures_path = ''\nk = 1\n")
    monkeypatch.setenv("VISNAV_NOTEBOOKS", str(nbs))
    out = tmp_path / "r"
    assert main(["reproduce", "--out", str(out), "-p", "k", "21", "--show-code"]) == 0
    text = (out / "p.html").read_text()
    assert "MARKER 42" in text and "marker_value" in text
    assert main(["reproduce", "--out", str(out)]) == 0
    assert "marker_value" not in (out / "p.html").read_text()  # code hidden by default
    assert main(["reproduce", "--out", str(out), "-p", "nope", "1"]) == 1


@pytest.mark.slow
def test_papermill_direct_with_parameter(tmp_path):
    """Researchers may run a notebook with papermill itself, as papermill users expect."""
    import papermill

    nb = rp.find_notebooks(["01"])[0]
    out = tmp_path / "out.ipynb"
    papermill.execute_notebook(str(nb), str(out), parameters={"fast": True, "theta_deg": 40.0,
                                                              "figures_path": str(tmp_path / "f.json")},
                               kernel_name="python3", progress_bar=False)
    data = json.loads((tmp_path / "f.json").read_text())
    assert data["parameters"]["theta_deg"] == 40.0


@pytest.mark.slow
def test_notebook_run_without_figures_path_writes_where_git_ignores(tmp_path, monkeypatch):
    """A notebook run in JupyterLab (no figures_path) leaves its JSON in an ignored folder."""
    nbs = tmp_path / "nbs"
    nbs.mkdir()
    _write_nb(nbs / "g.ipynb", _GOOD.format(name="g"))
    import papermill

    papermill.execute_notebook(str(nbs / "g.ipynb"), str(tmp_path / "out.ipynb"), kernel_name="python3",
                               progress_bar=False, cwd=str(nbs))
    assert (nbs / ".visnav" / "g.json").exists()
    ignore = (Path(rp.__file__).resolve().parents[1] / ".gitignore").read_text().split()
    assert ".visnav/" in ignore


def test_variant_run_never_clobbers_the_reference(tmp_path, monkeypatch):
    """`reproduce 01 -p theta_deg 40` goes to its own folder; the reference 01 is untouched."""
    monkeypatch.chdir(tmp_path)
    assert main(["reproduce", "01", "--fast", "--jobs", "1"]) == 0
    ref = tmp_path / "reports"
    files = ("01_color_invariance.html", "01_color_invariance.ipynb", "01_color_invariance.json")
    before = {f: (ref / f).read_bytes() for f in files}
    assert main(["reproduce", "01", "--fast", "-p", "theta_deg", "40"]) == 0
    assert {f: (ref / f).read_bytes() for f in files} == before
    params = {"theta_deg": 40.0, "fast": True}
    folder = rp.run_folder(ref, "01_color_invariance", params)
    assert folder.parent == ref / "runs" and folder.name.startswith("01_color_invariance-")
    variant = json.loads((folder / "01_color_invariance.json").read_text())
    assert variant["parameters"]["theta_deg"] == 40.0
    reference = json.loads(before["01_color_invariance.json"])
    assert reference["parameters"]["theta_deg"] == 43.58
    # The JSON records the parameters actually run: fast's smaller bootstrap, not the default.
    assert variant["parameters"]["n_bootstrap"] < 20
    runs = json.loads((ref / "runs.json").read_text())["runs"]
    assert len(runs) == 2 and sorted(bool(r["overrides"]) for r in runs) == [False, True]
    index = (ref / "index.html").read_text()
    assert index.index("Thesis claim vs measured") < index.index("<h2>Notebooks") < index.index("Variant runs")
    assert f'href="runs/{folder.name}/01_color_invariance.html"' in index
    _check_links(ref / "index.html")
    # No stray files beside the reports.
    assert sorted(p.name for p in tmp_path.iterdir()) == ["reports"]


@pytest.mark.parametrize("key, value, message", [
    ("theta_deg", "abc", "parameter 'theta_deg' of 01_color_invariance takes a float, got 'abc'"),
    ("seed", "1.5", "parameter 'seed' of 01_color_invariance takes an int, got 1.5"),
    ("fast", "3", "parameter 'fast' of 01_color_invariance takes a bool, got 3"),
])
def test_parameter_of_the_wrong_type_is_refused_before_running(tmp_path, capsys, key, value, message):
    out = tmp_path / "r"
    assert main(["reproduce", "01", "--out", str(out), "-p", key, value]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"visnav reproduce: {message}"]
    assert not out.exists()


def test_coerce_value_keeps_strings_for_string_parameters():
    assert rp.coerce_value("n", "spaces", "01", "str") == "01"
    assert rp.coerce_value("n", "k", 3, "float") == 3.0 and isinstance(rp.coerce_value("n", "k", 3, "float"), float)
    assert rp.coerce_value("n", "k", "[1, 2]", "None") == [1, 2]
    with pytest.raises(ValueError, match="takes an int, got True"):
        rp.coerce_value("n", "k", True, "int")


def test_strip_notebooks_removes_outputs(tmp_path):
    _write_nb(tmp_path / "a.ipynb", "print(1)")
    nb = nbformat.read(str(tmp_path / "a.ipynb"), as_version=4)
    nb.cells[1].outputs = [nbformat.v4.new_output("stream", name="stdout", text="1\n")]
    nb.cells[1].execution_count = 3
    nbformat.write(nb, str(tmp_path / "a.ipynb"))
    assert rp.strip_notebooks(tmp_path) == [tmp_path / "a.ipynb"]
    clean = nbformat.read(str(tmp_path / "a.ipynb"), as_version=4)
    assert clean.cells[1].outputs == [] and clean.cells[1].execution_count is None
    assert rp.strip_notebooks(tmp_path) == []


@pytest.mark.slow
def test_jobs_run_notebooks_in_parallel(tmp_path, monkeypatch, capsys):
    nbs = tmp_path / "nbs"
    nbs.mkdir()
    for name in ("a", "b", "c"):
        _write_nb(nbs / f"{name}.ipynb", "import time\ntime.sleep(3)\n" + _GOOD.format(name=name))
    monkeypatch.setenv("VISNAV_NOTEBOOKS", str(nbs))
    out = tmp_path / "r"
    import time

    t0 = time.perf_counter()
    assert main(["reproduce", "--out", str(out), "--jobs", "3"]) == 0
    wall = time.perf_counter() - t0
    runs = json.loads((out / "runs.json").read_text())["runs"]
    assert sorted(r["name"] for r in runs) == ["a", "b", "c"] and all(r["status"] == "ok" for r in runs)
    # Three 3-second notebooks in parallel take well under the 9 s they take in a row.
    assert wall < sum(r["seconds"] for r in runs)
    err = capsys.readouterr().err
    assert "[3/3]" in err and "\r" not in err  # plain lines when stderr is not a terminal
    assert "without encryption" not in err and "KeyboardInterrupt" not in err


#: Notebooks whose result prose is rendered from their key figures.
PROSE_NOTEBOOKS = ("00_datasets", "01_color_invariance", "02_path_detection", "03_features", "04_optical_flow_map",
                   "05_sift_odometry_map", "06_particle_filter", "07_path_planning", "08_closed_loop")


@pytest.mark.slow
@pytest.mark.parametrize("name", PROSE_NOTEBOOKS)
def test_result_paragraphs_quote_the_json(fast_reports, name):
    """Every number in a result paragraph is a key figure, printed as the JSON has it."""
    from visnav.experiments._report import render_value

    out, results = fast_reports
    assert results[name].status == "ok", results[name].error
    figures = json.loads((out / f"{name}.json").read_text())["figures"]
    nb = nbformat.read(str(out / f"{name}.ipynb"), as_version=4)
    quoted = []
    for cell in nb.cells:
        for o in cell.get("outputs", []):
            meta = o.get("metadata", {}).get("visnav_prose")
            if meta is None:
                continue
            text = o["data"]["text/markdown"]
            for v in meta["values"].values():
                assert v["key"] in figures, v["key"]
                assert render_value(figures[v["key"]]["value"], v["spec"]) == v["text"], v
                assert v["text"] in text
                quoted.append(v["key"])
            # No number in the paragraph that did not come from a figure (thesis constants aside).
            allowed = {v["text"].replace(" %", "").lstrip("+") for v in meta["values"].values()}
            # names that hold digits are not measurements: CamVid sequences (0016E5, 0001TP)
            bare = re.sub(r"\b\d+[A-Z]{1,2}\d*\b", "", text)
            bare = re.sub(r"43\.58|240×320|\b60\b|95 %|FastSLAM \d\.\d|(?:Figure|Table|Fig|notebooks?|KITTI) \d+(?: and \d+)?", "", bare)
            tokens = [t.rstrip(".,").lstrip("+") for t in re.findall(r"(?<![\w.])[-+]?\d[\d,.]*(?:e[-+]?\d+)?", bare)]
            stray = [t for t in tokens if t not in allowed]
            assert not stray, f"{name}: numbers typed into the prose: {stray}"
    assert len(quoted) >= 3, f"{name} has no result paragraph rendered from its figures"
