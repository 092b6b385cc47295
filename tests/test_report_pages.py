"""What every report page carries: its title, the way back to the index, where it ran, a
variant's overrides; figures stored compactly; wide tables marked; no lock left behind."""

from __future__ import annotations

import base64
import io
import json
import re

import nbformat
import numpy as np
import pytest

from visnav import reproduce as rp
from visnav.experiments._report import WIDE_TABLE_PX, key_columns_first, split_columns, table_html

from conftest import write_notebook

_BODY = ("import matplotlib\nmatplotlib.use('module://matplotlib_inline.backend_inline')\n"
         "import matplotlib.pyplot as plt, numpy as np\n"
         "from visnav.experiments import figure, write_figures\n"
         "fig, ax = plt.subplots(figsize=(4, 3)); ax.plot(np.arange(10) * k); plt.show()\n"
         "yy, xx = np.mgrid[0:240, 0:320]\n"
         "noise = np.random.default_rng(0).normal(0, 0.04, (240, 320, 3))  # photo-like: many colours\n"
         "img = np.clip(np.stack([np.sin(xx / 9.0), np.cos(yy / 7.0), np.sin((xx + yy) / 13.0)], -1) * 0.45\n"
         "              + 0.5 + noise, 0, 1)\n"
         "fig, ax = plt.subplots(figsize=(4, 3)); ax.imshow(img); plt.show()\n"
         "write_figures('{name}', dict(k=k), {{'k': figure(k)}}, figures_path or None)\n")


