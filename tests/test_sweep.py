"""Tests for visnav.sweep and ``visnav sweep``: grids, ids, one point, sweeps on a LocalCluster."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

from visnav import sweep
from visnav.cli import main

DEMO = "visnav.sweep:demo_point"


@pytest.fixture(scope="module")
def cluster():
    """One local cluster of two single-threaded worker processes for the module's sweeps."""
    distributed = pytest.importorskip("distributed")
    c = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                 dashboard_address=":0")
    yield c
    c.close()


def _write(tmp_path: Path, text: str, name: str = "grid.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return p


# ----------------------------------------------------------------------------------- grids


def test_grid_product_fixed_and_points(tmp_path):
    g = sweep.load_grid(_write(tmp_path, """
parameters:
  x: [1, 2]
  y: [10, 20, 30]
fixed:
  fast: true
points:
  - {x: 5, y: 0}
  - {x: 1, y: 10}   # already in the product: kept once
"""))
    pts = g.points()
    assert len(pts) == 2 * 3 + 1
    assert pts[0] == {"x": 1, "y": 10, "fast": True}
    assert pts[-1] == {"x": 5, "y": 0, "fast": True}
    assert list(pts[0]) == ["x", "y", "fast"]  # swept names first
    assert g.names == ["x", "y", "fast"]


def test_grid_point_overrides_fixed():
    g = sweep.load_grid({"fixed": {"y": 1}, "points": [{"x": 0, "y": 7}, {"x": 2}]})
    assert g.points() == [{"x": 0, "y": 7}, {"x": 2, "y": 1}]


def test_point_id_is_stable_and_order_free():
    a = sweep.point_id({"theta_deg": 45, "k": 3.0})
    assert a == sweep.point_id({"k": 3.0, "theta_deg": 45})
    assert len(a) == sweep.ID_LENGTH and all(c in "0123456789abcdef" for c in a)
    assert a != sweep.point_id({"theta_deg": 45.0, "k": 3.0})  # 45 and 45.0 differ
    assert a != sweep.point_id({"theta_deg": 45, "k": 2.0})


def test_grid_error_empty_list(tmp_path):
    with pytest.raises(ValueError, match="parameter 'k' .* has an empty list of values"):
        sweep.load_grid(_write(tmp_path, "parameters:\n  theta_deg: [1, 2]\n  k: []\n"))


def test_grid_error_malformed_yaml(tmp_path):
    with pytest.raises(ValueError, match=r"is not valid YAML at line \d+"):
        sweep.load_grid(_write(tmp_path, "parameters:\n  k: [1, 2\n  theta_deg: [3]\n"))


def test_grid_error_not_a_list(tmp_path):
    with pytest.raises(ValueError, match="parameter 'k' .* must be a list of values, got 3"):
        sweep.load_grid(_write(tmp_path, "parameters:\n  k: 3\n"))


def test_grid_error_unknown_key():
    with pytest.raises(ValueError, match="unknown key 'params'"):
        sweep.load_grid({"params": {"k": [1]}})


def test_grid_error_not_a_mapping(tmp_path):
    with pytest.raises(ValueError, match="must be a mapping .* got list"):
        sweep.load_grid(_write(tmp_path, "- 1\n- 2\n"))


def test_grid_error_no_points():
    with pytest.raises(ValueError, match="defines no points"):
        sweep.load_grid({"fixed": {"k": 1}})


def test_grid_error_swept_and_fixed():
    with pytest.raises(ValueError, match="'k' .* is both swept and fixed"):
        sweep.load_grid({"parameters": {"k": [1, 2]}, "fixed": {"k": 3}})


def test_grid_error_nan_value():
    with pytest.raises(ValueError, match="must be a finite number"):
        sweep.load_grid({"parameters": {"k": [1.0, float("nan")]}})


def test_grid_error_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="grid file .* does not exist"):
        sweep.load_grid(tmp_path / "nope.yaml")


# --------------------------------------------------------------------------------- targets


