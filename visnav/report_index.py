"""The reports' ``index.html``: the thesis's claims against ours, notebook status, key figures.

Built by :func:`visnav.reproduce.build_index` from the run records in ``runs.json``:

1. **Thesis claim vs measured**: every claim of :data:`visnav.thesis.CLAIMS` with our
   measurement and the verdict of :mod:`visnav.experiments.claims`, computed from the key
   figures of the reference runs (a claim whose notebook did not run says so);
2. **Notebooks**: status, run time and the parameters each reference run used;
3. **Variant runs** (runs with ``-p`` overrides), apart from the reference runs;
4. **Key figures** of each reference run, collapsed, beside the thesis's number where it
   gives one;
5. **Provenance**: the commit, package versions and machine of the runs.
"""

from __future__ import annotations

import html
import time
from typing import Any

from visnav.experiments._report import TABLE_CSS, fmt

__all__ = ["README_FIGURES", "index_page", "main", "readme_results_section", "readme_section", "results_snapshot",
           "small_png", "write_readme_results"]

_VERDICT_CLASS = {"holds": "v-holds", "partly": "v-partly", "does not hold": "v-no",
                  "not distinguishable": "v-none", "not run": "v-none", "fast setting: no verdict": "v-none"}


def _e(v: Any) -> str:
    return html.escape(str(v))


def _params(p: dict) -> str:
    # Parameters print in full (43.58, not 43.6): they are settings, not measurements.
    return ", ".join(f"{_e(k)}={_e(fmt(v, sig=8))}" for k, v in sorted(p.items())) or "defaults"


def _links(r: dict) -> str:
    name = _e(r["name"])
    main = f'<a href="{_e(r["html"])}">{name}</a>' if r.get("html") else name
    extra = [f'<a href="{_e(r[k])}">{k}</a>' for k in ("ipynb", "json") if r.get(k)]
    return main + (f'<br><small>{" · ".join(extra)}</small>' if extra else "")


def _status(r: dict) -> str:
    s = r.get("status", "?")
    err = f'<div class="err">{_e(r["error"])}</div>' if r.get("error") else ""
    return f'<span class="st-{_e(s)}">{_e(s)}</span>{err}'


def _claims_section(runs: list[dict]) -> str:
    from visnav.experiments.claims import FAST, claim_table, fast_notebooks, figures_by_notebook

    fast = fast_notebooks(runs)
    rows = claim_table(figures_by_notebook(runs), fast)
    counts = {v: sum(r["verdict"] == v for r in rows) for v in _VERDICT_CLASS}
    body = "".join(
        f'<tr><td>{_e(r["key"].replace("_", " "))}<br><small>notebook {_e(r["notebook"])}</small></td>'
        f'<td class="note"><small class="q">“{_e(r["quote"].replace(chr(36) + chr(92) + "theta" + chr(36), "θ"))}”</small><br><small>thesis {_e(r["where"])}</small></td>'
        f'<td class="note">{_e(r["statement"])}</td>'
        f'<td class="note">{_e(r["measured"])}<br><small>n: {_e(r["n"] or "none")}</small></td>'
        f'<td class="note"><small>{_e(r["interval"])}</small></td>'
        f'<td class="note"><small>{_e(r["rule"])}</small></td>'
        f'<td class="{_VERDICT_CLASS.get(r["verdict"], "v-none")}">{_e(r["verdict"])}</td></tr>'
        for r in rows)
    summary = ", ".join(f"{n} {v}" for v, n in counts.items() if n)
    warn = (f'<p class="err">{_e(FAST)}: notebook(s) {_e(", ".join(sorted(fast)))} ran in their small setting, '
            "so no claim that reads them is given a verdict.</p>" if fast else "")
    return (f"<h2>Thesis claim vs measured</h2><p>{len(rows)} claims: {_e(summary)}. Each verdict is "
            "computed from the key figures of the reference runs by the rule beside it "
            "(<code>visnav.experiments.claims</code>): a verdict word only where the interval or exact test "
            "decides, otherwise “not distinguishable”; “not run” where a figure is missing. Each quote is "
            "the thesis's own words, kept in <code>visnav.thesis</code>; our statement is what we test.</p>"
            f"{warn}"
            '<div class="vn-table"><table><thead><tr><th>claim</th><th>thesis (verbatim, place)</th>'
            "<th>our statement</th><th>evidence and n</th><th>interval</th><th>rule</th><th>verdict</th>"
            f"</tr></thead><tbody>{body}</tbody></table></div>")


