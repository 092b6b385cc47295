"""Run the experiment notebooks headlessly and publish them as HTML reports.

``visnav reproduce`` executes each notebook in ``notebooks/`` with papermill, writes
``<out>/<name>.ipynb``, ``<out>/<name>.html`` (code hidden unless asked) and the
notebook's own ``<out>/<name>.json`` of key figures, and rebuilds ``<out>/index.html``:
one row per experiment with its status, run time, parameters and key figures beside the
thesis's. A notebook that fails or times out does not stop the others: its report still
renders with the error shown, and the index marks it failed.

Every file is produced in a private staging folder inside ``<out>`` and moved into place
only when complete, so ``<out>`` never holds a half-written report; a staging folder left
by a run that was killed is removed by the next run. Each notebook's run is recorded in
``<out>/<name>.run.json`` (checked before it is saved), and ``runs.json`` and
``index.html`` are rebuilt from those records after every notebook, so one damaged
record shows as one damaged row and cannot stop a later run. A run holds a lock on
``<out>`` (:func:`visnav._io.folder_lock`): a second run into the same folder stops at
once with a sentence saying which run holds it.

Every report opens with a link back to the index and a line of provenance (:func:`provenance`:
the commit, package versions and machine, with the run's end time and length), kept in its
run record too; a variant run's page adds a banner naming each override beside its default.
Figures are stored compactly (:func:`compact_images`), and the folder's lock file goes when
the run ends.

A run with ``-p`` overrides never replaces the reference report: unless ``out_dir`` is
given, it goes to its own folder ``reports/runs/<name>-<hash of its parameters>/`` (its
record ``reports/<name>-<hash>.run.json``), and the index lists reference runs and variant
runs apart. Notebooks run in parallel (``jobs``), each in its own kernel.
"""

from __future__ import annotations

import hashlib
import html
import json
import math
import os
import shutil
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor, as_completed
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterable

from visnav._io import folder_lock, json_safe, write_json, write_text

__all__ = [
    "DEFAULT_OUT",
    "RunResult",
    "build_index",
    "coerce_value",
    "compact_images",
    "find_notebooks",
    "notebook_parameters",
    "notebooks_dir",
    "page_header",
    "parameters_hash",
    "provenance",
    "provenance_line",
    "parse_value",
    "read_figures",
    "run_folder",
    "run_notebook",
    "reproduce",
    "strip_notebooks",
]

#: Seconds one cell may run before the notebook counts as timed out.
DEFAULT_CELL_TIMEOUT = 1200

_MANIFEST = "runs.json"
_RECORD = ".run.json"  # <out>/<name>.run.json: one notebook's RunResult
_SCALARS = (bool, int, float, str, type(None))

#: Where reports go when no ``out_dir`` is given (relative to the working folder).
DEFAULT_OUT = "reports"

#: Subfolder of the reports folder that holds one folder per variant run.
RUNS_SUBDIR = "runs"


def notebooks_dir() -> Path:
    """The project's ``notebooks/`` folder (``$VISNAV_NOTEBOOKS`` overrides it)."""
    env = os.environ.get("VISNAV_NOTEBOOKS")
    d = Path(env) if env else Path(__file__).resolve().parents[1] / "notebooks"
    if not d.is_dir():
        raise FileNotFoundError(f"notebook folder {d} does not exist")
    return d


def find_notebooks(names: Iterable[str] = (), folder: str | os.PathLike | None = None) -> list[Path]:
    """The notebooks to run, in name order.

    Each of ``names`` may be a full stem (``01_color_invariance``), its number (``01``)
    or the part after the number (``color_invariance``). No names means all notebooks.
    """
    d = Path(folder) if folder else notebooks_dir()
    every = sorted(p for p in d.glob("*.ipynb") if not p.name.startswith("."))
    if not every:
        raise FileNotFoundError(f"no notebooks (*.ipynb) in {d}")
    names = list(names)
    if not names:
        return every
    chosen: list[Path] = []
    for name in names:
        stem = Path(name).stem
        hits = [p for p in every if p.stem == stem or p.stem.split("_", 1)[0] == stem
                or (p.stem.split("_", 1) + [""])[1] == stem]
        if not hits:
            raise ValueError(
                f"no notebook named {name!r}; choose from {', '.join(p.stem for p in every)}"
            )
        for p in hits:
            if p not in chosen:
                chosen.append(p)
    return sorted(chosen)


def notebook_parameters(path: str | os.PathLike) -> dict[str, dict]:
    """The parameters a notebook declares in its cell tagged ``parameters``.

    Returns a dict of name to papermill's description (``default``, ``inferred_type_name``,
    ``help``).
    """
    import papermill

    params = papermill.inspect_notebook(str(path))
    if not params:
        raise ValueError(f"notebook {path} has no cell tagged 'parameters'")
    return dict(params)


def parse_value(text: str) -> Any:
    """Turn a ``-p KEY VALUE`` string into a Python value (bool, int, float, None or str).

    Lists and dicts may be given in JSON (``[1, 2]``).
    """
    t = text.strip()
    low = t.lower()
    if low in ("true", "false"):
        return low == "true"
    if low in ("none", "null"):
        return None
    for conv in (int, float):
        try:
            return conv(t)
        except ValueError:
            pass
    if t[:1] in "[{":
        try:
            return json.loads(t)
        except json.JSONDecodeError:
            raise ValueError(f"parameter value {text!r} looks like JSON but does not parse") from None
    return t


