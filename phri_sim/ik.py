"""Differential inverse kinematics: Cartesian translational velocity -> joint velocity references.

Damped least squares on the 6 x 7 tool Jacobian. The commanded twist is the admittance's translational V_ref and an
angular velocity that holds the tool's orientation; the 7th DOF (elbow swivel) goes to a null-space posture task.
Joint velocities are scaled down together to stay within the velocity limits, and the integrated joint references
are kept a margin away from the joint limits. Torque limits are the servos' (``actuatorfrcrange`` in the MJCF).

The kernels are compiled with numba because they run at every 2 ms step; :func:`dls_reference` is a plain numpy
version used by the tests as the independent reference.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from phri_sim._checks import require_numbers
from phri_sim.errors import ConfigError

__all__ = ["IKConfig", "dls_joint_velocity", "dls_reference", "orientation_error"]


@dataclass(frozen=True)
class IKConfig:
    """Parameters of the differential IK.

    Attributes:
        damping: DLS damping lambda (dimensionless, on a Jacobian in m/rad and rad/rad).
        orientation_gain_per_s: Gain of the orientation-holding task in [1/s].
        posture_gain_per_s: Gain of the null-space posture task in [1/s].
        velocity_limit_fraction: Fraction of each joint's rated velocity that the references may use.
        joint_limit_margin_rad: Joint references stay this far inside the joint range, in [rad].
    """

    damping: float = 0.005
    orientation_gain_per_s: float = 20.0
    posture_gain_per_s: float = 2.0
    velocity_limit_fraction: float = 0.9
    joint_limit_margin_rad: float = math.radians(2.0)

    def __post_init__(self) -> None:
        require_numbers(self)  # a string or a bool is one clear error, not a TypeError later
        if not (0.0 <= self.damping <= 1.0):
            raise ConfigError(f"IK damping {self.damping} must be in [0, 1]")
        if not (0.0 <= self.orientation_gain_per_s <= 200.0):
            raise ConfigError("orientation_gain_per_s must be in [0, 200] 1/s")
        if not (0.0 <= self.posture_gain_per_s <= 50.0):
            raise ConfigError("posture_gain_per_s must be in [0, 50] 1/s")
        if not (0.0 < self.velocity_limit_fraction <= 1.0):
            raise ConfigError("velocity_limit_fraction must be in (0, 1]")
        if not (0.0 <= self.joint_limit_margin_rad <= 0.5):
            raise ConfigError("joint_limit_margin_rad must be in [0, 0.5] rad")


@numba.njit(cache=True)
def orientation_error(rot: np.ndarray, rot_des: np.ndarray, out: np.ndarray) -> None:
    """Small-angle orientation error (world frame) that rotates ``rot`` towards ``rot_des``.

    ``0.5 * sum_i r_i x r_des_i`` over the columns; equals the rotation-vector error to first order.
    Both matrices are row-major 3x3 flattened to 9 values.
    """
    out[0] = 0.0
    out[1] = 0.0
    out[2] = 0.0
    for i in range(3):
        ax, ay, az = rot[i], rot[3 + i], rot[6 + i]
        bx, by, bz = rot_des[i], rot_des[3 + i], rot_des[6 + i]
        out[0] += 0.5 * (ay * bz - az * by)
        out[1] += 0.5 * (az * bx - ax * bz)
        out[2] += 0.5 * (ax * by - ay * bx)


@numba.njit(cache=True)
def dls_joint_velocity(
    jac: np.ndarray,
    twist: np.ndarray,
    posture_velocity: np.ndarray,
    damping: float,
    qdot_max: np.ndarray,
    out: np.ndarray,
) -> float:
    """Joint velocity for a 6D twist by damped least squares, plus a null-space term.

    Args:
        jac: 6 x n Jacobian (linear rows first).
        twist: Desired 6D twist [m/s, rad/s].
        posture_velocity: Joint velocity the posture task asks for [rad/s], projected into the null space.
        damping: DLS damping lambda.
        qdot_max: Per-joint velocity limits [rad/s]; the result is scaled uniformly to respect them.
        out: Output joint velocity [rad/s], length n.

    Returns:
        The scale factor applied for the velocity limits (1.0 when none was needed).
    """
    n = jac.shape[1]
    a = jac @ jac.T
    for i in range(6):
        a[i, i] += damping * damping
    # J+ = J^T (J J^T + lambda^2 I)^-1 ; out = J+ twist + (I - J+ J) posture
    y = np.linalg.solve(a, twist)
    jp_twist = jac.T @ y
    z = np.linalg.solve(a, jac @ posture_velocity)
    null = posture_velocity - jac.T @ z
    scale = 1.0
    for i in range(n):
        out[i] = jp_twist[i] + null[i]
        ratio = abs(out[i]) / qdot_max[i]
        if ratio > 1.0 / scale:
            scale = 1.0 / ratio
    if scale < 1.0:
        for i in range(n):
            out[i] *= scale
    return scale


def dls_reference(
    jac: np.ndarray,
    twist: np.ndarray,
    posture_velocity: np.ndarray,
    damping: float,
    qdot_max: np.ndarray,
) -> np.ndarray:
    """Numpy reference for :func:`dls_joint_velocity` (pseudo-inverse form, no scaling shortcuts)."""
    jac = np.asarray(jac, dtype=float)
    u, sigma, vt = np.linalg.svd(jac, full_matrices=False)
    pinv = vt.T @ np.diag(sigma / (sigma**2 + damping**2)) @ u.T
    qdot = pinv @ twist + (np.eye(jac.shape[1]) - pinv @ jac) @ posture_velocity
    worst = np.max(np.abs(qdot) / qdot_max)
    return qdot / worst if worst > 1.0 else qdot