def _runs_table(runs: list[dict], variant: bool) -> str:
    head = ("<th>notebook</th><th>status</th><th>run time</th>"
            + ("<th>overrides</th>" if variant else "") + "<th>parameters run</th><th>figures</th>")
    body = []
    for r in runs:
        figs = r.get("figures") or {}
        n_thesis = sum(1 for f in figs.values() if isinstance(f, dict) and f.get("thesis") is not None)
        cells = [_links(r), _status(r),
                 f'<span style="white-space: nowrap">{fmt(float(r.get("seconds", 0)))} s<br>'
                 f'<small>{_e(r.get("finished", ""))}</small></span>']
        if variant:
            cells.append(_params(r.get("overrides") or {}) + f'<br><small>{_e(r.get("folder", ""))}</small>')
        cells += [f"<small>{_params(r.get('parameters') or {})}</small>",
                  f"{len(figs)}" + (f" ({n_thesis} with a thesis number)" if n_thesis else "")]
        body.append(f'<tr class="{_e(r.get("status", ""))}">' + "".join(f"<td>{c}</td>" for c in cells) + "</tr>")
    return f'<div class="vn-table"><table><thead><tr>{head}</tr></thead><tbody>{"".join(body)}</tbody></table></div>'


def _figures_section(runs: list[dict]) -> str:
    parts = []
    for r in runs:
        figs = r.get("figures") or {}
        if not figs:
            continue
        rows = "".join(
            f'<tr><td>{_e(k)}</td><td class="num">{_e(fmt(f.get("value")))} {_e(f.get("unit") or "")}</td>'
            f'<td class="num">{_e(fmt(f.get("thesis"), sig=4))}</td><td class="note">{_e(f.get("note") or "")}</td></tr>'
            for k, f in figs.items() if isinstance(f, dict))
        n_thesis = sum(1 for f in figs.values() if isinstance(f, dict) and f.get("thesis") is not None)
        parts.append(
            f"<details><summary>{_e(r['name'])}: {len(figs)} key figures"
            + (f", {n_thesis} beside a thesis number" if n_thesis else "") + "</summary>"
            '<div class="vn-table"><table><thead><tr><th>figure</th><th>measured</th><th>thesis</th>'
            f"<th>note</th></tr></thead><tbody>{rows}</tbody></table></div></details>")
    return "<h2>Key figures</h2>" + ("".join(parts) or "<p>No notebook has written key figures yet.</p>")


def _provenance_section(runs: list[dict]) -> str:
    """Where and with what the runs ran: one line per distinct commit, package set and
    machine, naming the notebooks that share it (a run record without it says so)."""
    from visnav.reproduce import provenance_line

    groups: dict[str, list[str]] = {}
    for r in runs:
        prov = r.get("provenance")
        line = provenance_line(prov) if isinstance(prov, dict) and prov else "not recorded (an older run record)"
        label = _e(r["name"]) + (f" <small>({_e(r['folder'])})</small>" if r.get("folder") else "")
        groups.setdefault(line, []).append(label)
    if not groups:
        return ""
    items = "".join(f"<li>{_e(line)}: <small>{', '.join(names)}</small></li>" for line, names in groups.items())
    same = "All runs share one commit, package set and machine." if len(groups) == 1 else (
        f"The runs come from {len(groups)} different commits, package sets or machines.")
    return f'<h2 id="provenance">Provenance</h2><p>{same}</p><ul class="prov">{items}</ul>'


