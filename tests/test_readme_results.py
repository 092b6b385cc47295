"""The README's results section: made from docs/results.json by code, images small."""

from __future__ import annotations

import base64
import io
import json
from pathlib import Path

import nbformat
import numpy as np

from visnav import report_index as ri

ROOT = Path(__file__).resolve().parents[1]


def test_readme_results_section_is_what_the_command_makes_from_the_snapshot():
    snapshot = json.loads((ROOT / "docs" / "results.json").read_text(encoding="utf-8"))
    committed = ri.readme_results_section(ROOT / "README.md")
    assert committed, "README.md has no results section; run python -m visnav.report_index readme"
    assert committed == ri.readme_section(snapshot), (
        "README.md's results section differs from docs/results.json; refresh both with "
        "`python -m visnav.report_index readme` after `make reproduce`")
    from PIL import Image

    assert len(snapshot["figures"]) >= 2
    for fig in snapshot["figures"]:
        path = ROOT / fig["file"]
        assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n", fig["file"]
        assert path.stat().st_size <= ri.README_IMAGE_BYTES, fig["file"]
        with Image.open(path) as img:
            assert img.width <= ri.README_IMAGE_WIDTH
    from visnav import thesis

    assert {c["key"] for c in snapshot["claims"]} == {c.key for c in thesis.CLAIMS}


def _png(h: int, w: int) -> str:
    from PIL import Image

    rng = np.random.default_rng(0)
    buf = io.BytesIO()
    Image.fromarray((rng.random((h, w, 3)) * 255).astype(np.uint8)).save(buf, "PNG")
    return base64.b64encode(buf.getvalue()).decode()


def _reports(tmp_path: Path) -> Path:
    """A reports folder with notebook 01 finished (its figure under its heading) and 02 failed."""
    rep = tmp_path / "reports"
    rep.mkdir()
    figs = {"shadow_contrast_grayscale": {"value": 4.0}, "shadow_contrast_log_chroma": {"value": 0.8}}
    runs = [{"name": "01_color_invariance", "status": "ok", "seconds": 1.0, "figures": figs,
             "parameters": {"fast": True}, "finished": "2026-01-02 03:04:05",
             "provenance": {"commit": "abcdef123456"}},
            {"name": "02_path_detection", "status": "failed", "seconds": 1.0, "error": "x"}]
    (rep / "runs.json").write_text(json.dumps({"runs": runs}))
    nb = nbformat.v4.new_notebook()
    cell = nbformat.v4.new_code_cell("x")
    cell.outputs = [nbformat.v4.new_output("display_data", data={"image/png": _png(300, 1600)})]
    nb.cells = [nbformat.v4.new_markdown_cell("# 01 · title\n\n## Figures 1 and 2: the photos"), cell]
    nbformat.write(nb, str(rep / "01_color_invariance.ipynb"))
    return rep


def test_command_writes_snapshot_images_and_section_and_is_repeatable(tmp_path, capsys):
    rep = _reports(tmp_path)
    readme = tmp_path / "README.md"
    readme.write_text("# x\n\nintro\n")
    docs = tmp_path / "docs"
    assert ri.main(["readme", "--reports", str(rep), "--readme", str(readme), "--docs", str(docs)]) == 0
    text = readme.read_text()
    assert text.startswith("# x\n\nintro\n") and ri.README_START in text and ri.README_END in text
    snap = json.loads((docs / "results.json").read_text())
    assert snap["fast"] and snap["commits"] == ["abcdef123456"] and snap["not_finished"] == ["02_path_detection"]
    assert ri.readme_results_section(readme) == ri.readme_section(snap)
    section = ri.readme_results_section(readme)
    assert "`--fast` setting" in section and "Not finished in that run: 02_path_detection" in section
    from visnav.experiments import claims

    runs = json.loads((rep / "runs.json").read_text())["runs"]
    expected = {r["statement"]: r["verdict"]
                for r in claims.claim_table(claims.figures_by_notebook(runs), claims.fast_notebooks(runs))}
    row = next(ln for ln in section.splitlines() if ln.startswith("| The log-chroma image leaves"))
    statement = next(s for s in expected if row.startswith(f"| {s[:40]}"))
    assert row.endswith(f"| **{expected[statement]}** |")  # the verdict the claims code gives
    from PIL import Image

    (fig,) = snap["figures"]
    assert fig["caption"] == "Figures 1 and 2: the photos"
    path = Path(fig["file"])  # as the README links it: here the absolute docs folder given
    with Image.open(path) as img:
        assert img.width <= ri.README_IMAGE_WIDTH and path.stat().st_size <= ri.README_IMAGE_BYTES
    # A second refresh replaces the section in place and leaves the rest alone.
    readme.write_text(text + "\n## After\n\nmore\n")
    assert ri.main(["readme", "--reports", str(rep), "--readme", str(readme), "--docs", str(docs)]) == 0
    again = readme.read_text()
    assert again.count(ri.README_START) == 1 and again.endswith("## After\n\nmore\n")


def test_command_without_a_run_is_one_line(tmp_path, capsys):
    (tmp_path / "README.md").write_text("x\n")
    assert ri.main(["readme", "--reports", str(tmp_path / "nothing"), "--readme", str(tmp_path / "README.md"),
                    "--docs", str(tmp_path / "docs")]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "runs.json does not exist" in err[0]
    assert not (tmp_path / "docs").exists()


def test_small_png_fits_its_byte_budget():
    raw = base64.b64decode(_png(600, 1800))  # noise: the hardest image to compress
    small = ri.small_png(raw, max_width=900, max_bytes=120_000)
    from PIL import Image

    with Image.open(io.BytesIO(small)) as img:
        assert len(small) <= 120_000 and img.width <= 900 and img.mode == "P"
