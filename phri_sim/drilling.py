"""The drill's spindle on the drilling board (Experiment C): the vibration the rotating bit puts on the tool sensor.

The cutting itself is in the MJCF (``assets/iiwa7/scene_drill.xml``): a layer in front of the board recedes under
the bit only while the thrust exceeds a threshold T0 (joint frictionloss) and at a feed rate that grows with the
excess thrust (joint damping c_f), thrust = T0 + c_f * feed rate, the linearized thrust-feed law of twist drills
in wood (``tests/test_testbed.py`` measures T0 and c_f back from the simulation); the board's own elasticity is a
second slide joint. A bit that does not turn does not cut: until the motor is switched on, an equality constraint
holds the layer at depth 0 (:meth:`phri_sim.simulation.Simulation.set_cutting`). What the MJCF cannot express is
the rotating spindle, which this module adds as a force on the motor body (below the tool's force sensor, so the
sensor measures it):

* a rotating unbalance of the spindle and chuck, m e w^2 in the plane normal to the bit, at the spindle frequency;
* while the bit presses on the wood, a fluctuation of its thrust along the bit at twice the spindle frequency (two
  cutting lips), a share of the thrust the tool sensor measures, plus broadband cutting noise proportional to it.

Default values (:class:`SpindleConfig`) are for a small DC drill with a 6 mm twist bit in plywood at 2400 rpm; the
cutting law's values and their sources are in ``assets/iiwa7/README.md`` (measured thrust in wood composites grows
with the feed, and depends on the spindle speed too: Li et al., BioResources 2014; Prakash et al. 2012,
doi:10.1504/IJMTM.2012.047723; the law here is for one speed, 2400 rpm). The
unbalance (about 0.3 N at 2400 rpm: 50 g off-centre by 0.1 mm) and the 15 % two-lip thrust fluctuation are
order-of-magnitude values for a small hand drill, not measured on the paper's setup.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from phri_sim._checks import require_numbers
from phri_sim.errors import ConfigError

__all__ = ["MAX_SPEED_RPM", "SPINDLE_SWITCH_ON", "Spindle", "SpindleConfig"]

MAX_SPEED_RPM = 6000.0
"""The fastest spindle [rpm] whose force the 500 Hz control step can sample: the two-lip ripple (twice the spindle
frequency, 200 Hz at 6000 rpm) stays below the 250 Hz Nyquist frequency (at 30000 rpm it aliased to a constant
49 N sideways push)."""

SPINDLE_SWITCH_ON = {
    "start": "at the start of the trial",
    "grab": "at the GRAB cue",
    "go": "at the GO cue",
}
"""When the drill's motor may be switched on, and what each setting means: at the start of the trial, at the GRAB
THE HANDLE cue, or at the GO cue (before Driving). The paper does not say; ``start`` is the default."""


@dataclass(frozen=True)
class SpindleConfig:
    """Parameters of the spindle's vibration.

    Attributes:
        speed_rpm: Spindle speed [rpm], 100 to :data:`MAX_SPEED_RPM`. The thrust of the cut does not depend on it
            (the cutting law is in feed per second, not per revolution).
        unbalance_kg_m: Unbalance m e of the rotating parts [kg m]: a chuck and bit of about 50 g running 0.1 mm
            off-centre, 5e-6 kg m, about 0.3 N at 2400 rpm.
        lip_fraction: Amplitude of the two-lip thrust fluctuation as a share of the thrust.
        noise_fraction: Standard deviation of the broadband cutting noise as a share of the thrust.
        switch_on: When the motor starts, one of :data:`SPINDLE_SWITCH_ON`. Until then the spindle puts no force
            on the tool sensor. The paper does not say when its DC drill ran; a drill left running through the
            whole trial (``start``) is the simplest protocol and the default. The motor reaches its speed at once
            (no spin-up).
    """

    speed_rpm: float = 2400.0
    unbalance_kg_m: float = 5e-6
    lip_fraction: float = 0.15
    noise_fraction: float = 0.05
    switch_on: Literal["start", "grab", "go"] = "start"

    def __post_init__(self) -> None:
        require_numbers(self)  # a string or a bool is one clear error, not a TypeError later
        if self.switch_on not in SPINDLE_SWITCH_ON:
            raise ConfigError(f"spindle switch_on={self.switch_on!r} must be one of {tuple(SPINDLE_SWITCH_ON)}")
        if not (100.0 <= self.speed_rpm <= MAX_SPEED_RPM):
            raise ConfigError(
                f"speed_rpm must be in [100, {MAX_SPEED_RPM:g}] (the spindle's force is updated every 2 ms control "
                f"step: its two-lip ripple must stay below 250 Hz), not {self.speed_rpm:g}"
            )
        for key, hi in (("unbalance_kg_m", 1e-3), ("lip_fraction", 1.0), ("noise_fraction", 1.0)):
            value = getattr(self, key)
            if not 0.0 <= value <= hi:
                raise ConfigError(f"spindle {key}={value!r} must be in [0, {hi:g}]")

    @property
    def lip_frequency_hz(self) -> float:
        """The two-lip ripple's frequency [Hz], twice the spindle's: the fastest part of its force, which the control
        step must sample (the testbed checks it against its own control period)."""
        return 2.0 * self.speed_rpm / 60.0


class Spindle:
    """Computes the spindle's force on the motor body at each control step.

    Args:
        config: The spindle.
        rng: Random generator (phase and noise).
    """

    def __init__(self, config: SpindleConfig, rng: np.random.Generator) -> None:
        self.config = config
        self.omega = 2.0 * math.pi * config.speed_rpm / 60.0
        self.unbalance_n = config.unbalance_kg_m * self.omega**2
        self.phase = float(rng.uniform(0.0, 2.0 * math.pi))
        self.rng = rng
        self.force = np.zeros(3)

    def update(self, t: float, axis: np.ndarray, thrust_n: float, running: bool = True) -> np.ndarray:
        """The force [N] (world frame) on the motor at time ``t``, with the bit along the unit vector ``axis``;
        zero while the motor is not ``running``.

        Args:
            thrust_n: The bit's push on the workpiece along ``axis`` [N], as the tool sensor measured it at this
                step (0 off the workpiece): the lip ripple and the cutting noise are shares of it. (They were shares
                of the cutting law's T0 + c_f v_feed, which read 8 N, not the push, while a push below T0 did not
                cut.)
        """
        e1 = np.cross(axis, [0.0, 0.0, 1.0])
        if np.linalg.norm(e1) < 1e-6:
            e1 = np.cross(axis, [0.0, 1.0, 0.0])
        e1 /= np.linalg.norm(e1)
        e2 = np.cross(axis, e1)
        angle = self.omega * t + self.phase
        thrust = max(thrust_n, 0.0)
        axial = thrust * (
            self.config.lip_fraction * math.sin(2.0 * angle) + self.config.noise_fraction * self.rng.normal()
        )
        self.force[:] = self.unbalance_n * (math.cos(angle) * e1 + math.sin(angle) * e2) - axial * axis
        if not running:
            # Drawn all the same, so that switching the motor on later leaves every other random draw in place
            # (the variants of a trial share their sensor noise).
            self.force[:] = 0.0
        return self.force