def index_page(runs: list[dict]) -> str:
    """The HTML of ``index.html`` for the run records ``runs`` (see ``RunResult``)."""
    ref = sorted((r for r in runs if not r.get("overrides")), key=lambda r: r["name"])
    var = sorted((r for r in runs if r.get("overrides")), key=lambda r: (r["name"], r.get("folder", "")))
    n_ok = sum(r.get("status") == "ok" for r in ref)
    total = sum(float(r.get("seconds", 0)) for r in ref)
    variants = (f"<h2>Variant runs</h2><p>Runs with <code>-p</code> overrides, each in its own folder; "
                f"they never replace a reference report.</p>{_runs_table(var, True)}") if var else ""
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>visnav reports</title>
<style>
body {{ font-family: system-ui, sans-serif; margin: 2em auto; max-width: 1300px; padding: 0 1em;
  color: #222; }}
h2 {{ margin-top: 1.6em; }}
{TABLE_CSS}
.vn-table td small.q, small.q {{ color: #555; font-style: italic; }}
.v-holds {{ color: #176117; font-weight: bold; }} .v-partly {{ color: #8a5a00; font-weight: bold; }}
.v-no {{ color: #a11; font-weight: bold; }} .v-none {{ color: #777; }}
.st-ok {{ color: #176117; font-weight: bold; }} .st-failed, .st-timeout {{ color: #a11; font-weight: bold; }}
.err {{ color: #a11; font-family: monospace; white-space: pre-wrap; max-width: 40em; }}
.prov {{ font-size: 13px; color: #444; }} .prov-top {{ font-size: 13px; color: #555; }}
details {{ margin: 0.3em 0; }} summary {{ cursor: pointer; }}
</style></head><body>
<h1>visnav: reproduced experiments</h1>
<p>West (2014), <em>Enhanced Visual Navigation for Mobile Robots</em>, reproduced on public
data and a physically lit synthetic world. {n_ok} of {len(ref)} reference notebooks ran
({fmt(total)} s of notebook time). Index built {_e(time.strftime("%Y-%m-%d %H:%M:%S %Z"))};
<a href="#provenance">provenance</a> (commit, package versions, machine) at the end.</p>
{_claims_section(ref)}
<h2>Notebooks</h2>
{_runs_table(ref, False)}
{variants}
{_figures_section(ref)}
{_provenance_section(ref + var)}
</body></html>
"""


# ------------------------------------------------------------------ the README's results section

#: The figures the README shows, each as (notebook, the start of the Markdown heading above
#: it, which image under that heading, file name in ``docs/``).
README_FIGURES = (
    ("01_color_invariance", "Figures 1 and 2:", 0, "results_color_invariance.png"),
    ("02_path_detection", "Figure 8:", 0, "results_path_detection.png"),
    ("04_optical_flow_map", "KITTI odometry 06", 0, "results_kitti_odometry.png"),
)

#: The README's results section lies between these two lines.
README_START = "<!-- results: generated by `python -m visnav.report_index readme`; do not edit by hand -->"
README_END = "<!-- results: end -->"

#: Each README image is at most this wide (pixels) and this many bytes.
README_IMAGE_WIDTH = 1000
README_IMAGE_BYTES = 150_000


def results_snapshot(runs: list[dict]) -> dict:
    """What the README's results section shows, from the run records of a reports folder:
    the claim table and where it came from (commit, run date, fast setting or not).

    Only finished reference runs count (as on the index page).
    """
    from visnav.experiments.claims import claim_table, figures_by_notebook

    ref = sorted((r for r in runs if not r.get("overrides")), key=lambda r: r["name"])
    rows = claim_table(figures_by_notebook(ref))
    ok = [r for r in ref if r.get("status") == "ok"]
    commits = sorted({str((r.get("provenance") or {}).get("commit", "unknown")) for r in ok})
    fast = sorted({bool((r.get("parameters") or {}).get("fast")) for r in ok})
    return {
        "notebooks": [r["name"] for r in ok],
        "not_finished": [r["name"] for r in ref if r.get("status") != "ok"],
        "commits": commits,
        "fast": fast == [True],
        "mixed_settings": len(fast) > 1,
        "finished": max((str(r.get("finished", "")) for r in ok), default=""),
        "claims": [{k: r[k] for k in ("key", "statement", "where", "notebook", "measured", "verdict")} for r in rows],
        "figures": [],
    }


def _md(text: Any) -> str:
    """Text for a Markdown table cell (pipes escaped, one line)."""
    return " ".join(str(text).split()).replace("|", "\\|")


def readme_section(snapshot: dict) -> str:
    """The README's results section (Markdown, markers included) for a :func:`results_snapshot`
    with its ``figures`` filled in by :func:`write_readme_results`."""
    claims = snapshot["claims"]
    counts = {}
    for c in claims:
        counts[c["verdict"]] = counts.get(c["verdict"], 0) + 1
    from visnav.experiments.claims import VERDICTS

    summary = ", ".join(f"{counts[v]} {v}" for v in VERDICTS if v in counts)
    setting = ("each notebook's small `--fast` setting (fewer frames, worlds and seeds than the reference "
               "run: numbers and intervals differ from `make reproduce`'s)" if snapshot["fast"] else
               "the reference setting (`make reproduce`)")
    if snapshot.get("mixed_settings"):
        setting = "a mix of fast and reference settings"
    lines = [README_START, "", "## Results", "",
             f"What the reproduction finds, from a run of {len(snapshot['notebooks'])} notebooks in {setting}, "
             f"at commit {', '.join(f'`{c}`' for c in snapshot['commits']) or 'unknown'} "
             f"(finished {snapshot['finished'] or 'unknown'})."
             + (f" Not finished in that run: {', '.join(snapshot['not_finished'])}." if snapshot["not_finished"] else "")
             + " `reports/index.html` has the same table with the thesis's words beside each claim, then every "
             "key figure; refresh this section from a run with `python -m visnav.report_index readme` "
             "(`tests/test_readme_results.py` checks that it matches `docs/results.json`).", "",
             f"{len(claims)} thesis claims: {summary}.", "",
             "| claim (thesis) | notebook | measured | verdict |", "|---|---|---|---|"]
    for c in claims:
        lines.append(f"| {_md(c['statement'])} <sub>{_md(c['where'])}</sub> | {_md(c['notebook'])} | "
                     f"{_md(c['measured'])} | **{_md(c['verdict'])}** |")
    for f in snapshot.get("figures", []):
        lines += ["", f"**{_md(f['caption'])}** (notebook `{f['notebook']}`)", "",
                  f"![{_md(f['caption'])}]({f['file']})"]
    lines += ["", README_END]
    return "\n".join(lines)


def _image_under(nb_path, heading: str, which: int) -> bytes:
    """The ``which``-th image output under the first Markdown heading starting with ``heading``."""
    import base64

    import nbformat

    nb = nbformat.read(str(nb_path), as_version=4)
    found, images = False, []
    for cell in nb.cells:
        if cell.cell_type == "markdown":
            heads = [ln for ln in cell.source.splitlines() if ln.startswith("#")]
            if heads and found and images:
                break
            if any(h.lstrip("#").strip().startswith(heading) for h in heads):
                found = True
        elif found:
            for out in cell.get("outputs", []):
                data = out.get("data") or {}
                for kind in ("image/png", "image/jpeg"):
                    if kind in data:
                        images.append(base64.b64decode(data[kind]))
                        break
    if not found:
        raise ValueError(f"{nb_path.name} has no heading starting with {heading!r}")
    if which >= len(images):
        raise ValueError(f"{nb_path.name} has {len(images)} image(s) under {heading!r}, not {which + 1}")
    return images[which]


def small_png(raw: bytes, max_width: int = README_IMAGE_WIDTH, max_bytes: int = README_IMAGE_BYTES) -> bytes:
    """An image (PNG or JPEG bytes) as a palette PNG at most ``max_width`` pixels wide and
    ``max_bytes`` long (narrower until it fits)."""
    import io

    from PIL import Image

    img = Image.open(io.BytesIO(raw)).convert("RGB")
    width = min(max_width, img.width)
    while True:
        h = max(1, round(img.height * width / img.width))
        small = img.resize((width, h), Image.Resampling.LANCZOS) if width != img.width else img
        buf = io.BytesIO()
        small.quantize(256, method=Image.Quantize.MEDIANCUT, dither=Image.Dither.NONE).save(
            buf, "PNG", optimize=True)
        if len(buf.getvalue()) <= max_bytes or width <= 200:
            return buf.getvalue()
        width = int(width * 0.85)


def write_readme_results(reports, readme="README.md", docs="docs") -> dict:
    """Refresh the README's results section from the reports folder ``reports``.

    Writes ``docs/results.json`` (the snapshot the section is made from), the images of
    :data:`README_FIGURES` as small PNGs in ``docs/``, and the section of ``readme``
    between :data:`README_START` and :data:`README_END` (added at the end if missing).
    Returns the snapshot.

    Raises
    ------
    ValueError
        One sentence when the reports folder has no run records or a figure is missing.
    """
    import json
    from pathlib import Path

    from visnav._io import write_bytes, write_json, write_text

    rep, docs_dir, readme_path = Path(reports), Path(docs), Path(readme)
    manifest = rep / "runs.json"
    if not manifest.is_file():
        raise ValueError(f"{manifest} does not exist; run `visnav reproduce` first")
    runs = json.loads(manifest.read_text(encoding="utf-8")).get("runs", [])
    snap = results_snapshot(runs)
    if not snap["notebooks"]:
        raise ValueError(f"{manifest} has no finished reference run")
    images = {}
    for nb, heading, which, file in README_FIGURES:
        if nb not in snap["notebooks"]:
            continue
        images[file] = small_png(_image_under(rep / f"{nb}.ipynb", heading, which))
        snap["figures"].append({"notebook": nb, "caption": _heading_text(rep / f"{nb}.ipynb", heading),
                                "file": f"{docs_dir.as_posix()}/{file}"})
    text = readme_path.read_text(encoding="utf-8")
    section = readme_section(snap)
    if README_START in text and README_END in text:
        head, rest = text.split(README_START, 1)
        text = head + section + rest.split(README_END, 1)[1]
    else:
        text = text.rstrip("\n") + "\n\n" + section + "\n"
    for file, data in images.items():
        write_bytes(docs_dir / file, data)
    write_json(docs_dir / "results.json", snap)
    write_text(readme_path, text)
    return snap


def _heading_text(nb_path, heading: str) -> str:
    import nbformat

    for cell in nbformat.read(str(nb_path), as_version=4).cells:
        if cell.cell_type == "markdown":
            for ln in cell.source.splitlines():
                if ln.startswith("#") and ln.lstrip("#").strip().startswith(heading):
                    return ln.lstrip("#").strip()
    return heading


def readme_results_section(readme="README.md") -> str:
    """The results section as it stands in ``readme`` (markers included; "" if absent)."""
    from pathlib import Path

    text = Path(readme).read_text(encoding="utf-8")
    if README_START not in text or README_END not in text:
        return ""
    return README_START + text.split(README_START, 1)[1].split(README_END, 1)[0] + README_END


def main(argv: list[str] | None = None) -> int:
    """``python -m visnav.report_index readme [--reports DIR]``: refresh the README's results."""
    import argparse
    import sys

    p = argparse.ArgumentParser(prog="python -m visnav.report_index",
                                description="Refresh the README's results section from a reports folder.")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("readme", help="write docs/results.json, its images and the README's results section")
    r.add_argument("--reports", default="reports", help="the reports folder of a run (default: reports)")
    r.add_argument("--readme", default="README.md")
    r.add_argument("--docs", default="docs")
    args = p.parse_args(argv)
    try:
        snap = write_readme_results(args.reports, args.readme, args.docs)
    except (ValueError, OSError) as exc:
        print(f"python -m visnav.report_index: {exc}", file=sys.stderr)
        return 1
    print(f"{args.readme}: results of {len(snap['notebooks'])} notebooks, {len(snap['claims'])} claims, "
          f"{len(snap['figures'])} figures in {args.docs}/")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
