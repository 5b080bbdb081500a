"""The force sensors' model against independent constructions: the low-pass, the payload compensation, the
deadband."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from phri_sim.scene import SceneConditions
from phri_sim.sensing import GRAVITY_M_PER_S2, SensorConfig, compensate_payload, lowpass_alpha
from phri_sim.testbed import Testbed, TestbedConfig


@pytest.mark.parametrize(("cutoff_hz", "dt_s"), [(5.0, 0.002), (30.0, 0.002), (2.0, 0.01)])
def test_lowpass_step_response_is_the_continuous_first_order_one_at_the_samples(cutoff_hz, dt_s):
    alpha = lowpass_alpha(cutoff_hz, dt_s)
    y, response = 0.0, []
    for _ in range(200):
        y += alpha * (1.0 - y)
        response.append(y)
    t = dt_s * np.arange(1, 201)
    np.testing.assert_allclose(response, 1.0 - np.exp(-2.0 * math.pi * cutoff_hz * t), rtol=1e-12, atol=1e-14)


def test_payload_compensation_recovers_the_external_force():
    # Newton on the payload below the site: R f_site = m (a - g) - F_ext, so a reading built from a known F_ext (with
    # a tared offset) must give it back, in any orientation and at any acceleration.
    rng = np.random.default_rng(3)
    g = np.array([0.0, 0.0, -GRAVITY_M_PER_S2])
    for _ in range(20):
        rot = Rotation.random(random_state=rng).as_matrix()
        mass = rng.uniform(0.1, 2.0)
        accel = rng.uniform(-5.0, 5.0, 3)
        external = rng.uniform(-30.0, 30.0, 3)
        offset = rng.uniform(-2.0, 2.0, 3)
        reading = rot.T @ (mass * (accel - g) - external) + offset
        out = np.empty(3)
        compensate_payload(reading, offset, rot.reshape(-1).copy(), mass, accel, out)
        np.testing.assert_allclose(out, external, atol=1e-9)


@pytest.mark.parametrize(("force_n", "moves"), [(0.3, False), (0.8, True)])
def test_a_hand_force_below_the_deadband_does_not_move_the_robot(force_n, moves, rng):
    assert SensorConfig().deadband_n == 0.5
    testbed = Testbed(TestbedConfig(scene=SceneConditions(lp_m=0.28), initial_damping_ns_per_m=100.0), rng)
    for _ in range(250):
        assert testbed.step(np.array([0.0, force_n, 0.0]))
    vref = testbed.recording()[["vref_x", "vref_y", "vref_z"]].to_numpy()
    if moves:
        assert vref[-1, 1] > 0.5 * force_n / 100.0  # well on its way to F / b
    else:
        assert np.all(vref == 0.0)
