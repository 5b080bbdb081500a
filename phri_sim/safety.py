"""Protective stops, as on a collaborative robot.

A stop is never silent and never a crash: the testbed freezes the robot (velocity reference zero, joint references
held at the measured position), stops the trial, and reports a :class:`StopReason` with a message.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

from phri_sim._checks import require_numbers
from phri_sim.errors import ConfigError

__all__ = ["SafetyLimits", "StopReason"]


class StopReason(enum.IntEnum):
    """Why the robot made a protective stop (0: it did not)."""

    NONE = 0
    HAND_FORCE = 1
    ENVIRONMENT_FORCE = 2
    SPEED = 3
    JOINT_LIMIT = 4
    NON_FINITE = 5
    DIVERGING = 6
    SIMULATOR_WARNING = 7
    ARM_COLLISION = 8

    def describe(self) -> str:
        return _DESCRIPTIONS[self]


_DESCRIPTIONS = {
    StopReason.NONE: "no stop",
    StopReason.HAND_FORCE: "protective stop: excessive hand force",
    StopReason.ENVIRONMENT_FORCE: "protective stop: excessive tool force",
    StopReason.SPEED: "protective stop: end-effector speed above the hand-guiding limit",
    StopReason.JOINT_LIMIT: "protective stop: a joint approached its limit",
    StopReason.NON_FINITE: "protective stop: non-finite state",
    StopReason.DIVERGING: "protective stop: diverging joint velocity",
    StopReason.SIMULATOR_WARNING: "protective stop: MuJoCo reported a warning",
    StopReason.ARM_COLLISION: "protective stop: the arm touched the workpiece",
}


@dataclass(frozen=True)
class SafetyLimits:
    """Thresholds of the protective stops.

    Attributes:
        max_hand_force_n: Largest admissible measured hand force magnitude, in [N].
        max_env_force_n: Largest admissible measured tool (environment) force magnitude, in [N].
        max_speed_m_per_s: Hand-guiding speed limit of the end-effector, in [m/s].
        joint_limit_margin_rad: Stop when a joint comes this close to its range, in [rad].
        max_joint_speed_factor: Stop when a joint moves faster than this factor times its rated velocity.
    """

    max_hand_force_n: float = 150.0
    max_env_force_n: float = 250.0
    max_speed_m_per_s: float = 0.25
    joint_limit_margin_rad: float = math.radians(3.0)
    max_joint_speed_factor: float = 1.2

    def __post_init__(self) -> None:
        require_numbers(self)  # a string or a bool is one clear error, not a TypeError later
        for name, lo, hi in (
            ("max_hand_force_n", 1.0, 2000.0),
            ("max_env_force_n", 1.0, 5000.0),
            ("max_speed_m_per_s", 0.01, 2.0),
            ("joint_limit_margin_rad", 0.0, 0.5),
            ("max_joint_speed_factor", 1.0, 10.0),
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and lo <= value <= hi):
                raise ConfigError(f"safety {name}={value} is outside [{lo}, {hi}]")
