"""The admittance controller of the paper's eq. (1) and its damping schedule.

Per translational DOF, ``Y(s) = V_ref(s) / F_int(s) = 1 / (m s + b)``. Discretized exactly with a zero-order hold on
F_int at the control period dt:

    v[k+1] = a v[k] + (1 - a) / b * F[k],     a = exp(-b dt / m)

which is what :func:`zoh_coefficients` returns and what the 500 Hz loop applies (with ``b`` re-read every step, since
the schedule may change it). The damping moves between levels along a cubic with zero slope at both ends over
``t_w`` (the paper's 200 ms): :class:`DampingSchedule`.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from phri_sim._checks import require_numbers
from phri_sim.errors import ConfigError

__all__ = [
    "DAMPING_RANGE_NS_PER_M",
    "DampingLevels",
    "DampingSchedule",
    "cubic_blend",
    "is_damping",
    "zoh_coefficients",
]

DAMPING_RANGE_NS_PER_M = (1.0, 10_000.0)
"""The dampings a level, a target or a fixed controller may take [Ns/m]."""


def is_damping(value) -> bool:
    """Whether ``value`` is a damping in :data:`DAMPING_RANGE_NS_PER_M`: a real number (a 0-d array counts, as
    ``np.where`` returns; a bool, NaN or None does not)."""
    if isinstance(value, np.ndarray) and value.ndim == 0:
        value = value[()]
    lo, hi = DAMPING_RANGE_NS_PER_M
    return isinstance(value, numbers.Real) and not isinstance(value, bool | np.bool_) and lo <= value <= hi


@dataclass(frozen=True)
class DampingLevels:
    """The three damping values of the paper, in [Ns/m]."""

    low_ns_per_m: float = 100.0
    med_ns_per_m: float = 300.0
    high_ns_per_m: float = 500.0

    def __post_init__(self) -> None:
        require_numbers(self)  # a string or a bool is one clear error, not a TypeError later
        for name in ("low_ns_per_m", "med_ns_per_m", "high_ns_per_m"):
            value = getattr(self, name)
            if not is_damping(value):
                raise ConfigError(f"{name}={value} must be in [1, 10000] Ns/m")
        if not (self.low_ns_per_m <= self.med_ns_per_m <= self.high_ns_per_m):
            raise ConfigError(
                f"damping levels must be ordered low <= med <= high, got {self.low_ns_per_m:g}, "
                f"{self.med_ns_per_m:g}, {self.high_ns_per_m:g} Ns/m"
            )


def zoh_coefficients(mass_kg: float, damping_ns_per_m: float, dt_s: float) -> tuple[float, float]:
    """Exact zero-order-hold discretization of 1/(m s + b).

    Args:
        mass_kg: Admittance mass m in [kg].
        damping_ns_per_m: Admittance damping b in [Ns/m].
        dt_s: Control period in [s].

    Returns:
        ``(a, g)`` with ``v[k+1] = a v[k] + g F[k]``; ``a = exp(-b dt/m)``, ``g = (1 - a)/b`` in [m/(N s)].
    """
    if not all(math.isfinite(v) and v > 0 for v in (mass_kg, damping_ns_per_m, dt_s)):  # NaN passes "<= 0"
        raise ConfigError("mass, damping and dt must be finite and positive")
    a = math.exp(-damping_ns_per_m * dt_s / mass_kg)
    return a, (1.0 - a) / damping_ns_per_m


def cubic_blend(s: float) -> float:
    """The cubic 3 s^2 - 2 s^3 on [0, 1]: 0 -> 1 with zero slope at both ends; clamped outside."""
    if s <= 0.0:
        return 0.0
    if s >= 1.0:
        return 1.0
    return s * s * (3.0 - 2.0 * s)


class DampingSchedule:
    """Damping b(t) that moves to each new target along the cubic over ``transition_s``.

    A new target set while a transition runs starts from the value reached at that instant, so b(t) stays
    continuous.

    Args:
        initial_ns_per_m: b at t = 0 in [Ns/m].
        transition_s: Duration t_w of each change in [s] (the paper's 0.2 s).
    """

    def __init__(self, initial_ns_per_m: float, transition_s: float = 0.2) -> None:
        if not is_damping(initial_ns_per_m):  # DampingLevels' and FixedDamping's range; NaN and None fail too
            raise ConfigError(f"initial damping {initial_ns_per_m!r} must be a number in [1, 10000] Ns/m")
        if not (0.0 <= transition_s <= 5.0):
            raise ConfigError(f"transition_s={transition_s} must be in [0, 5] s")
        self.transition_s = float(transition_s)
        self._start_value = float(initial_ns_per_m)
        self._target = float(initial_ns_per_m)
        self._t_start = -math.inf

    @property
    def target_ns_per_m(self) -> float:
        """The damping the schedule is moving to (or holds)."""
        return self._target

    def set_target(self, target_ns_per_m: float, t_s: float) -> None:
        """Start moving to ``target_ns_per_m`` at time ``t_s`` [s]; a no-op if it is already the target.

        A new target during a transition starts a full cubic from the present value: b stays continuous, its rate
        restarts from zero (the paper does not say how a change that interrupts another is blended).
        """
        if target_ns_per_m == self._target:
            return
        if not is_damping(target_ns_per_m):  # DampingLevels' and FixedDamping's range; NaN and None fail too
            raise ConfigError(f"damping target {target_ns_per_m!r} must be a number in [1, 10000] Ns/m")
        self._start_value = self.value(t_s)
        self._target = float(target_ns_per_m)
        self._t_start = float(t_s)

    def value(self, t_s: float) -> float:
        """b(t) in [Ns/m]."""
        if self.transition_s == 0.0:
            return self._target if t_s >= self._t_start else self._start_value
        s = (t_s - self._t_start) / self.transition_s
        return self._start_value + (self._target - self._start_value) * cubic_blend(s)
