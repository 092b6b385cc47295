"""The path detectors' defaults chosen on data, and the record that re-derives them.

``python -m visnav.experiments.path_detection tune`` runs every grid of
:data:`visnav.experiments.path_detection.TUNE_GRIDS` on the training split
(:func:`visnav.experiments.path_detection.train_items`), prints each grid's choice and writes
the record ``data/tuned_defaults.json``: the split, each grid, its score and its choice.
:func:`defaults_table` sets the record beside the code's defaults; a test checks that they
agree, so a default chosen on data cannot drift from what the command derives.

Not every tuned parameter becomes a default. Where the thesis states the value itself
(:data:`THESIS_VALUES`: the projection angle 43.58 deg of 4.1.2), the default stays the
thesis's and the tuned value is reported beside it, not used in its place.
"""

from __future__ import annotations

import inspect
import json
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

import pandas as pd

from visnav import datasets, segment, thesis

__all__ = ["ADOPTION", "COMMAND", "TARGETS", "THESIS_VALUES", "defaults_table", "load_record", "record_path",
           "run_tune", "tune_record"]

#: The command that writes the record.
COMMAND = "python -m visnav.experiments.path_detection tune"

#: For each tuning grid, the :mod:`visnav.segment` function whose keyword defaults it chooses.
TARGETS: dict[str, str] = {
    "invariant": "detect_path",
    "theta": "detect_path",
    "color": "detect_path_color",
    "trapezoid": "detect_path_trapezoid",
    "likelihood": "detect_path_likelihood",
    "kmeans": "detect_path_kmeans",
    "geometric": "detect_path_geometric",
    "cnn_geometric": "detect_path_cnn",
}

#: Grids whose record also says whether the refinement they tune is adopted as the
#: detector's default (``adopted``), and the keyword that switches it on.
ADOPTION: dict[str, str] = {"cnn_geometric": "geometry"}

#: Tuned parameters whose default is the thesis's own value (``(grid, parameter)`` ->
#: :data:`visnav.thesis.NUMBERS` key): the default is the thesis's, not chosen on data.
THESIS_VALUES: dict[tuple[str, str], str] = {("theta", "theta_deg"): "theta_deg"}


def record_path() -> Path:
    """Where the record lives: ``tuned_defaults.json`` in the data folder (``VISNAV_DATA``)."""
    return datasets.data_dir() / "tuned_defaults.json"


def load_record(path: str | Path | None = None) -> dict[str, Any]:
    """Read the tuning record (default :func:`record_path`).

    Raises
    ------
    FileNotFoundError
        If there is no record (run :data:`COMMAND`).
    ValueError
        If the file holds no ``grids`` mapping.
    """
    p = Path(path) if path is not None else record_path()
    if not p.exists():
        raise FileNotFoundError(f"tuning record {p} does not exist; write it with {COMMAND}")
    data = json.loads(p.read_text(encoding="utf-8"))
    if not isinstance(data.get("grids"), dict):
        raise ValueError(f"tuning record {p} must hold a 'grids' mapping, got keys {sorted(data)}")
    return data


def _jsonable(v: Any) -> Any:
    if isinstance(v, tuple):
        return [_jsonable(x) for x in v]
    if isinstance(v, list):
        return [_jsonable(x) for x in v]
    if isinstance(v, dict):
        return {k: _jsonable(x) for k, x in v.items()}
    if hasattr(v, "item"):
        return v.item()
    return v


