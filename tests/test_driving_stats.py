"""Per-trial Driving statistics, the calibration table and the online per-trial scores, against hand-made cases."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from sklearn.metrics import accuracy_score, confusion_matrix, f1_score, mean_squared_error, r2_score

from phri_sim.driving_stats import PROFILE_POINTS, calibration_table, driving_trial_stats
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
