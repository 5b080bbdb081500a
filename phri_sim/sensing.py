"""Force/torque sensing as on the real setup: two Mini45-like sensors, tared and payload-compensated.

A MuJoCo ``<force>`` sensor on a jointless sensor body reports, in the site frame, the force that the parent (the
end-effector mount) exerts on the subtree below the site. For a payload of mass m whose centre of mass accelerates
with a, Newton's law on that subtree gives

    R f_site = m (a - g) - F_ext

with R the site's orientation, g = (0, 0, -9.81) m/s^2 and F_ext the external force on the payload: the hand on the
handle, or the workpiece on the drill bit. The controller inverts this with the *known* payload mass (a real system
identifies it once) and an acceleration estimate from the robot's own measured velocity, as a real controller does.

Model of a real sensor (all configurable in :class:`SensorConfig`):
- a constant electrical offset per sensor and trial, removed by taring at rest with the hand off;
- white measurement noise (Mini45: ~1/16 N resolution);
- a first-order low-pass on the compensated force (the sensor's and the driver's filtering);
- a pass-through deadband on the compensated force's magnitude, so that sensor noise and residual offsets do not
  make an admittance-controlled robot creep (a standard cobot measure). Above the deadband the force passes unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba
import numpy as np

from phri_sim._checks import require_numbers
from phri_sim.errors import ConfigError

__all__ = ["GRAVITY_M_PER_S2", "SensorConfig", "compensate_payload", "lowpass_alpha"]

GRAVITY_M_PER_S2 = 9.81


@dataclass(frozen=True)
class SensorConfig:
    """Parameters of the two F/T sensors and their compensation.

    Attributes:
        noise_std_n: Standard deviation of the white noise on each force axis, in [N].
        offset_std_n: Standard deviation of each axis' electrical offset (removed by taring), in [N].
        lowpass_hz: Cut-off of the first-order low-pass on the compensated force, in [Hz].
        deadband_n: Magnitude below which a compensated force reads as zero, in [N]; 0 disables it.
        accel_lowpass_hz: Cut-off of the low-pass on the acceleration estimate used for inertia compensation, [Hz].
        tare_s: Duration of the taring average at rest, in [s].
    """

    noise_std_n: float = 0.05
    offset_std_n: float = 0.5
    lowpass_hz: float = 60.0
    deadband_n: float = 0.5
    accel_lowpass_hz: float = 25.0
    tare_s: float = 0.1

    def __post_init__(self) -> None:
        require_numbers(self)  # a string or a bool is one clear error, not a TypeError later
        checks = {
            "noise_std_n": (0.0, 5.0),
            "offset_std_n": (0.0, 20.0),
            "lowpass_hz": (1.0, 250.0),
            "deadband_n": (0.0, 5.0),
            "accel_lowpass_hz": (1.0, 250.0),
            "tare_s": (0.002, 2.0),
        }
        for name, (lo, hi) in checks.items():
            value = getattr(self, name)
            if not (math.isfinite(value) and lo <= value <= hi):
                raise ConfigError(f"sensor {name}={value} is outside [{lo}, {hi}]")


def lowpass_alpha(cutoff_hz: float, dt_s: float) -> float:
    """Coefficient of the exact discrete first-order low-pass y += alpha (x - y)."""
    return 1.0 - math.exp(-2.0 * math.pi * cutoff_hz * dt_s)


@numba.njit(cache=True)
def compensate_payload(
    reading_site: np.ndarray,
    offset_site: np.ndarray,
    rot: np.ndarray,
    payload_mass_kg: float,
    accel_world: np.ndarray,
    out: np.ndarray,
) -> None:
    """External force on the payload, in the world frame, from one sensor reading.

    Args:
        reading_site: Raw force reading in the site frame [N] (3,).
        offset_site: Tared electrical offset in the site frame [N] (3,).
        rot: Site orientation, row-major 3x3 flattened (9,).
        payload_mass_kg: Mass below the sensor site [kg].
        accel_world: Acceleration estimate of the payload [m/s^2] (3,).
        out: External force on the payload in the world frame [N] (3,).
    """
    fx = reading_site[0] - offset_site[0]
    fy = reading_site[1] - offset_site[1]
    fz = reading_site[2] - offset_site[2]
    for i in range(3):
        world = rot[3 * i] * fx + rot[3 * i + 1] * fy + rot[3 * i + 2] * fz
        gravity = -GRAVITY_M_PER_S2 if i == 2 else 0.0
        out[i] = payload_mass_kg * (accel_world[i] - gravity) - world
