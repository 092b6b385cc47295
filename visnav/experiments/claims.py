"""The thesis's claims against our measurements: one verdict per claim, from the key figures.

Each claim of :data:`visnav.thesis.CLAIMS` has a rule here (:data:`RULES`, in words) and a
function that applies it to the key figures of the notebook(s) that measure it. The
function returns what we measured (with its ``n``), the interval the verdict rests on, and
the verdict:

* ``"holds"``, ``"partly"`` or ``"does not hold"`` only where an interval or an exact test
  decides the comparison the claim makes;
* ``"not distinguishable"`` where the interval includes no difference (or the sample is
  too small to decide);
* ``"not run"`` when a figure the rule needs is absent (the notebook did not run, or does
  not measure it yet: the finding names the figure);
* ``"fast setting: no verdict"`` when a notebook the rule read ran in its small setting.

The index of the reports shows the table first; :func:`claim_table` gives it as rows.

Examples
--------
>>> figs = {"01": {"synth_shadow_contrast_l2_minus_grayscale": {"value": -1.0},
...                "synth_shadow_contrast_l2_minus_grayscale_lo95": {"value": -1.4},
...                "synth_shadow_contrast_l2_minus_grayscale_hi95": {"value": -0.6},
...                "synth_shadow_scenes": {"value": 12}}}
>>> assess("l2_removes_shadow", figs).verdict
'holds'
>>> assess("l2_removes_shadow", figs, fast={"01"}).verdict
'fast setting: no verdict'
>>> assess("filter_beats_odometry", figs).verdict
'not run'
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace
from typing import Callable, Iterable

from visnav import thesis
from visnav.experiments._report import fmt
from visnav.metrics.stats import (binomial_test, clopper_pearson_interval, mcnemar_exact, proportions_differ,
                                  wilson_interval)

__all__ = ["FAST", "Finding", "RULES", "VERDICTS", "assess", "claim_table", "fast_notebooks",
           "figures_by_notebook"]

#: Verdict of a claim whose evidence comes from a run in the small (fast) setting.
FAST = "fast setting: no verdict"
#: The verdict words, best first.
VERDICTS = ("holds", "partly", "does not hold", "not distinguishable", "not run", FAST)
#: Significance level of the exact tests and coverage of the intervals.
ALPHA = 0.05

#: Thresholds the rules use (each named in its rule).
NON_INFERIORITY_IOU = 0.05  # "comparable": the IoU interval stays above minus this
MUCH_FASTER = 2.0  # "much faster": at least this ratio of times
NEARLY_INVISIBLE_SD = 0.5  # "nearly invisible": shadow contrast below this many pooled sd
PRESERVED_SD = 1.0  # "preserved": different surfaces more than this many pooled sd apart
THETA_TOLERANCE = 1.25  # "acceptable": at most this times the calibrated angle's shadow contrast
MANY_SHARE = 0.5  # "in many cases": meets or exceeds in at least this share of pairs
VIDEO_RATE_HZ = 30.0  # the rate the whole step must keep up with
VAST_GAIN = 0.10  # "vast improvement": at least this gain in success rate
MAP_IOU_GOOD, MAP_IOU_POOR = 0.5, 0.25  # view map against the true map
ON_PATH_SHARE = 0.9  # share of a plan's cells on the true path for "stays on the path"
OR_PERMANENT, OR_MOVING = 0.9, 0.1  # share of cells kept marked: permanent at least, moving at most

Figures = dict[str, dict[str, dict]]


@dataclass(frozen=True)
class Finding:
    """What we measured for one claim, and the verdict.

    Attributes
    ----------
    measured : str
        What we measured, in one sentence, with the sample sizes.
    verdict : str
        One of :data:`VERDICTS`.
    n : str
        The sample the verdict rests on (frames, scenes, pairs, seeds, worlds, drives).
    interval : str
        The interval or test the verdict rests on ("" where none applies).
    """

    measured: str
    verdict: str
    n: str = ""
    interval: str = ""


class _Missing(Exception):
    """A figure a claim needs is absent (its notebook did not run or does not write it)."""

    def __init__(self, nb: str, key: str):
        super().__init__(f"{nb}:{key}")
        self.nb, self.key = nb, key


class _Figs:
    """The key figures, recording which notebooks a rule read."""

    def __init__(self, figs: Figures):
        self.figs, self.used = figs, set()

    def raw(self, nb: str, key: str):
        """The figure's value as recorded (number, string, bool or null)."""
        try:
            val = self.figs[nb][key]["value"]
        except (KeyError, TypeError):
            raise _Missing(nb, key) from None
        self.used.add(nb)
        return val

    def v(self, nb: str, key: str) -> float:
        """The figure's value, which a rule reads as a number: anything else is a damaged record."""
        val = self.raw(nb, key)
        if isinstance(val, bool) or not isinstance(val, (int, float)) or not math.isfinite(val):
            raise ValueError(f"key figure {key!r} of notebook {nb} must be a finite number, got {val!r:.40}")
        return val

    def has(self, nb: str, *keys: str) -> bool:
        return all(k in self.figs.get(nb, {}) for k in keys)

    def note(self, nb: str, key: str) -> str:
        self.v(nb, key)
        return str(self.figs[nb][key].get("note") or "")

    def keys(self, nb: str) -> list[str]:
        return sorted(self.figs.get(nb, {}))


def _side(lo: float, hi: float, zero: float = 0.0) -> int:
    """+1 when the interval lies above ``zero``, -1 below, 0 when it holds ``zero``."""
    return 1 if lo > zero else (-1 if hi < zero else 0)


