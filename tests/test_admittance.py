"""Admittance discretization and the damping schedule against independent references."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import signal

from phri_sim.admittance import DampingLevels, DampingSchedule, cubic_blend, zoh_coefficients
from phri_sim.errors import ConfigError


@pytest.mark.parametrize("b", [100.0, 300.0, 500.0])
def test_zoh_matches_scipy(b):
    m, dt = 50.0, 0.002
    num, den, _ = signal.cont2discrete(([1.0], [m, b]), dt, method="zoh")
    a, g = zoh_coefficients(m, b, dt)
    # First-order system: the discrete pole is a, the numerator is g, and the DC gain g / (1 - a) is 1 / b.
    assert -den[1] == pytest.approx(a, rel=1e-12)
    assert num.ravel()[-1] == pytest.approx(g, rel=1e-9)
    assert g / (1 - a) == pytest.approx(1 / b, rel=1e-12)


def test_cubic_blend_shape():
    s = np.linspace(0, 1, 1001)
    values = np.array([cubic_blend(x) for x in s])
    assert values[0] == 0.0
    assert values[-1] == 1.0
    slope = np.gradient(values, s)
    assert abs(slope[0]) < 1e-2
    assert abs(slope[-1]) < 1e-2
    assert np.all(np.diff(values) >= 0)
    assert slope.max() == pytest.approx(1.5, rel=1e-3)


def test_schedule_follows_cubic_and_stays_continuous():
    schedule = DampingSchedule(300.0, 0.2)
    schedule.set_target(100.0, 1.0)
    assert schedule.value(0.99) == 300.0
    assert schedule.value(1.1) == pytest.approx(200.0)
    assert schedule.value(1.2) == pytest.approx(100.0)
    # Retarget mid-transition: continuous at the switch.
    schedule.set_target(500.0, 1.05)
    before = 300.0 - 200.0 * cubic_blend(0.25)
    assert schedule.value(1.05) == pytest.approx(before)
    assert schedule.value(1.25) == pytest.approx(500.0)


def test_bad_schedule_inputs():
    with pytest.raises(ConfigError):
        DampingSchedule(-1.0)
    with pytest.raises(ConfigError):
        DampingSchedule(100.0, transition_s=-0.1)
    with pytest.raises(ConfigError):
        zoh_coefficients(0.0, 100.0, 0.002)
    with pytest.raises(ConfigError, match="ordered low <= med <= high"):
        DampingLevels(500.0, 300.0, 100.0)
