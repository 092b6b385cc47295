"""The thesis's claims against our measurements: one verdict per claim, from the key figures.

Each claim of :data:`visnav.thesis.CLAIMS` has a test here that reads the key figures of
the notebook(s) that measure it and returns what we measured, in one sentence, and a
verdict chosen by a comparison: ``"holds"``, ``"partly"`` or ``"does not hold"``; or
``"not run"`` when a notebook it needs has no figures. The index of the reports shows the
table first; :func:`claim_table` gives it as rows.

Examples
--------
>>> figs = {"01": {"shadow_contrast_grayscale": {"value": 4.0},
...                "shadow_contrast_log_chroma": {"value": 0.8}}}
>>> assess("invariant_removes_shadow", figs).verdict
'holds'
>>> assess("filter_beats_odometry", figs).verdict
'not run'
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from typing import Callable

from visnav import thesis
from visnav.experiments._report import fmt
from visnav.metrics.stats import proportions_differ, wilson_interval

__all__ = ["Finding", "VERDICTS", "assess", "claim_table", "figures_by_notebook"]

#: The verdict words, best first.
VERDICTS = ("holds", "partly", "does not hold", "not run")

Figures = dict[str, dict[str, dict]]


@dataclass(frozen=True)
class Finding:
    """What we measured for one claim, and the verdict."""

    measured: str
    verdict: str


class _Missing(Exception):
    """A figure a claim needs is absent (its notebook did not run or did not write it)."""

    def __init__(self, nb: str, key: str):
        super().__init__(f"{nb}:{key}")
        self.nb = nb


def _v(figs: Figures, nb: str, key: str) -> float:
    try:
        return figs[nb][key]["value"]
    except (KeyError, TypeError):
        raise _Missing(nb, key) from None


def _has(figs: Figures, nb: str, key: str) -> bool:
    return key in figs.get(nb, {})


def _count(pos: int, n: int) -> str:
    """Holds when all ``n`` agree, does not hold when none do, partly between."""
    if n and pos == n:
        return "holds"
    return "does not hold" if pos == 0 else "partly"


def _detection(figs: Figures) -> Finding:
    prefix = "iou_margin_invariant_minus_color_"
    nb = figs.get("02", {})

    def held_out(key: str) -> bool:  # sets the detectors were tuned on do not count
        note = str(nb[key].get("note", "")).lower()
        return not key.endswith("_train") and "(train)" not in note and "train split" not in note

    sets = sorted(k[len(prefix):] for k in nb if k.startswith(prefix) and held_out(k))
    if not sets:
        raise _Missing("02", prefix + "*")
    margins = {s: _v(figs, "02", prefix + s) for s in sets}
    pos = sum(m > 0 for m in margins.values())
    parts = ", ".join(f"{s} {fmt(m, sign=True)}" for s, m in margins.items())
    return Finding(f"IoU of the invariant detector minus the colour one on the held-out sets: {parts} "
                   f"(invariant ahead on {pos} of {len(margins)})", _count(pos, len(margins)))


def _table1(figs: Figures) -> Finding:
    rows = int(_v(figs, "02", "table1_rows_invariant_below_color"))
    note = figs["02"]["table1_rows_invariant_below_color"].get("note", "")
    m = re.search(r"of (\d+)", note)
    n = int(m.group(1)) if m else rows
    if n == 0:
        return Finding("no held-out Table 1 row in this run (the fast setting keeps only training rows)",
                       "not run")
    suffix = "" if _has(figs, "02", "sad_invariant_mean") else "_all_rows"
    inv, col = _v(figs, "02", f"sad_invariant_mean{suffix}"), _v(figs, "02", f"sad_color_mean{suffix}")
    th = thesis.NUMBERS
    text = (f"invariant closer to k-means in {rows} of {n} held-out rows (thesis: 9 of 9); mean SAD "
            f"{fmt(inv)} vs {fmt(col)} px{' over all rows' if suffix else ''} (thesis: "
            f"{fmt(th['table1_sad_invariant_mean'].value)} vs {fmt(th['table1_sad_color_mean'].value)})")
    if n and rows == n and inv < col:
        verdict = "holds"
    elif inv >= col and rows * 2 <= n:
        verdict = "does not hold"
    else:
        verdict = "partly"
    return Finding(text, verdict)


def _and_noise(figs: Figures) -> Finding:
    fp = {m: _v(figs, "01", f"false_path_share_{m}") for m in ("l2", "log_chroma", "and")}
    best_single = min(fp["l2"], fp["log_chroma"])
    text = (f"share of true non-path pixels called path: L2 alone {fmt(fp['l2'])}, log-chroma alone "
            f"{fmt(fp['log_chroma'])}, AND {fmt(fp['and'])}")
    if fp["and"] <= 0.5 * best_single:
        verdict = "holds"
    elif fp["and"] < best_single:
        verdict = "partly"
    else:
        verdict = "does not hold"
    return Finding(text, verdict)


def _theta(figs: Figures) -> Finding:
    at, cal = _v(figs, "01", "shadow_contrast_log_chroma"), _v(figs, "01", "shadow_contrast_log_chroma_calibrated")
    parts = [f"shadow contrast at 43.58° {fmt(at)} vs {fmt(cal)} at the calibrated angle "
             f"(ratio {fmt(at / cal if cal else float('inf'))})"]
    for key, what in (("theta_shadow_median_deg", "from shadow edges"), ("theta_entropy_median_deg", "by entropy")):
        if _has(figs, "01", key):
            parts.append(f"angle {what} {fmt(_v(figs, '01', key))}°")
    ratio = at / cal if cal else float("inf")
    verdict = "holds" if ratio <= 1.25 else ("partly" if ratio <= 2 else "does not hold")
    return Finding("; ".join(parts), verdict)


def _shadow(figs: Figures) -> Finding:
    gray, lc = _v(figs, "01", "shadow_contrast_grayscale"), _v(figs, "01", "shadow_contrast_log_chroma")
    ratio = lc / gray if gray else float("inf")
    verdict = "holds" if ratio <= 0.5 else ("partly" if ratio < 1 else "does not hold")
    return Finding(f"shadow contrast {fmt(lc)} (log-chroma) vs {fmt(gray)} (grayscale) pooled sd", verdict)


def _table2(figs: Figures) -> Finding:
    share = _v(figs, "03", "synth_invariant_meets_gray")
    th = thesis.value("table2_meets_or_exceeds")
    text = f"invariant image meets or exceeds grayscale's matches in {fmt(share)} of pairs (thesis {fmt(th)})"
    if _has(figs, "03", "synth_precision_invariant") and _has(figs, "03", "synth_precision_gray"):
        text += (f"; precision {fmt(_v(figs, '03', 'synth_precision_invariant'))} vs "
                 f"{fmt(_v(figs, '03', 'synth_precision_gray'))}")
    verdict = "holds" if share >= th else ("partly" if share >= th / 2 else "does not hold")
    return Finding(text, verdict)


def _keypoints(figs: Figures) -> Finding:
    parts, pos, n = [], 0, 0
    for src in ("photo", "synth"):
        g, lc = f"fig9_{src}_shadow_edge_fraction_gray", f"fig9_{src}_shadow_edge_fraction_log_chroma"
        if _has(figs, "03", g) and _has(figs, "03", lc):
            a, b = _v(figs, "03", g), _v(figs, "03", lc)
            parts.append(f"{src}: {fmt(b)} vs {fmt(a)}")
            pos += b < a
            n += 1
    if not n:
        raise _Missing("03", "fig9_*")
    return Finding("share of corners on shadow edges, log-chroma vs grayscale: " + "; ".join(parts),
                   _count(pos, n))


def _localisation(figs: Figures) -> Finding:
    parts, pos, n = [], 0, 0
    for nb in ("04", "05"):
        for key in sorted(figs.get(nb, {})):
            m = re.fullmatch(r"ate_(\w+?)_invariant_m", key)
            if m and _has(figs, nb, f"ate_{m.group(1)}_gray_m"):
                inv, gray = _v(figs, nb, key), _v(figs, nb, f"ate_{m.group(1)}_gray_m")
                parts.append(f"{m.group(1)} {fmt(inv)} vs {fmt(gray)} m")
                pos += inv < gray
                n += 1
    if not n:
        raise _Missing("04", "ate_*_invariant_m")
    return Finding("ATE on the invariant image vs grayscale (synthetic drive): " + ", ".join(parts)
                   + f"; invariant better for {pos} of {n} methods", _count(pos, n))


def _filter(figs: Figures) -> Finding:
    gain = _v(figs, "06", "pose_gain_m")
    filt, odo = _v(figs, "06", "pose_rmse_filter_m"), _v(figs, "06", "pose_rmse_odometry_m")
    ci = _v(figs, "06", "pose_gain_ci95_m") if _has(figs, "06", "pose_gain_ci95_m") else 0.0
    text = (f"pose RMSE {fmt(filt)} m (filter) vs {fmt(odo)} m (odometry); gain {fmt(gain)} "
            f"± {fmt(ci)} m (95 % CI)")
    if _has(figs, "06", "keypoints_noisy_vo_pose_rmse_filter_m"):
        text += (f"; on tracked keypoints {fmt(_v(figs, '06', 'keypoints_noisy_vo_pose_rmse_filter_m'))} vs "
                 f"{fmt(_v(figs, '06', 'keypoints_noisy_vo_pose_rmse_odometry_m'))} m")
    verdict = "holds" if gain - ci > 0 else ("partly" if gain > 0 else "does not hold")
    if _has(figs, "06", "vo_filter_wins"):
        # The thesis filters visual odometry: driven by real visual odometry, the filter must
        # beat it too for the claim to hold in full.
        wins, n = int(_v(figs, "06", "vo_filter_wins")), int(_v(figs, "06", "vo_methods"))
        text += f"; driven by real visual odometry it beats {wins} of {n} methods"
        if wins < n and verdict == "holds":
            verdict = "partly"
    return Finding(text, verdict)


def _real_time(figs: Figures) -> Finding:
    ms = _v(figs, "01", "ms_per_frame_color_stage")
    budget = 1000.0 / thesis.value("frames_per_second")
    text = f"colour stage {fmt(ms)} ms per frame ({fmt(1000 / ms)} frames/s; thesis {thesis.value('color_stage_ms')} ms)"
    step = None
    if _has(figs, "08", "ms_per_step_invariant"):
        step = _v(figs, "08", "ms_per_step_invariant")
        text += f"; whole closed-loop step {fmt(step)} ms ({fmt(1000 / step)} steps/s)"
    if ms <= budget and step is not None and step <= 1000.0 / 30:
        verdict = "holds"
    elif ms <= budget:
        verdict = "partly"
    else:
        verdict = "does not hold"
    return Finding(text, verdict)


def _planning(figs: Figures) -> Finding:
    r = _v(figs, "07", "fig20_reached_fraction")
    text = f"D* Lite plans on the detected masks reaching the goal: {fmt(r)}"
    if _has(figs, "07", "field_local_minimum_fraction"):
        text += f"; potential field stuck in a local minimum in {fmt(_v(figs, '07', 'field_local_minimum_fraction'))} of runs"
    verdict = "holds" if r >= 0.9 else ("partly" if r >= 0.5 else "does not hold")
    return Finding(text, verdict)


def _navigation(figs: Figures) -> Finding:
    n = int(_v(figs, "08", "n_worlds"))
    inv, col = _v(figs, "08", "success_rate_invariant"), _v(figs, "08", "success_rate_color")
    ki, kc = round(inv * n), round(col * n)
    lo_i, hi_i = wilson_interval(ki, n)
    lo_c, hi_c = wilson_interval(kc, n)
    text = (f"success {ki}/{n} (95 % CI {fmt(lo_i)}-{fmt(hi_i)}) for the thesis detector vs {kc}/{n} "
            f"({fmt(lo_c)}-{fmt(hi_c)}) for colour classification")
    significant = proportions_differ(ki, n, kc, n)
    if inv > col and significant:
        verdict = "holds"
    elif inv > col:
        verdict, text = "partly", text + "; the difference is not significant"
    else:
        verdict = "does not hold"
        if not significant:
            text += "; the difference is not significant"
    return Finding(text, verdict)


_TESTS: dict[str, Callable[[Figures], Finding]] = {
    "invariance_improves_detection": _detection,
    "table1_pattern": _table1,
    "and_reduces_noise": _and_noise,
    "theta_acceptable": _theta,
    "invariant_removes_shadow": _shadow,
    "table2_pattern": _table2,
    "fewer_shadow_keypoints": _keypoints,
    "localisation_improves": _localisation,
    "filter_beats_odometry": _filter,
    "real_time": _real_time,
    "planning_on_masks": _planning,
    "navigation_improves": _navigation,
}


def assess(key: str, figures: Figures) -> Finding:
    """The finding for claim ``key`` from ``figures`` (notebook number -> key figures)."""
    thesis.claim(key)  # raises KeyError for an unknown claim
    test = _TESTS.get(key)
    if test is None:
        return Finding("not measured by any notebook", "not run")
    try:
        return test(figures)
    except _Missing as miss:
        return Finding(f"notebook {miss.nb} did not run or did not write the figure this needs", "not run")


def figures_by_notebook(runs: list[dict]) -> Figures:
    """Key figures of the reference runs that finished, keyed by notebook number ("01")."""
    out: Figures = {}
    for r in runs:
        if r.get("status") == "ok" and not r.get("overrides"):
            out[str(r["name"]).split("_", 1)[0]] = r.get("figures") or {}
    return out


def claim_table(figures: Figures) -> list[dict]:
    """One row per claim: ``key``, ``statement``, ``where``, ``quote``, ``notebook``,
    ``measured`` and ``verdict``, in the order of :data:`visnav.thesis.CLAIMS`."""
    rows = []
    for c in thesis.CLAIMS:
        f = assess(c.key, figures)
        rows.append(dict(key=c.key, statement=c.statement, where=c.where, quote=c.quote,
                         notebook=c.notebook, measured=f.measured, verdict=f.verdict))
    return rows
