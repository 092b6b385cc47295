"""Every claim rule can reach each of its verdicts on plausible figures."""

from __future__ import annotations

import pytest

from visnav import thesis
from visnav.experiments import claims, figure


def _f(nb: str, **values) -> dict:
    return {nb: {k: figure(v) for k, v in values.items()}}


def _noted(nb: str, notes: dict, **values) -> dict:
    out = _f(nb, **values)
    for k, note in notes.items():
        out[nb][k]["note"] = note
    return out


def _det(lo_a, hi_a, lo_b, hi_b, km=None):
    figs = dict(iou_margin_invariant_minus_color_a=(lo_a + hi_a) / 2, frames_a=30,
                iou_margin_invariant_minus_color_lo95_a=lo_a, iou_margin_invariant_minus_color_hi95_a=hi_a,
                iou_margin_invariant_minus_color_b=(lo_b + hi_b) / 2, frames_b=24,
                iou_margin_invariant_minus_color_lo95_b=lo_b, iou_margin_invariant_minus_color_hi95_b=hi_b,
                iou_margin_invariant_minus_color_camvid_train=0.5)
    if km is not None:
        figs.update(iou_margin_invariant_minus_kmeans_table1=sum(km) / 2,
                    iou_margin_invariant_minus_kmeans_lo95_table1=km[0],
                    iou_margin_invariant_minus_kmeans_hi95_table1=km[1])
    return _f("02", **figs)


def _and(l2, lc):
    figs = dict(and_scenes=40, and_iou_and=0.7, and_iou_l2=0.6, and_iou_log_chroma=0.6)
    for band, (lo, hi) in (("l2", l2), ("log_chroma", lc)):
        figs.update({f"and_iou_gain_vs_{band}": (lo + hi) / 2, f"and_iou_gain_vs_{band}_lo95": lo,
                     f"and_iou_gain_vs_{band}_hi95": hi})
    return _f("01", **figs)


def _shadow(lo, hi, lc_hi, surface_lo=None, l2_photo=None):
    figs = dict(synth_shadow_scenes=40, synth_shadow_contrast_log_chroma_minus_grayscale=(lo + hi) / 2,
                synth_shadow_contrast_log_chroma_minus_grayscale_lo95=lo,
                synth_shadow_contrast_log_chroma_minus_grayscale_hi95=hi,
                synth_shadow_contrast_log_chroma=lc_hi / 2, synth_shadow_contrast_log_chroma_lo95=0.0,
                synth_shadow_contrast_log_chroma_hi95=lc_hi,
                synth_shadow_contrast_l2_minus_grayscale=(lo + hi) / 2,
                synth_shadow_contrast_l2_minus_grayscale_lo95=lo, synth_shadow_contrast_l2_minus_grayscale_hi95=hi)
    if surface_lo is not None:
        figs.update(synth_surface_contrast_log_chroma=surface_lo + 0.5,
                    synth_surface_contrast_log_chroma_lo95=surface_lo)
    if l2_photo is not None:
        figs.update(shadow_contrast_l2=l2_photo, shadow_contrast_grayscale=1.0)
    return _f("01", **figs)


def _t2(k, n, prec_inv=(90, 100), prec_gray=(90, 100)):
    return _noted("03", {"synth_invariant_meets_gray": f"pairs ... ({k} of {n}), path region; thesis: 4 of 7"},
                  synth_invariant_meets_gray=k / n, synth_correct_gray=prec_gray[0], synth_matches_gray=prec_gray[1],
                  synth_correct_invariant=prec_inv[0], synth_matches_invariant=prec_inv[1])


def _fig9(photo, synth):
    notes, vals = {}, {}
    for src, (g, lc) in (("photo", photo), ("synth", synth)):
        for space, (k, n) in (("gray", g), ("log_chroma", lc)):
            key = f"fig9_{src}_shadow_edge_fraction_{space}"
            vals[key] = k / n
            notes[key] = f"{k} of {n} Harris + Shi-Tomasi corners within the edge band, 5 frames"
    return _noted("03", notes, **vals)


def _prec(a, b):
    (ga, na), (gb, nb) = a, b  # source a: (correct gray, correct invariant) of 200 each; b likewise
    return _f("03", a_correct_gray=ga, a_matches_gray=200, a_correct_invariant=na, a_matches_invariant=200,
              b_correct_gray=gb, b_matches_gray=200, b_correct_invariant=nb, b_matches_invariant=200)


def _drives(key, lo, hi, nb="05"):
    return _f(nb, **{f"{key}_m": (lo + hi) / 2, f"{key}_lo95_m": lo, f"{key}_hi95_m": hi, f"{key}_drives": 6})