_TYPES: dict[str, tuple[type, ...]] = {"int": (int,), "float": (int, float), "bool": (bool,), "str": (str,)}


def coerce_value(notebook: str, key: str, value: Any, type_name: str | None) -> Any:
    """Check an override against the type its notebook declares, converting where safe.

    Parameters
    ----------
    notebook : str
        The notebook's name (for the message).
    key : str
        The parameter's name.
    value : Any
        The value given: a Python value, or the text of a ``-p KEY VALUE`` (parsed with
        :func:`parse_value` unless the parameter takes a string).
    type_name : str or None
        papermill's ``inferred_type_name`` (``"int"``, ``"float"``, ``"bool"``, ``"str"``,
        or ``"None"`` when the cell gives no annotation).

    Returns
    -------
    Any
        The value to inject (an int given for a float parameter becomes a float).

    Raises
    ------
    ValueError
        If the value does not have the declared type.

    Examples
    --------
    >>> coerce_value("01_color_invariance", "theta_deg", "40", "float")
    40.0
    >>> coerce_value("01_color_invariance", "seed", "x", "int")
    Traceback (most recent call last):
    ...
    ValueError: parameter 'seed' of 01_color_invariance takes an int, got 'x'
    """
    kinds = _TYPES.get(str(type_name))
    if isinstance(value, str) and kinds != (str,):
        value = parse_value(value)
    if kinds is None:
        return value
    ok = isinstance(value, kinds) and (bool in kinds or not isinstance(value, bool))
    if not ok:
        article = "an" if type_name == "int" else "a"
        raise ValueError(f"parameter {key!r} of {notebook} takes {article} {type_name}, got {value!r}")
    return float(value) if type_name == "float" else value


def parameters_hash(parameters: dict) -> str:
    """A short, stable hash of a parameter dict (8 hex digits), for a variant run's folder.

    >>> parameters_hash({"theta_deg": 40.0}) == parameters_hash({"theta_deg": 40.0})
    True
    >>> len(parameters_hash({}))
    8
    """
    text = json.dumps(parameters, sort_keys=True, default=str)
    return hashlib.sha1(text.encode("utf-8")).hexdigest()[:8]


def run_folder(base: str | os.PathLike, name: str, parameters: dict) -> Path:
    """The folder of a variant run: ``<base>/runs/<name>-<parameters_hash>``."""
    return Path(base) / RUNS_SUBDIR / f"{name}-{parameters_hash(parameters)}"


def strip_notebooks(folder: str | os.PathLike | None = None) -> list[Path]:
    """Remove outputs, execution counts and run metadata from every notebook in ``folder``.

    Notebooks are committed without outputs (``make strip`` runs this on ``notebooks/``).
    Returns the notebooks that changed; the others are left untouched.
    """
    import nbformat

    changed = []
    for path in find_notebooks((), folder):
        nb = nbformat.read(str(path), as_version=4)
        before = nbformat.writes(nb)
        for cell in nb.cells:
            if cell.cell_type == "code":
                cell.outputs = []
                cell.execution_count = None
            for key in ("execution", "papermill", "collapsed", "scrolled"):
                cell.metadata.pop(key, None)
        for key in ("papermill", "widgets"):
            nb.metadata.pop(key, None)
        if nbformat.writes(nb) != before:
            write_text(path, nbformat.writes(nb))
            changed.append(path)
    return changed


def read_figures(path: str | os.PathLike) -> dict[str, dict]:
    """The ``figures`` of a notebook's key-figures JSON, after checking their layout.

    Each figure must be an object with a ``value`` (number, string, bool or null, finite);
    ``unit``, ``thesis`` and ``note`` likewise scalars when given.

    Raises
    ------
    ValueError
        One sentence naming the file and what is wrong with it.
    """
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise ValueError(f"key-figures file {p.name} is not valid JSON: {exc.msg} at line {exc.lineno}") from None
    except UnicodeDecodeError:
        raise ValueError(f"key-figures file {p.name} is not UTF-8 text") from None
    if not isinstance(data, dict) or not isinstance(data.get("figures", {}), dict):
        got = type(data).__name__ if not isinstance(data, dict) else f"'figures' as {type(data['figures']).__name__}"
        raise ValueError(f"key-figures file {p.name} must be an object with 'figures' an object, got {got}")
    figures = data.get("figures", {})
    for key, fig in figures.items():
        problem = _figure_problem(key, fig, f" in {p.name}")
        if problem:
            raise ValueError(problem)
    return figures


def _figure_problem(key: Any, fig: Any, where: str = "") -> str:
    """What is wrong with one key figure (``""``: nothing).

    A figure is an object with a ``value``; ``value``, ``unit``, ``thesis`` and ``note``
    are each a number, string, bool or null, and finite.
    """
    if not isinstance(fig, dict) or "value" not in fig:
        return f"key figure {key!r}{where} must be an object with a 'value', got {fig!r:.80}"
    for field_name in ("value", "unit", "thesis", "note"):
        v = fig.get(field_name)
        if not isinstance(v, _SCALARS):
            return (f"key figure {key!r}{where}: {field_name!r} must be a number, string, bool or null, "
                    f"got {type(v).__name__}")
        if isinstance(v, float) and not math.isfinite(v):
            return f"key figure {key!r}{where}: {field_name!r} is not finite ({v!r})"
    return ""


