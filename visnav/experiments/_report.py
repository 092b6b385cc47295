"""The key-figures record every notebook writes as ``<name>.json``.

Layout (read by ``visnav.reproduce`` for ``reports/index.html``)::

    {"name": "01_color_invariance",
     "parameters": {...},
     "figures": {"<key>": {"value": 0.12, "unit": "ms", "thesis": 15.6, "note": "..."}}}
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

from visnav._io import write_json

__all__ = [
    "SCRATCH_DIR",
    "TABLE_CSS",
    "WIDE_TABLE_PX",
    "Prose",
    "Table",
    "figure",
    "figures_frame",
    "figures_table",
    "fmt",
    "key_columns_first",
    "markdown_cell_problems",
    "number_words",
    "prose_problems",
    "stray_numbers",
    "thesis_constants",
    "paragraph",
    "render_value",
    "settings_table",
    "show_table",
    "split_columns",
    "table_html",
    "table_width_px",
    "write_figures",
]

#: Where a notebook run outside ``visnav reproduce`` writes its key figures.
SCRATCH_DIR = ".visnav"


def figure(value: Any, unit: str = "", thesis: Any = None, note: str = "") -> dict:
    """One key figure: the measured ``value``, its ``unit``, the thesis's number or None."""
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"figure value must be finite, got {value!r} (note: {note!r})")
    if hasattr(value, "item"):
        value = value.item()
    if hasattr(thesis, "item"):
        thesis = thesis.item()
    return {"value": value, "unit": unit, "thesis": thesis, "note": note}


def write_figures(
    name: str,
    parameters: dict,
    figures: dict[str, dict],
    path: str | os.PathLike | None = None,
) -> Path:
    """Write the key-figures JSON atomically.

    Parameters
    ----------
    name : str
        Notebook name, e.g. ``"01_color_invariance"``.
    parameters : dict
        The notebook's parameters as run.
    figures : dict of str to dict
        Each value made by :func:`figure`.
    path : path-like, optional
        Where to write; defaults to ``.visnav/<name>.json`` in the current folder (a
        folder git ignores, so a notebook run in JupyterLab or with papermill leaves no
        untracked file beside the notebooks).
    """
    for key, fig in figures.items():
        if not isinstance(fig, dict) or "value" not in fig:
            raise ValueError(f"figure {key!r} must be made by figure(), got {fig!r}")
    target = Path(path) if path else Path(SCRATCH_DIR) / f"{name}.json"
    return write_json(target, {"name": name, "parameters": parameters, "figures": figures})


# ------------------------------------------------------------------ report style helpers

import html as _html
import re as _re
import string as _string


def fmt(value: Any, sig: int = 3, sign: bool = False) -> str:
    """A number as a reader wants it: ``sig`` significant figures, thousands grouped.

    Integers print whole; floats of 1000 or more print without decimals; others with ``sig``
    significant figures and no exponent (very small or large values excepted). None and NaN
    print as an empty string; text prints as is.

    Examples
    --------
    >>> fmt(3102.333333), fmt(0.046767), fmt(12), fmt(None), fmt(0.0), fmt(0.25, sign=True)
    ('3,102', '0.0468', '12', '', '0', '+0.25')
    >>> fmt(1.0), fmt(-0.0), fmt(2.5e-7)
    ('1', '0', '2.5e-07')
    """
    if value is None:
        return ""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if hasattr(value, "item") and not isinstance(value, (list, tuple, dict)):
        value = value.item()
    if isinstance(value, int):
        text = f"{value:,}"
        return ("+" + text) if sign and value > 0 else text
    if isinstance(value, float):
        if not math.isfinite(value):
            return "" if math.isnan(value) else ("∞" if value > 0 else "−∞")
        if value == 0:
            return "0"
        a = abs(value)
        if a >= 1000:
            text = f"{value:,.0f}"
        elif a < 1e-4 or a >= 1e7:
            text = f"{value:.{sig - 1}e}"
            mant, exp = text.split("e")
            text = mant.rstrip("0").rstrip(".") + "e" + exp
        else:
            decimals = max(sig - 1 - int(math.floor(math.log10(a))), 0)
            text = f"{value:.{decimals}f}"
            if "." in text:
                text = text.rstrip("0").rstrip(".")
        if text in ("-0", "0"):
            return "0"
        return ("+" + text) if sign and value > 0 else text
    if isinstance(value, (list, tuple)):
        return ", ".join(fmt(v, sig) for v in value)
    return str(value)


