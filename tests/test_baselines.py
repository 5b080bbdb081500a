"""The motion estimators that are not neural networks, against cases whose answer is known independently."""

from __future__ import annotations

import numpy as np
import pytest

from phri_sim.errors import ConfigError
from phri_sim.learning.baselines import DTWEstimator, GPREstimator, MinimumJerkEstimator, min_jerk


def test_min_jerk_is_the_quintic_with_rest_to_rest_boundaries():
    s = np.linspace(0.0, 1.0, 11)
    np.testing.assert_allclose(min_jerk(s), 10 * s**3 - 15 * s**4 + 6 * s**5)
    assert min_jerk(np.array([-0.5, 1.5])).tolist() == [0.0, 1.0]
    # velocity 30 s^2 (1 - s)^2 peaks at 15/8 in the middle
    ds = 1e-6
    assert (min_jerk(np.array([0.5 + ds])) - min_jerk(np.array([0.5 - ds])))[0] / (2 * ds) == pytest.approx(1.875)


def test_minimum_jerk_fit_recovers_a_minimum_jerk_reach():
    dt, duration_s = 0.002, 3.0
    start = 100
    n = start + int(duration_s / dt) + 1
    t = np.maximum(np.arange(n) - start, 0) * dt
    goal = np.array([0.12, -0.05, 0.03])
    xyz = np.outer(min_jerk(t / duration_s), goal) + np.array([0.5, 0.0, 0.4])
    ends = start + np.array([500, 800, 1100])  # 1.0, 1.6, 2.2 s into the reach
    tau, lam = MinimumJerkEstimator().estimate_trial(xyz, start, ends)
    elapsed = (ends - start) * dt
    np.testing.assert_allclose(tau, elapsed / duration_s, atol=0.01)
    np.testing.assert_allclose(lam, min_jerk(elapsed / duration_s), atol=0.01)


def _ramp_features(n: int) -> np.ndarray:
    u = np.linspace(0.0, 1.0, n)
    return np.column_stack([u, 1.0 - u])


def test_dtw_finds_where_a_prefix_of_the_template_ends():
    # Every training sequence is the same ramp, so the template is that ramp and a prefix of it ends where it ends.
    n = 1001
    dtw = DTWEstimator(template_points=101, every=20).fit([_ramp_features(n), _ramp_features(2 * n)])
    start = 50
    features = np.vstack([np.zeros((start, 2)), _ramp_features(n)])
    ends = start + np.array([200, 413, 719, 999, 1000])  # not all a multiple of 20 steps after the start
    tau = dtw.estimate_trial(features, start, ends)
    # The newest sample is matched: the estimate is the end's own progress, to the template's 1 % grid.
    np.testing.assert_allclose(tau, (ends - start) / (n - 1), atol=0.011)


def test_dtw_needs_its_template():
    with pytest.raises(ConfigError, match="template"):
        DTWEstimator().estimate_trial(np.zeros((10, 2)), 0, np.array([5]))
    with pytest.raises(ConfigError, match="at least one"):
        DTWEstimator().fit([])


def test_gpr_has_the_papers_kernel_and_subsamples_its_training_set():
    rng = np.random.default_rng(0)
    x = rng.normal(size=(300, 4, 2))
    y = x[:, :, 0].mean(axis=1)
    gpr = GPREstimator(max_train=80, restarts=1, seed=3).fit(x, y)
    kernel = gpr.model.kernel
    assert (kernel.nu, kernel.length_scale, kernel.length_scale_bounds) == (0.5, 1.0, (1e-20, 1e5))
    assert gpr.model.alpha == 0.5 and gpr.model.n_restarts_optimizer == 1
    assert gpr.model.X_train_.shape == (80, 8)
    assert gpr.predict(x[:5]).shape == (5,)
    with pytest.raises(ConfigError, match="fit the GPR"):
        GPREstimator().predict(x)