def _combine(sides: list[int]) -> str:
    """All ahead: holds; none ahead and some behind: does not hold; all undecided: not
    distinguishable; a mix with some ahead: partly."""
    if not sides:
        raise ValueError("no comparison to combine")
    if all(s > 0 for s in sides):
        return "holds"
    if not any(s > 0 for s in sides):
        return "does not hold" if any(s < 0 for s in sides) else "not distinguishable"
    return "partly"


def _cap(verdict: str) -> str:
    """A verdict capped at "partly" (half the claim untested or failed)."""
    return "partly" if verdict == "holds" else verdict


def _ci(lo: float, hi: float, sign: bool = True) -> str:
    return f"95 % CI {fmt(lo, sign=sign)} to {fmt(hi, sign=sign)}"


def _of(note: str) -> tuple[int, int] | None:
    """``(k, n)`` from a note saying "k of n"."""
    m = re.search(r"\(?(\d+) of (\d+)", note)
    return (int(m.group(1)), int(m.group(2))) if m else None


# ----------------------------------------------------------------------------- path detection (02)


def _held_out_sets(f: _Figs, prefix: str) -> list[str]:
    nb = f.figs.get("02", {})
    out = []
    for k in nb:
        if not k.startswith(prefix) or re.search(r"_(lo|hi)95_", k):
            continue
        note = str(nb[k].get("note", "")).lower()
        if k.endswith("_train") or "(train)" in note or "train split" in note or "training" in note:
            continue
        out.append(k[len(prefix):])
    return sorted(out)


def _detection(f: _Figs) -> Finding:
    prefix = "iou_margin_invariant_minus_color_"
    sets = _held_out_sets(f, prefix)
    if not sets:
        raise _Missing("02", prefix + "<set>")
    sides, parts, ns, cis = [], [], [], []
    for s in sets:
        m = f.v("02", prefix + s)
        n = int(f.v("02", f"frames_{s}")) if f.has("02", f"frames_{s}") else None
        ns.append(f"{s} {n if n is not None else '?'} frames")
        lo_k, hi_k = f"iou_margin_invariant_minus_color_lo95_{s}", f"iou_margin_invariant_minus_color_hi95_{s}"
        if f.has("02", lo_k, hi_k):
            lo, hi = f.v("02", lo_k), f.v("02", hi_k)
            sides.append(_side(lo, hi))
            cis.append(f"{s} {fmt(lo, sign=True)} to {fmt(hi, sign=True)}")
        else:
            sides.append(0)
            cis.append(f"{s}: no interval (figure {lo_k} absent)")
        parts.append(f"{s} {fmt(m, sign=True)}")
    verdict = _combine(sides)
    text = "IoU of the invariant detector minus the colour one, held-out sets: " + ", ".join(parts)
    km = "iou_margin_invariant_minus_kmeans_table1"
    if f.has("02", km, km.replace("_table1", "_lo95_table1"), km.replace("_table1", "_hi95_table1")):
        lo, hi = f.v("02", km.replace("_table1", "_lo95_table1")), f.v("02", km.replace("_table1", "_hi95_table1"))
        comparable = _side(lo, hi, -NON_INFERIORITY_IOU)
        text += f"; against k-means on the Table 1 images {fmt(f.v('02', km), sign=True)}"
        cis.append(f"k-means {fmt(lo, sign=True)} to {fmt(hi, sign=True)}")
        if comparable < 0:
            verdict = "partly" if verdict == "holds" else verdict
        elif comparable == 0:
            verdict = _cap(verdict)
    else:
        text += "; the k-means half (IoU against k-means) is not measured"
        verdict = _cap(verdict)
    return Finding(text, verdict, "; ".join(ns), "95 % paired bootstrap over frames: " + "; ".join(cis))


def _kmeans_speed(f: _Figs) -> Finding:
    inv, km = f.v("02", "ms_per_frame_invariant"), f.v("02", "ms_per_frame_kmeans")
    ratio = km / inv if inv > 0 else float("inf")
    verdict = "holds" if ratio >= MUCH_FASTER else ("partly" if ratio > 1 else "does not hold")
    return Finding(f"{fmt(inv)} ms per 240×320 frame for the invariant detector vs {fmt(km)} ms for k-means "
                   f"(ratio {fmt(ratio)})", verdict, "one frame, median of repeated runs",
                   "timing medians (no interval)")


def _table1(f: _Figs) -> Finding:
    rows = int(f.v("02", "table1_rows_invariant_below_color"))
    if f.has("02", "table1_held_out_rows"):
        n = int(f.v("02", "table1_held_out_rows"))
    else:
        m = re.search(r"of (\d+)", f.note("02", "table1_rows_invariant_below_color"))
        n = int(m.group(1)) if m else rows
    if n == 0:
        return Finding("no held-out Table 1 row in this run", "not run", "0 rows")
    inv, col = f.v("02", "sad_invariant_mean"), f.v("02", "sad_color_mean")
    p = binomial_test(rows, n)
    th = thesis.NUMBERS
    text = (f"invariant closer to k-means in {rows} of {n} held-out rows (thesis: 9 of 9); mean SAD "
            f"{fmt(inv)} vs {fmt(col)} px (thesis: {fmt(th['table1_sad_invariant_mean'].value)} vs "
            f"{fmt(th['table1_sad_color_mean'].value)})")
    if p >= ALPHA:
        verdict = "not distinguishable"
    elif rows * 2 > n:
        verdict = "holds" if rows == n else "partly"
    else:
        verdict = "does not hold"
    return Finding(text, verdict, f"{n} rows", f"sign test p = {fmt(p)}")


# ----------------------------------------------------------------------------- colour models (01)


def _interval3(f: _Figs, nb: str, key: str) -> tuple[float, float, float]:
    return f.v(nb, key), f.v(nb, key + "_lo95"), f.v(nb, key + "_hi95")