def test_function_target_reads_signature():
    t = sweep.resolve_target(DEMO)
    assert t.kind == "function"
    assert t.accepts == ("x", "y", "fast") and t.required == ("x",) and t.takes_fast


def test_function_target_error_unknown_parameter():
    t = sweep.resolve_target(DEMO)
    with pytest.raises(ValueError, match="unknown parameter 'z'.*takes x, y, fast"):
        t.check(sweep.load_grid({"parameters": {"x": [1], "z": [2]}}))


def test_function_target_error_missing_required():
    t = sweep.resolve_target(DEMO)
    with pytest.raises(ValueError, match="needs parameter 'x'"):
        t.check(sweep.load_grid({"parameters": {"y": [1, 2]}}))


def test_function_target_error_import():
    with pytest.raises(ValueError, match="cannot import module 'visnav.no_such_module'"):
        sweep.resolve_target("visnav.no_such_module:f")
    with pytest.raises(ValueError, match="has no function 'no_such_function'"):
        sweep.resolve_target("visnav.sweep:no_such_function")


def test_notebook_target_error_unknown_parameter():
    t = sweep.resolve_target("01")
    assert t.kind == "notebook" and Path(t.path).is_absolute() and "theta_deg" in t.accepts
    with pytest.raises(ValueError, match="unknown parameter 'theta'.*theta_deg"):
        t.check(sweep.load_grid({"parameters": {"theta": [1.0]}}))
    with pytest.raises(ValueError, match="figures_path is set by the sweep"):
        t.check(sweep.load_grid({"parameters": {"figures_path": ["a.json"]}}))


def test_notebook_target_error_unknown_name():
    with pytest.raises(ValueError, match="no notebook named 'no_such_notebook'"):
        sweep.resolve_target("no_such_notebook")


def test_missing_dask_is_one_sentence(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)
    with pytest.raises(ImportError, match=r"install the dask extra \(pip install 'visnav\[dask\]'\)"):
        sweep._import_dask()


# ------------------------------------------------------------------------------- one point


def test_run_point_records_result_and_failure(tmp_path):
    t = sweep.resolve_target(DEMO)
    ok = sweep.run_point(t, {"x": 2, "y": 3}, str(tmp_path / "a"))
    assert ok["status"] == "ok" and ok["figures"] == {"sum": 5, "product": 6}
    assert ok["attempts"] == 1 and ok["report"] == "result.json"
    assert json.loads((tmp_path / "a" / "result.json").read_text())["figures"]["sum"] == 5
    assert sweep.read_status(tmp_path / "a") == ok
    bad = sweep.run_point(t, {"x": -1}, str(tmp_path / "b"))
    assert bad["status"] == "failed" and "ValueError: x must be >= 0, got -1" in bad["error"]
    assert not (tmp_path / "b" / "result.json").exists()
    again = sweep.run_point(t, {"x": -1}, str(tmp_path / "b"))
    assert again["attempts"] == 2


def test_run_point_error_relative_folder():
    with pytest.raises(ValueError, match="point_dir must be an absolute path"):
        sweep.run_point(sweep.resolve_target(DEMO), {"x": 1}, "points/x")


@pytest.mark.parametrize("result, message", [
    ([1, 2], "returned list, not a dict"),
    ({"a": float("inf")}, "key figure 'a' is not finite"),
    ({"a": {"value": [1, 2]}}, "key figure 'a' must be a number"),
])
def test_figure_values_error(result, message):
    with pytest.raises(ValueError, match=message):
        sweep._figure_values(result)


def test_figure_values_flattens_records():
    from visnav.experiments import figure

    assert sweep._figure_values({"a": figure(0.5, "IoU"), "b": 3, "c": None}) == {"a": 0.5, "b": 3, "c": None}


# ---------------------------------------------------------------------------------- sweeps