def _cell_text(v: Any, sig: int) -> str:
    if isinstance(v, float) and math.isnan(v):
        return ""
    return fmt(v, sig)


#: Text cells up to this many characters never wrap (a label such as "KITTI 06 (pitch 1.07 deg, estimated)").
SHORT_CELL = 40

#: CSS shared by the index page and the tables the notebooks show: wide tables scroll
#: inside their box with a scrollbar that stays visible (also where the system hides
#: scrollbars until used), a shadow at the edge where more columns lie, and their first
#: column held in place; numbers align right, short labels stay on one line, notes wrap.
TABLE_CSS = """
.vn-table { overflow-x: auto; max-width: 100%; margin: 0.4em 0 1em; scrollbar-width: auto;
  scrollbar-color: #8a8a8a #ececec; }
.vn-table::-webkit-scrollbar { height: 12px; width: 12px; }
.vn-table::-webkit-scrollbar-track { background: #ececec; }
.vn-table::-webkit-scrollbar-thumb { background: #8a8a8a; border-radius: 6px; border: 2px solid #ececec; }
.vn-table table { border-collapse: collapse; font-size: 13px; }
.vn-table th, .vn-table td { border-bottom: 1px solid #ddd; padding: 3px 8px; text-align: left !important;
  vertical-align: top; }
.vn-table td.short { white-space: nowrap; }
.vn-table td.num { text-align: right !important; font-variant-numeric: tabular-nums; white-space: nowrap; }
.vn-table th { background: #f4f4f4; }
.vn-table caption, .vn-table .vn-caption { caption-side: top; text-align: left; font-weight: 600;
  padding: 2px 0 4px; font-size: 13px; }
.vn-table td.note { min-width: 18em; max-width: 40em; white-space: normal; }
.vn-table details summary { cursor: pointer; color: #245; margin: 4px 0; }
.vn-table.vn-wide { background:
    linear-gradient(to right, #fff 30%, rgba(255,255,255,0)) left center / 40px 100% no-repeat local,
    linear-gradient(to left, #fff 30%, rgba(255,255,255,0)) right center / 40px 100% no-repeat local,
    radial-gradient(farthest-side at 0 50%, rgba(0,0,0,.28), rgba(0,0,0,0)) left center / 14px 100% no-repeat scroll,
    radial-gradient(farthest-side at 100% 50%, rgba(0,0,0,.28), rgba(0,0,0,0)) right center / 14px 100% no-repeat scroll; }
.vn-table.vn-wide tr > :first-child { position: sticky; left: 0; z-index: 1; background: #fff;
  box-shadow: 1px 0 0 #ccc; }
.vn-table.vn-wide thead tr > :first-child { background: #f4f4f4; }
.vn-table .vn-scroll-hint { font-weight: normal; color: #666; font-size: 12px; }
"""

#: A table estimated wider than this many pixels (at the table font) counts as wide: its
#: caption says how many columns it has and that it scrolls sideways, and its first column
#: stays in view while it scrolls. A report page's content is about 1,150 px wide at a
#: 1,400 px window.
WIDE_TABLE_PX = 1100