def _and_noise(f: _Figs) -> Finding:
    n = int(f.v("01", "and_scenes"))
    sides, parts, cis = [], [], []
    for band, label in (("l2", "L2"), ("log_chroma", "log-chroma")):
        d, lo, hi = _interval3(f, "01", f"and_iou_gain_vs_{band}")
        sides.append(_side(lo, hi))
        parts.append(f"{label} alone {fmt(f.v('01', f'and_iou_{band}'))}")
        cis.append(f"AND minus {label} {fmt(d, sign=True)} ({fmt(lo, sign=True)} to {fmt(hi, sign=True)})")
    text = f"IoU with the true path before the blob step: AND {fmt(f.v('01', 'and_iou_and'))}, " + ", ".join(parts)
    if f.has("01", "false_path_share_and", "path_recall_and"):
        text += (f"; the AND calls {fmt(f.v('01', 'false_path_share_and'))} of the non-path pixels path and "
                 f"keeps {fmt(f.v('01', 'path_recall_and'))} of the path")
    return Finding(text, _combine(sides), f"{n} synthetic scenes", "95 % paired bootstrap over scenes: " + "; ".join(cis))


def _photo_contrast(f: _Figs, model: str) -> str:
    if f.has("01", f"shadow_contrast_{model}", "shadow_contrast_grayscale"):
        return (f"; on the masked photos {fmt(f.v('01', f'shadow_contrast_{model}'))} vs "
                f"{fmt(f.v('01', 'shadow_contrast_grayscale'))}")
    return ""


def _l2_shadow(f: _Figs) -> Finding:
    key = "synth_shadow_contrast_l2_minus_grayscale"
    d, lo, hi = _interval3(f, "01", key)
    n = int(f.v("01", "synth_shadow_scenes"))
    side = -_side(lo, hi)  # less shadow is ahead
    verdict = _combine([side])
    photos = _photo_contrast(f, "l2")
    if verdict == "holds" and photos and f.v("01", "shadow_contrast_l2") >= f.v("01", "shadow_contrast_grayscale"):
        verdict = "partly"  # the photos disagree
    return Finding(f"shadow contrast of L2 minus grayscale {fmt(d, sign=True)} pooled sd on rendered scenes{photos}",
                   verdict, f"{n} synthetic scenes", "95 % paired bootstrap over scenes: " + _ci(lo, hi))


def _theta(f: _Figs) -> Finding:
    at, cal = f.v("01", "shadow_contrast_log_chroma"), f.v("01", "shadow_contrast_log_chroma_calibrated")
    ratio = at / cal if cal else float("inf")
    n = int(f.v("01", "shadow_photos")) if f.has("01", "shadow_photos") else None
    within = int(f.v("01", "theta_photos_within_tolerance")) if f.has("01", "theta_photos_within_tolerance") else None
    theta = f.v("01", "theta_deg") if f.has("01", "theta_deg") else thesis.value("theta_deg")
    parts = [f"shadow contrast at {fmt(theta, sig=4)}° {fmt(at)} vs {fmt(cal)} at the angle calibrated on each photo "
             f"(ratio {fmt(ratio)})"]
    for key, what in (("theta_shadow_median_deg", "from shadow edges"), ("theta_entropy_median_deg", "by entropy")):
        if f.has("01", key):
            parts.append(f"angle {what} {fmt(f.v('01', key))}°")
    if n is None or within is None:
        return Finding("; ".join(parts), "not run", "",
                       "needs the per-photo count (figure theta_photos_within_tolerance)")
    if n < 3:
        verdict = "not distinguishable"
    else:
        verdict = "holds" if within == n else ("does not hold" if within == 0 else "partly")
    return Finding("; ".join(parts) + f"; within {fmt(THETA_TOLERANCE)} times on {within} of {n} photos",
                   verdict, f"{n} masked photos", "count of photos (too few below three to decide)")


def _shadow(f: _Figs) -> Finding:
    key = "synth_shadow_contrast_log_chroma_minus_grayscale"
    d, lo, hi = _interval3(f, "01", key)
    n = int(f.v("01", "synth_shadow_scenes"))
    lc, _lc_lo, lc_hi = _interval3(f, "01", "synth_shadow_contrast_log_chroma")
    side = -_side(lo, hi)
    text = (f"shadow contrast on rendered scenes: log-chroma {fmt(lc)} pooled sd, {fmt(d, sign=True)} against "
            f"grayscale{_photo_contrast(f, 'log_chroma')}")
    cis = [f"log-chroma minus grayscale {fmt(lo, sign=True)} to {fmt(hi, sign=True)}",
           f"log-chroma up to {fmt(lc_hi)}"]
    verdict = _combine([side])
    if verdict == "holds" and lc_hi >= NEARLY_INVISIBLE_SD:
        verdict = "partly"  # less shadow than grayscale, but not nearly invisible
    if f.has("01", "synth_surface_contrast_log_chroma", "synth_surface_contrast_log_chroma_lo95"):
        s, s_lo = f.v("01", "synth_surface_contrast_log_chroma"), f.v("01", "synth_surface_contrast_log_chroma_lo95")
        text += f"; path against its surround {fmt(s)} pooled sd in log-chroma"
        cis.append(f"surface contrast from {fmt(s_lo)}")
        if s_lo < PRESERVED_SD:
            verdict = _cap(verdict)
    else:
        text += "; colour differences preserved: not measured"
        verdict = _cap(verdict)
    return Finding(text, verdict, f"{n} synthetic scenes", "95 % bootstrap over scenes: " + "; ".join(cis))


# ----------------------------------------------------------------------------- features (03)


def _prefixes(f: _Figs, nb: str, pattern: str) -> list[str]:
    return sorted({m.group(1) for k in f.keys(nb) if (m := re.fullmatch(pattern, k))})


