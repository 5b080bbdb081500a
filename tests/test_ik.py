"""The numba IK kernels against plain numpy references."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from phri_sim.ik import dls_joint_velocity, dls_reference, orientation_error


@pytest.mark.parametrize("damping", [0.0, 0.005, 0.1])
def test_dls_matches_svd_reference(rng, damping):
    for _ in range(50):
        jac = rng.normal(size=(6, 7))
        twist = rng.normal(size=6)
        posture = rng.normal(size=7)
        qdot_max = rng.uniform(0.5, 3.0, 7)
        out = np.empty(7)
        dls_joint_velocity(jac, twist, posture, damping, qdot_max, out)
        np.testing.assert_allclose(out, dls_reference(jac, twist, posture, damping, qdot_max), rtol=1e-7, atol=1e-9)
        assert np.all(np.abs(out) <= qdot_max * (1 + 1e-12))


def test_dls_tracks_twist_and_keeps_posture_in_null_space(rng):
    jac = rng.normal(size=(6, 7))
    twist = rng.normal(size=6) * 0.01
    posture = rng.normal(size=7) * 0.01
    out, task_only = np.empty(7), np.empty(7)
    dls_joint_velocity(jac, twist, posture, 1e-6, np.full(7, 100.0), out)
    dls_joint_velocity(jac, twist, np.zeros(7), 1e-6, np.full(7, 100.0), task_only)
    np.testing.assert_allclose(jac @ out, twist, atol=1e-8)
    # The posture term is the posture velocity projected onto the null space, N = I - J^+ J (numpy's pseudo-
    # inverse, not the kernel's damped solve): present, and invisible to the task.
    null = np.eye(7) - np.linalg.pinv(jac) @ jac
    np.testing.assert_allclose(out - task_only, null @ posture, atol=1e-8)
    assert np.linalg.norm(null @ posture) > 1e-3


def test_orientation_error_is_the_rotation_vector_for_small_angles(rng):
    for _ in range(20):
        r_des = Rotation.random(random_state=rng.integers(1 << 31))
        delta = rng.normal(size=3) * 1e-3
        rot = Rotation.from_rotvec(-delta) * r_des  # rotating rot by +delta (world frame) gives r_des
        err = np.empty(3)
        orientation_error(rot.as_matrix().ravel(), r_des.as_matrix().ravel(), err)
        np.testing.assert_allclose(err, delta, rtol=1e-3, atol=1e-9)
