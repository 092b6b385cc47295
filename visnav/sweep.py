"""Parameter sweeps on Dask: one notebook or experiment function run at every grid point.

A sweep takes a *target* and a *grid* and runs the target once per grid point on
``dask.distributed`` (a local cluster of worker processes by default, or an existing
scheduler given by its address), then gathers one table of every point's key figures.

Targets
-------
A notebook
    a name as ``visnav reproduce`` accepts it (``01``, ``color_invariance``,
    ``01_color_invariance``) or a path to an ``.ipynb``. Each point runs it with papermill
    (:func:`visnav.reproduce.run_notebook`) and keeps its ``.ipynb``, ``.html`` report and
    key-figures ``.json``.
An experiment function
    ``module:function`` (e.g. ``visnav.experiments.sweeps:path_detection_point``) taking
    keyword parameters and returning a dict of key figures: each value a number (or
    str / bool / None) or a record made by :func:`visnav.experiments.figure`. Each point
    keeps the returned dict as ``result.json``.

Grid files
----------
YAML with up to three keys::

    parameters:          # Cartesian product of these lists
      theta_deg: [0, 15, 30, 43.58]
      k: [2.0, 3.0]
    fixed:               # the same value at every point
      fast: false
    points:              # explicit points, instead of or besides the product
      - {theta_deg: 90, k: 5.0}

Every name is checked against the notebook's ``parameters`` cell or the function's
signature before anything runs; a value given by a point overrides a ``fixed`` one.

Output folder
-------------
::

    <out>/points/<id>/status.json     # status, seconds, error, figures, attempts, ...
    <out>/points/<id>/<report files>  # notebook: <name>.ipynb/.html/.json; function: result.json
    <out>/sweep.csv, <out>/sweep.html # one row per point, written atomically

``<id>`` is a short hash of the point's sorted parameters, so it is the same in every run
of the same grid. A point's status in the table is ``ok``, ``failed`` or ``timeout`` when
it ran; ``pending`` when it has not been started; ``interrupted`` when a run started it
but stopped (Ctrl-C, SIGTERM, a killed process) before it finished. A sweep holds a lock
on ``<out>`` while it runs (:func:`visnav._io.folder_lock`): a second sweep into the same
folder stops at once with a sentence saying which run holds it. On Ctrl-C or SIGTERM
the sweep stops its workers and still writes ``sweep.csv`` and ``sweep.html``. A sweep started again in the same folder skips every point whose
``status.json`` says ``ok`` for the same target and setting, and runs the others again
(failed ones too, unless ``retry_failed=False``). A point that raises or whose notebook
fails is recorded as failed with its error; the other points go on.

All paths handed to the workers are absolute and no process changes its working folder,
so points may run in threads or processes side by side. With a remote scheduler, the
output folder must be on a file system the workers share, and visnav must be installed
where they run.
"""

from __future__ import annotations

import contextlib
import hashlib
import html
import importlib
import inspect
import itertools
import json
import logging
import math
import os
import signal
import socket
import sys
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Mapping

from visnav._io import folder_lock, write_json, write_text

__all__ = [
    "Grid",
    "Target",
    "demo_point",
    "headline_figure",
    "load_grid",
    "point_id",
    "read_status",
    "resolve_target",
    "run_point",
    "run_sweep",
    "summary_pivot",
    "sweep_table",
]

#: Characters of the hex digest kept as a point's id.
ID_LENGTH = 10

_GRID_KEYS = ("parameters", "fixed", "points")
_SCALARS = (bool, int, float, str, type(None))

#: Most points a grid may define (the product of the value lists plus the explicit points).
MAX_POINTS = 50_000
#: Most values (scalars, lists and mappings counted one each) a grid file may hold: a YAML
#: alias refers to a value again without storing it again, so a small file can name
#: billions of values.
MAX_GRID_VALUES = 100_000
#: Longest string value, in characters.
MAX_STRING_CHARS = 10_000
#: Deepest nesting of lists / mappings inside one value.
MAX_VALUE_DEPTH = 20
#: Most local worker processes per core.
MAX_WORKERS_PER_CORE = 4


# ----------------------------------------------------------------------------------- grids