def _precision_side(f: _Figs, prefix: str) -> tuple[int, str, int]:
    """+1 when log-chroma's match precision is above grayscale's (Wilson intervals apart)."""
    cg, ng = int(f.v("03", f"{prefix}_correct_gray")), int(f.v("03", f"{prefix}_matches_gray"))
    ci_, ni = int(f.v("03", f"{prefix}_correct_invariant")), int(f.v("03", f"{prefix}_matches_invariant"))
    if not ng or not ni:
        return 0, f"{prefix}: no matches in one image", ng + ni
    pg, pi = cg / ng, ci_ / ni
    side = 0
    if proportions_differ(ci_, ni, cg, ng):
        side = 1 if pi > pg else -1
    (glo, ghi), (ilo, ihi) = wilson_interval(cg, ng), wilson_interval(ci_, ni)
    return side, (f"{prefix} precision log-chroma {fmt(pi)} ({fmt(ilo)}-{fmt(ihi)}, {ni} matches) vs grayscale "
                  f"{fmt(pg)} ({fmt(glo)}-{fmt(ghi)}, {ng} matches)"), ng + ni


def _table2(f: _Figs) -> Finding:
    prefixes = _prefixes(f, "03", r"(\w+)_invariant_meets_gray")
    if not prefixes:
        raise _Missing("03", "<source>_invariant_meets_gray")
    sides, parts, ns, cis = [], [], [], []
    worse_precision = False
    for p in prefixes:
        share = f.v("03", f"{p}_invariant_meets_gray")
        kn = _of(f.note("03", f"{p}_invariant_meets_gray"))
        if kn is None:
            raise _Missing("03", f"{p}_invariant_meets_gray (its note must say 'k of n')")
        k, n = kn
        lo, hi = clopper_pearson_interval(k, n)
        sides.append(1 if lo >= MANY_SHARE else (-1 if hi < MANY_SHARE else 0))
        parts.append(f"{p}: meets or exceeds grayscale in {k} of {n} pairs ({fmt(share)})")
        ns.append(f"{p} {n} pairs")
        cis.append(f"{p} {fmt(lo)}-{fmt(hi)}")
        if f.has("03", f"{p}_correct_gray", f"{p}_matches_gray", f"{p}_correct_invariant", f"{p}_matches_invariant"):
            ps, txt, _ = _precision_side(f, p)
            parts.append(txt)
            worse_precision |= ps < 0
    verdict = _combine(sides)
    if worse_precision:
        verdict = _cap(verdict)
    return Finding("; ".join(parts) + f" (thesis: 4 of 7)", verdict, "; ".join(ns),
                   "95 % Clopper-Pearson interval of the share: " + "; ".join(cis)
                   + "; precision by 95 % Wilson intervals")


def _keypoints(f: _Figs) -> Finding:
    sides, parts, ns = [], [], []
    for src in _prefixes(f, "03", r"(fig9_\w+?)_shadow_edge_fraction_gray"):
        g, lc = f"{src}_shadow_edge_fraction_gray", f"{src}_shadow_edge_fraction_log_chroma"
        if not f.has("03", lc):
            continue
        kg, kl = _of(f.note("03", g)), _of(f.note("03", lc))
        if kg is None or kl is None:
            raise _Missing("03", f"{g} (its note must say 'k of n')")
        side = 0
        if proportions_differ(kl[0], kl[1], kg[0], kg[1]):
            side = 1 if kl[0] / max(kl[1], 1) < kg[0] / max(kg[1], 1) else -1
        sides.append(side)
        name = src[len("fig9_"):]
        parts.append(f"{name}: {fmt(f.v('03', lc))} (log-chroma) vs {fmt(f.v('03', g))} (grayscale)")
        ns.append(f"{name} {kl[1]} + {kg[1]} corners")
    if not sides:
        raise _Missing("03", "fig9_<source>_shadow_edge_fraction_*")
    return Finding("share of corners on shadow edges, " + "; ".join(parts), _combine(sides), "; ".join(ns),
                   "95 % Wilson intervals of the two shares apart or not")


def _wrong_matches(f: _Figs) -> Finding:
    prefixes = [p for p in _prefixes(f, "03", r"(\w+)_correct_gray")
                if f.has("03", f"{p}_matches_gray", f"{p}_correct_invariant", f"{p}_matches_invariant")]
    if not prefixes:
        raise _Missing("03", "<source>_correct_gray / _invariant")
    sides, parts, ns = [], [], []
    for p in prefixes:
        side, txt, n = _precision_side(f, p)
        sides.append(side)
        parts.append(txt)
        ns.append(f"{p} {n} matches")
    return Finding("; ".join(parts), _combine(sides), "; ".join(ns), "95 % Wilson intervals of the precisions")


def _window(f: _Figs) -> Finding:
    win, full = f.v("03", "ms_match_window"), f.v("03", "ms_match_full_frame")
    ratio = full / win if win > 0 else float("inf")
    verdict = "holds" if ratio >= 1.5 else ("partly" if ratio > 1 else "does not hold")
    return Finding(f"matching in the expected-location window {fmt(win)} ms vs the whole frame {fmt(full)} ms "
                   f"(ratio {fmt(ratio)})", verdict, "median of repeated runs", "timing medians (no interval)")


# ----------------------------------------------------------------------------- odometry and maps (04, 05)


def _paired_drives(f: _Figs, nb: str, key: str, label: str, better_low: bool = True) -> Finding:
    """A paired difference over drives: ``key`` with ``_lo95`` / ``_hi95`` and ``<key>_drives``."""
    d, lo, hi = f.v(nb, key + "_m"), f.v(nb, key + "_lo95_m"), f.v(nb, key + "_hi95_m")
    n = int(f.v(nb, key + "_drives"))
    side = -_side(lo, hi) if better_low else _side(lo, hi)
    return Finding(f"{label}: {fmt(d, sign=True)} m", _combine([side]), f"{n} drives",
                   "95 % paired interval over drives: " + _ci(lo, hi))