def _check_record(rec: Any, where: str) -> dict:
    """A run record (a :class:`RunResult` as a dict) after checking its fields' types.

    Each key figure is checked as :func:`read_figures` checks a notebook's JSON (a value
    that is a list, an object or not finite is refused).

    Raises
    ------
    ValueError
        One sentence starting with ``where`` and naming the field that is wrong.
    """
    if not isinstance(rec, dict):
        raise ValueError(f"{where} must be an object, got {type(rec).__name__}")
    kinds = {"name": str, "status": str, "seconds": (int, float), "parameters": dict, "error": str,
             "figures": dict, "html": str, "ipynb": str, "json": str, "finished": str,
             "overrides": dict, "folder": str, "provenance": dict}
    for k, kind in kinds.items():
        if k in ("name", "status") and k not in rec:
            raise ValueError(f"{where} has no {k!r}")
        if k in rec and (not isinstance(rec[k], kind) or isinstance(rec[k], bool)):
            raise ValueError(f"{where}: {k!r} must be {getattr(kind, '__name__', 'a number')}, "
                             f"got {type(rec[k]).__name__}")
    if "seconds" in rec and not math.isfinite(rec["seconds"]):
        raise ValueError(f"{where}: 'seconds' is not finite ({rec['seconds']!r})")
    for key, fig in rec.get("figures", {}).items():
        problem = _figure_problem(key, fig)
        if problem:
            raise ValueError(f"{where}: {problem}")
    json.dumps(rec, allow_nan=False)  # ValueError on NaN; TypeError on what JSON cannot hold
    return rec


def _claims_problem(runs: list[dict]) -> str:
    """Why the claims table cannot be computed from ``runs`` (``""``: it can).

    A figure the claims read as a number may hold a string (``"abc"``) in a hand-edited or
    damaged record; that must cost the record its row, not the index.
    """
    from visnav.experiments.claims import claim_table, figures_by_notebook

    try:
        claim_table(figures_by_notebook(runs))
    except Exception as exc:  # noqa: BLE001 - any failure names the record, the index still builds
        return f"{type(exc).__name__}: {exc}"
    return ""


def _damaged_row(name: str, file: str, why: str) -> dict:
    return {"name": name, "status": "failed", "seconds": 0.0,
            "error": f"the run record {file} is damaged ({why}); run the notebook again"}


def _load_records(out: Path, warned: set | None = None) -> list[dict]:
    """Every notebook's run record in ``out``; a damaged one becomes a failed row naming it.

    A record is damaged when it is not valid JSON, fails :func:`_check_record`, or holds
    key figures the claims table of the index cannot read (a number that is text). Each
    damaged record is named in a one-line warning (``UserWarning``), once per file for a
    given ``warned`` set (which this function fills).
    """
    runs: list[dict] = []
    files: list[str] = []
    damaged: dict[str, str] = {}
    for p in sorted(out.glob(f"*{_RECORD}")):
        name = p.name[: -len(_RECORD)]
        try:
            runs.append(_check_record(json.loads(p.read_text(encoding="utf-8")), "the record"))
        except (ValueError, TypeError, UnicodeDecodeError) as exc:
            damaged[p.name] = str(exc)
            runs.append(_damaged_row(name, p.name, str(exc)))
        files.append(p.name)
    if _claims_problem(runs):
        # Keep the records the claims can read, one at a time; each one they cannot is damaged.
        kept: list[dict] = []
        for i, rec in enumerate(runs):
            problem = _claims_problem(kept + [rec])
            if problem:
                damaged[files[i]] = f"its key figures cannot be read by the claims table: {problem}"
                runs[i] = _damaged_row(str(rec.get("name", files[i])), files[i], damaged[files[i]])
            kept.append(runs[i])
    if damaged:
        import warnings

        for file, why in damaged.items():
            if warned is None or file not in warned:
                warnings.warn(f"the run record {out.name}/{file} is damaged ({why}); its row shows as failed "
                              "until the notebook runs again", UserWarning, stacklevel=2)
                if warned is not None:
                    warned.add(file)
    return runs


@dataclass
class RunResult:
    """What happened to one notebook."""

    name: str
    status: str  # "ok", "failed" or "timeout"
    seconds: float
    #: The parameters the notebook ran with, as it recorded them (after ``fast``), else
    #: the ones it was given.
    parameters: dict = field(default_factory=dict)
    error: str = ""
    figures: dict = field(default_factory=dict)
    html: str = ""
    ipynb: str = ""
    json: str = ""
    finished: str = ""
    #: The ``-p`` overrides the run was given (empty: a reference run).
    overrides: dict = field(default_factory=dict)
    #: The folder of the files, relative to the index ("" for the index's own folder).
    folder: str = ""
    #: Where and with what the notebook ran (:func:`provenance`): commit, package
    #: versions, machine.
    provenance: dict = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.status == "ok"