def test_function_sweep_on_local_cluster_then_resume(tmp_path, cluster):
    grid = {"parameters": {"x": [-1, 1, 2]}, "fixed": {"y": 3}}
    out = tmp_path / "sweep"
    table = sweep.run_sweep(DEMO, grid, out, workers=2, progress=False)
    assert list(table["x"]) == [-1, 1, 2]
    assert list(table["status"]) == ["failed", "ok", "ok"]
    assert "x must be >= 0" in table["error"][0]
    assert list(table["sum"][1:]) == [4, 5] and list(table["product"][1:]) == [3, 6]
    ids = list(table["id"])
    assert ids == [sweep.point_id({"x": x, "y": 3}) for x in (-1, 1, 2)]
    for pid in ids:
        assert (out / "points" / pid / "status.json").is_file()
    assert table["report"][1] == f"points/{ids[1]}/result.json"
    assert (out / "sweep.csv").read_text().splitlines()[0].startswith("id,x,y,status,seconds")
    assert f'href="points/{ids[2]}/result.json"' in (out / "sweep.html").read_text()

    stamps = {pid: (out / "points" / pid / "status.json").stat().st_mtime_ns for pid in ids}
    # A second run (here on an existing scheduler) skips the finished points and retries
    # the failed one.
    again = sweep.run_sweep(DEMO, grid, out, scheduler=cluster.scheduler_address, progress=False)
    assert list(again["attempts"]) == [2, 1, 1]
    for pid in ids[1:]:
        assert (out / "points" / pid / "status.json").stat().st_mtime_ns == stamps[pid]
    assert (out / "points" / ids[0] / "status.json").stat().st_mtime_ns != stamps[ids[0]]
    # Without retries nothing runs at all (no cluster is needed).
    third = sweep.run_sweep(DEMO, grid, out, scheduler="tcp://127.0.0.1:1", retry_failed=False,
                            progress=False)
    assert list(third["attempts"]) == [2, 1, 1] and list(third["status"]) == ["failed", "ok", "ok"]


def test_sweep_on_scheduler_address_reruns_other_setting(tmp_path, cluster):
    out = tmp_path / "s"
    grid = {"parameters": {"x": [1.0, 2.0]}}
    first = sweep.run_sweep(DEMO, grid, out, scheduler=cluster.scheduler_address, progress=False)
    assert list(first["status"]) == ["ok", "ok"] and list(first["attempts"]) == [1, 1]
    # A point done without fast is not "done" for a fast sweep.
    fast = sweep.run_sweep(DEMO, grid, out, scheduler=cluster.scheduler_address, fast=True,
                           progress=False)
    assert list(fast["attempts"]) == [2, 2]
    st = sweep.read_status(out / "points" / first["id"][0])
    assert st["fast"] is True and st["target"] == DEMO and st["target_key"] == DEMO


def test_cli_sweep_exit_status_and_summary(tmp_path, cluster, capsys):
    grid = _write(tmp_path, "parameters:\n  x: [-1, 1]\n")
    out = tmp_path / "cli"
    status = main(["sweep", DEMO, str(grid), "--scheduler", cluster.scheduler_address,
                   "--out", str(out), "--no-progress"])
    cap = capsys.readouterr()
    assert status == 1
    assert f"table: {out / 'sweep.csv'}" in cap.out
    assert "2 point(s): 1 failed, 1 ok" in cap.out
    assert "1 of 2 point(s) did not finish" in cap.err
    ok_grid = _write(tmp_path, "parameters:\n  x: [1]\n", "ok.yaml")
    assert main(["sweep", DEMO, str(ok_grid), "--scheduler", cluster.scheduler_address,
                 "--out", str(out), "--no-progress"]) == 0