def _sift_mask(f: _Figs) -> Finding:
    return _paired_drives(f, "05", "ate_sift_mask_minus_full", "ATE of SIFT inside the path mask minus SIFT on the "
                          "full frame")


def _localisation(f: _Figs) -> Finding:
    for nb in ("05", "04"):
        if f.has(nb, "ate_sift_invariant_m", "ate_sift_gray_m"):
            inv, gray = f.v(nb, "ate_sift_invariant_m"), f.v(nb, "ate_sift_gray_m")
            text = f"ATE of SIFT inside the path mask, log-chroma {fmt(inv)} m vs grayscale {fmt(gray)} m"
            key = "ate_sift_invariant_minus_gray"
            if f.has(nb, key + "_lo95_m", key + "_hi95_m", key + "_drives"):
                lo, hi, n = f.v(nb, key + "_lo95_m"), f.v(nb, key + "_hi95_m"), int(f.v(nb, key + "_drives"))
                verdict = _combine([-_side(lo, hi)])
                if (verdict == "holds" and f.has(nb, "drift_sift_invariant_pct", "drift_sift_gray_pct")
                        and f.v(nb, "drift_sift_invariant_pct") > f.v(nb, "drift_sift_gray_pct")):
                    verdict = "partly"  # lower ATE but more end-point drift
                return Finding(text, verdict, f"{n} drives", "95 % paired interval over drives: " + _ci(lo, hi))
            return Finding(text + "; one drive, no interval", "not distinguishable", "1 drive",
                           f"none (figures {key}_lo95_m / _hi95_m / _drives absent)")
    raise _Missing("05", "ate_sift_invariant_m")


def _view_maps(f: _Figs) -> Finding:
    if f.has("04", "map_iou_invariant"):
        iou, who = f.v("04", "map_iou_invariant"), "the thesis's invariant detector"
    else:
        iou, who = f.v("04", "map_iou_best"), "the recommended detector best (no view map from the thesis's detector)"
    verdict = "holds" if iou >= MAP_IOU_GOOD else ("does not hold" if iou < MAP_IOU_POOR else "partly")
    if "best" in who:
        verdict = _cap(verdict)
    text = f"view map from {who} against the true map: IoU {fmt(iou)}"
    if f.has("04", "map_iou_true_poses"):
        text += f" ({fmt(f.v('04', 'map_iou_true_poses'))} with the true poses)"
    return Finding(text, verdict, "1 drive", f"threshold {fmt(MAP_IOU_GOOD)} (no interval over drives)")


# ----------------------------------------------------------------------------- particle filter (06)


def _filter(f: _Figs) -> Finding:
    sides, parts, ns, cis = [], [], [], []
    for m in _prefixes(f, "06", r"vo_(\w+?)_vo_pose_gain_m"):
        k = f"vo_{m}_vo"
        g, h = f.v("06", f"{k}_pose_gain_m"), f.v("06", f"{k}_pose_gain_ci95_m")
        enough = not f.has("06", "vo_n_seeds") or f.v("06", "vo_n_seeds") >= 2
        sides.append(_side(g - h, g + h) if enough else 0)
        parts.append(f"{m} {fmt(f.v('06', f'{k}_pose_rmse_filter_m'))} vs {fmt(f.v('06', f'{k}_pose_rmse_odometry_m'))} m")
        cis.append(f"{m} {fmt(g - h, sign=True)} to {fmt(g + h, sign=True)}")
    if parts:
        n = int(f.v("06", "vo_n_seeds")) if f.has("06", "vo_n_seeds") else None
        ns.append(f"{n if n is not None else '?'} seeds per visual-odometry method")
    if f.has("06", "keypoints_vo_pose_gain_m", "keypoints_vo_pose_gain_ci95_m"):
        g, h = f.v("06", "keypoints_vo_pose_gain_m"), f.v("06", "keypoints_vo_pose_gain_ci95_m")
        n_kp = int(f.v("06", "keypoints_n_seeds")) if f.has("06", "keypoints_n_seeds") else 0
        sides.append(_side(g - h, g + h) if n_kp >= 2 else 0)  # one drive: no interval
        parts.append(f"tracked keypoints, odometry as measured {fmt(f.v('06', 'keypoints_vo_pose_rmse_filter_m'))} vs "
                     f"{fmt(f.v('06', 'keypoints_vo_pose_rmse_odometry_m'))} m")
        cis.append(f"keypoints {fmt(g - h, sign=True)} to {fmt(g + h, sign=True)}")
        ns.append(f"{int(f.v('06', 'keypoints_n_seeds')) if f.has('06', 'keypoints_n_seeds') else '?'} rendered drives")
    if not sides:
        raise _Missing("06", "vo_<method>_vo_pose_gain_m")
    text = "pose RMSE, filter vs the visual odometry driving it: " + "; ".join(parts)
    if f.has("06", "pose_rmse_filter_m", "pose_rmse_odometry_m"):
        text += (f" (simulated odometry with multilateration on landmarks of known position, not counted: "
                 f"{fmt(f.v('06', 'pose_rmse_filter_m'))} vs {fmt(f.v('06', 'pose_rmse_odometry_m'))} m)")
    return Finding(text, _combine(sides), "; ".join(ns), "95 % paired t interval of the gain: " + "; ".join(cis))