@dataclass(frozen=True)
class Grid:
    """The points of a sweep.

    Attributes
    ----------
    parameters : dict of str to list
        Swept names and their values; every combination is a point (Cartesian product).
    fixed : dict of str to value
        Values given to every point.
    extra : list of dict
        Explicit points, run besides the product (each merged over ``fixed``).
    """

    parameters: dict[str, list] = field(default_factory=dict)
    fixed: dict[str, Any] = field(default_factory=dict)
    extra: list[dict[str, Any]] = field(default_factory=list)

    @property
    def names(self) -> list[str]:
        """Every parameter name the grid sets, in first-seen order."""
        seen: dict[str, None] = {}
        for k in itertools.chain(self.parameters, self.fixed, *self.extra):
            seen.setdefault(k, None)
        return list(seen)

    def points(self) -> list[dict[str, Any]]:
        """Every point as a dict of parameters: the product first, then the explicit points.

        A point that occurs twice (same parameters) is kept once.
        """
        out: dict[str, dict[str, Any]] = {}
        if self.parameters:
            names = list(self.parameters)
            for combo in itertools.product(*(self.parameters[n] for n in names)):
                p = dict(zip(names, combo))
                p.update((k, v) for k, v in self.fixed.items() if k not in p)
                out.setdefault(point_id(p), p)
        for q in self.extra:
            p = dict(q)
            p.update((k, v) for k, v in self.fixed.items() if k not in p)
            out.setdefault(point_id(p), p)
        if not out and self.fixed:
            out[point_id(self.fixed)] = dict(self.fixed)
        return list(out.values())


class _Budget:
    """Values still allowed in one grid (see :data:`MAX_GRID_VALUES`)."""

    def __init__(self, where: str, limit: int = MAX_GRID_VALUES):
        self.where, self.left, self.limit = where, limit, limit

    def take(self) -> None:
        self.left -= 1
        if self.left < 0:
            from visnav._checks import SizeLimitError

            raise SizeLimitError(f"{self.where} holds more than {self.limit:,} values (YAML aliases "
                                 "count once per use); split the grid")


def _check_value(value: Any, where: str, budget: _Budget | None = None, depth: int = 0) -> Any:
    """A grid value must be a JSON-like scalar or a list / dict of them (no NaN), of
    bounded size (:data:`MAX_STRING_CHARS`, :data:`MAX_VALUE_DEPTH`, :data:`MAX_GRID_VALUES`)."""
    budget = budget if budget is not None else _Budget(where)
    budget.take()
    if depth > MAX_VALUE_DEPTH:
        raise ValueError(f"{where} is nested more than {MAX_VALUE_DEPTH} levels deep")
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{where} must be a finite number, got {value!r}")
    if isinstance(value, str) and len(value) > MAX_STRING_CHARS:
        raise ValueError(f"{where} is a string of {len(value):,} characters, more than the limit of "
                         f"{MAX_STRING_CHARS:,}")
    if isinstance(value, _SCALARS):
        return value
    if isinstance(value, (list, tuple)):
        return [_check_value(v, where, budget, depth + 1) for v in value]
    if isinstance(value, dict):
        return {str(k): _check_value(v, where, budget, depth + 1) for k, v in value.items()}
    raise ValueError(f"{where} must be a number, string, bool, null or a list / mapping of them, "
                     f"got {type(value).__name__}")


def _check_name(name: Any, where: str) -> str:
    if not isinstance(name, str) or not name.isidentifier():
        raise ValueError(f"{where} must be parameter names (identifiers), got {name!r}")
    return name