def table_width_px(df, sig: int = 3, index: bool = True) -> int:
    """A rough width in pixels of ``df`` rendered by :func:`table_html` (13 px font:
    about 7 px a character, 16 px of padding a cell); used to tell a wide table."""
    d = df.reset_index() if index and not _plain_index(df) else df
    total = 0
    for c in d.columns:
        texts = [_cell_text(v, sig) for v in d[c].head(50)]
        longest = max([len(str(c))] + [len(t) for t in texts])
        if str(c) == "note":
            longest = min(longest, 40)  # notes wrap at 40 em
        total += 7 * min(longest, SHORT_CELL * 2) + 16
    return total


def key_columns_first(df, key_columns=()):
    """``df`` with the ``key_columns`` (those present, in the order given) moved to the front.

    >>> import pandas as pd
    >>> list(key_columns_first(pd.DataFrame(columns=["a", "b", "c"]), ["c", "x"]).columns)
    ['c', 'a', 'b']
    """
    first = [c for c in key_columns if c in df.columns]
    return df[first + [c for c in df.columns if c not in first]]


def split_columns(df, key_columns=(), max_columns: int = 10) -> list:
    """``df`` cut into several tables of at most ``max_columns`` columns, each repeating the
    ``key_columns`` (the row labels) first: for a table too wide to read in one piece.

    >>> import pandas as pd
    >>> parts = split_columns(pd.DataFrame(columns=["set", *"abcde"]), ["set"], max_columns=3)
    >>> [list(p.columns) for p in parts]
    [['set', 'a', 'b'], ['set', 'c', 'd'], ['set', 'e']]
    """
    keys = [c for c in key_columns if c in df.columns]
    rest = [c for c in df.columns if c not in keys]
    step = max(max_columns - len(keys), 1)
    return [df[keys + rest[i:i + step]] for i in range(0, max(len(rest), 1), step)]


def table_html(df, caption: str = "", *, sig: int = 3, max_rows: int = 15, summary=None,
               index: bool = True, key_columns=()) -> str:
    """A DataFrame as a styled HTML table (``.vn-table``), long ones collapsed.

    Parameters
    ----------
    df : pandas.DataFrame
        The table. NaN and None cells are left blank.
    caption : str
        A title above the table (say what it shows and on which sets).
    sig : int
        Significant figures for floats (see :func:`fmt`).
    max_rows : int
        A table with more rows shows ``summary`` (or its first ``max_rows`` rows) and the
        full table inside a collapsed ``<details>``.
    summary : pandas.DataFrame, optional
        A short table shown in place of a long one (e.g. a pivot or a group mean).
    index : bool
        Show the index as the first column(s).
    key_columns : sequence of str
        Columns to show first (those present), e.g. the row label and the headline score,
        so that they are on screen before the table scrolls.

    A table wider than :data:`WIDE_TABLE_PX` gets ``vn-wide``: its caption names its
    column count and says that it scrolls sideways, its first column stays in view.
    """
    wide = table_width_px(df, sig, index) > WIDE_TABLE_PX

    def render(d, cap: str) -> str:
        d = d.reset_index() if index and not _plain_index(d) else d
        d = key_columns_first(d, key_columns)
        head = "".join(f"<th>{_html.escape(str(c))}</th>" for c in d.columns)
        rows = []
        for rec in d.itertuples(index=False):
            cells = []
            for c, v in zip(d.columns, rec):
                num = isinstance(v, (int, float)) and not isinstance(v, bool)
                text = _cell_text(v, sig)
                cls = (' class="num"' if num else ' class="note"' if str(c) == "note"
                       else ' class="short"' if len(text) <= SHORT_CELL else "")
                cells.append(f"<td{cls}>{_html.escape(text)}</td>")
            rows.append("<tr>" + "".join(cells) + "</tr>")
        hint = (f' <span class="vn-scroll-hint">({len(d.columns)} columns: scroll sideways for the rest '
                '&#8594;)</span>') if wide and cap else ""
        # The caption is a line above the table, not a <caption>: a <caption> is as wide as
        # its table, so a narrow table's caption wrapped over several lines.
        cap_html = f'<div class="vn-caption">{_html.escape(cap)}{hint}</div>' if cap else ""
        return f"{cap_html}<table><thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table>"

    if len(df) <= max_rows:
        body = render(df, caption)
    else:
        short = summary if summary is not None else df.head(max_rows)
        label = "summary" if summary is not None else f"first {max_rows} rows"
        body = (render(short, f"{caption} ({label}; {len(df)} rows in all)" if caption else "")
                + f"<details><summary>show all {len(df)} rows</summary>{render(df, '')}</details>")
    return f'<div class="vn-table{" vn-wide" if wide else ""}"><style>{TABLE_CSS}</style>{body}</div>'


