"""Per-trial Driving statistics, the calibration table and the online per-trial scores, against hand-made cases."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from sklearn.metrics import accuracy_score, confusion_matrix, f1_score, mean_squared_error, r2_score

from phri_sim.driving_stats import (
    MANY_PLOTS,
    PROFILE_POINTS,
    calibration_table,
    driving_trial_stats,
    format_calibration,
    many_plots_table,
    subject_comparison,
)
from phri_sim.trial import online_metrics


def test_driving_stats_of_a_straight_reach_with_a_triangular_speed():
    # Speed rising linearly to 0.1 m/s at 40 % of Driving, then falling to 0.02 m/s at Contact, along x.
    t = np.arange(0.0, 5.0, 0.002)
    t_d, t_c = 1.0, 4.0
    tau = np.clip((t - t_d) / (t_c - t_d), 0.0, 1.0)
    speed = np.where(tau <= 0.4, 0.01 + (0.1 - 0.01) * tau / 0.4, 0.1 - (0.1 - 0.02) * (tau - 0.4) / 0.6)
    x = np.concatenate([[0.0], np.cumsum(speed[1:] * np.diff(t))])
    signals = pd.DataFrame({"t": t, "x": x, "y": 0.0, "z": 0.4, "vx": speed, "vy": 0.0, "vz": 0.0})
    stats, profile = driving_trial_stats(signals, t_d, t_c)
    assert stats["driving_s"] == pytest.approx(3.0)
    # The mean of the piecewise-linear speed: areas of the two trapezoids over the duration.
    expected_avg = 0.4 * (0.01 + 0.1) / 2 + 0.6 * (0.1 + 0.02) / 2
    assert stats["avg_speed_mps"] == pytest.approx(expected_avg, rel=1e-3)
    assert stats["peak_speed_mps"] == pytest.approx(0.1, rel=1e-3)
    assert stats["peak_time"] == pytest.approx(0.4, abs=1e-3)
    assert stats["onset_speed_mps"] == pytest.approx(0.01, rel=1e-3)
    assert stats["contact_speed_mps"] == pytest.approx(0.02, rel=1e-3)
    assert stats["path_ratio"] == pytest.approx(1.0)
    assert profile.shape == (PROFILE_POINTS,) and profile[0] == pytest.approx(0.01, rel=1e-3)


def _stats_table() -> tuple[pd.DataFrame, np.ndarray]:
    """Two subjects, two target sizes (IoD 3 large, 5 small), two distances; every value set apart."""
    rows, profiles = [], []
    for s, subject in enumerate(("S1", "S2")):
        for iod in (3.0, 5.0):
            for lp in (12.0, 24.0):
                small = iod == 5.0
                rows.append(
                    {
                        "subject": subject,
                        "iod": iod,
                        "lp_cm": lp,
                        "driving_s": (6.0 if small else 4.0) + s + lp / 100,
                        "avg_speed_mps": (0.03 if small else 0.05) + 0.001 * lp,
                        "peak_time": 0.2 if small else 0.3,
                        "onset_speed_mps": 0.01,
                        "contact_speed_mps": 0.012 if small else 0.022,
                        "path_ratio": 1.05,
                    }
                )
                profiles.append(np.sin(np.linspace(0, np.pi, PROFILE_POINTS)) * (0.06 if lp == 12.0 else 0.08))
    return pd.DataFrame(rows), np.array(profiles)


def test_calibration_table_reads_each_target_from_its_own_trials():
    stats, profiles = _stats_table()
    targets, per = calibration_table(stats, profiles)
    measured = targets.set_index("key").measured
    assert measured["contact_speed_small"] == "1.20" and measured["contact_speed_large"] == "2.20"
    assert measured["duration_small"] == "6.12-7.24" and measured["duration_large"] == "4.12-5.24"
    assert measured["avg_speed_small"] == "4.20-5.40" and measured["avg_speed_large"] == "6.20-7.40"
    assert measured["profile_peak_12"] == f"{6.0 * np.sin(np.pi * 50 / 100):.2f}"
    assert measured["profile_peak_24"] == "8.00"
    assert measured["onset_speed"] == "1.00" and measured["path_ratio"] == "1.05"
    assert len(per) == 8 and set(per.trials) == {1}
    # per subject, the mean of its small-target cells: S1 (6.12 + 6.24) / 2, S2 (7.12 + 7.24) / 2
    assert measured["subject_duration_small_fastest"] == "6.18"
    assert measured["subject_duration_small_slowest"] == "7.18"


def test_many_plots_table_has_every_colour_size_and_distance_once():
    table = many_plots_table()
    assert len(table) == 5 * 2 * 4 and not table.duplicated(["subject", "iod", "lp_cm"]).any()
    row = table[(table.subject == "S5") & (table.iod == 5.0) & (table.lp_cm == 12.0)].iloc[0]
    assert (row.colour, row.duration_s, row.avg_speed_cms, row.peak_time_pct) == ("blue", 8.59, 1.99, 11.4)
    # calibration.md's reading of the figure holds in the table: every subject slower on small targets (on average
    # over L_p; cyan at 20 cm is the one cell where it is not, 4.24 against 4.30 s)
    for colour in ("red", "cyan", "magenta", "green", "blue"):
        small, large = MANY_PLOTS[(colour, 5.0)][0], MANY_PLOTS[(colour, 3.0)][0]
        assert np.mean(small) > np.mean(large)
        assert sum(s > g for s, g in zip(small, large, strict=True)) >= (3 if colour == "cyan" else 4)


def test_subject_comparison_against_hand_computed_differences():
    stats, profiles = _stats_table()
    _, per = calibration_table(stats, profiles)
    table = subject_comparison(per).set_index(["subject", "iod"])
    assert len(table) == 4 and set(table.cells) == {2}  # the paper's L_p 12 and 24 only
    s1_large = table.loc[("S1", 3.0)]
    assert s1_large.colour == "red"
    # S1 at IoD 3: 4.12 and 4.24 s against red's 2.91 and 3.87 s
    assert s1_large.duration_s == pytest.approx(4.18)
    assert s1_large.paper_duration_s == pytest.approx((2.91 + 3.87) / 2)
    assert s1_large.rms_duration_s == pytest.approx(np.sqrt(((4.12 - 2.91) ** 2 + (4.24 - 3.87) ** 2) / 2))
    # S2 at IoD 5: 4.2 and 5.4 cm/s against cyan's 3.95 and 5.39 cm/s
    s2_small = table.loc[("S2", 5.0)]
    assert s2_small.rms_avg_speed_cms == pytest.approx(np.sqrt(((4.2 - 3.95) ** 2 + (5.4 - 5.39) ** 2) / 2))
    assert s2_small.rms_peak_time_pct == pytest.approx(np.sqrt(((20 - 27.7) ** 2 + (20 - 27.7) ** 2) / 2))
    # a subject the figure does not have is left out
    assert subject_comparison(per.assign(subject="S9")).empty


def test_the_overall_rms_counts_every_cell_once():
    stats, profiles = _stats_table()
    _, per = calibration_table(stats, profiles)
    per = per.drop(per.index[(per.subject == "S1") & (per.iod == 3.0) & (per.lp_cm == 24.0)])  # a group of 1 cell
    both = per.merge(many_plots_table(), on=["subject", "iod", "lp_cm"], suffixes=("", "_paper"))
    expected = np.sqrt(np.mean((both.duration_s - both.duration_s_paper) ** 2))  # over the 7 cells, unweighted
    table = pd.DataFrame([{"description": "x", "target": "1-2", "measured": "1", "ok": True}])
    line = next(line for line in format_calibration(table, per).splitlines() if "cells, duration_s" in line)
    assert line.strip() == f"rms over all 7 cells, duration_s: {expected:.2f} s"


def test_online_scores_of_a_trial_against_sklearn():
    rng = np.random.default_rng(0)
    phase = np.repeat([0, 1, 2, 3], [200, 300, 1000, 500])
    pred = phase.copy()
    flips = rng.choice(len(phase), 150, replace=False)
    pred[flips] = rng.integers(0, 4, 150)
    lam = np.where(phase == 2, np.cumsum(phase == 2) / 1000.0, np.nan)
    est = np.where(pred == 2, lam + rng.normal(0, 0.05, len(lam)), np.nan)
    signals = pd.DataFrame({"phase": phase, "phase_pred": pred, "progress_est": est, "lam": lam})
    out = online_metrics(signals, {"t_adapt": 3.0, "t_c": 3.4})
    assert out["online_accuracy"] == pytest.approx(accuracy_score(phase, pred))
    assert out["online_weighted_f1"] == pytest.approx(f1_score(phase, pred, average="weighted"))
    np.testing.assert_array_equal(np.reshape(out["online_confusion"], (4, 4)), confusion_matrix(phase, pred))
    scored = (phase == 2) & np.isfinite(est)
    assert out["estimator_coverage"] == pytest.approx(scored.sum() / 1000)
    assert out["estimator_rmse"] == pytest.approx(np.sqrt(mean_squared_error(lam[scored], est[scored])))
    assert out["estimator_r2"] == pytest.approx(r2_score(lam[scored], est[scored]))
    assert out["adapted_before_contact"] and out["adapt_lead_s"] == pytest.approx(0.4)
    late = online_metrics(signals, {"t_adapt": 3.5, "t_c": 3.4})
    assert not late["adapted_before_contact"]


def test_the_driving_stats_figure_draws_the_paper_subject_beside_each_a_subject_only():
    from phri_sim.plotting import plot_driving_stats

    rows = [
        {"subject": subject, "iod": iod, "lp_cm": lp, "driving_s": 4.0, "avg_speed_mps": 0.05, "peak_time": 0.3}
        for subject in ("S1", "X9")
        for iod in (3.0, 5.0)
        for lp in (12.0, 24.0)
    ]
    trials = pd.DataFrame(rows).assign(status="ok")

    def paper_lines_of(ax):
        return [line for line in ax.get_lines() if line.get_linestyle() == ":" and len(line.get_xdata())]

    def paper_lines(fig):
        return [line for ax in fig.axes for line in paper_lines_of(ax)]

    fig = plot_driving_stats(trials)
    lines = paper_lines(fig)
    assert len(lines) == 3 * 2  # three rows x two target sizes, S1's only: X9 plays no one in the figure
    small_durations, large_durations = fig.axes[0], fig.axes[1]  # row 1: small targets left, large right
    (small,) = paper_lines_of(small_durations)
    (large,) = paper_lines_of(large_durations)
    assert list(small.get_ydata()) == list(MANY_PLOTS[("red", 5.0)][0])
    assert list(large.get_ydata()) == list(MANY_PLOTS[("red", 3.0)][0])
    # in S1's own colour, which is red, the colour of the paper's subject it plays
    s1 = next(line for line in small_durations.get_lines() if line.get_label() == "S1")
    assert small.get_color() == s1.get_color() == "r"
    assert not paper_lines(plot_driving_stats(trials, show_paper=False))