def load_grid(source: str | os.PathLike | Mapping[str, Any]) -> Grid:
    """Read and check a grid: a YAML file's path, or the mapping such a file holds.

    Parameters
    ----------
    source : path-like or mapping
        A YAML file with ``parameters`` (name to non-empty list of values), optionally
        ``fixed`` (name to value) and ``points`` (a list of name-to-value mappings); at
        least one of ``parameters`` and ``points``.

    Returns
    -------
    Grid

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ValueError
        For malformed YAML, an unknown top-level key, a swept name whose values are not a
        non-empty list, a name that is both swept and fixed, or a grid with no points.
    """
    if isinstance(source, Mapping):
        data: Any = dict(source)
        where = "the grid"
    else:
        import yaml

        path = Path(source)
        where = f"grid file {path}"
        from visnav._io import check_input

        check_input(path, "grid file")
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            raise ValueError(f"{where} is not UTF-8 text") from None
        try:
            data = yaml.safe_load(text)
        except RecursionError:
            raise ValueError(f"{where} is nested too deeply to read (lists or mappings inside "
                             f"one another; at most {MAX_VALUE_DEPTH} levels are used)") from None
        except yaml.YAMLError as exc:
            mark = getattr(exc, "problem_mark", None)
            at = f" at line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
            problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
            raise ValueError(f"{where} is not valid YAML{at}: {problem}") from None
    if not isinstance(data, dict):
        raise ValueError(f"{where} must be a mapping with 'parameters' (and optionally 'fixed', "
                         f"'points'), got {type(data).__name__}")
    unknown = [k for k in data if k not in _GRID_KEYS]
    if unknown:
        raise ValueError(f"{where} has unknown key {unknown[0]!r}; the keys are {', '.join(_GRID_KEYS)}")
    params = data.get("parameters") or {}
    fixed = data.get("fixed") or {}
    points = data.get("points") or []
    if not isinstance(params, dict):
        raise ValueError(f"'parameters' in {where} must map names to lists of values, got "
                         f"{type(params).__name__}")
    if not isinstance(fixed, dict):
        raise ValueError(f"'fixed' in {where} must map names to values, got {type(fixed).__name__}")
    if not isinstance(points, list):
        raise ValueError(f"'points' in {where} must be a list of mappings, got {type(points).__name__}")
    budget = _Budget(where)
    swept: dict[str, list] = {}
    for name, values in params.items():
        _check_name(name, f"the keys of 'parameters' in {where}")
        if not isinstance(values, list):
            raise ValueError(f"parameter {name!r} in {where} must be a list of values, got {_short(values)}")
        if not values:
            raise ValueError(f"parameter {name!r} in {where} has an empty list of values")
        swept[name] = [_check_value(v, f"each value of parameter {name!r}", budget, 1) for v in values]
    fixed_ok: dict[str, Any] = {}
    for name, value in fixed.items():
        _check_name(name, f"the keys of 'fixed' in {where}")
        if name in swept:
            raise ValueError(f"parameter {name!r} in {where} is both swept and fixed")
        fixed_ok[name] = _check_value(value, f"fixed value {name!r}", budget)
    extra: list[dict[str, Any]] = []
    for i, q in enumerate(points):
        if not isinstance(q, dict) or not q:
            raise ValueError(f"point {i + 1} in {where} must be a non-empty mapping of names to "
                             f"values, got {_short(q)}")
        extra.append({_check_name(k, f"the keys of point {i + 1} in {where}"):
                      _check_value(v, f"value {k!r} of point {i + 1}", budget) for k, v in q.items()})
    if not swept and not extra:
        raise ValueError(f"{where} defines no points: give 'parameters' (lists of values) or 'points'")
    n = math.prod(len(v) for v in swept.values()) if swept else 0
    if n + len(extra) > MAX_POINTS:
        from visnav._checks import SizeLimitError

        sizes = " x ".join(str(len(v)) for v in swept.values())
        raise SizeLimitError(f"{where} defines {n + len(extra):,} points ({sizes} combinations"
                             f"{f' and {len(extra)} explicit' if extra else ''}), more than the limit of "
                             f"{MAX_POINTS:,}; split the grid")
    return Grid(swept, fixed_ok, extra)