def _plain_index(df) -> bool:
    import pandas as pd

    return isinstance(df.index, pd.RangeIndex) and df.index.name is None


class Table:
    """A table for a notebook cell: renders as :func:`table_html` (``_repr_html_``)."""

    def __init__(self, df, caption: str = "", **kwargs):
        self.df, self.caption, self.kwargs = df, caption, kwargs

    def _repr_html_(self) -> str:
        return table_html(self.df, self.caption, **self.kwargs)

    def __repr__(self) -> str:
        return f"Table({self.caption!r}, {len(self.df)} rows)"


def show_table(df, caption: str = "", **kwargs) -> Table:
    """Show ``df`` in a notebook with the shared report style (see :func:`table_html`)."""
    return Table(df, caption, **kwargs)


def figures_frame(figures: dict[str, dict]):
    """The key figures as a DataFrame: figure, measured (with unit), thesis, note.

    The thesis column is blank where the thesis gives no number.
    """
    import pandas as pd

    rows = []
    for key, f in figures.items():
        unit = f.get("unit") or ""
        rows.append({"figure": key, "measured": f"{fmt(f.get('value'))} {unit}".strip(),
                     "thesis": (f"{fmt(f.get('thesis'), sig=4)} {unit}".strip() if f.get("thesis") is not None else ""),
                     "note": f.get("note") or ""})
    return pd.DataFrame(rows, columns=["figure", "measured", "thesis", "note"])


def figures_table(figures: dict[str, dict], caption: str = "Key figures (written to this notebook's JSON)") -> Table:
    """The key figures as a styled table, collapsed when long."""
    return show_table(figures_frame(figures), caption, index=False, max_rows=25)


class Prose:
    """A result paragraph rendered from key figures (Markdown in the notebook).

    The output carries metadata ``visnav_prose`` naming each figure it quotes and the text
    it printed, so a test can check the paragraph against the notebook's JSON.
    """

    def __init__(self, text: str, values: dict[str, dict]):
        self.text, self.values = text, values

    def _repr_markdown_(self) -> str:
        return self.text

    def _repr_mimebundle_(self, include=None, exclude=None):
        return ({"text/markdown": self.text, "text/plain": self.text},
                {"visnav_prose": {"values": self.values}})

    def __str__(self) -> str:
        return self.text


def render_value(value: Any, spec: str = "") -> str:
    """A figure's value as :func:`paragraph` prints it: ``spec`` is ``""`` (:func:`fmt`),
    ``"pct"`` (times 100, with %), ``"sign"`` (with + for positive), ``"abs"``
    (magnitude) or ``"full"`` (a setting, printed in full: 43.58, not 43.6)."""
    if spec == "full":
        return fmt(value, sig=8)
    if spec == "pct":
        return fmt(value * 100) + " %"
    if spec == "sign":
        return fmt(value, sign=True)
    if spec == "abs":
        return fmt(abs(value))
    if spec == "":
        return fmt(value)
    raise ValueError(f"unknown format {spec!r} in a paragraph template; use '', 'pct', 'sign', 'abs' or 'full'")