def _export_html(nb_path: Path, html_path: Path, show_code: bool, banner: str = "", *,
                 title: str = "", header: str = "") -> None:
    """Render an executed notebook to standalone HTML (images embedded as data URIs).

    ``banner`` is Markdown shown first (a failed run's error); ``title`` the page's
    ``<title>``; ``header`` HTML put at the top of the page (the link back to the index,
    the provenance line, a variant run's overrides), styled by :data:`PAGE_CSS`.
    """
    import nbformat
    from nbconvert import HTMLExporter

    nb = nbformat.read(str(nb_path), as_version=4)
    if banner:
        cell = nbformat.v4.new_markdown_cell(banner)
        nb.cells.insert(0, cell)
    exporter = HTMLExporter(template_name="lab", exclude_input=not show_code,
                            exclude_input_prompt=True, exclude_output_prompt=True)
    resources = {"metadata": {"name": title or nb_path.stem}}
    body, _ = exporter.from_notebook_node(nb, resources=resources)
    html_path.write_text(_decorate_page(body, header), encoding="utf-8")


#: CSS of the lines :func:`page_header` puts at the top of every report, and of the wide
#: tables of every output (:data:`visnav.experiments._report.TABLE_CSS`, repeated here so
#: that a table the notebook shows with plain pandas scrolls with a visible bar too).
PAGE_CSS = """
.vn-nav { font: 14px system-ui, sans-serif; margin: 0 0 0.6em; padding: 0.5em 0; border-bottom: 1px solid #ddd; }
.vn-nav a { color: #245; }
.vn-prov { font: 12px system-ui, sans-serif; color: #555; margin-top: 0.3em; }
.vn-variant { font: 14px system-ui, sans-serif; background: #fff4d6; border: 1px solid #e0b400;
  border-left: 6px solid #e0b400; padding: 0.6em 0.9em; margin: 0.6em 0 1em; }
.jp-RenderedHTMLCommon, .jp-OutputArea-output { overflow-x: auto; scrollbar-color: #8a8a8a #ececec; }
.jp-OutputArea-output::-webkit-scrollbar { height: 12px; }
.jp-OutputArea-output::-webkit-scrollbar-track { background: #ececec; }
.jp-OutputArea-output::-webkit-scrollbar-thumb { background: #8a8a8a; border-radius: 6px; }
.jp-OutputArea-output img { max-width: 100%; height: auto; }
"""


def _decorate_page(body: str, header: str) -> str:
    """Put :data:`PAGE_CSS` in the page's head and ``header`` first in its body."""
    import re

    if "</head>" in body:
        body = body.replace("</head>", f"<style>{PAGE_CSS}</style>\n</head>", 1)
    if header:
        m = re.search(r"<main[^>]*>", body) or re.search(r"<body[^>]*>", body)
        at = m.end() if m else 0
        body = body[:at] + f'\n<div class="jp-Cell vn-header">{header}</div>\n' + body[at:]
    return body


def page_header(name: str, *, index_href: str = "", provenance_line: str = "",
                overrides: dict | None = None, defaults: dict | None = None, reference_href: str = "") -> str:
    """The HTML put at the top of a report: a link back to the index, the provenance line
    and, for a variant run, a banner naming each override beside its default.

    >>> "theta_deg = 40" in page_header("01_x", overrides={"theta_deg": 40.0}, defaults={"theta_deg": "43.58"})
    True
    """
    from visnav.experiments._report import fmt

    e = html.escape
    back = f'<a href="{e(index_href)}">&#8592; all reports (index)</a> · ' if index_href else ""
    parts = [f'<div class="vn-nav">{back}<strong>{e(name)}</strong>'
             + (f'<div class="vn-prov">{e(provenance_line)}</div>' if provenance_line else "") + "</div>"]
    if overrides:
        defaults = defaults or {}
        items = "; ".join(
            f"<code>{e(k)} = {e(fmt(v, sig=8))}</code>"
            + (f" (default {e(str(defaults[k]))})" if k in defaults else "")
            for k, v in sorted(overrides.items()))
        ref = (f' The reference report: <a href="{e(reference_href)}">{e(Path(reference_href).name)}</a>.'
               if reference_href else "")
        parts.append(f'<div class="vn-variant"><strong>Variant run</strong>, not the reference: it ran with '
                     f"{items}. Every number, table and figure on this page comes from these settings; a "
                     f"sentence that names a setting's default value describes the reference run.{ref}</div>")
    return "".join(parts)


