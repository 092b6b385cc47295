"""The reports' ``index.html``: the thesis's claims against ours, notebook status, key figures.

Built by :func:`visnav.reproduce.build_index` from the run records in ``runs.json``:

1. **Thesis claim vs measured**: every claim of :data:`visnav.thesis.CLAIMS` with our
   measurement and the verdict of :mod:`visnav.experiments.claims`, computed from the key
   figures of the reference runs (a claim whose notebook did not run says so);
2. **Notebooks**: status, run time and the parameters each reference run used;
3. **Variant runs** (runs with ``-p`` overrides), apart from the reference runs;
4. **Key figures** of each reference run, collapsed, beside the thesis's number where it
   gives one.
"""

from __future__ import annotations

import html
from typing import Any

from visnav.experiments._report import TABLE_CSS, fmt

__all__ = ["index_page"]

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
details {{ margin: 0.3em 0; }} summary {{ cursor: pointer; }}
</style></head><body>
<h1>visnav: reproduced experiments</h1>
<p>West (2014), <em>Enhanced Visual Navigation for Mobile Robots</em>, reproduced on public
data and a physically lit synthetic world. {n_ok} of {len(ref)} reference notebooks ran
({fmt(total)} s of notebook time).</p>
{_claims_section(ref)}
<h2>Notebooks</h2>
{_runs_table(ref, False)}
{variants}
{_figures_section(ref)}
</body></html>
"""