def _loc(lo, hi, drift=(1.0, 2.0)):
    figs = dict(ate_sift_invariant_m=0.1, ate_sift_gray_m=0.2, ate_sift_invariant_minus_gray_lo95_m=lo,
                ate_sift_invariant_minus_gray_hi95_m=hi, ate_sift_invariant_minus_gray_drives=5,
                drift_sift_invariant_pct=drift[0], drift_sift_gray_pct=drift[1])
    return _f("05", **figs)


def _vo(*gains):
    figs = {"vo_n_seeds": 10}
    for i, (g, h) in enumerate(gains):
        figs.update({f"vo_m{i}_vo_pose_gain_m": g, f"vo_m{i}_vo_pose_gain_ci95_m": h,
                     f"vo_m{i}_vo_pose_rmse_filter_m": 0.2, f"vo_m{i}_vo_pose_rmse_odometry_m": 0.2 + g})
    return _f("06", **figs)


def _or(p, m):
    return _noted("07", {"map_or_permanent_marked_share": "binary OR map, permanent obstacle, 120 cells",
                         "map_or_moving_marked_share": "binary OR map, moving obstacle, 300 cells"},
                  map_or_permanent_marked_share=p, map_or_moving_marked_share=m)


def _minima(goal, linear, n=20):
    return _f("07", field_runs=n, field_local_minimum_fraction=goal / n, field_linear_local_minimum_fraction=linear / n)


def _goals(k, n, on=0.95):
    return _f("07", truth_goal_plans=n, truth_goal_reached=k, truth_goal_on_true_path_fraction=on)


def _rt(colour, step):
    return _f("01", ms_per_frame_color_stage=colour, ms_per_navigation_step=step)


def _nav(inv, col, b, c, n=100):
    return _f("08", n_worlds=n, success_rate_invariant=inv, success_rate_color=col,
              discordant_invariant_only=b, discordant_color_only=c)


def _sole(k, n=100, ratio=1.1):
    return _f("08", n_worlds=n, success_rate_invariant=k / n, distance_ratio_invariant=ratio)


def _theta(within, n=4):
    return _f("01", shadow_contrast_log_chroma=0.5, shadow_contrast_log_chroma_calibrated=0.45, shadow_photos=n,
              theta_photos_within_tolerance=within)


def _t1(rows, n):
    return _noted("02", {"table1_rows_invariant_below_color": f"held-out Table 1 rows (of {n}) where ..."},
                  table1_rows_invariant_below_color=rows, sad_invariant_mean=3000.0, sad_color_mean=9000.0)