def paragraph(template: str, figures: dict[str, dict], **words: str) -> Prose:
    """Render a result paragraph: ``{key}`` fields take the figure's value, formatted.

    Parameters
    ----------
    template : str
        Markdown with ``{figure_key}`` or ``{figure_key:spec}`` fields (specs of
        :func:`render_value`) and ``{word}`` fields for the ``words``.
    figures : dict
        The key figures (made by :func:`figure`).
    **words : str
        Verdict words and names chosen by code (``holds`` / ``does not hold``); they may not
        contain digits: every number must come from a figure.

    Examples
    --------
    >>> figs = {"gain_m": figure(0.2241, "m")}
    >>> str(paragraph("The filter gains {gain_m} m: the claim {v}.", figs, v="holds"))
    'The filter gains 0.224 m: the claim holds.'
    """
    values: dict[str, dict] = {}
    out = []
    for literal, field, spec, _ in _string.Formatter().parse(template):
        out.append(literal)
        if field is None:
            continue
        if field in words:
            w = str(words[field])
            if _re.search(r"\d", w):
                raise ValueError(f"word {field!r} = {w!r} contains a number; pass numbers as figures")
            out.append(w)
        elif field in figures:
            text = render_value(figures[field]["value"], spec or "")
            values[f"{field}:{spec or ''}"] = {"key": field, "spec": spec or "", "text": text}
            out.append(text)
        else:
            raise ValueError(f"paragraph field {field!r} is neither a key figure nor a word; "
                             f"figures: {', '.join(figures)}")
    return Prose("".join(out), values)


def settings_table(obj, caption: str = "Settings") -> Table:
    """A dataclass or dict of settings as a two-column table (name, value): no raw repr."""
    import dataclasses

    import pandas as pd

    items = dataclasses.asdict(obj) if dataclasses.is_dataclass(obj) else dict(obj)
    rows = [{"setting": k, "value": fmt(v) if not isinstance(v, str) else v} for k, v in items.items()]
    return show_table(pd.DataFrame(rows), caption, index=False, max_rows=40)


# ------------------------------------------------------------------ prose checks

#: Words that state a measured ratio or count without a digit ("twice as fast").
NUMBER_WORDS = ("twice", "thrice", "half as", "halved", "halves the", "doubled", "doubles", "tripled", "triples",
                "tenfold", "hundredfold", "an order of magnitude")

#: Numbers that are references, not measurements: thesis sections, figures, tables, equations,
#: notebooks, data-set sequence names, the confidence level, the working frame size, and the
#: version numbers in method names.
_REFERENCES = (
    r"(?:thesis|section|sections|chapter|§)\s+[1-6](?:\.\d){1,2}(?:\s*(?:[,–-]|and|to)\s*[1-6](?:\.\d){1,2})*",
    r"\(\s*[1-6](?:\.\d){1,2}(?:\s*(?:[,–-]|and)\s*[1-6](?:\.\d){1,2})*\s*[,;)]",
    r"(?:Figures?|Figs?\.?|Tables?|eqs?\.?|equations?|notebooks?|KITTI odometry sequence|sequence)\s+\d+"
    r"(?:\s*(?:[,–-]|and|through|to)\s*\d+)*",
    r"KITTI \d\d\b",
    r"\b95 %",
    r"240\s*[×x]\s*320",
    r"FastSLAM \d\.\d",
    r"^#+\s*\d\d\b",
    r"^\s*\d+\.\s",  # list numbering
    r"(?:thesis's|in|of|from|see)\s+[1-6]\.\d(?:\.\d)?\b",
    r"(?<![\d.,])\b0\d\b(?![.,]\d)(?!\s*%)",  # notebook numbers (00-08)
    r"frames? \d+\s*[-–]\s*\d+",  # a data set's frame range
    r"[A-Z][A-Za-z&.,\s]*? (?:19|20)\d\d\b",  # a citation's year
)


def thesis_constants() -> set[str]:
    """The thesis's own numbers as prose prints them (``fmt`` and in full): quoting the
    thesis is not typing a measurement."""
    from visnav import thesis

    out: set[str] = set()
    for n in thesis.NUMBERS.values():
        for v in (n.value if isinstance(n.value, tuple) else (n.value,)):
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                out |= {fmt(v), fmt(v, sig=8), fmt(float(v), sig=4)}
    return out