def test_cli_sweep_bad_grid_is_one_line(tmp_path, capsys):
    grid = _write(tmp_path, "parameters:\n  z: [1]\n")
    assert main(["sweep", DEMO, str(grid), "--out", str(tmp_path / "o")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("visnav sweep: unknown parameter 'z'") and "\n" not in err
    assert not (tmp_path / "o").exists()


def test_cli_sweep_error_workers(tmp_path, capsys):
    grid = _write(tmp_path, "parameters:\n  x: [1]\n")
    assert main(["sweep", DEMO, str(grid), "--workers", "0"]) == 1
    assert "--workers must be >= 1, got 0" in capsys.readouterr().err


@pytest.mark.slow
def test_notebook_sweep_fast(tmp_path, cluster):
    out = tmp_path / "nb"
    table = sweep.run_sweep("01_color_invariance", {"parameters": {"theta_deg": [30.0, 60.0]}},
                            out, scheduler=cluster.scheduler_address, fast=True, progress=False)
    assert list(table["status"]) == ["ok", "ok"], list(table["error"])
    for pid, report in zip(table["id"], table["report"]):
        assert report == f"points/{pid}/01_color_invariance.html"
        folder = out / "points" / pid
        for name in ("01_color_invariance.html", "01_color_invariance.ipynb",
                     "01_color_invariance.json", "status.json"):
            assert (folder / name).is_file()
        assert not list(folder.glob(".staging-*"))
    assert sweep.read_status(out / "points" / table["id"][0])["parameters"] == {"theta_deg": 30.0}
    contrast = list(table["shadow_contrast_log_chroma"])
    assert contrast[0] != contrast[1]  # the angle reached the notebook
    # "01" names the same notebook: both points count as done, nothing runs.
    again = sweep.run_sweep("01", {"parameters": {"theta_deg": [30.0, 60.0]}}, out,
                            scheduler="tcp://127.0.0.1:1", fast=True, progress=False)
    assert list(again["attempts"]) == [1, 1] and list(again["status"]) == ["ok", "ok"]


# ------------------------------------------------------------------ the path-detection point


def test_path_detection_point_fast():
    from visnav.experiments.sweeps import FAST_FRAMES, path_detection_point

    figs = path_detection_point(theta_deg=43.58, k=3.0, fast=True)
    for name in ("camvid_shadows", "kitti_road", "diplodoc"):
        assert 0.0 < figs[f"iou_{name}"]["value"] <= 1.0
    assert figs["frames"]["value"] == FAST_FRAMES + 2 + 1  # KITTI has 2, DIPLODOC 1 with truth
    means = [figs[f"iou_{n}"]["value"] for n in ("camvid_shadows", "kitti_road", "diplodoc")]
    assert figs["iou_mean"]["value"] == pytest.approx(sum(means) / 3)
    # 0 and 180 degrees project onto the same line with opposite signs: the band about
    # the seed mean is symmetric, so the masks and scores are the same.
    a = path_detection_point(theta_deg=0.0, k=2.0, sets=["diplodoc"])
    b = path_detection_point(theta_deg=180.0, k=2.0, sets=["diplodoc"])
    assert a["iou_diplodoc"]["value"] == pytest.approx(b["iou_diplodoc"]["value"], abs=1e-6)


def test_path_detection_point_error_set():
    from visnav.experiments.sweeps import path_detection_point

    with pytest.raises(ValueError, match="sets must be drawn from .* got 'leuven'"):
        path_detection_point(sets=["leuven"])
    with pytest.raises(ValueError, match="sets must name at least one data set"):
        path_detection_point(sets=[])


def test_sweep_html_is_sorted_by_the_headline_and_has_a_pivot(tmp_path):
    import json as _json

    points = [{"a": a, "b": b} for a in (1, 2) for b in (10, 20, 30)]
    out = tmp_path / "sw"
    for p in points:
        d = out / "points" / sweep.point_id(p)
        d.mkdir(parents=True)
        (d / "status.json").write_text(_json.dumps({"status": "ok", "seconds": 1.0, "attempts": 1,
                                                    "figures": {"n": 1, "score_mean": p["a"] * 100 + p["b"]}}))
    table = sweep.sweep_table(out, points)
    assert sweep.headline_figure(table, ["n", "score_mean"]) == "score_mean"
    pivot = sweep.summary_pivot(table, ["a", "b"], "score_mean")
    assert pivot.loc[2, 30] == 230 and pivot.shape == (2, 3)
    page = (out / "sweep.html").read_text()
    assert "score_mean by a and b" in page
    rows = page.split("<summary>every point")[1]
    assert rows.index(">230<") < rows.index(">110<")  # best first