#: claim -> {verdict: figures}; each claim must reach holds, partly and does not hold.
CASES = {
    "invariance_improves_detection": {
        "holds": _det(0.02, 0.1, 0.01, 0.2, km=(-0.03, 0.04)),
        "partly": _det(0.02, 0.1, 0.01, 0.2),  # the k-means half not measured
        "does not hold": _det(-0.1, -0.02, -0.05, 0.03),
        "not distinguishable": _det(-0.01, 0.02, -0.05, 0.03, km=(-0.03, 0.04)),
    },
    "invariant_faster_than_kmeans": {
        "holds": _f("02", ms_per_frame_invariant=1.0, ms_per_frame_kmeans=40.0),
        "partly": _f("02", ms_per_frame_invariant=1.0, ms_per_frame_kmeans=1.5),
        "does not hold": _f("02", ms_per_frame_invariant=3.0, ms_per_frame_kmeans=2.0),
    },
    "table1_pattern": {
        "holds": _t1(9, 9), "partly": _t1(12, 14), "does not hold": _t1(1, 12), "not distinguishable": _t1(3, 4),
    },
    "and_reduces_noise": {
        "holds": _and((0.01, 0.05), (0.02, 0.06)),
        "partly": _and((0.01, 0.05), (-0.02, 0.03)),
        "does not hold": _and((-0.05, -0.01), (-0.02, 0.03)),
        "not distinguishable": _and((-0.01, 0.05), (-0.02, 0.03)),
    },
    "l2_removes_shadow": {
        "holds": _shadow(-1.0, -0.2, 0.3, l2_photo=0.5),
        "partly": _shadow(-1.0, -0.2, 0.3, l2_photo=1.5),  # the photos disagree
        "does not hold": _shadow(0.1, 0.5, 0.3),
        "not distinguishable": _shadow(-0.2, 0.3, 0.3),
    },
    "theta_acceptable": {
        "holds": _theta(4), "partly": _theta(2), "does not hold": _theta(0), "not distinguishable": _theta(2, n=2),
    },
    "invariant_removes_shadow": {
        "holds": _shadow(-2.0, -1.0, 0.3, surface_lo=1.5),
        "partly": _shadow(-2.0, -1.0, 0.9, surface_lo=1.5),  # less shadow, but not nearly invisible
        "does not hold": _shadow(0.2, 0.8, 1.5, surface_lo=1.5),
        "not distinguishable": _shadow(-0.3, 0.2, 0.3, surface_lo=1.5),
    },
    "table2_pattern": {
        "holds": _t2(40, 50),
        "partly": _t2(40, 50, prec_inv=(40, 100), prec_gray=(98, 100)),  # matches, but lower precision
        "does not hold": _t2(5, 50),
        "not distinguishable": _t2(4, 7),
    },
    "fewer_shadow_keypoints": {
        "holds": _fig9(((80, 400), (20, 400)), ((70, 500), (30, 500))),
        "partly": _fig9(((80, 400), (20, 400)), ((21, 500), (35, 500))),  # synth: not apart
        "does not hold": _fig9(((20, 400), (80, 400)), ((30, 500), (33, 500))),
        "not distinguishable": _fig9(((30, 400), (28, 400)), ((30, 500), (33, 500))),
    },
    "grayscale_wrong_matches": {
        "holds": _prec((120, 190), (100, 180)),
        "partly": _prec((120, 190), (150, 152)),
        "does not hold": _prec((190, 120), (150, 152)),
    },
    "sift_in_path_localises": {
        "holds": _drives("ate_sift_mask_minus_full", -0.3, -0.1),
        "does not hold": _drives("ate_sift_mask_minus_full", 0.1, 0.3),
        "not distinguishable": _drives("ate_sift_mask_minus_full", -0.1, 0.3),
    },
    "window_speeds_matching": {
        "holds": _f("03", ms_match_window=1.0, ms_match_full_frame=4.0),
        "partly": _f("03", ms_match_window=1.0, ms_match_full_frame=1.2),
        "does not hold": _f("03", ms_match_window=1.0, ms_match_full_frame=0.9),
    },
    "localisation_improves": {
        "holds": _loc(-0.2, -0.05),
        "partly": _loc(-0.2, -0.05, drift=(3.0, 2.0)),  # lower ATE, more end-point drift
        "does not hold": _loc(0.05, 0.2),
        "not distinguishable": _f("05", ate_sift_invariant_m=0.1, ate_sift_gray_m=0.2),  # one drive
    },
    "view_maps_from_invariance": {
        "holds": _f("04", map_iou_invariant=0.7, map_iou_true_poses=0.8),
        "partly": _f("04", map_iou_best=0.7),  # not the thesis's detector
        "does not hold": _f("04", map_iou_invariant=0.1),
    },
    "filter_beats_odometry": {
        "holds": _vo((0.1, 0.03), (0.05, 0.01)),
        "partly": _vo((0.1, 0.03), (-0.05, 0.01)),
        "does not hold": _vo((-0.1, 0.03), (0.0, 0.01)),
        "not distinguishable": _vo((0.01, 0.03), (0.0, 0.01)),
    },
    "pf_more_robust_than_ekf": {
        "holds": _f("06", pf_minus_ekf_pose_rmse_m=-0.2, pf_minus_ekf_pose_rmse_lo95_m=-0.3,
                    pf_minus_ekf_pose_rmse_hi95_m=-0.1, pf_ekf_seeds=20),
        "does not hold": _f("06", pf_minus_ekf_pose_rmse_m=0.2, pf_minus_ekf_pose_rmse_lo95_m=0.1,
                            pf_minus_ekf_pose_rmse_hi95_m=0.3, pf_ekf_seeds=20),
        "not distinguishable": _f("06", pf_minus_ekf_pose_rmse_m=0.0, pf_minus_ekf_pose_rmse_lo95_m=-0.1,
                                  pf_minus_ekf_pose_rmse_hi95_m=0.1, pf_ekf_seeds=20),
    },
    "or_keeps_permanent_obstacles": {
        "holds": _or(0.97, 0.02), "partly": _or(0.97, 0.5), "does not hold": _or(0.3, 0.5),
    },
    "density_map_unblocks": {
        "holds": _f("07", fig20_density_only_reached=12, fig20_binary_only_reached=0, fig20_scenes=30,
                    fig20_density_on_path_fraction=0.97),
        "partly": _f("07", fig20_density_only_reached=12, fig20_binary_only_reached=0, fig20_scenes=30,
                     fig20_density_on_path_fraction=0.6),
        "does not hold": _f("07", fig20_density_only_reached=0, fig20_binary_only_reached=12, fig20_scenes=30,
                            fig20_density_on_path_fraction=0.97),
        "not distinguishable": _f("07", fig20_density_only_reached=2, fig20_binary_only_reached=1, fig20_scenes=8,
                                  fig20_density_on_path_fraction=0.97),
    },
    "field_local_minima": {
        "holds": _minima(3, 5), "partly": _minima(0, 5, n=80), "does not hold": _minima(0, 0, n=80),
        "not distinguishable": _minima(0, 0, n=10),
    },
    "planning_on_masks": {
        "holds": _goals(45, 50), "partly": _goals(45, 50, on=0.6), "does not hold": _goals(5, 50),
        "not distinguishable": _goals(5, 8),
    },
    "real_time": {
        "holds": _rt(2.0, 20.0), "partly": _rt(2.0, 80.0), "does not hold": _rt(20.0, 80.0),
    },
    "navigation_improves": {
        "holds": _nav(0.71, 0.55, 20, 4), "partly": _nav(0.63, 0.55, 8, 0), "does not hold": _nav(0.5, 0.7, 3, 23),
        "not distinguishable": _nav(0.55, 0.5, 3, 2, n=20),
    },
    "vision_sole_sensor": {
        "holds": _sole(80), "partly": _sole(80, ratio=2.0), "does not hold": _sole(20), "not distinguishable": _sole(5, n=9),
    },
}