def provenance(root: str | os.PathLike | None = None) -> dict:
    """Where and with what a run happens: the project's commit, package versions, machine.

    Parameters
    ----------
    root : path-like, optional
        The project's checkout (default: the folder above this package).

    Returns
    -------
    dict
        ``commit`` (12 hex digits, ``"+ local changes"`` appended when tracked files differ
        from it; ``"unknown"`` outside a git checkout), ``python``, ``packages`` (name to
        version, of the packages the results depend on), ``machine`` (OS, architecture,
        processor, cores).
    """
    import platform
    import subprocess
    from importlib import metadata

    here = Path(root) if root else Path(__file__).resolve().parents[1]

    def git(*args: str) -> str:
        try:
            done = subprocess.run(["git", "-C", str(here), *args], capture_output=True, text=True, timeout=10)
        except (OSError, subprocess.SubprocessError):
            return ""
        return done.stdout.strip() if done.returncode == 0 else ""

    commit = git("rev-parse", "--short=12", "HEAD") or "unknown"
    if commit != "unknown" and git("status", "--porcelain", "--untracked-files=no"):
        commit += " + local changes"
    packages = {}
    for dist in ("visnav", "numpy", "scipy", "opencv-python-headless", "scikit-image", "scikit-learn",
                 "pandas", "matplotlib", "numba", "torch", "papermill", "nbconvert"):
        try:
            packages[dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            pass
    cpu = platform.processor() or ""
    try:
        for line in Path("/proc/cpuinfo").read_text(encoding="utf-8", errors="replace").splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    machine = f"{platform.system()} {platform.machine()}, {cpu or 'unknown processor'}, {os.cpu_count() or '?'} cores"
    return {"commit": commit, "python": platform.python_version(), "packages": packages, "machine": machine}


#: Short names of the packages in a provenance line.
_SHORT = {"opencv-python-headless": "OpenCV", "scikit-image": "scikit-image", "scikit-learn": "scikit-learn"}


def provenance_line(prov: dict, finished: str = "", seconds: float | None = None, fast: bool = False) -> str:
    """One line of text for :func:`provenance` (and a run's end time and length).

    >>> provenance_line({"commit": "abc", "python": "3.11", "packages": {"numpy": "2.1"}, "machine": "Linux"},
    ...                 "2026-01-01 10:00:00", 12.5)
    'run 2026-01-01 10:00:00 (12.5 s) · commit abc · Python 3.11, numpy 2.1 · Linux'
    """
    from visnav.experiments._report import fmt

    parts = []
    if finished:
        parts.append(f"run {finished}" + (f" ({fmt(float(seconds))} s)" if seconds is not None else "")
                     + (", fast setting" if fast else ""))
    if prov.get("commit"):
        parts.append(f"commit {prov['commit']}")
    pk = prov.get("packages") or {}
    versions = ", ".join([f"Python {prov['python']}"] * bool(prov.get("python"))
                         + [f"{_SHORT.get(k, k)} {v}" for k, v in pk.items() if isinstance(v, str)])
    if versions:
        parts.append(versions)
    if prov.get("machine"):
        parts.append(str(prov["machine"]))
    return " · ".join(parts)


#: A figure with at most this many colours is drawn, not photographed (see :func:`compact_images`).
PLOT_COLOURS = 8192


def compact_images(nb, *, jpeg_quality: int = 90) -> int:
    """Store each PNG output of ``nb`` (a notebook node, changed in place) in fewer bytes.

    A figure of at most :data:`PLOT_COLOURS` colours (plots, masks, maps: a few colours and
    their anti-aliased blends) becomes a palette PNG of 256 colours, which is lossless for
    one of at most 256 and keeps every line and letter of the others; one with more
    (photographs, colour images) becomes a JPEG at ``jpeg_quality`` without chroma
    subsampling when that is under 60 % of the PNG's bytes.
    A transparent background is put on white first (as the page shows it). Returns the
    bytes saved (of the decoded images).
    """
    import base64
    import io

    from PIL import Image

    saved = 0
    for cell in nb.cells:
        for out in cell.get("outputs", []):
            data = out.get("data") or {}
            if "image/png" not in data:
                continue
            try:
                raw = base64.b64decode(data["image/png"])
                img = Image.open(io.BytesIO(raw))
                img.load()
            except Exception:  # noqa: BLE001 - an image we cannot read is kept as it is
                continue
            if img.mode in ("RGBA", "LA", "P"):
                rgba = img.convert("RGBA")
                flat = Image.new("RGB", rgba.size, (255, 255, 255))
                flat.paste(rgba, mask=rgba.getchannel("A"))
            else:
                flat = img.convert("RGB")
            buf = io.BytesIO()
            if flat.getcolors(PLOT_COLOURS) is not None:
                flat.quantize(256, method=Image.Quantize.FASTOCTREE, dither=Image.Dither.NONE).save(
                    buf, "PNG", optimize=True)
                kind, limit = "image/png", len(raw)
            else:
                flat.save(buf, "JPEG", quality=jpeg_quality, subsampling=0, optimize=True)
                kind, limit = "image/jpeg", 0.6 * len(raw)
            if len(buf.getvalue()) < limit:
                saved += len(raw) - len(buf.getvalue())
                del data["image/png"]
                data[kind] = base64.b64encode(buf.getvalue()).decode("ascii")
    return saved


def _notebook_title(nb_path: Path) -> str:
    """The first Markdown heading of a notebook (without its ``#``), else its name."""
    import nbformat

    try:
        nb = nbformat.read(str(nb_path), as_version=4)
    except Exception:  # noqa: BLE001 - a damaged notebook is titled by its name
        return nb_path.stem
    for cell in nb.cells:
        if cell.cell_type == "markdown":
            for line in cell.source.splitlines():
                if line.startswith("#"):
                    return line.lstrip("#").strip() or nb_path.stem
    return nb_path.stem


def _quiet_kernel_manager():
    """A kernel manager whose kernel's own log lines (its warning about plain TCP, its
    "parent appears to have exited") stay off the terminal.

    The notebook's output still reaches the notebook: it travels over the kernel's
    messages, not its stderr. A kernel that dies is still reported, as a failed run.
    """
    import subprocess

    from jupyter_client import AsyncKernelManager

    class QuietKernelManager(AsyncKernelManager):
        async def _async_launch_kernel(self, kernel_cmd, **kw):
            kw.setdefault("stderr", subprocess.DEVNULL)
            return await super()._async_launch_kernel(kernel_cmd, **kw)

    return QuietKernelManager


def _execute(src: Path, staged_nb: Path, params: dict, cell_timeout: float) -> tuple[str, str, float]:
    """Run the notebook with papermill: (status, error, seconds); never raises for a failure."""
    import papermill
    from nbclient.exceptions import CellTimeoutError, DeadKernelError
    from papermill.exceptions import PapermillExecutionError

    status, error = "ok", ""
    t0 = time.perf_counter()
    try:
        papermill.execute_notebook(
            str(src), str(staged_nb), parameters=params, kernel_name="python3",
            progress_bar=False, log_output=False, execution_timeout=cell_timeout,
            request_save_on_cell_execute=True, kernel_manager_class=_quiet_kernel_manager(),
        )
    except PapermillExecutionError as exc:
        status, error = "failed", f"{exc.ename}: {exc.evalue}"
    except CellTimeoutError:
        status, error = "timeout", f"a cell ran longer than {cell_timeout:g} s"
    except DeadKernelError as exc:
        status, error = "failed", f"the kernel died: {exc}"
    except Exception as exc:  # noqa: BLE001 - any failure is recorded, the others go on
        status, error = "failed", f"{type(exc).__name__}: {exc}"
    return status, error, time.perf_counter() - t0


def run_notebook(
    path: str | os.PathLike,
    out_dir: str | os.PathLike,
    parameters: dict | None = None,
    *,
    show_code: bool = False,
    cell_timeout: float = DEFAULT_CELL_TIMEOUT,
    staging: str | os.PathLike | None = None,
    overrides: dict | None = None,
    index_href: str = "",
    prov: dict | None = None,
) -> RunResult:
    """Execute one notebook with papermill and publish its ``.ipynb``, ``.html`` and ``.json``.

    Parameters
    ----------
    path : path-like
        The notebook.
    out_dir : path-like
        Where the finished files go (created if needed).
    parameters : dict, optional
        Papermill parameters; ``figures_path`` is always set to the staged JSON path.
    show_code : bool
        Keep code cells in the HTML.
    cell_timeout : float
        Seconds per cell before the run counts as timed out.
    staging : path-like, optional
        A private folder for the files while they are written (default: a new hidden
        folder inside ``out_dir``, removed afterwards).
    overrides : dict, optional
        The user's ``-p`` overrides among ``parameters``: the page then opens with a banner
        naming each beside its default, and its title says it is a variant.
    index_href : str
        The index page relative to ``out_dir``, for the link back at the top of the page.
    prov : dict, optional
        :func:`provenance` of the run (default: computed here), shown at the top of the
        page and kept in the result.

    Figures are stored compactly (:func:`compact_images`) in the published notebook and page.

    Returns
    -------
    RunResult
        ``status`` is ``"ok"``, ``"failed"`` or ``"timeout"``; never raises for a notebook
        that fails.
    """
    src = Path(path).resolve()
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    own_staging = staging is None
    stage = Path(tempfile.mkdtemp(prefix=".staging-", dir=out)) if own_staging else Path(staging)
    name = src.stem
    params = dict(parameters or {})
    staged_json = stage / f"{name}.json"
    params["figures_path"] = str(staged_json)
    staged_nb = stage / f"{name}.ipynb"
    staged_html = stage / f"{name}.html"
    try:  # the staging folder goes on every way out, an interrupt (Ctrl-C, SIGTERM) too
        status, error, seconds = _execute(src, staged_nb, params, cell_timeout)
        if not staged_nb.exists():
            # The kernel never started or the notebook could not be read: publish the source.
            shutil.copyfile(src, staged_nb)
        figures: dict = {}
        if status == "ok":
            if not staged_json.exists():
                status, error = "failed", "the notebook finished without writing its key-figures JSON"
            else:
                try:
                    figures = read_figures(staged_json)
                except ValueError as exc:
                    status, error = "failed", str(exc)
                    staged_json.unlink()  # a damaged record is not published
        banner = "" if status == "ok" else (
            f"**This notebook did not finish ({status}).** {html.escape(error)}"
        )
        result_params = {k: v for k, v in params.items() if k != "figures_path"}
        if status == "ok" and staged_json.exists():
            # The parameters as the notebook ran them (after its fast setting).
            ran = json.loads(staged_json.read_text(encoding="utf-8")).get("parameters")
            if isinstance(ran, dict):
                result_params = {k: v for k, v in ran.items() if k != "figures_path"}
        _compact_staged(staged_nb)
        finished = time.strftime("%Y-%m-%d %H:%M:%S %Z")
        prov = dict(prov) if prov is not None else provenance()
        given = dict(overrides or {})
        title = _notebook_title(src)
        if given:
            title = f"{title} [variant: " + ", ".join(f"{k}={v}" for k, v in sorted(given.items())) + "]"
        header = page_header(
            name, index_href=index_href, overrides=given, defaults=_defaults(src) if given else None,
            provenance_line=provenance_line(prov, finished, seconds, bool(result_params.get("fast"))),
            reference_href=str(Path(index_href).parent / f"{name}.html") if given and index_href else "")
        _export_html(staged_nb, staged_html, show_code, banner, title=f"{title} · visnav", header=header)
        # Publish: each file replaces its old version only now that it is complete.
        published = {}
        for kind, staged in (("ipynb", staged_nb), ("html", staged_html), ("json", staged_json)):
            target = out / staged.name
            if staged.exists():
                os.replace(staged, target)
                published[kind] = target.name
            elif target.exists() and status != "ok":
                target.unlink()  # an old JSON would misreport a failed run's figures
        return RunResult(name, status, round(seconds, 2), result_params, error, figures,
                         published.get("html", ""), published.get("ipynb", ""),
                         published.get("json", ""), finished, given, provenance=prov)
    finally:
        if own_staging:
            shutil.rmtree(stage, ignore_errors=True)


def _compact_staged(nb_path: Path) -> None:
    """Rewrite a staged notebook with its figures stored compactly (:func:`compact_images`)."""
    import nbformat

    try:
        nb = nbformat.read(str(nb_path), as_version=4)
    except Exception:  # noqa: BLE001 - an unreadable notebook is published as it is
        return
    if compact_images(nb):
        nbformat.write(nb, str(nb_path))


def _defaults(nb_path: Path) -> dict:
    """Each parameter's default as its notebook's parameters cell writes it."""
    try:
        return {k: v.get("default") for k, v in notebook_parameters(nb_path).items()}
    except Exception:  # noqa: BLE001 - the banner then names the overrides only
        return {}


def build_index(out_dir: str | os.PathLike, runs: list[dict]) -> Path:
    """Write ``index.html``: the thesis claims against our measurements, each notebook's
    status and run time (reference runs, then variant runs), then the key figures."""
    from visnav.report_index import index_page

    return write_text(Path(out_dir) / "index.html", index_page(runs))


def _relative(result: RunResult, folder: str) -> RunResult:
    """``result`` with its file names made relative to the index folder."""
    if not folder:
        return result
    for kind in ("html", "ipynb", "json"):
        name = getattr(result, kind)
        if name:
            setattr(result, kind, f"{folder}/{name}")
    result.folder = folder
    return result


def _close_thread_loop() -> None:
    """Close the event loop the notebook client opened in this worker thread (it would
    otherwise leak its socket pair when the thread ends)."""
    import asyncio
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        try:
            loop = asyncio.get_event_loop_policy().get_event_loop()
        except RuntimeError:
            return
    if not loop.is_running() and not loop.is_closed():
        loop.close()


def reproduce(
    names: Iterable[str] = (),
    out_dir: str | os.PathLike | None = None,
    overrides: dict[str, Any] | None = None,
    *,
    fast: bool = False,
    show_code: bool = False,
    cell_timeout: float = DEFAULT_CELL_TIMEOUT,
    folder: str | os.PathLike | None = None,
    progress: Callable[[str, int, int], None] | None = None,
    jobs: int = 1,
) -> list[RunResult]:
    """Run notebooks and rebuild the index; returns one result per notebook, in name order.

    Parameters
    ----------
    names : iterable of str
        Notebooks to run (see :func:`find_notebooks`); none means all.
    out_dir : path-like, optional
        Where every report goes. Without it, reference runs go to ``reports/`` and a
        notebook given any override goes to its own ``reports/runs/<name>-<hash>/``, so it
        never replaces the reference report; the index in ``reports/`` lists both.
    overrides : dict, optional
        Parameter overrides, checked against each notebook's parameters first: a name no
        chosen notebook declares, or a value of the wrong type, is a ValueError and nothing
        runs. A name is passed to the notebooks that declare it. Strings are parsed as on
        the command line (:func:`coerce_value`).
    fast : bool
        Run each notebook in its small setting.
    progress : callable, optional
        Called as ``progress(name, done, total)``: once with ``("", 0, total)`` before the
        first notebook, then after each notebook finishes.
    jobs : int
        Notebooks run at the same time (each in its own kernel).
    """
    if not isinstance(jobs, int) or isinstance(jobs, bool) or jobs < 1:
        raise ValueError(f"jobs must be a whole number >= 1, got {jobs!r}")
    notebooks = find_notebooks(names, folder)
    overrides = dict(overrides or {})
    declared, unreadable = _declared_parameters(notebooks)
    _check_overrides(overrides, declared)
    plan = _plan(notebooks, declared, overrides, fast, separate_folders=out_dir is None)
    base = Path(out_dir if out_dir is not None else DEFAULT_OUT).resolve()
    results: dict[Path, RunResult] = {}
    warned: set[str] = set()  # damaged records already named in a warning
    prov = provenance()

    def one(nb: Path, params: dict, given: dict, sub: str) -> RunResult:
        if nb in unreadable:
            return RunResult(nb.stem, "failed", 0.0, error=unreadable[nb],
                             finished=time.strftime("%Y-%m-%d %H:%M:%S %Z"), provenance=prov)
        where = base / sub if sub else base
        res = run_notebook(nb, where, params, show_code=show_code, cell_timeout=cell_timeout,
                           overrides=given, prov=prov,
                           index_href=Path(os.path.relpath(base / "index.html", where)).as_posix())
        res.overrides = dict(given)
        return _relative(res, sub)

    def in_thread(*item) -> RunResult:
        try:
            return one(*item)
        finally:
            _close_thread_loop()

    def publish(res: RunResult, sub: str) -> None:
        record = json_safe(asdict(res))
        _check_record(record, f"the run record of {res.name}")
        write_json(base / f"{Path(sub).name if sub else res.name}{_RECORD}", record)
        # Keep the index current after every notebook, so a stopped run still shows its rows.
        runs = _load_records(base, warned)
        write_json(base / _MANIFEST, {"runs": runs})
        build_index(base, runs)
        if progress:
            progress(res.name, len(results), len(plan))

    with folder_lock(base, "visnav reproduce"):
        _remove_stale_staging(base)
        if progress:
            progress("", 0, len(plan))
        if jobs == 1 or len(plan) == 1:
            for item in plan:
                res = one(*item)
                results[item[0]] = res
                publish(res, item[3])
        else:
            pool = ThreadPoolExecutor(max_workers=min(jobs, len(plan)))
            try:
                futures = {pool.submit(in_thread, *item): item for item in plan}
                for fut in as_completed(futures):
                    item = futures[fut]
                    results[item[0]] = fut.result()
                    publish(results[item[0]], item[3])
            except BaseException:
                # Ctrl-C / SIGTERM: do not wait for the notebooks still running (the command
                # line ends the process; their kernels exit with their parent); drop their staging.
                pool.shutdown(wait=False, cancel_futures=True)
                _remove_stale_staging(base)
                raise
            pool.shutdown(wait=True)
    return [results[nb] for nb in notebooks]


def _declared_parameters(notebooks: list[Path]) -> tuple[dict[Path, dict], dict[Path, str]]:
    """Each notebook's declared parameters, and why each unreadable notebook cannot be read."""
    declared: dict[Path, dict] = {}
    unreadable: dict[Path, str] = {}
    for nb in notebooks:
        try:
            declared[nb] = notebook_parameters(nb)
        except Exception as exc:  # noqa: BLE001 - a damaged notebook is reported, the others run
            unreadable[nb] = f"the notebook cannot be read: {type(exc).__name__}: {exc}"
    return declared, unreadable


def _check_overrides(overrides: dict[str, Any], declared: dict[Path, dict]) -> None:
    """Refuse an override of ``figures_path`` or of a parameter no chosen notebook declares."""
    for key in overrides:
        if key == "figures_path":
            raise ValueError("figures_path is set by the runner and cannot be overridden")
        if not any(key in d for d in declared.values()):
            known = sorted({k for d in declared.values() for k in d} - {"figures_path"})
            raise ValueError(f"unknown parameter {key!r}; the chosen notebooks take: {', '.join(known)}")


def _plan(notebooks: list[Path], declared: dict[Path, dict], overrides: dict[str, Any], fast: bool,
          separate_folders: bool) -> list[tuple[Path, dict, dict, str]]:
    """One ``(notebook, parameters, user overrides, folder relative to the index)`` per run.

    Each notebook gets the overrides it declares (coerced to and checked against their
    declared types) and ``fast=True`` when asked and declared; with ``separate_folders``
    a run with overrides goes to its own folder (:func:`run_folder`).
    """
    plan = []
    for nb in notebooks:
        given = {}
        for key, value in overrides.items():
            if nb in declared and key in declared[nb]:
                spec = declared[nb][key]
                given[key] = coerce_value(nb.stem, key, value, spec.get("inferred_type_name"))
                _check_type(key, given[key], spec, nb.stem)
        params = dict(given)
        if fast and "fast" in declared.get(nb, {}):
            params["fast"] = True
        sub = run_folder("", nb.stem, params).as_posix() if given and separate_folders else ""
        plan.append((nb, params, given, sub))
    return plan


def _check_type(key: str, value: Any, spec: dict, notebook: str) -> None:
    """Refuse an override the notebook's parameter cannot take (``k = 1`` given ``1.5``)."""
    declared = (spec.get("inferred_type_name") or "").lower()
    if declared in ("", "none"):  # no annotation: the type of the default's literal
        import ast

        try:
            declared = type(ast.literal_eval(str(spec.get("default")))).__name__
        except (ValueError, SyntaxError):
            declared = ""
    shown = f"parameter {key!r} of {notebook} is declared {declared or 'untyped'}"
    if declared == "int" and not (isinstance(value, int) and not isinstance(value, bool)):
        raise ValueError(f"{shown} (default {spec.get('default')}), so it needs an integer, got {value!r}")
    if declared == "float" and (isinstance(value, bool) or not isinstance(value, (int, float))):
        raise ValueError(f"{shown} (default {spec.get('default')}), so it needs a number, got {value!r}")
    if declared == "bool" and not isinstance(value, bool):
        raise ValueError(f"{shown} (default {spec.get('default')}), so it needs true or false, got {value!r}")
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"parameter {key!r} must be a finite number, got {value!r}")


def _remove_stale_staging(out: Path) -> None:
    """Remove staging folders a killed run left behind (the caller holds the folder's lock)."""
    for d in out.glob(".staging-*"):
        if d.is_dir():
            shutil.rmtree(d, ignore_errors=True)
