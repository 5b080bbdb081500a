"""Damping policies: what decides the admittance damping b from what the system measures.

A policy gets the latest signal row of the testbed (what the robot's controller measures, and the simulator's ground
truth beside it: :meth:`DampingPolicy.update` says which is which) and the cues the system showed, and returns the
damping to move to. It never holds the simulator.

* :class:`RuleBasedDetector`: Experiment A's ideal hard-coded subtask detector. Thresholds on the measured hand
  force detect Tool-Attachment (a grip) and, after the GO cue, Driving; Contact is detected the moment the bit
  touches the workpiece. b_med in Idle and Tool-Attachment, b_low from Driving, b_high from Contact.
* :class:`FixedDamping`: controller C1 (b = 500 Ns/m throughout).
* The learned controllers C2 and C3 are in :mod:`phri_sim.online`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from phri_sim._checks import require_numbers
from phri_sim.admittance import DampingLevels, is_damping
from phri_sim.errors import ConfigError
from phri_sim.human import Cues

__all__ = ["DampingPolicy", "FixedDamping", "RuleBasedDetector"]

_FH = slice(11, 14)
_CONTACT = 24


class DampingPolicy:
    """Interface of a damping policy."""

    name = "policy"

    def reset(self, levels: DampingLevels) -> float:
        """Start a trial; returns the initial damping [Ns/m]."""
        raise NotImplementedError

    def update(self, t: float, row: np.ndarray, cues: Cues) -> float:
        """The damping target [Ns/m] after the step that produced ``row`` at time ``t``.

        ``row`` is the whole recorded step (``SIGNAL_COLUMNS``). A real controller has ``t``, ``b``, ``x..z``,
        ``vx..vz``, ``vref_x..z`` and ``q1..q7`` (the robot's own state), ``fh_x..z`` (handle sensor), ``fenv_x..z``
        (tool sensor) and their sum ``fint_x..z``; the others (``fh_applied_*``, the force the virtual subject
        applied, ``depth``, ``contact``, ``q_workpiece``) are the simulator's ground truth, there for analysis and
        oracle baselines. The learned controllers read ``vx..vz``, ``fh_x..z`` and ``fint_x..z`` only.
        """
        raise NotImplementedError

    @property
    def expected_driving_damping(self) -> float:
        """The damping a subject used to this controller expects while Driving [Ns/m]."""
        raise NotImplementedError

    def signals(self, n: int) -> dict:
        """Extra per-step signal columns of the first ``n`` steps (none by default)."""
        return {}

    def trial_info(self, t_contact_s: float = math.nan) -> dict:
        """Extra per-trial facts for the summary (none by default), after the trial.

        Args:
            t_contact_s: When Contact began in [s] (the protocol's truth; NaN if it never did), for facts that are
                relative to it. The policy never sees it during the trial.
        """
        return {}


@dataclass
class FixedDamping(DampingPolicy):
    """Controller C1: one damping throughout the trial."""

    damping_ns_per_m: float = 500.0
    name: str = "C1"

    def __post_init__(self) -> None:
        require_numbers(self)  # a string or a bool is one clear error, not a TypeError later
        if not is_damping(self.damping_ns_per_m):
            raise ConfigError("damping_ns_per_m must be in [1, 10000] Ns/m")

    def reset(self, levels: DampingLevels) -> float:
        return self.damping_ns_per_m

    def update(self, t: float, row: np.ndarray, cues: Cues) -> float:
        return self.damping_ns_per_m

    @property
    def expected_driving_damping(self) -> float:
        return self.damping_ns_per_m


@dataclass
class RuleBasedDetector(DampingPolicy):
    """Experiment A's hard-coded subtask detector driving the damping.

    Attributes:
        grip_threshold_n: Measured hand force that counts as a grip [N] ...
        grip_hold_s: ... when it lasts this long [s].
        driving_threshold_n: Measured hand force that starts Driving once GO was shown [N].
    """

    grip_threshold_n: float = 1.0
    grip_hold_s: float = 0.05
    driving_threshold_n: float = 6.0
    name: str = "rule"
    phase: int = field(default=0, init=False)
    _above_since: float = field(default=math.inf, init=False)
    _levels: DampingLevels = field(default_factory=DampingLevels, init=False)

    def __post_init__(self) -> None:
        require_numbers(self)  # a string or a bool is one clear error, not a TypeError later
        # Beyond these a trial never leaves Idle (no hand pushes 200 N) and runs at the wrong damping throughout.
        for key, largest in (("grip_threshold_n", 200.0), ("grip_hold_s", 5.0), ("driving_threshold_n", 200.0)):
            value = getattr(self, key)
            if not (math.isfinite(value) and 0.0 < value <= largest):
                raise ConfigError(f"{key}={value!r} must be in (0, {largest:g}]")
        if self.grip_threshold_n > self.driving_threshold_n:
            raise ConfigError(
                f"grip_threshold_n={self.grip_threshold_n!r} must not exceed driving_threshold_n="
                f"{self.driving_threshold_n!r} (a push that starts Driving is a grip too)"
            )

    def reset(self, levels: DampingLevels) -> float:
        self._levels = levels
        self.phase = 0
        self._above_since = math.inf
        return levels.med_ns_per_m

    def update(self, t: float, row: np.ndarray, cues: Cues) -> float:
        fh = row[_FH]
        force = math.sqrt(float(fh[0] * fh[0] + fh[1] * fh[1] + fh[2] * fh[2]))
        if self.phase == 0:
            if force >= self.grip_threshold_n:
                self._above_since = min(self._above_since, t)
                if t - self._above_since >= self.grip_hold_s:
                    self.phase = 1
            else:
                self._above_since = math.inf
        if self.phase == 1 and cues.go_s is not None and force >= self.driving_threshold_n:
            self.phase = 2
        if self.phase in (1, 2) and row[_CONTACT] > 0:
            self.phase = 3
        levels = self._levels
        return (levels.med_ns_per_m, levels.med_ns_per_m, levels.low_ns_per_m, levels.high_ns_per_m)[self.phase]

    @property
    def expected_driving_damping(self) -> float:
        return self._levels.low_ns_per_m