def _short(value: Any, limit: int = 60) -> str:
    """``repr(value)`` on one line, cut to ``limit`` characters."""
    text = " ".join(repr(value).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def point_id(parameters: Mapping[str, Any]) -> str:
    """A short stable id of a point: the first hex digits of the SHA-1 of its sorted parameters.

    ``{"k": 3.0, "theta_deg": 45}`` always gives the same id, whatever the key order;
    ``45`` and ``45.0`` are different points.
    """
    text = json.dumps(dict(parameters), sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha1(text.encode("utf-8")).hexdigest()[:ID_LENGTH]


# --------------------------------------------------------------------------------- targets


@dataclass(frozen=True)
class Target:
    """What a sweep runs.

    Attributes
    ----------
    spec : str
        The target as given: a notebook name, a notebook's absolute path, or ``module:function``.
    kind : {"notebook", "function"}
    path : str
        The notebook's absolute path (empty for a function).
    accepts : tuple of str
        The parameter names the target declares.
    open_ended : bool
        True for a function with ``**kwargs``: any name is accepted.
    required : tuple of str
        Names a function needs without a default.
    """

    spec: str
    kind: str
    path: str = ""
    accepts: tuple[str, ...] = ()
    open_ended: bool = False
    required: tuple[str, ...] = ()

    @property
    def key(self) -> str:
        """What identifies the target across runs: the notebook's name, or ``module:function``.

        ``01`` and ``01_color_invariance`` name the same notebook and share one key.
        """
        return Path(self.path).stem if self.kind == "notebook" else self.spec

    @property
    def takes_fast(self) -> bool:
        """Whether the target has a ``fast`` parameter (``fast=True`` is then passed on)."""
        return "fast" in self.accepts

    def check(self, grid: Grid) -> None:
        """Raise ValueError when ``grid`` names a parameter the target does not take.

        For a function, every point must also give each parameter the function requires.
        """
        for name in grid.names:
            if name == "figures_path" and self.kind == "notebook":
                raise ValueError("figures_path is set by the sweep for each point and cannot be swept")
            if name not in self.accepts and not self.open_ended:
                what = "notebook" if self.kind == "notebook" else "function"
                known = ", ".join(a for a in self.accepts if a != "figures_path") or "no parameters"
                raise ValueError(f"unknown parameter {name!r}: the {what} {self.spec} takes {known}")
        for p in grid.points():
            missing = [r for r in self.required if r not in p]
            if missing:
                raise ValueError(f"the function {self.spec} needs parameter {missing[0]!r}, which the "
                                 f"grid does not give at point {p}")


def _load_function(spec: str) -> Callable[..., Any]:
    module_name, _, func_name = spec.partition(":")
    if not module_name or not func_name:
        raise ValueError(f"a function target must look like module:function, got {spec!r}")
    try:
        module = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"cannot import module {module_name!r} of target {spec!r}: {exc}") from None
    func = module
    for part in func_name.split("."):
        func = getattr(func, part, None)
        if func is None:
            raise ValueError(f"module {module_name!r} has no function {func_name!r}")
    if not callable(func):
        raise ValueError(f"{spec!r} is not callable")
    return func  # type: ignore[return-value]


def resolve_target(target: str | os.PathLike) -> Target:
    """Find what ``target`` names and read the parameters it takes.

    Parameters
    ----------
    target : str or path-like
        ``module:function``, a notebook path (``*.ipynb``), or a notebook name as
        :func:`visnav.reproduce.find_notebooks` accepts it.

    Raises
    ------
    ValueError
        For a function that cannot be imported, or a name that matches no notebook or
        more than one.
    FileNotFoundError
        For a notebook path that does not exist.
    """
    from visnav import reproduce

    spec = os.fspath(target)
    if not isinstance(spec, str) or not spec:
        raise ValueError(f"target must be a notebook or module:function, got {target!r}")
    is_path = spec.endswith(".ipynb") or os.sep in spec or Path(spec).is_file()
    if ":" in spec and not is_path:
        func = _load_function(spec)
        try:
            sig = inspect.signature(func)
        except (TypeError, ValueError):
            raise ValueError(f"cannot read the signature of {spec!r}") from None
        accepts, required, open_ended = [], [], False
        for p in sig.parameters.values():
            if p.kind is p.VAR_KEYWORD:
                open_ended = True
            elif p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY):
                accepts.append(p.name)
                if p.default is p.empty:
                    required.append(p.name)
        return Target(spec, "function", "", tuple(accepts), open_ended, tuple(required))
    if is_path:
        path = Path(spec).resolve()
        if not path.is_file():
            raise FileNotFoundError(f"notebook {spec} does not exist")
    else:
        found = reproduce.find_notebooks([spec])
        if len(found) != 1:
            raise ValueError(f"target {spec!r} names {len(found)} notebooks "
                             f"({', '.join(p.stem for p in found)}); give one")
        path = found[0].resolve()
    accepts = tuple(reproduce.notebook_parameters(path))
    return Target(spec, "notebook", str(path), accepts)


# ---------------------------------------------------------------------------- one point


def read_status(point_dir: str | os.PathLike) -> dict | None:
    """A point's ``status.json`` as a dict, or None when it is missing or unreadable."""
    p = Path(point_dir) / "status.json"
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None
    return data if isinstance(data, dict) else None


def _figure_values(result: Any) -> dict[str, Any]:
    """The plain value of each key figure of a function's result (a ValueError if malformed)."""
    if not isinstance(result, Mapping):
        raise ValueError(f"the target returned {type(result).__name__}, not a dict of key figures")
    out: dict[str, Any] = {}
    for key, fig in result.items():
        if not isinstance(key, str):
            raise ValueError(f"key figure names must be strings, got {key!r}")
        value = fig.get("value") if isinstance(fig, Mapping) else fig
        if hasattr(value, "item") and not isinstance(value, (list, dict)):
            value = value.item()  # numpy scalar
        if not isinstance(value, _SCALARS):
            raise ValueError(f"key figure {key!r} must be a number, string, bool or None, "
                             f"got {type(value).__name__}")
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"key figure {key!r} is not finite ({value!r})")
        out[key] = value
    return out