def tune_record(table: pd.DataFrame, set_frames: dict[str, dict[str, int]],
                previous: dict[str, Any] | None = None) -> dict[str, Any]:
    """The record of a :func:`~visnav.experiments.path_detection.tune` run.

    Parameters
    ----------
    table : DataFrame
        ``tune``'s result (index = grid name; ``chosen``, ``iou``, ``points``).
    set_frames : dict
        Per grid, the training frames scored per set, e.g. ``{"invariant": {"camvid_0016E5": 51, ...}}``.
    previous : dict, optional
        An earlier record: grids not in ``table`` are kept from it (a ``--only`` run).

    Returns
    -------
    dict
        ``{"description", "command", "split", "score", "grids": {name: {"function", "grid",
        "points", "sets", "chosen", "iou", "written"}}}``; a grid of :data:`ADOPTION` also
        records ``set_iou``, ``unrefined_iou`` and ``adopted``.
    """
    from visnav.experiments import path_detection as pd_exp

    grids = dict(previous.get("grids", {})) if previous else {}
    now = datetime.now(timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ")
    for name, row in table.iterrows():
        grids[name] = {"function": f"visnav.segment.{TARGETS[name]}",
                       "grid": _jsonable(pd_exp.TUNE_GRIDS[name]), "points": int(row["points"]),
                       "sets": set_frames[name], "chosen": _jsonable(row["chosen"]),
                       "iou": round(float(row["iou"]), 6), "written": now}
        for key in ("set_iou", "unrefined_iou"):
            if isinstance(row.get(key), dict):
                grids[name][key] = {s: round(float(v), 6) for s, v in row[key].items()}
        if isinstance(row.get("guard_only"), list):
            grids[name]["guard_only"] = list(row["guard_only"])
        if name in ADOPTION:
            grids[name]["rule"] = ("the highest mean (over the sets not in guard_only) of the points that score "
                                   "no set below the unrefined probabilities (unrefined_iou); adopted as the "
                                   "default when it also beats their mean")
            grids[name]["adopted"] = bool(row["adopted"])
    order = [g for g in pd_exp.TUNE_GRIDS if g in grids]
    return {
        "description": ("Defaults of the path detectors chosen on the training split: each grid varies "
                        "its own parameters with every other parameter at its code default and keeps the "
                        "point of the highest score. Written by " + COMMAND + "; tests/test_tuning.py "
                        "checks the code defaults against it."),
        "command": COMMAND,
        "split": {"train_camvid_sequences": list(pd_exp.TRAIN_CAMVID_SEQUENCES),
                  "train_synth_seed": pd_exp.TRAIN_SYNTH_SEED,
                  "train_synth_scenes": pd_exp.TRAIN_SYNTH_SCENES,
                  "kmeans_frame_stride": pd_exp.KMEANS_TUNE_STRIDE,
                  "held_out": "KITTI road, DIPLODOC, synthetic scenes of any other seed"},
        "score": "mean over the training sets of each set's mean road IoU (each set counts once)",
        "grids": {g: grids[g] for g in order},
    }


def run_tune(which: tuple[str, ...] | None = None, path: str | Path | None = None,
             items: list | None = None) -> pd.DataFrame:
    """Run the grids ``which`` (default all) on the training split, write the record and
    return :func:`defaults_table` of the new record.

    A ``which`` that leaves out grids keeps their entries of the existing record.
    """
    from visnav.experiments import path_detection as pd_exp

    which = tuple(pd_exp.TUNE_GRIDS) if which is None else tuple(which)
    items = pd_exp.train_items() if items is None else items
    table = pd_exp.tune(items, which=which)
    sets: dict[str, dict[str, int]] = {}
    for name in which:
        chosen = pd_exp.tune_sets(items, name)
        sets[name] = {s: len(v) for s, v in chosen.items()}
    p = Path(path) if path is not None else record_path()
    previous = load_record(p) if p.exists() else None
    rec = tune_record(table, sets, previous)
    tmp = p.with_name(p.name + ".tmp")
    tmp.write_text(json.dumps(rec, indent=1) + "\n", encoding="utf-8")
    tmp.replace(p)
    return defaults_table(rec)


def _default(function: str, parameter: str) -> Any:
    fn = getattr(segment, function)
    par = inspect.signature(fn).parameters.get(parameter)
    if par is None or par.default is inspect.Parameter.empty:
        raise ValueError(f"visnav.segment.{function} has no keyword default {parameter!r}")
    return _jsonable(par.default)


def defaults_table(record: dict[str, Any] | None = None) -> pd.DataFrame:
    """Each tuned parameter: the code's default, the record's choice and where the default
    comes from.

    Returns
    -------
    DataFrame
        One row per (grid, parameter): ``function``, ``default`` (the code's),
        ``tuned`` (the record's choice), ``source`` (``"training split"`` or ``"thesis
        <section>"``), ``thesis`` (the thesis's value, when it is the source) and
        ``agrees`` (the default equals the tuned value, or the thesis value when the
        thesis is the source).
    """
    record = load_record() if record is None else record
    rows = []
    for name, entry in record["grids"].items():
        if name not in TARGETS:
            raise ValueError(f"tuning record names an unknown grid {name!r}; known: {', '.join(TARGETS)}")
        for par, tuned in entry["chosen"].items():
            default = _default(TARGETS[name], par)
            key = THESIS_VALUES.get((name, par))
            if key is None:
                source, th, agrees = "training split", None, default == tuned
            else:
                th = thesis.value(key)
                source, agrees = f"thesis {thesis.NUMBERS[key].where}", default == th
            rows.append({"grid": name, "parameter": par, "function": entry["function"],
                         "default": default, "tuned": tuned, "source": source, "thesis": th,
                         "agrees": bool(agrees)})
    return pd.DataFrame(rows)
