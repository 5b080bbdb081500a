"""The trial protocol of the paper's Experiment A, as a state machine on the testbed's clock.

Cues (what the screen shows) and ground-truth subtasks (what the subject is actually doing):

* **Idle** (0) from the start of the trial: the subject waits, hand off the handle. After ``idle_s`` the screen shows
  GRAB THE HANDLE.
* **Tool-Attachment** (1) begins at the first step at which the hand holds the handle (``t_grip``). The protocol
  shows GO ``hold_s`` = 3 s after the grip.
* **Driving** (2) begins at ``t_d``: the first step after the GO cue at which the force the subject applies exceeds
  ``driving_onset_n``. This is the paper's rule (its ideal hard-coded detector used thresholds of the human force),
  applied to the true applied force rather than the measured one: the instant the push that moves the tool is
  evident. Tool-Attachment therefore ends at that same step. At ``t_d`` the tool is typically already creeping at
  about 1 cm/s, as in the paper's data.
* **Contact** (3) begins at ``t_c``, the first step at which the drill bit touches the workpiece, wherever it
  touches; ``hit`` records whether the tip was inside the target circle then. While the bit presses inside the
  circle a progress bar shows the depth; ``t_f`` is the first step at which the depth reaches ``depth_target_m``
  (4 mm) with the progress bar shown. The screen then shows RETRACT, which ends the trial. A touch outside the circle
  shows no progress bar; the subject re-aims (counted by the subject), and the trial stays in Contact.

Every control step gets exactly one label. The ground-truth progress of Driving (eqs. 2 and 3 of the paper) is
computed from the recording by :func:`driving_progress`.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from phri_sim._checks import require_numbers
from phri_sim.errors import ConfigError
from phri_sim.human import Cues

__all__ = ["Phase", "ProtocolConfig", "TrialProtocol", "driving_progress"]


class Phase(enum.IntEnum):
    """The four subtasks, with the integer labels used in every dataset."""

    IDLE = 0
    TOOL_ATTACHMENT = 1
    DRIVING = 2
    CONTACT = 3


@dataclass(frozen=True)
class ProtocolConfig:
    """Timing and thresholds of the protocol.

    Attributes:
        idle_min_s, idle_max_s: The GRAB cue appears after a uniformly drawn time in this range [s].
        hold_s: GO appears this long after the grip [s] (the paper's 3 s).
        driving_onset_n: Applied hand force that marks the onset of Driving after GO [N].
        depth_target_m: Depth that ends the trial [m] (the paper's 4 mm).
        max_duration_s: A trial still running after this long fails with a timeout [s].
    """

    idle_min_s: float = 1.0
    idle_max_s: float = 2.0
    hold_s: float = 3.0
    driving_onset_n: float = 6.0
    depth_target_m: float = 0.004
    max_duration_s: float = 45.0

    def __post_init__(self) -> None:
        require_numbers(self)  # a string or a bool is one clear error, not a TypeError later
        if not (0.0 <= self.idle_min_s <= self.idle_max_s <= 30.0):
            raise ConfigError("need 0 <= idle_min_s <= idle_max_s <= 30 s")
        if not (0.5 <= self.hold_s <= 30.0):
            raise ConfigError("hold_s must be in [0.5, 30] s")
        if not (0.5 <= self.driving_onset_n <= 30.0):
            raise ConfigError("driving_onset_n must be in [0.5, 30] N")
        if not (0.0005 <= self.depth_target_m <= 0.02):
            raise ConfigError("depth_target_m must be in [0.5, 20] mm")
        if not (5.0 <= self.max_duration_s <= 600.0):
            raise ConfigError("max_duration_s must be in [5, 600] s")


class TrialProtocol:
    """Cues and ground-truth labels of one trial.

    Args:
        config: Protocol timing and thresholds.
        target_center_m: Centre of the target circle on the workpiece surface, world frame [m].
        target_diameter_m: Diameter of the circle [m].
        rng: The trial's random generator (draws the idle time).
        normal: Drilling direction.
    """

    def __init__(
        self,
        config: ProtocolConfig,
        target_center_m: np.ndarray,
        target_diameter_m: float,
        rng: np.random.Generator,
        normal: tuple[float, float, float] = (1.0, 0.0, 0.0),
    ) -> None:
        self.config = config
        self.cues = Cues()
        self._center = np.asarray(target_center_m, dtype=float)
        self._radius = 0.5 * float(target_diameter_m)
        self._normal = np.asarray(normal, dtype=float)
        self.idle_s = float(rng.uniform(config.idle_min_s, config.idle_max_s))
        self.phase = Phase.IDLE
        self.t_grip: float | None = None
        self.t_d: float | None = None
        self.t_c: float | None = None
        self.t_f: float | None = None
        self.hit: bool | None = None
        self.touches = 0
        self._touching = False
        self._touch_inside = False
        self._last_contact_s = -math.inf
        self.debounce_s = 0.25
        self.done = False
        self.failure: str | None = None

    def _inside(self, tip: np.ndarray) -> bool:
        lateral = tip - self._center
        lateral = lateral - self._normal * float(lateral @ self._normal)
        return float(np.linalg.norm(lateral)) <= self._radius

    def update(self, t: float, row: np.ndarray, gripping: bool, applied_force_n: float) -> Phase:
        """Advance the protocol after the step that ended with signal ``row`` at time ``t``; returns its label.

        Args:
            t: Time of the step [s].
            row: The step's signal row (``phri_sim.testbed.SIGNAL_COLUMNS``).
            gripping: Whether the subject's hand holds the handle.
            applied_force_n: Magnitude of the force the subject applied in that step [N].
        """
        cfg, cues = self.config, self.cues
        contact = row[24] > 0.0
        if cues.grab_s is None and t >= self.idle_s:
            cues.grab_s = t
        if self.phase == Phase.IDLE and gripping:
            self.phase, self.t_grip = Phase.TOOL_ATTACHMENT, t
        if self.t_grip is not None and cues.go_s is None and t >= self.t_grip + cfg.hold_s:
            cues.go_s = t
        if self.phase == Phase.TOOL_ATTACHMENT and cues.go_s is not None and applied_force_n >= cfg.driving_onset_n:
            self.phase, self.t_d = Phase.DRIVING, t
        if contact and self.phase in (Phase.IDLE, Phase.TOOL_ATTACHMENT):
            self.failure = "the tip touched the workpiece before Driving began"
            self.done = True
        # Touch episodes: the progress bar shows while the bit presses inside the circle. A touch that follows
        # another within ``debounce_s`` (the bit bouncing at contact) belongs to the same episode.
        if contact:
            if not self._touching and t - self._last_contact_s > self.debounce_s:
                self.touches += 1
                self._touch_inside = self._inside(row[2:5])
                if self.phase == Phase.DRIVING:
                    self.phase, self.t_c, self.hit = Phase.CONTACT, t, self._touch_inside
            self._last_contact_s = t
        self._touching = contact
        cues.progress_bar = contact and self._touch_inside
        if self.phase == Phase.CONTACT and cues.progress_bar and self.t_f is None and row[23] >= cfg.depth_target_m:
            self.t_f = t
            cues.retract_s = t
            self.done = True
        if not self.done and t >= cfg.max_duration_s:
            if self.phase == Phase.CONTACT:
                what = f"the target depth of {1000 * cfg.depth_target_m:g} mm not reached"
            else:
                what = f"no {Phase(self.phase + 1).name.lower().replace('_', '-')}"
            self.failure = f"timeout: {what} within {cfg.max_duration_s:g} s"
            self.done = True
        return self.phase


def driving_progress(t: np.ndarray, speed: np.ndarray, t_d: float, t_c: float) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth time progress tau (eq. 2) and trajectory progress lambda (eq. 3).

    Args:
        t: Step times [s].
        speed: Measured end-effector speed ||V|| at those steps [m/s].
        t_d: Onset of Driving [s].
        t_c: Onset of Contact [s].

    Returns:
        ``(tau, lam)``, NaN outside Driving (t_d <= t < t_c); tau rises linearly from 0 and lambda monotonically from
        0, both reaching 1 at t_c. lambda integrates the speed with the trapezoidal rule.
    """
    if not (math.isfinite(t_d) and math.isfinite(t_c) and t_c > t_d):
        raise ConfigError(f"need t_d < t_c, got t_d={t_d}, t_c={t_c}")
    t = np.asarray(t, dtype=float)
    speed = np.asarray(speed, dtype=float)
    tau = np.full(t.shape, np.nan)
    lam = np.full(t.shape, np.nan)
    driving = (t >= t_d) & (t < t_c)
    tau[driving] = (t[driving] - t_d) / (t_c - t_d)
    idx = np.flatnonzero((t >= t_d) & (t <= t_c))
    if idx.size >= 2:
        seg_t, seg_v = t[idx], speed[idx]
        length = np.concatenate([[0.0], np.cumsum(0.5 * (seg_v[1:] + seg_v[:-1]) * np.diff(seg_t))])
        total = length[-1]
        if total > 0:
            lam_seg = length / total
            inside = driving[idx]
            lam[idx[inside]] = lam_seg[inside]
    return tau, lam