def run_point(
    target: Target,
    parameters: Mapping[str, Any],
    point_dir: str,
    *,
    fast: bool = False,
    cell_timeout: float | None = None,
) -> dict:
    """Run ``target`` at one point and record it in ``point_dir`` (absolute); never raises.

    This runs on a worker. It first writes ``status.json`` with status ``"running"``
    (so a sweep stopped now will run the point again), then the target's output, then
    the final ``status.json``: ``id``, ``target`` (as given), ``target_key``
    (:attr:`Target.key`), ``kind``, ``parameters``, ``fast``,
    ``status`` (``"ok"``, ``"failed"`` or ``"timeout"``), ``seconds``, ``error``,
    ``figures`` (name to value), ``report`` (file name inside ``point_dir``),
    ``attempts`` (how many times the point has been started), ``started``,
    ``finished`` and ``worker`` (host and process id).

    Returns
    -------
    dict
        The final status record.
    """
    folder = Path(point_dir)
    if not folder.is_absolute():
        raise ValueError(f"point_dir must be an absolute path, got {point_dir!r}")
    folder.mkdir(parents=True, exist_ok=True)
    previous = read_status(folder) or {}
    params = dict(parameters)
    status = {
        "id": point_id(params),
        "target": target.spec,
        "target_key": target.key,
        "kind": target.kind,
        "parameters": params,
        "fast": bool(fast),
        "status": "running",
        "seconds": 0.0,
        "error": "",
        "figures": {},
        "report": "",
        "attempts": int(previous.get("attempts", 0) or 0) + 1,
        "started": time.strftime("%Y-%m-%d %H:%M:%S"),
        "finished": "",
        "worker": f"{socket.gethostname()}:{os.getpid()}",
    }
    write_json(folder / "status.json", status)
    call = dict(params)
    if fast and target.takes_fast:
        call["fast"] = True
    t0 = time.perf_counter()
    try:
        if target.kind == "notebook":
            from visnav import reproduce

            kwargs = {} if cell_timeout is None else {"cell_timeout": cell_timeout}
            res = reproduce.run_notebook(target.path, folder, call, **kwargs)
            status.update(status=res.status, error=res.error, report=res.html,
                          figures=_figure_values(res.figures))
        else:
            func = _load_function(target.spec)
            result = func(**call)
            figures = _figure_values(result)
            write_json(folder / "result.json", {"target": target.spec, "parameters": call,
                                                "figures": dict(result)})
            status.update(status="ok", figures=figures, report="result.json")
    except Exception as exc:  # noqa: BLE001 - a failing point is recorded, the sweep goes on
        tb = traceback.extract_tb(exc.__traceback__)
        where = f" (at {Path(tb[-1].filename).name}:{tb[-1].lineno})" if tb else ""
        status.update(status="failed", error=f"{type(exc).__name__}: {exc}{where}")
        if (folder / "result.json").exists() and target.kind == "function":
            (folder / "result.json").unlink()
    status["seconds"] = round(time.perf_counter() - t0, 3)
    status["finished"] = time.strftime("%Y-%m-%d %H:%M:%S")
    write_json(folder / "status.json", status)
    return status


def demo_point(x: float, y: float = 0.0, fast: bool = False) -> dict:
    """A tiny experiment function for trying the sweep machinery without data.

    Returns ``{"sum": x + y, "product": x * y}``; raises ValueError for a negative ``x``
    (so a grid can hold a point that fails on purpose).
    """
    if x < 0:
        raise ValueError(f"x must be >= 0, got {x}")
    return {"sum": x + y, "product": x * y}


# ------------------------------------------------------------------------------- the table


def _same_run(status: dict | None, target: Target, fast: bool) -> bool:
    """Whether a recorded point was run for this target in this setting."""
    return bool(status) and status.get("target_key") == target.key \
        and bool(status.get("fast")) == bool(fast)


def _is_done(status: dict | None, target: Target, fast: bool, point: Mapping[str, Any] | None = None,
             folder: Path | None = None) -> bool:
    """Whether a recorded point is finished: ``ok`` for this target and setting, and (given
    the point and its folder) a record of this very point whose report is in place."""
    if not (_same_run(status, target, fast) and status.get("status") == "ok"):
        return False
    if point is None:
        return True
    if status.get("id") != point_id(point) or status.get("parameters") != json.loads(json.dumps(point)):
        return False
    if not isinstance(status.get("figures"), dict):
        return False
    report = status.get("report") or ""
    return folder is None or not report or (folder / Path(report).name).is_file()


def sweep_table(out_dir: str | os.PathLike, points: list[dict[str, Any]]):
    """Gather the points' ``status.json`` into a table and write ``sweep.csv`` and ``sweep.html``.

    Parameters
    ----------
    out_dir : path-like
        The sweep's folder.
    points : list of dict
        The grid's points, in order; a point without a ``status.json`` is ``"pending"``.

    Returns
    -------
    pandas.DataFrame
        One row per point: ``id``, each parameter, ``status``, ``seconds``, ``attempts``,
        ``error``, each key figure's value, ``report`` (path relative to ``out_dir``).
    """
    import pandas as pd

    out = Path(out_dir).resolve()
    names: list[str] = []
    for p in points:
        names += [k for k in p if k not in names]
    # A parameter named like a column of its own ("seconds", "status") is "parameter_<name>".
    own = ("id", "status", "seconds", "attempts", "error", "report")
    param_cols = {n: (f"parameter_{n}" if n in own else n) for n in names}
    rows, figure_names = [], []
    for p in points:
        pid = point_id(p)
        st = read_status(out / "points" / pid) or {}
        if st.get("status") == "running":
            # Only the run holding the folder's lock starts points, and it is done with them:
            # this one was stopped before it finished.
            st = {**st, "status": "interrupted", "error": st.get("error") or "stopped before it finished"}
        figs = st.get("figures") or {}
        figure_names += [k for k in figs if k not in figure_names]
        report = f"points/{pid}/{st['report']}" if st.get("report") else ""
        rows.append({"id": pid, **{param_cols[n]: p.get(n) for n in names}, "status": st.get("status", "pending"),
                     "seconds": st.get("seconds"), "attempts": st.get("attempts", 0),
                     "error": st.get("error", ""), "_figures": figs, "report": report})
    fixed_cols = ["id", *param_cols.values(), "status", "seconds", "attempts", "error"]
    # A key figure named like a parameter or a column keeps its value under "figure_<name>".
    fig_cols = {f: (f"figure_{f}" if f in fixed_cols or f == "report" else f) for f in figure_names}
    for r in rows:
        figs = r.pop("_figures")
        for f, col in fig_cols.items():
            r[col] = figs.get(f)
    table = pd.DataFrame(rows, columns=[*fixed_cols, *fig_cols.values(), "report"])
    write_text(out / "sweep.csv", table.to_csv(index=False))
    write_text(out / "sweep.html", _table_html(table, out, names, list(fig_cols.values())))
    return table