def _pf_ekf(f: _Figs) -> Finding:
    d, lo, hi = f.v("06", "pf_minus_ekf_pose_rmse_m"), f.v("06", "pf_minus_ekf_pose_rmse_lo95_m"), \
        f.v("06", "pf_minus_ekf_pose_rmse_hi95_m")
    n = int(f.v("06", "pf_ekf_seeds"))
    return Finding(f"pose RMSE of the particle filter minus an EKF's {fmt(d, sign=True)} m", _combine([-_side(lo, hi)]),
                   f"{n} seeds", "95 % paired interval over seeds: " + _ci(lo, hi))


# ----------------------------------------------------------------------------- planning and maps (07)


def _or_obstacles(f: _Figs) -> Finding:
    p, m = f.v("07", "map_or_permanent_marked_share"), f.v("07", "map_or_moving_marked_share")
    ok = [p >= OR_PERMANENT, m <= OR_MOVING]
    verdict = "holds" if all(ok) else ("partly" if any(ok) else "does not hold")
    n = re.findall(r"(\d+) cells", f.note("07", "map_or_permanent_marked_share") + " "
                   + f.note("07", "map_or_moving_marked_share"))
    return Finding(f"OR map keeps {fmt(p)} of the permanent obstacle's cells marked and {fmt(m)} of the moving one's "
                   "(exact masks: a demonstration of the mapping, no detector)", verdict,
                   " and ".join(f"{c} cells" for c in n) or "one drive",
                   f"thresholds {fmt(OR_PERMANENT)} / {fmt(OR_MOVING)}; deterministic (no interval)")


def _density(f: _Figs) -> Finding:
    b = int(f.v("07", "fig20_density_only_reached"))
    c = int(f.v("07", "fig20_binary_only_reached"))
    n = int(f.v("07", "fig20_scenes"))
    p = mcnemar_exact(b, c)
    verdict = "not distinguishable" if p >= ALPHA else ("holds" if b > c else "does not hold")
    if verdict == "holds" and f.v("07", "fig20_density_on_path_fraction") < ON_PATH_SHARE:
        verdict = "partly"  # unblocked by leaving the detected path
    return Finding(f"goal reached on the density map only in {b} frames, on the binary mask only in {c}", verdict,
                   f"{n} frames", f"exact McNemar p = {fmt(p)}")


def _local_minima(f: _Figs) -> Finding:
    n = int(f.v("07", "field_runs"))
    sides, parts, cis = [], [], []
    for key, label in (("field_local_minimum_fraction", "goal tilt"),
                       ("field_linear_local_minimum_fraction", "linear tilt")):
        if not f.has("07", key):
            continue
        k = round(f.v("07", key) * n)
        lo, hi = clopper_pearson_interval(k, n)
        sides.append(1 if k > 0 else (-1 if hi < ALPHA else 0))
        parts.append(f"{label} stuck in {k} of {n} runs")
        cis.append(f"{label} {fmt(lo)}-{fmt(hi)}")
    if not sides:
        raise _Missing("07", "field_local_minimum_fraction")
    return Finding("potential field: " + "; ".join(parts), _combine(sides), f"{n} runs per tilt",
                   "95 % Clopper-Pearson interval: " + "; ".join(cis))


def _planning(f: _Figs) -> Finding:
    if not f.has("07", "truth_goal_plans"):
        if f.has("07", "fig20_reached_fraction"):
            return Finding(f"demonstration only: the goal is chosen reachable from the start, so reaching it "
                           f"({fmt(f.v('07', 'fig20_reached_fraction'))} of the plans) cannot fail", "not run",
                           "", "needs goals taken from the true path (figure truth_goal_plans)")
        raise _Missing("07", "truth_goal_plans")
    n, k = int(f.v("07", "truth_goal_plans")), int(f.v("07", "truth_goal_reached"))
    on = f.v("07", "truth_goal_on_true_path_fraction")
    lo, hi = clopper_pearson_interval(k, n)
    if hi < 0.5:
        verdict = "does not hold"
    elif lo >= 0.5:
        verdict = "holds" if on >= ON_PATH_SHARE else "partly"
    else:
        verdict = "not distinguishable"
    return Finding(f"plans on the detected mask reach a goal taken from the true path in {k} of {n} plans; "
                   f"{fmt(on)} of the planned cells lie on the true path", verdict, f"{n} plans",
                   f"95 % Clopper-Pearson interval of the share reached {fmt(lo)}-{fmt(hi)}")


# ----------------------------------------------------------------------------- real time (01) and closed loop (08)


def _real_time(f: _Figs) -> Finding:
    ms = f.v("01", "ms_per_frame_color_stage")
    budget = 1000.0 / thesis.value("frames_per_second")
    text = f"colour stage {fmt(ms)} ms per frame (thesis {fmt(thesis.value('color_stage_ms'))} ms)"
    if not f.has("01", "ms_per_navigation_step"):
        return Finding(text + "; the whole step (path detection, SIFT in the path, filter, planning) is not timed",
                       "not run", "", "needs figure ms_per_navigation_step")
    step = f.v("01", "ms_per_navigation_step")
    text += (f"; the whole step (colour stage, path detection, SIFT inside the path, particle filter update, "
             f"planning) {fmt(step)} ms ({fmt(1000 / step)} steps/s)")
    if ms > budget:
        verdict = "does not hold"
    else:
        verdict = "holds" if step <= 1000.0 / VIDEO_RATE_HZ else "partly"
    return Finding(text, verdict, "one 240×320 frame, median of repeated runs",
                   f"budgets {fmt(budget)} ms (colour stage) and {fmt(1000 / VIDEO_RATE_HZ)} ms (whole step); "
                   "timing medians, no interval")


