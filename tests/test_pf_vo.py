"""The particle filter driven by visual odometry (thesis 5.4), on hand-made drives."""

import numpy as np
import pytest

from visnav import se2
from visnav.experiments import particle_filter as pf
from visnav.experiments import simulation
from visnav.experiments._report import figure


def _drive(scale: float = 1.0, n: int = 60) -> pf.VODrive:
    truth = simulation.make_path("curved", n, 0.1)
    inc = se2.relative(truth[:-1], truth[1:])
    biased = inc.copy()
    biased[:, :2] *= scale
    return pf.VODrive(truth, {"exact": inc, "biased": biased},
                      {"exact": np.array([0.002, 0.002, 0.002]), "biased": pf.vo_error_std(biased, truth)},
                      0.1, 100)


def test_error_std_of_white_noise_is_its_std_and_a_bias_counts_more():
    truth = simulation.make_path("straight", 2001, 0.1)
    inc = se2.relative(truth[:-1], truth[1:])
    rng = np.random.default_rng(0)
    noisy = inc + rng.standard_normal(inc.shape) * [0.01, 0.0, 0.0]
    est = pf.vo_error_std(noisy, truth)
    assert est[0] == pytest.approx(0.01, rel=0.1)
    assert est[1] == pytest.approx(pf.VO_MIN_STD[1])  # floored
    biased = inc * [1.02, 1.0, 1.0]  # 2 mm too long every step: no per-step scatter
    b = pf.vo_error_std(biased, truth)
    assert b[0] == pytest.approx(0.002 * np.sqrt(pf.VO_NOISE_WINDOW), rel=1e-6)
    assert pf.vo_error_std(biased, truth, window=1)[0] == pytest.approx(0.002, rel=1e-6)
    with pytest.raises(ValueError, match=r"increments must be \(2000, 3\) for 2001 poses, got \(5, 3\)"):
        pf.vo_error_std(inc[:5], truth)


def test_vo_table_pairs_the_inputs_and_scores_the_odometry_it_was_given():
    drive = _drive(scale=1.05)
    table = pf.vo_table(drive, range(2), pf.Setting(n_particles=30))
    assert len(table) == 2 * 2 * 2
    assert set(table["odometry_input"]) == set(pf.VO_INPUTS)
    exact = table[(table.method == "exact") & (table.odometry_input == pf.VO_INPUTS[0])]
    assert np.all(exact["pose_rmse_odometry_m"] < 1e-9)  # the exact increments integrate to the truth
    biased = table[(table.method == "biased") & (table.odometry_input == pf.VO_INPUTS[0])]
    assert np.all(biased["pose_rmse_odometry_m"] > 0.05)  # 5 % long over about 6 m
    assert table.groupby("seed")["landmarks"].nunique().eq(1).all()
    s = pf.vo_summary(table)
    assert list(s["method"]) == ["exact", "exact", "biased", "biased"]
    figs = pf.vo_figures(s, drive)
    assert figs["vo_drive_length_m"]["value"] == pytest.approx(5.9, abs=1e-6)
    assert figs["vo_methods"]["value"] == 2 and 0 <= figs["vo_filter_wins"]["value"] <= 2
    text = str(pf.vo_paragraph(figs, ["exact", "biased", "missing"]))
    assert "driven by `exact`" in text and "`missing`" not in text
    assert "the thesis's claim that the filter improves on odometry" in text
    fig = pf.figure_vo(drive, 0, pf.Setting(n_particles=30))
    assert len(fig.axes) == 2 and fig.axes[1].get_title().startswith("biased: odometry")


def _figs(gain: float, half: float) -> dict:
    out = {"vo_drive_length_m": figure(20.0, "m")}
    for tag, g in (("vo", gain), ("white", -gain)):
        out.update({f"vo_block_{tag}_pose_rmse_filter_m": figure(0.1, "m"),
                    f"vo_block_{tag}_pose_rmse_odometry_m": figure(0.1 + g, "m"),
                    f"vo_block_{tag}_pose_gain_m": figure(g, "m"),
                    f"vo_block_{tag}_pose_gain_ci95_m": figure(half, "m")})
    return out


@pytest.mark.parametrize("gain, half, vo_word, white_word", [
    (0.05, 0.01, "beats", "is worse than"),
    (0.005, 0.01, "cannot be told apart from", "cannot be told apart from"),
])
def test_vo_verdicts_follow_the_paired_interval(gain, half, vo_word, white_word):
    text = str(pf.vo_paragraph(_figs(gain, half), ["block"]))
    assert f"the filter (0.1 m) {vo_word} the odometry alone" in text
    assert f"same size it {white_word} it" in text


def test_vo_bad_input_is_refused():
    with pytest.raises(ValueError, match="methods must be drawn from block, flow, sift, epipolar, got \\['orb'\\]"):
        pf.vo_drive(10, methods=("orb",))
    with pytest.raises(ValueError, match="no visual-odometry figures"):
        pf.vo_paragraph({}, ["block"])
    with pytest.raises(ValueError, match="got 'eq6'"):
        pf.vo_table(_drive(), range(1), pf.Setting(observation="eq6"))