def headline_figure(table, figure_cols: list[str]) -> str | None:
    """The key figure a sweep is ranked by: the first numeric one named ``*_mean``, else the
    first numeric one; None when no figure is numeric."""
    import pandas as pd

    numeric = [c for c in figure_cols if pd.api.types.is_numeric_dtype(table[c])
               and not pd.api.types.is_bool_dtype(table[c]) and table[c].notna().any()]
    means = [c for c in numeric if c.endswith("_mean")]
    return (means or numeric or [None])[0]


def summary_pivot(table, names: list[str], headline: str):
    """The headline figure over the first two parameters that vary (mean over the rest):
    rows = the first, columns = the second; one column when only one parameter varies."""
    varying = [n for n in names if table[n].nunique(dropna=False) > 1]
    if not varying:
        return None
    ok = table[table["status"] == "ok"]
    if len(varying) == 1:
        return ok.groupby(varying[0])[headline].mean().to_frame(headline)
    return ok.pivot_table(index=varying[0], columns=varying[1], values=headline, aggfunc="mean")


def _cell(v: Any) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return ""
    if isinstance(v, float):
        return f"{v:.4g}"
    return html.escape(str(v))


def _table_html(table, out: Path, names: list[str] | None = None, figure_cols: list[str] | None = None) -> str:
    from visnav.experiments._report import table_html

    names, figure_cols = list(names or []), list(figure_cols or [])
    headline = headline_figure(table, figure_cols) if figure_cols else None
    summary = ""
    if headline is not None:
        # Best first; points without the figure (failed, pending) last.
        table = table.sort_values(headline, ascending=False, na_position="last", kind="stable")
        pivot = summary_pivot(table, names, headline)
        if pivot is not None and len(pivot):
            by = " and ".join(str(n) for n in (pivot.index.name, pivot.columns.name) if n)
            summary = table_html(pivot, f"{headline} by {by} (mean over finished points)")
    cols = [c for c in table.columns if c != "report"]
    head = "".join(f"<th>{html.escape(str(c))}</th>" for c in cols) + "<th>report</th>"
    body = []
    for r in table.to_dict(orient="records"):
        css = {"status": ' class="status"', "error": ' class="err"'}
        cells = "".join(f"<td{css.get(c, '')}>{_cell(r[c])}</td>" for c in cols)
        link = (f'<a href="{html.escape(r["report"])}">{html.escape(Path(r["report"]).name)}</a>'
                if r["report"] else "")
        body.append(f'<tr class="{html.escape(str(r["status"]))}">{cells}<td>{link}</td></tr>')
    n_ok = int((table["status"] == "ok").sum())
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>visnav sweep: {html.escape(out.name)}</title>
<style>
body {{ font-family: system-ui, sans-serif; margin: 2em; }}
table {{ border-collapse: collapse; }}
td, th {{ border: 1px solid #ccc; padding: 3px 7px; text-align: left; font-size: 90%; }}
tr.ok td.status {{ color: #176117; font-weight: bold; }}
tr.failed td.status, tr.timeout td.status, tr.pending td.status {{ color: #a11; font-weight: bold; }}
td.err {{ color: #a11; font-family: monospace; }}
</style></head><body>
<h1>Sweep {html.escape(out.name)}</h1>
<p>{n_ok} of {len(table)} points ran to the end. {"Rows are sorted by " + html.escape(headline) + ", best first; " if headline else ""}each row links to its point's report.</p>
{summary}
<details{" open" if len(table) <= 20 else ""}><summary>every point ({len(table)})</summary>
<div style="overflow-x: auto"><table><tr>{head}</tr>
{chr(10).join(body)}
</table></div></details></body></html>
"""


# ------------------------------------------------------------------------------- the sweep


def _import_dask():
    try:
        import distributed  # noqa: F401
    except ImportError:
        raise ImportError("sweeps need dask.distributed: install the dask extra "
                          "(pip install 'visnav[dask]')") from None
    import distributed

    return distributed


def run_sweep(
    target: str | os.PathLike | Target,
    grid: str | os.PathLike | Mapping[str, Any] | Grid,
    out_dir: str | os.PathLike,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    fast: bool = False,
    progress: bool = True,
    retry_failed: bool = True,
    cell_timeout: float | None = None,
):
    """Run ``target`` at every point of ``grid`` on Dask and write the sweep's table.

    Parameters
    ----------
    target : str, path-like or Target
        A notebook (name or path) or ``module:function``; see the module notes.
    grid : path-like, mapping or Grid
        A YAML grid file, the mapping it holds, or a :class:`Grid`.
    out_dir : path-like
        The sweep's folder (created); points go to ``out_dir/points/<id>/``.
    scheduler : str, optional
        Address of a running Dask scheduler (``tcp://host:8786``). Default: a
        ``LocalCluster`` of ``workers`` single-threaded worker processes, closed at the end.
    workers : int, optional
        Worker processes of the local cluster (default: one per core, but no more than
        the points to run).
    fast : bool
        Pass ``fast=True`` to a target that has a ``fast`` parameter.
    progress : bool
        Show a progress bar on stderr.
    retry_failed : bool
        Run again the points a previous run left failed (default); False keeps their record.
    cell_timeout : float, optional
        Seconds a notebook cell may run (default: the runner's).

    Returns
    -------
    pandas.DataFrame
        The table also written to ``out_dir/sweep.csv`` and ``out_dir/sweep.html``
        (see :func:`sweep_table`).

    Raises
    ------
    ValueError
        For a bad grid, a name the target does not take, or a bad ``workers``.
    ImportError
        When dask.distributed is not installed.
    """
    from visnav._checks import check_int

    tgt = target if isinstance(target, Target) else resolve_target(target)
    g = grid if isinstance(grid, Grid) else load_grid(grid)
    tgt.check(g)
    if workers is not None:
        workers = check_int(workers, "workers", minimum=1)
        most = MAX_WORKERS_PER_CORE * (os.cpu_count() or 1)
        if workers > most:
            from visnav._checks import SizeLimitError

            raise SizeLimitError(f"workers {workers} is more than the limit of {most} "
                                 f"({MAX_WORKERS_PER_CORE} per core on {os.cpu_count() or 1} cores)")
    if cell_timeout is not None and not cell_timeout > 0:
        raise ValueError(f"cell_timeout must be > 0 seconds, got {cell_timeout}")
    points = g.points()
    out = Path(out_dir).resolve()
    with folder_lock(out, f"visnav sweep {tgt.spec}"):
        (out / "points").mkdir(parents=True, exist_ok=True)
        todo = []
        for p in points:
            st = read_status(out / "points" / point_id(p))
            if _is_done(st, tgt, fast, p, out / "points" / point_id(p)):
                continue
            if not retry_failed and _same_run(st, tgt, fast) and st.get("status") in ("failed", "timeout"):
                continue
            todo.append(p)
        try:
            if todo:
                with _quiet_dask():
                    _run_on_dask(tgt, todo, out, scheduler=scheduler, workers=workers, fast=fast,
                                 progress=progress, cell_timeout=cell_timeout)
        finally:
            # Also after an interruption: the table shows what is done so far.
            table = sweep_table(out, points)
    return table


def _run_on_dask(tgt: Target, todo: list[dict], out: Path, *, scheduler: str | None,
                 workers: int | None, fast: bool, progress: bool,
                 cell_timeout: float | None) -> None:
    distributed = _import_dask()
    from tqdm import tqdm

    cluster = None
    if scheduler:
        try:
            client = distributed.Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            raise ValueError(f"cannot reach the Dask scheduler at {scheduler}: {exc}") from None
    else:
        n = min(workers or os.cpu_count() or 1, len(todo))  # never more workers than points
        # Worker warnings (e.g. a nanny killing a slow-to-exit worker at close) would
        # clutter the progress bar; a point's own failure is recorded in its status.json.
        with _workers_ignore_ctrl_c():
            cluster = distributed.LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                               dashboard_address=":0", silence_logs=_SILENT)
        client = distributed.Client(cluster)
    stopped = True  # until the points are all gathered: a signal, an error
    try:
        futures = {}
        attempts = {point_id(p): int((read_status(out / "points" / point_id(p)) or {}).get("attempts", 0) or 0)
                    for p in todo}
        for p in todo:
            pid = point_id(p)
            fut = client.submit(run_point, tgt, p, str(out / "points" / pid), fast=fast,
                                cell_timeout=cell_timeout, key=f"sweep-point-{pid}-{time.time_ns()}",
                                pure=False)
            futures[fut] = (pid, p)
        bar = tqdm(total=len(futures), unit="point", file=sys.stderr, disable=not progress,
                   dynamic_ncols=True, desc="sweep")
        failed = 0
        try:
            for fut in _completed(distributed, list(futures)):
                pid, p = futures[fut]
                if fut.status != "finished":
                    # The worker died or the task could not run: record it from here.
                    try:
                        exc = fut.exception()
                    except Exception as lost:  # noqa: BLE001 - e.g. a cancelled future
                        exc = lost
                    if not _record_lost(out / "points" / pid, tgt, p, fast, exc, attempts[pid]):
                        failed += 1
                elif fut.result().get("status") != "ok":
                    failed += 1
                bar.update(1)
                bar.set_postfix(failed=failed)
        finally:
            bar.close()
        stopped = False
    finally:
        # Stopped early, the scheduler's complaints about the connections closing under it
        # (CommClosedError, "Closed comm") are expected and not the user's to read; and the
        # close should not wait for running points.
        wait = 2 if stopped else 30
        try:
            client.close(timeout=wait)
        except Exception:  # noqa: BLE001 - closing a client whose scheduler is gone
            pass
        if cluster is not None:
            try:
                cluster.close(timeout=wait)
            except Exception:  # noqa: BLE001 - a worker that had to be killed
                pass


def _completed(distributed, futures: list, poll_s: float = 0.1):
    """The futures as they finish, checking every ``poll_s`` seconds for a stop request.

    A signal's exception may land in a callback that swallows it (Dask's garbage-collector
    diagnosis); the signal is recorded too (:mod:`visnav._interrupt`), and seen here.
    """
    from visnav import _interrupt

    done = distributed.as_completed(futures)
    while not done.is_empty():
        _interrupt.raise_if_pending()
        if not done.has_ready():
            time.sleep(poll_s)
            continue
        yield from done.next_batch(block=False)
    _interrupt.raise_if_pending()


#: A log level above CRITICAL: Dask's loggers print nothing at it.
_SILENT = logging.CRITICAL + 10

#: Loggers of the scheduler and its event loop, which the local cluster runs in this process.
_DASK_LOGGERS = ("distributed", "tornado", "asyncio", "bokeh")


@contextlib.contextmanager
def _quiet_dask():
    """Keep Dask's (and its event loop's) log lines off the terminal while a sweep runs.

    A point's own failure is recorded in its ``status.json``; the scheduler's messages
    (a connection closed by a signal, a worker restarted) are not the user's to read.
    """
    loggers = [logging.getLogger(name) for name in _DASK_LOGGERS]
    before = [(lg.level, lg.propagate) for lg in loggers]
    for lg in loggers:
        lg.setLevel(_SILENT)
    try:
        yield
    finally:
        for lg, (level, propagate) in zip(loggers, before):
            lg.setLevel(level)
            lg.propagate = propagate


@contextlib.contextmanager
def _workers_ignore_ctrl_c():
    """Start worker processes with SIGINT ignored (the disposition survives their start-up).

    Ctrl-C at a terminal reaches every process of the foreground group: the workers would
    each print a KeyboardInterrupt traceback. This process alone handles it, stops the
    cluster and writes the table.
    """
    try:
        previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    except ValueError:  # not the main thread: nothing to change
        yield
        return
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def _lost_reason(exc: BaseException | None) -> str:
    if exc is None:
        return "the task was lost"
    if type(exc).__name__ == "KilledWorker":
        return "every worker that ran this point died (KilledWorker): it crashes its process"
    return f"{type(exc).__name__}: {exc}"


def _record_lost(folder: Path, tgt: Target, p: dict, fast: bool, exc: BaseException | None,
                 attempts_before: int) -> bool:
    """Record a point whose task was lost; True when the point had finished ok regardless.

    A worker may die after the point wrote its final ``status.json`` (and its report): that
    record, of this attempt, stands.
    """
    st = read_status(folder) or {}
    if int(st.get("attempts") or 0) > attempts_before and st.get("status") in ("ok", "failed", "timeout"):
        return st["status"] == "ok"
    st.update(id=point_id(p), target=tgt.spec, target_key=tgt.key, kind=tgt.kind, parameters=p, fast=bool(fast),
              status="failed", error=_lost_reason(exc),
              figures={}, finished=time.strftime("%Y-%m-%d %H:%M:%S"))
    st.setdefault("seconds", 0.0)
    st.setdefault("attempts", 1)
    st.setdefault("report", "")
    write_json(folder / "status.json", st)
    return False