def _navigation(f: _Figs) -> Finding:
    n = int(f.v("08", "n_worlds"))
    inv, col = f.v("08", "success_rate_invariant"), f.v("08", "success_rate_color")
    ki, kc = round(inv * n), round(col * n)
    text = f"success {ki}/{n} for the thesis detector vs {kc}/{n} for colour classification on the same worlds"
    if f.has("08", "discordant_invariant_only", "discordant_color_only"):
        b, c = int(f.v("08", "discordant_invariant_only")), int(f.v("08", "discordant_color_only"))
        if b - c != ki - kc or b + c > n:
            return Finding(text + f"; the discordant counts ({b}, {c}) do not fit the success counts", "not run",
                           f"{n} worlds", "inconsistent figures")
        p = mcnemar_exact(b, c)
        text += f"; only the invariant one succeeded in {b} worlds, only colour in {c}"
        if p >= ALPHA:
            verdict = "not distinguishable"
        elif b > c:
            verdict = "holds" if inv - col >= VAST_GAIN else "partly"
        else:
            verdict = "does not hold"
        return Finding(text, verdict, f"{n} worlds", f"exact McNemar p = {fmt(p)}")
    lo_i, hi_i = wilson_interval(ki, n)
    lo_c, hi_c = wilson_interval(kc, n)
    differ = proportions_differ(ki, n, kc, n)
    verdict = ("not distinguishable" if not differ else
               ("holds" if inv - col >= VAST_GAIN else "partly") if inv > col else "does not hold")
    return Finding(text + "; the paired test is not in the figures (discordant_invariant_only / _color_only)",
                   verdict, f"{n} worlds",
                   f"unpaired 95 % Wilson intervals {fmt(lo_i)}-{fmt(hi_i)} vs {fmt(lo_c)}-{fmt(hi_c)}")


def _sole_sensor(f: _Figs) -> Finding:
    n = int(f.v("08", "n_worlds"))
    k = round(f.v("08", "success_rate_invariant") * n)
    lo, hi = clopper_pearson_interval(k, n)
    text = f"the thesis detector with visual odometry reaches its goal in {k} of {n} worlds"
    if hi < 0.5:
        verdict = "does not hold"
    elif lo >= 0.5:
        verdict = "holds"
        if f.has("08", "distance_ratio_invariant") and f.v("08", "distance_ratio_invariant") > 1.5:
            verdict = "partly"  # reaches, but by long detours
    else:
        verdict = "not distinguishable"
    if f.has("08", "distance_ratio_invariant"):
        text += f", driving {fmt(f.v('08', 'distance_ratio_invariant'))} times the shortest distance"
    return Finding(text, verdict, f"{n} worlds", f"95 % Clopper-Pearson interval {fmt(lo)}-{fmt(hi)} against one half")


_TESTS: dict[str, Callable[[_Figs], Finding]] = {
    "invariance_improves_detection": _detection,
    "invariant_faster_than_kmeans": _kmeans_speed,
    "table1_pattern": _table1,
    "and_reduces_noise": _and_noise,
    "l2_removes_shadow": _l2_shadow,
    "theta_acceptable": _theta,
    "invariant_removes_shadow": _shadow,
    "table2_pattern": _table2,
    "fewer_shadow_keypoints": _keypoints,
    "grayscale_wrong_matches": _wrong_matches,
    "sift_in_path_localises": _sift_mask,
    "window_speeds_matching": _window,
    "localisation_improves": _localisation,
    "view_maps_from_invariance": _view_maps,
    "filter_beats_odometry": _filter,
    "pf_more_robust_than_ekf": _pf_ekf,
    "or_keeps_permanent_obstacles": _or_obstacles,
    "density_map_unblocks": _density,
    "field_local_minima": _local_minima,
    "planning_on_masks": _planning,
    "real_time": _real_time,
    "navigation_improves": _navigation,
    "vision_sole_sensor": _sole_sensor,
}