def _notebook(path, name):
    write_notebook(path, _BODY.format(name=name), params="fast = False\nfigures_path = ''\nk = 2\n")
    nb = nbformat.read(str(path), as_version=4)
    nb.cells.insert(0, nbformat.v4.new_markdown_cell("# A tiny experiment\n\nText."))
    nbformat.write(nb, str(path))
    return path


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A reference run and a variant run of one tiny notebook, into one reports folder."""
    root = tmp_path_factory.mktemp("pages")
    nbs = root / "nbs"
    nbs.mkdir()
    _notebook(nbs / "a_tiny.ipynb", "a_tiny")
    out = root / "reports"
    ref = rp.reproduce(["a_tiny"], out, folder=nbs)[0]
    import os

    cwd = os.getcwd()
    os.chdir(root)  # variant runs go under reports/ of the working folder
    try:
        var = rp.reproduce(["a_tiny"], None, {"k": 3}, folder=nbs)[0]
    finally:
        os.chdir(cwd)
    return out, ref, var


@pytest.mark.slow
def test_reference_page_has_title_link_back_and_provenance(runs):
    out, ref, _ = runs
    assert ref.ok, ref.error
    page = (out / ref.html).read_text()
    assert re.search(r"<title>A tiny experiment · visnav</title>", page)
    assert '<a href="index.html">' in page
    prov = ref.provenance
    assert prov["commit"] and prov["python"] and "numpy" in prov["packages"] and prov["machine"]
    assert f"Python {prov['python']}" in page and f"numpy {prov['packages']['numpy']}" in page
    assert "Variant run" not in page
    record = json.loads((out / "a_tiny.run.json").read_text())
    assert record["provenance"] == prov
    index = (out / "index.html").read_text()
    assert "Provenance" in index and f"numpy {prov['packages']['numpy']}" in index


@pytest.mark.slow
def test_variant_page_names_its_overrides_and_links_to_the_reference(runs):
    out, _, var = runs
    assert var.ok and var.folder.startswith("runs/a_tiny-")
    page = (out / var.html).read_text()
    assert "Variant run" in page and "k = 3" in page and "(default 2)" in page
    assert '<a href="../../index.html">' in page and 'href="../../a_tiny.html"' in page
    assert "[variant: k=3]" in re.search(r"<title>(.*?)</title>", page).group(1)


@pytest.mark.slow
def test_no_lock_left_and_figures_stored_compactly(runs):
    out, ref, _ = runs
    assert not (out / ".visnav.lock").exists() and not list(out.glob(".staging-*"))
    nb = nbformat.read(str(out / ref.ipynb), as_version=4)
    kinds = [k for c in nb.cells for o in c.get("outputs", []) for k in (o.get("data") or {}) if k.startswith("image/")]
    # The line plot has few colours: a palette PNG; the smooth colour image has many: a JPEG.
    assert kinds == ["image/png", "image/jpeg"]
    from PIL import Image

    png = next(o["data"]["image/png"] for c in nb.cells for o in c.get("outputs", []) if "image/png" in o.get("data", {}))
    assert Image.open(io.BytesIO(base64.b64decode(png))).mode == "P"
    page = (out / ref.html).read_text()
    assert "data:image/jpeg;base64," in page and "data:image/png;base64," in page


def _png(img: np.ndarray) -> str:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(img).save(buf, "PNG")
    return base64.b64encode(buf.getvalue()).decode()


def test_compact_images_keeps_a_few_colour_figure_exact_and_shrinks_a_photo():
    from PIL import Image

    flat = np.full((80, 120, 3), 255, np.uint8)
    flat[:, 40:] = (200, 30, 30)
    flat[20:30] = (10, 200, 10)
    yy, xx = np.mgrid[0:240, 0:320]
    noise = np.random.default_rng(1).normal(0, 10, (240, 320, 3))
    photo = np.clip(np.stack([np.sin(xx / 9.0), np.cos(yy / 7.0), np.sin((xx + yy) / 13.0)], -1) * 110 + 128
                    + noise, 0, 255).astype(np.uint8)
    nb = nbformat.v4.new_notebook()
    cell = nbformat.v4.new_code_cell("x")
    cell.outputs = [nbformat.v4.new_output("display_data", data={"image/png": _png(flat), "text/plain": "f"}),
                    nbformat.v4.new_output("display_data", data={"image/png": _png(photo), "text/plain": "p"})]
    nb.cells = [cell]
    photo_bytes = len(base64.b64decode(cell.outputs[1]["data"]["image/png"]))
    saved = rp.compact_images(nb)
    first, second = cell.outputs[0]["data"], cell.outputs[1]["data"]
    back = np.asarray(Image.open(io.BytesIO(base64.b64decode(first["image/png"]))).convert("RGB"))
    assert np.array_equal(back, flat)  # three colours: stored without loss
    assert list(second) == ["text/plain", "image/jpeg"] and saved > photo_bytes * 0.4
    jp = np.asarray(Image.open(io.BytesIO(base64.b64decode(second["image/jpeg"]))).convert("RGB"))
    # JPEG at quality 90 without chroma subsampling: the mean error stays a few grey levels
    # (on top of the noise of sd 10 it was given).
    assert jp.shape == photo.shape and np.abs(jp.astype(int) - photo).mean() < 6
    assert first["text/plain"] == "f"


def test_wide_table_is_marked_and_key_columns_come_first():
    import pandas as pd

    df = pd.DataFrame({f"score_of_method_{i}": [0.5, 0.25] for i in range(20)})
    df.insert(0, "set", ["a", "b"])
    df["headline"] = [1.0, 2.0]
    html = table_html(df, "scores", index=False, key_columns=["set", "headline"])
    assert 'class="vn-table vn-wide"' in html and "22 columns: scroll sideways" in html
    heads = re.findall(r"<th>(.*?)</th>", html)
    assert heads[:3] == ["set", "headline", "score_of_method_0"]
    narrow = table_html(df[["set", "headline"]], "two", index=False)
    assert 'class="vn-table vn-wide"' not in narrow and "scroll sideways" not in narrow
    assert WIDE_TABLE_PX > 0
    assert list(key_columns_first(df, ["headline"]).columns)[0] == "headline"
    parts = split_columns(df, ["set"], max_columns=8)
    assert all(list(p.columns)[0] == "set" and len(p.columns) <= 8 for p in parts)
    assert sum(len(p.columns) - 1 for p in parts) == len(df.columns) - 1


def test_page_header_escapes_and_lists_each_override():
    head = rp.page_header("n<1>", index_href="index.html", provenance_line="commit x",
                          overrides={"a": 1, "b": "<x>"}, defaults={"a": 0})
    assert "n&lt;1&gt;" in head and "&lt;x&gt;" in head and "(default 0)" in head
    assert head.index("<code>a = 1</code>") < head.index("<code>b = &lt;x&gt;</code>")


def test_shared_figures_take_the_shared_font_sizes():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from visnav import plots

    fig, ax = plt.subplots()
    plots.show_image(ax, np.zeros((4, 5, 3), np.uint8), "t")
    assert ax.title.get_fontsize() == plots.TITLE_SIZE
    plt.close(fig)
    grid = plots.image_grid([[np.zeros((4, 5)), np.zeros((4, 5))]], titles=[["a", ""]], col_titles=["x", "y"])
    sizes = [a.title.get_fontsize() for a in grid.axes]
    assert sizes == [plots.PANEL_TITLE_SIZE, plots.TITLE_SIZE]
    plt.close(grid)
    assert plots.LEGEND_SIZE >= 8 and plots.PANEL_TITLE_SIZE >= 9  # readable once a wide grid is scaled down


def test_folder_lock_file_goes_when_the_run_ends_and_a_stale_one_is_taken_over(tmp_path):
    from visnav._io import FolderBusyError, folder_lock

    out = tmp_path / "reports"
    with folder_lock(out, "first run"):
        assert "first run" in (out / ".visnav.lock").read_text()
        with pytest.raises(FolderBusyError, match="in use by first run"):
            with folder_lock(out, "second run"):
                pass
    assert not (out / ".visnav.lock").exists()
    (out / ".visnav.lock").write_text("a run that was killed (pid 1)")  # nobody holds it
    with folder_lock(out, "third run"):
        assert "third run" in (out / ".visnav.lock").read_text()
    assert not (out / ".visnav.lock").exists()