def _strip_references(text: str) -> str:
    text = _re.sub(r"`[^`]*`", " ", text)  # code spans: names and settings, not prose
    text = _re.sub(r"\$[^$]*\$", " ", text)  # maths
    text = _re.sub(r"<[^>]+>", " ", text)  # HTML tags
    for pat in _REFERENCES:
        text = _re.sub(pat, " ", text, flags=_re.MULTILINE | _re.IGNORECASE)
    return text


def stray_numbers(text: str, allowed=()) -> list[str]:
    """Numbers in ``text`` that are neither references (sections, figures, notebooks, ...),
    thesis constants, nor in ``allowed`` (the texts of the figures the prose quotes).

    Examples
    --------
    >>> stray_numbers("In 5 of 7 frames (thesis 4.1.3, Table 2) the IoU was 0.8.", allowed={"0.8"})
    ['5', '7']
    """
    bare = _strip_references(text)
    ok = {str(a).replace(" %", "").lstrip("+") for a in allowed} | thesis_constants()
    for a in allowed:  # a quoted text figure (a name) may hold digits of its own
        ok |= {t.rstrip(".,;:").lstrip("+") for t in _re.findall(r"[-+]?\d[\d,.]*", str(a))}
    tokens = [t.rstrip(".,;:").lstrip("+") for t in _re.findall(r"(?<![\w.])[-+−]?\d[\d,.]*(?:e[-+]?\d+)?", bare)]
    return [t for t in tokens if t and t.replace("−", "-") not in ok and t.lstrip("-−") not in ok]


def number_words(text: str) -> list[str]:
    """The :data:`NUMBER_WORDS` in ``text`` (a measured ratio written as a word)."""
    low = text.lower()
    return [w for w in NUMBER_WORDS if _re.search(rf"\b{_re.escape(w)}\b", low)]


def markdown_cell_problems(nb) -> list[str]:
    """Numbers typed into a notebook's Markdown cells (which no code renders): one line per
    cell that has any, naming them. References, thesis constants, code spans and maths
    are not counted."""
    out = []
    for i, cell in enumerate(nb.cells):
        if cell.cell_type != "markdown":
            continue
        stray = stray_numbers(cell.source)
        if stray:
            out.append(f"Markdown cell {i}: typed numbers {stray}")
    return out


def prose_problems(nb, figures: dict[str, dict]) -> list[str]:
    """What is wrong with the prose an executed notebook printed: numbers a rendered
    paragraph did not take from its key figures (``figures``, the notebook's JSON), a
    quoted figure whose text is not the JSON's, number words in result prose, and Markdown
    output printed without the record of :class:`Prose` (``Markdown(...)``) that holds a
    number."""
    out = []
    for i, cell in enumerate(nb.cells):
        for o in cell.get("outputs", []):
            data = o.get("data", {})
            if "text/markdown" not in data:
                continue
            text = data["text/markdown"]
            text = "".join(text) if isinstance(text, list) else text
            meta = o.get("metadata", {}).get("visnav_prose")
            if meta is None:
                stray = stray_numbers(text)
                if stray:
                    out.append(f"cell {i}: Markdown output with numbers not rendered from figures {stray}")
                continue
            for v in meta["values"].values():
                if v["key"] not in figures:
                    out.append(f"cell {i}: quotes {v['key']!r}, which is not a key figure")
                elif render_value(figures[v["key"]]["value"], v["spec"]) != v["text"]:
                    out.append(f"cell {i}: {v['key']!r} printed as {v['text']!r}, not as the JSON has it")
            stray = stray_numbers(text, {v["text"] for v in meta["values"].values()})
            if stray:
                out.append(f"cell {i}: numbers typed into the prose {stray}")
            words = number_words(text)
            if words:
                out.append(f"cell {i}: number words in the prose {words}")
    return out