#: Each claim's rule, in words, as the index prints it.
RULES: dict[str, str] = {
    "invariance_improves_detection":
        "per held-out set, the 95 % paired bootstrap interval over frames of IoU(invariant) - IoU(colour): all sets "
        "above 0 holds, none above and some below does not hold, all containing 0 not distinguishable, a mix partly; "
        f"capped at partly unless IoU(invariant) - IoU(k-means) stays above -{NON_INFERIORITY_IOU} (comparable)",
    "invariant_faster_than_kmeans":
        f"k-means time / invariant time: at least {MUCH_FASTER} holds, above 1 partly, else does not hold",
    "table1_pattern":
        "exact sign test over held-out rows (invariant SAD below colour SAD): p >= 0.05 not distinguishable; "
        "significant with every row holds, with most rows partly, the other way does not hold",
    "and_reduces_noise":
        "95 % paired bootstrap over scenes of IoU(AND) - IoU(band alone), for each band: both above 0 holds, "
        "one partly, none and one below does not hold, both containing 0 not distinguishable",
    "l2_removes_shadow":
        "95 % paired bootstrap over rendered scenes of shadow contrast L2 - grayscale: below 0 holds (partly when "
        "the masked photos disagree), above 0 does not hold, else not distinguishable",
    "theta_acceptable":
        f"the shadow contrast at the fixed angle is at most {THETA_TOLERANCE} times the calibrated angle's on every "
        "masked photo: all holds, none does not hold, some partly; fewer than three photos not distinguishable",
    "invariant_removes_shadow":
        "95 % paired bootstrap over rendered scenes of shadow contrast log-chroma - grayscale below 0, the "
        f"log-chroma contrast's upper bound below {NEARLY_INVISIBLE_SD} pooled sd (nearly invisible) and the path "
        f"against its surround above {PRESERVED_SD} pooled sd (preserved): all holds; less shadow only partly; "
        "more shadow does not hold; interval containing 0 not distinguishable",
    "table2_pattern":
        f"per source, the 95 % Clopper-Pearson interval of the share of pairs where log-chroma meets or exceeds "
        f"grayscale's matches: above {MANY_SHARE} ahead, below behind; combined as for detection; capped at partly "
        "when log-chroma's match precision is below grayscale's (95 % Wilson intervals apart)",
    "fewer_shadow_keypoints":
        "per source, the share of corners on shadow edges, log-chroma vs grayscale, by 95 % Wilson intervals "
        "apart: all sources lower holds, a mix partly, none lower and some higher does not hold",
    "grayscale_wrong_matches":
        "per source, match precision of grayscale vs log-chroma, by 95 % Wilson intervals apart: grayscale lower "
        "everywhere holds, a mix partly, nowhere lower and somewhere higher does not hold",
    "sift_in_path_localises":
        "95 % paired interval over drives of ATE(SIFT in the path mask) - ATE(SIFT on the full frame): below 0 "
        "holds, above 0 does not hold, else not distinguishable",
    "window_speeds_matching":
        "full-frame matching time / windowed matching time: at least 1.5 holds, above 1 partly, else does not hold",
    "localisation_improves":
        "95 % paired interval over drives of ATE(log-chroma) - ATE(grayscale), SIFT inside the path mask (the "
        "thesis's method; block, phase and flow not counted): below 0 holds (partly when the end-point drift is "
        "larger), above 0 does not hold; one drive not distinguishable",
    "view_maps_from_invariance":
        f"IoU of the view map with the true map: at least {MAP_IOU_GOOD} holds, below {MAP_IOU_POOR} does not hold, "
        "between partly; capped at partly when the map is not from the thesis's detector",
    "filter_beats_odometry":
        "per visual-odometry input (the methods of 04/05 on the synthetic drive, and tracked keypoints with the "
        "odometry as measured), the 95 % paired t interval of odometry minus filter pose RMSE: combined as for "
        "detection; multilateration on known landmarks is shown, not counted",
    "pf_more_robust_than_ekf":
        "95 % paired interval over seeds of pose RMSE(particle filter) - RMSE(EKF): below 0 holds, above 0 does "
        "not hold, else not distinguishable",
    "or_keeps_permanent_obstacles":
        f"share of cells left marked in the OR map: permanent at least {OR_PERMANENT} and moving at most "
        f"{OR_MOVING} holds, one of the two partly, neither does not hold (exact masks, deterministic)",
    "density_map_unblocks":
        "exact McNemar test over frames of the goal reached on the density map vs on the binary mask: "
        "p >= 0.05 not distinguishable; density better holds (partly when its plans leave the detected path), "
        "binary better does not hold",
    "field_local_minima":
        "per tilt, potential-field runs stuck in a local minimum: any holds for that tilt, none with the 95 % "
        "Clopper-Pearson upper bound below 0.05 against, else undecided; combined as for detection",
    "planning_on_masks":
        "goals taken from the true path: the 95 % Clopper-Pearson interval of the share reached above one half "
        f"holds (partly when under {ON_PATH_SHARE} of the plan lies on the true path), below one half does not hold, "
        "else not distinguishable; a goal chosen reachable is a demonstration (not run)",
    "real_time":
        f"colour stage within 1/{thesis.value('frames_per_second')} s and the whole step within 1/{VIDEO_RATE_HZ:g} s "
        "holds; colour stage within but the step over partly; colour stage over does not hold",
    "navigation_improves":
        "exact McNemar test over the same worlds (invariant vs colour): p >= 0.05 not distinguishable; invariant "
        f"better by at least {VAST_GAIN} in success rate holds, by less partly; colour better does not hold",
    "vision_sole_sensor":
        "95 % Clopper-Pearson interval of the success rate with camera-only odometry: above one half holds "
        "(partly when the drives are over 1.5 times the shortest), below one half does not hold, else not "
        "distinguishable",
}


def assess(key: str, figures: Figures, fast: Iterable[str] = ()) -> Finding:
    """The finding for claim ``key`` from ``figures`` (notebook number -> key figures).

    ``fast`` names the notebooks whose figures come from the small setting: a finding
    that read any of them gets the verdict :data:`FAST`.
    """
    thesis.claim(key)  # raises KeyError for an unknown claim
    test = _TESTS.get(key)
    if test is None:
        return Finding("not measured by any notebook", "not run")
    f = _Figs(figures)
    try:
        found = test(f)
    except _Missing as miss:
        return Finding(f"notebook {miss.nb} did not run or does not write the figure {miss.key}", "not run")
    if found.verdict != "not run" and f.used & set(fast):
        found = replace(found, verdict=FAST)
    return found


def figures_by_notebook(runs: list[dict]) -> Figures:
    """Key figures of the reference runs that finished, keyed by notebook number ("01")."""
    out: Figures = {}
    for r in runs:
        if r.get("status") == "ok" and not r.get("overrides"):
            out[str(r["name"]).split("_", 1)[0]] = r.get("figures") or {}
    return out


def fast_notebooks(runs: list[dict]) -> set[str]:
    """Numbers of the reference runs that ran in their small setting (``fast=True``)."""
    return {str(r["name"]).split("_", 1)[0] for r in runs
            if r.get("status") == "ok" and not r.get("overrides") and (r.get("parameters") or {}).get("fast")}


def claim_table(figures: Figures, fast: Iterable[str] = ()) -> list[dict]:
    """One row per claim: ``key``, ``statement``, ``where``, ``quote``, ``notebook``,
    ``measured``, ``n``, ``interval``, ``rule`` and ``verdict``, in the order of
    :data:`visnav.thesis.CLAIMS`."""
    fast = set(fast)
    rows = []
    for c in thesis.CLAIMS:
        f = assess(c.key, figures, fast)
        rows.append(dict(key=c.key, statement=c.statement, where=c.where, quote=c.quote, notebook=c.notebook,
                         measured=f.measured, n=f.n, interval=f.interval, rule=RULES.get(c.key, ""),
                         verdict=f.verdict))
    return rows
