"""Virtual subjects: named parameter sets of the human model, and the population they are drawn from.

A subject is a :class:`SubjectParams`: how fast it reacts, plans and moves, how its hand and arm behave, how noisy
its force is and how it pushes in Contact. The five subjects of Experiment A and the three of Experiments B and C are
stored in ``operators/subjects.toml``; the population model that generated the latter (and that can sample new
subjects) is in ``operators/population.toml``. What each parameter does is documented on the field; how the values
were chosen is in ``operators/README.md``.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from phri_sim.errors import ConfigError
from phri_sim.paths import operators_dir

__all__ = ["Population", "SubjectParams", "load_population", "load_subjects", "subject", "to_toml"]


@dataclass(frozen=True)
class SubjectParams:
    """Parameters of one virtual subject. Units are in the field names.

    Timing
        rt_grab_s: Mean reaction time to the GRAB THE HANDLE cue.
        reach_s: Time to reach the handle and close the grip after reacting.
        rt_go_s: Mean reaction time to the GO cue (until the push starts).
        rt_sd_s: Trial-to-trial standard deviation of every reaction time.
        contact_perception_s: Delay between the tip touching the workpiece and the subject's reaction to it.
        miss_perception_s: Delay until the subject sees that a touch landed outside the circle.
    Driving plan (the subject's intended tip motion from home to an aim point inside the target)
        duration_base_s: Planned Driving duration at IoD 3 and a straight distance of 0.2 m.
        duration_per_bit_s: Extra planned duration per bit of index of difficulty.
        duration_per_m_s: Extra planned duration per metre of straight distance.
        duration_cv: Coefficient of variation of the planned duration across trials.
        profile_rise: Exponent a of the primary movement's position profile, the regularized incomplete beta function
            I_s(a, b) (speed proportional to s^(a-1) (1-s)^(b-1)); a = b = 3 is exactly the minimum-jerk profile
            10 s^3 - 15 s^4 + 6 s^5.
        profile_decay: Exponent b at IoD 3; b > a puts the speed peak early (at (a-1)/(a+b-2) of the primary
            movement) and stretches the deceleration. Each trial draws b no lower than its a (the deceleration is
            never the shorter part): a subject whose mean b lies below its a (S4 at IoD 3) moves with a symmetric
            primary profile in most of those trials.
        profile_decay_per_bit: Increase of b per bit of IoD (small targets: earlier peak, longer deceleration).
        profile_decay_per_m: Increase of b per metre of the primary movement's straight distance (from the start of
            the reach to where the slow final approach takes over) beyond 0.2 m: a longer reach peaks earlier in its
            course. Without it the peak's share of Driving grew with L_p two to three times as much as in the
            paper's subjects (operators/README.md). Negative below 0.2 m; b stays no lower than a.
        profile_sd: Trial-to-trial standard deviation of both exponents.
        primary_fraction: Share of the distance to the approach point covered by the primary movement.
        primary_time_fraction: Share of the planned duration taken by the primary movement when corrective
            submovements follow it (without them, the primary movement takes 95 % of it).
        endpoint_error: Standard deviation of the primary movement's endpoint error, as a share of the distance.
        curvature: Amplitude of the path's sideways bow, as a share of the distance.
        curvature_angle_rad: Preferred direction of the bow around the movement axis (0: towards +z).
        curvature_angle_sd_rad: Trial-to-trial spread of that direction.
        corrections_base: Mean number of corrective submovements at IoD 3 (Poisson).
        corrections_per_bit: Extra corrective submovements per bit of IoD.
        approach_speed_large_mps: Speed of the final slow approach to the surface for a large target (IoD 3).
        approach_speed_small_mps: The same for a small target (IoD 5); interpolated in between.
        approach_start_fraction: When the slow approach along the surface normal blends in, as a share of the
            planned duration; it runs in parallel with the rest of the movement until Contact.
        aim_scatter: Standard deviation of the aim point around the target centre, as a share of its radius.
        visual_gain_per_s: Gain of the visual correction of the lateral tip error in the late movement.
        alignment_distance_m: Within this distance of the surface the subject checks that the tip is over the aim ...
        alignment_tolerance: ... within this share of the target's radius; if not, it holds the approach and lines
            the tip up first (released at 60 % of the tolerance).
    Hand and arm
        hand_stiffness_n_per_m: Stiffness of the hand around the intended motion.
        hand_damping_ns_per_m: Damping of the hand around the intended motion.
        arm_mass_kg: Mass of the forearm and hand moving with the handle.
        feedforward_gain: How much of the internal model's force the subject applies (1: all of it).
        mass_estimate_kg: The subject's estimate of the robot's (admittance) mass.
        damping_adapt_s: Time constant with which the estimate of the robot's damping follows what is felt.
        damping_slowdown_exponent: Planned duration scales with (expected damping / 100 Ns/m) to this power, and the
            final approach speed with its inverse; when the damping felt rises above the one the plan was made for
            (as when C3 adapts), the subject slows its progress along the plan by the same law.
        damping_jnd: The rise of the felt damping over the plan's that the subject notices (a Weber fraction; about
            0.34 for viscosity, Jones and Hunter 1993).
        heaviness_tau_s: Time over which the subject integrates the felt damping before it slows down.
        max_force_n: Largest force the subject applies.
        muscle_tau_s: Time constant of the neuromuscular activation: forces follow the motor command with this lag.
        replan_lag_m: The subject re-plans when the tool lags this far behind the plan.
    Force noise
        sdn_fraction: Signal-dependent noise, standard deviation as a share of the commanded force (the muscle's
            activation lag halves it at the handle).
        tremor_rms_n: RMS of the physiological tremor (8-12 Hz band) in the motor command [N]; the activation lag
            leaves about a quarter of it at the handle.
        drift_std_n: Standard deviation of the slow force drift.
        drift_tau_s: Correlation time of the drift.
    Tool-Attachment
        grip_peak_n: Peak of the force transient when the hand closes on the handle.
        grip_tau_s: Decay time of that transient.
    Contact
        push_speed_mps: Planned penetration speed while pushing to the target depth.
        push_overshoot_m: How far beyond the target depth the subject aims.
        stiffness_prior_n_per_m: The subject's expectation of the workpiece's stiffness at first touch.
        stiffness_adapt_s: Time constant with which that expectation follows what is felt.
    """

    name: str = "reference"
    rt_grab_s: float = 0.45
    reach_s: float = 0.7
    rt_go_s: float = 0.32
    rt_sd_s: float = 0.06
    contact_perception_s: float = 0.09
    miss_perception_s: float = 0.35
    duration_base_s: float = 4.2
    duration_per_bit_s: float = 0.8
    duration_per_m_s: float = 13.0
    duration_cv: float = 0.12
    profile_rise: float = 2.6
    profile_decay: float = 3.3
    profile_decay_per_bit: float = 0.0
    profile_decay_per_m: float = 16.0
    profile_sd: float = 0.2
    primary_fraction: float = 0.88
    primary_time_fraction: float = 0.8
    endpoint_error: float = 0.04
    curvature: float = 0.05
    curvature_angle_rad: float = 1.2
    curvature_angle_sd_rad: float = 0.6
    corrections_base: float = 0.6
    corrections_per_bit: float = 0.5
    approach_speed_large_mps: float = 0.022
    approach_speed_small_mps: float = 0.013
    approach_start_fraction: float = 0.4
    aim_scatter: float = 0.35
    visual_gain_per_s: float = 4.0
    alignment_distance_m: float = 0.01
    alignment_tolerance: float = 0.5
    hand_stiffness_n_per_m: float = 500.0
    hand_damping_ns_per_m: float = 25.0
    arm_mass_kg: float = 1.0
    feedforward_gain: float = 0.9
    mass_estimate_kg: float = 45.0
    damping_adapt_s: float = 0.35
    damping_slowdown_exponent: float = 0.25
    damping_jnd: float = 0.34
    heaviness_tau_s: float = 0.5
    max_force_n: float = 45.0
    muscle_tau_s: float = 0.05
    replan_lag_m: float = 0.03
    sdn_fraction: float = 0.03
    tremor_rms_n: float = 0.15
    drift_std_n: float = 0.3
    drift_tau_s: float = 1.5
    grip_peak_n: float = 3.0
    grip_tau_s: float = 0.25
    push_speed_mps: float = 0.003
    push_overshoot_m: float = 0.0015
    stiffness_prior_n_per_m: float = 6000.0
    stiffness_adapt_s: float = 0.4

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name:
            raise ConfigError("a subject needs a non-empty name")
        for field_name, (lo, hi) in _RANGES.items():
            value = getattr(self, field_name)
            bad_type = isinstance(value, bool) or not isinstance(value, int | float)
            if bad_type or not math.isfinite(value) or not (lo <= value <= hi):
                raise ConfigError(f"subject {self.name!r}: {field_name}={value!r} is outside [{lo}, {hi}]")
        if self.approach_speed_small_mps > self.approach_speed_large_mps:
            raise ConfigError(
                f"subject {self.name!r}: the approach to a small target cannot be faster than a large one"
            )

    def approach_speed_mps(self, iod: float) -> float:
        """Final approach speed for a target of index of difficulty ``iod`` (linear in IoD between 3 and 5)."""
        s = min(max((iod - 3.0) / 2.0, 0.0), 1.0)
        return self.approach_speed_large_mps + s * (self.approach_speed_small_mps - self.approach_speed_large_mps)

    def damping_slowdown(self, damping_ns_per_m: float, reference_ns_per_m: float = 100.0) -> float:
        """How much slower the subject moves under ``damping_ns_per_m`` than under ``reference_ns_per_m`` [Ns/m].

        Above 1 when the damping is higher than the reference. One law for the planned duration, the final approach
        speed and the pace along a plan once the robot turns heavier than planned.
        """
        return (max(damping_ns_per_m, 1.0) / max(reference_ns_per_m, 1.0)) ** self.damping_slowdown_exponent

    def planned_duration_s(self, iod: float, distance_m: float) -> float:
        """Mean planned Driving duration for a target of ``iod`` at straight distance ``distance_m``."""
        return self.duration_base_s + self.duration_per_bit_s * (iod - 3.0) + self.duration_per_m_s * (distance_m - 0.2)


# Admissible range of every numeric parameter: wide enough for any plausible person, narrow enough to catch typos.
_RANGES: dict[str, tuple[float, float]] = {
    "rt_grab_s": (0.1, 2.0),
    "reach_s": (0.2, 3.0),
    "rt_go_s": (0.1, 1.5),
    "rt_sd_s": (0.0, 0.5),
    "contact_perception_s": (0.02, 0.5),
    "miss_perception_s": (0.05, 1.5),
    "duration_base_s": (1.0, 15.0),
    "duration_per_bit_s": (0.0, 5.0),
    "duration_per_m_s": (0.0, 60.0),
    "duration_cv": (0.0, 0.5),
    "profile_rise": (1.5, 5.0),
    "profile_decay": (1.5, 8.0),
    "profile_decay_per_bit": (0.0, 3.0),
    "profile_decay_per_m": (0.0, 60.0),
    "profile_sd": (0.0, 1.0),
    "primary_fraction": (0.6, 1.0),  # the ranges the per-movement draws are clipped to (human.py)
    "primary_time_fraction": (0.4, 0.95),
    "endpoint_error": (0.0, 0.2),
    "curvature": (0.0, 0.3),
    "curvature_angle_rad": (-2 * math.pi, 2 * math.pi),
    "curvature_angle_sd_rad": (0.0, math.pi),
    "corrections_base": (0.0, 4.0),
    "corrections_per_bit": (0.0, 3.0),
    "approach_speed_large_mps": (0.002, 0.08),
    "approach_speed_small_mps": (0.002, 0.08),
    "approach_start_fraction": (0.1, 0.9),
    "aim_scatter": (0.0, 1.0),
    "visual_gain_per_s": (0.0, 20.0),
    "alignment_distance_m": (0.0, 0.05),
    "alignment_tolerance": (0.1, 1.0),
    "hand_stiffness_n_per_m": (20.0, 3000.0),
    "hand_damping_ns_per_m": (0.0, 300.0),
    "arm_mass_kg": (0.0, 5.0),
    "feedforward_gain": (0.0, 1.5),
    "mass_estimate_kg": (0.0, 200.0),
    "damping_adapt_s": (0.05, 3.0),
    "damping_slowdown_exponent": (0.0, 1.0),
    "damping_jnd": (0.0, 2.0),
    "heaviness_tau_s": (0.01, 5.0),
    "max_force_n": (10.0, 150.0),
    "muscle_tau_s": (0.005, 0.3),
    "replan_lag_m": (0.005, 0.2),
    "sdn_fraction": (0.0, 0.3),
    "tremor_rms_n": (0.0, 2.0),
    "drift_std_n": (0.0, 3.0),
    "drift_tau_s": (0.1, 10.0),
    "grip_peak_n": (0.0, 15.0),
    "grip_tau_s": (0.02, 2.0),
    "push_speed_mps": (0.0005, 0.02),
    "push_overshoot_m": (0.0, 0.01),
    "stiffness_prior_n_per_m": (500.0, 100000.0),
    "stiffness_adapt_s": (0.05, 3.0),
}
_NUMERIC_FIELDS = tuple(_RANGES)
assert set(_NUMERIC_FIELDS) == {f.name for f in dataclasses.fields(SubjectParams)} - {"name"}


def _read_toml(path: Path) -> dict:
    if not path.is_file():
        raise ConfigError(f"subject file not found: {path}")
    try:
        with path.open("rb") as f:
            return tomllib.load(f)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: malformed TOML: {exc}") from None


def _subject_from_table(name: str, table: dict, source: Path) -> SubjectParams:
    if not isinstance(table, dict):
        raise ConfigError(f"{source}: [{name}] must be a table of parameters")
    unknown = set(table) - set(_NUMERIC_FIELDS) - {"note"}
    if unknown:
        raise ConfigError(f"{source}: subject {name!r} has unknown parameters: {', '.join(sorted(unknown))}")
    values = {k: v for k, v in table.items() if k != "note"}
    return SubjectParams(name=name, **values)


def load_subjects(path: str | Path | None = None) -> dict[str, SubjectParams]:
    """All named subjects of ``operators/subjects.toml`` (or ``path``), by name.

    Parameters a subject does not list take the defaults of :class:`SubjectParams` (the reference subject; not the
    means of ``population.toml``, which summarize S1-S5).
    """
    source = Path(path) if path is not None else operators_dir() / "subjects.toml"
    doc = _read_toml(source)
    subjects = doc.get("subjects")
    if not isinstance(subjects, dict) or not subjects:
        raise ConfigError(f"{source}: expected a [subjects.<name>] table per subject")
    return {name: _subject_from_table(name, table, source) for name, table in subjects.items()}


def subject(name: str) -> SubjectParams:
    """One named subject from ``operators/subjects.toml``."""
    subjects = load_subjects()
    if name not in subjects:
        raise ConfigError(f"unknown subject {name!r}; known: {', '.join(subjects)}")
    return subjects[name]


@dataclass(frozen=True)
class Population:
    """The population model: each parameter independently normal (or log-normal), clipped to a range (a draw outside
    lands on the bound; the small-target approach speed is capped at the large-target one).

    Attributes:
        mean: Population mean of each parameter.
        sd: Population standard deviation of each parameter (in log space for ``log`` parameters).
        log: Parameters drawn log-normally (positive, skewed: durations, stiffnesses, noise levels).
        lo, hi: Clipping range of each parameter.
    """

    mean: dict[str, float]
    sd: dict[str, float]
    log: frozenset[str]
    lo: dict[str, float]
    hi: dict[str, float]

    def sample(self, rng: np.random.Generator, name: str) -> SubjectParams:
        """Draw a new subject (parameters not in the model keep the defaults)."""
        values: dict[str, float] = {}
        for key, mu in self.mean.items():
            sd = self.sd.get(key, 0.0)
            value = float(np.exp(rng.normal(np.log(mu), sd))) if key in self.log else float(rng.normal(mu, sd))
            values[key] = float(np.clip(value, self.lo[key], self.hi[key]))
        if values.get("approach_speed_small_mps", 0) > values.get("approach_speed_large_mps", math.inf):
            values["approach_speed_small_mps"] = values["approach_speed_large_mps"]
        return SubjectParams(name=name, **values)


def load_population(path: str | Path | None = None) -> Population:
    """The population model of ``operators/population.toml`` (or ``path``)."""
    source = Path(path) if path is not None else operators_dir() / "population.toml"
    doc = _read_toml(source)
    params = doc.get("parameters")
    if not isinstance(params, dict) or not params:
        raise ConfigError(f"{source}: expected a [parameters.<name>] table per parameter")
    mean, sd, lo, hi, log = {}, {}, {}, {}, set()
    for key, spec in params.items():
        if key not in _RANGES:
            raise ConfigError(f"{source}: unknown parameter {key!r}")
        if not isinstance(spec, dict) or "mean" not in spec or "sd" not in spec:
            raise ConfigError(f"{source}: parameter {key!r} needs 'mean' and 'sd'")
        unknown = sorted(set(spec) - {"mean", "sd", "lo", "hi", "log"})
        if unknown:
            raise ConfigError(f"{source}: parameter {key!r} has unknown keys {unknown} (mean, sd, lo, hi, log)")
        range_lo, range_hi = _RANGES[key]
        numbers_of = {"lo": range_lo, "hi": range_hi} | {k: spec[k] for k in ("mean", "sd", "lo", "hi") if k in spec}
        for k, v in numbers_of.items():
            if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
                raise ConfigError(f"{source}: parameter {key!r}: {k} must be a finite number, not {v!r}")
        mean[key], sd[key] = float(numbers_of["mean"]), float(numbers_of["sd"])
        lo[key], hi[key] = float(numbers_of["lo"]), float(numbers_of["hi"])
        if not (range_lo <= lo[key] <= mean[key] <= hi[key] <= range_hi) or sd[key] < 0:
            raise ConfigError(f"{source}: parameter {key!r} has an inconsistent mean/sd/range")
        if not isinstance(spec.get("log", False), bool):
            raise ConfigError(f"{source}: parameter {key!r}: log must be true or false, not {spec['log']!r}")
        if spec.get("log", False):
            if mean[key] <= 0:  # the draw is exp(normal(log mean, sd))
                raise ConfigError(
                    f"{source}: parameter {key!r}: log-normal, so its mean must be positive, not {mean[key]:g}"
                )
            log.add(key)
    return Population(mean=mean, sd=sd, log=frozenset(log), lo=lo, hi=hi)


def to_toml(params: SubjectParams, note: str = "") -> str:
    """The ``[subjects.<name>]`` table of a subject, listing every parameter."""
    lines = [f"[subjects.{params.name}]"]
    if note:
        lines.append(f'note = "{note}"')
    for key in _NUMERIC_FIELDS:
        lines.append(f"{key} = {float(getattr(params, key))!r}")
    return "\n".join(lines) + "\n"