#: Claims whose rule compares a ratio or a threshold, or tests an interval alone: "partly" is not
#: a verdict their comparison can give.
NO_PARTLY = {"sift_in_path_localises", "pf_more_robust_than_ekf"}


def test_every_claim_has_cases_and_a_rule():
    assert set(CASES) == {c.key for c in thesis.CLAIMS} == set(claims.RULES)


@pytest.mark.parametrize("key", sorted(CASES))
def test_each_verdict_is_reachable(key):
    wanted = {"holds", "does not hold"} | (set() if key in NO_PARTLY else {"partly"})
    assert wanted <= set(CASES[key]), f"{key}: missing cases {wanted - set(CASES[key])}"
    for verdict, figs in CASES[key].items():
        f = claims.assess(key, figs)
        assert f.verdict == verdict, f"{key}: expected {verdict!r}, got {f.verdict!r} ({f.measured}; {f.interval})"
        assert f.n, f"{key}: no sample size for {verdict!r}"
        assert not any(w in f.measured for w in ("nan", "None")), f.measured


@pytest.mark.parametrize("key", sorted(CASES))
def test_fast_runs_and_missing_figures_give_no_verdict(key):
    figs = CASES[key]["holds"]
    nb = next(iter(figs))
    assert claims.assess(key, figs, fast={nb}).verdict == claims.FAST
    assert claims.assess(key, figs, fast={"99"}).verdict == "holds"  # another notebook's setting does not matter
    assert claims.assess(key, {}).verdict == "not run"


def test_the_planning_demonstration_is_not_a_verdict():
    f = claims.assess("planning_on_masks", _f("07", fig20_reached_fraction=1.0))
    assert f.verdict == "not run" and "demonstration" in f.measured


def test_real_time_needs_the_whole_step():
    f = claims.assess("real_time", _f("01", ms_per_frame_color_stage=0.3))
    assert f.verdict == "not run" and "not timed" in f.measured


def test_navigation_without_the_paired_test_says_so():
    f = claims.assess("navigation_improves", _f("08", n_worlds=20, success_rate_invariant=0.55,
                                                  success_rate_color=0.55))
    assert f.verdict == "not distinguishable" and "paired test is not in the figures" in f.measured


def test_detection_without_intervals_is_not_distinguishable():
    figs = _f("02", iou_margin_invariant_minus_color_a=0.2, frames_a=30)
    f = claims.assess("invariance_improves_detection", figs)
    assert f.verdict == "not distinguishable" and "no interval" in f.interval


def test_claim_table_rows_carry_every_column():
    runs = [{"name": "01_color_invariance", "status": "ok", "overrides": {}, "parameters": {"fast": True},
             "figures": CASES["and_reduces_noise"]["holds"]["01"]},
            {"name": "07_path_planning", "status": "ok", "overrides": {}, "parameters": {"fast": False},
             "figures": CASES["or_keeps_permanent_obstacles"]["holds"]["07"]}]
    fast = claims.fast_notebooks(runs)
    assert fast == {"01"}
    rows = {r["key"]: r for r in claims.claim_table(claims.figures_by_notebook(runs), fast)}
    assert rows["and_reduces_noise"]["verdict"] == claims.FAST
    assert rows["or_keeps_permanent_obstacles"]["verdict"] == "holds"
    for r in rows.values():
        assert set(r) >= {"key", "statement", "where", "quote", "notebook", "measured", "n", "interval", "rule",
                          "verdict"}
        assert r["verdict"] in claims.VERDICTS and r["rule"]
