"""One trial, end to end: the testbed, a virtual subject, the protocol and a damping policy on one clock.

Per 2 ms step: the subject turns its latest observation into a hand force; the testbed applies it and advances;
the protocol labels the step and shows cues; the damping policy reads the step's measurements and sets the damping
for the next step. The result holds the recorded signals with the ground-truth labels, and the trial's summary.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from phri_sim.errors import ConfigError
from phri_sim.experiments import TrialSpec
from phri_sim.human import TaskGeometry, TrialContext, VirtualSubject
from phri_sim.metrics import task_metrics
from phri_sim.policies import DampingPolicy, FixedDamping, RuleBasedDetector
from phri_sim.protocol import ProtocolConfig, TrialProtocol, driving_progress
from phri_sim.scene import home_tip_position
from phri_sim.subjects import SubjectParams
from phri_sim.testbed import SIGNAL_COLUMNS, Testbed, TestbedConfig

__all__ = ["TrialResult", "default_policy", "run_trial"]

_FHA = slice(14, 17)


@dataclass(frozen=True)
class TrialResult:
    """What a trial produced.

    Attributes:
        spec: The trial.
        status: ``"ok"`` or ``"failed"``.
        error: Why it failed ("" if it did not).
        summary: The trial's identity, times, outcome and task metrics. A run's ``trials.parquet`` adds the Driving
            statistics (average and peak speed, peak time, ...) of
            :func:`phri_sim.driving_stats.driving_trial_stats` on the signals.
        signals: One row per control step: the testbed's signals, ``phase``, ``tau``, ``lam`` (and the online
            models' outputs for B and C).
    """

    spec: TrialSpec
    status: str
    error: str
    summary: dict
    signals: pd.DataFrame = field(repr=False)


def default_policy(controller: str) -> DampingPolicy:
    """The damping policy of a controller that needs no trained model (``rule`` and ``C1``)."""
    if controller == "rule":
        return RuleBasedDetector()
    if controller == "C1":
        return FixedDamping(500.0)
    if controller in ("C2", "C3"):
        raise ConfigError(f"controller {controller!r} needs trained models: use phri_sim.online")
    raise ConfigError(f"controller {controller!r} has no built-in policy: pass the policy that runs it")


def run_trial(
    spec: TrialSpec,
    subject: SubjectParams,
    policy: DampingPolicy | None = None,
    *,
    testbed_config: TestbedConfig | None = None,
    protocol: ProtocolConfig | None = None,
    max_duration_s: float | None = None,
) -> TrialResult:
    """Run one trial and return its signals and summary; never raises for a failed trial (it is recorded).

    Args:
        spec: The trial (conditions, controller, seed).
        subject: The virtual subject.
        policy: The damping policy (default: the controller's, for ``rule`` and ``C1``).
        testbed_config: Testbed settings (the scene and the drill's spindle are always the trial's).
        protocol: Protocol timing and thresholds.
        max_duration_s: Stop after this much simulated time (a truncated trial is reported as failed); None runs
            to the end of the protocol.

    Raises:
        ConfigError: The policy returned a damping that is not a number in [1, 10000] Ns/m (a bug of the policy,
            not a failed trial), or the controller has no built-in policy and none was given.
    """
    rng = np.random.default_rng(spec.seed)
    policy = policy if policy is not None else default_policy(spec.controller)
    protocol_cfg = protocol or ProtocolConfig()
    scene = spec.scene()
    config = testbed_config or TestbedConfig(scene=scene, max_duration_s=protocol_cfg.max_duration_s + 1.0)
    levels = config.damping
    initial = policy.reset(levels)
    config = TestbedConfig(
        **{**config.__dict__, "scene": scene, "spindle": spec.spindle, "initial_damping_ns_per_m": initial}
    )
    testbed = Testbed(config, np.random.default_rng(rng.integers(1 << 63)))
    home = home_tip_position(scene.workpiece)
    surface_x = testbed.sim.workpiece_surface_x
    center = np.array([surface_x, home[1] + scene.target_offset_m[0], home[2] + scene.target_offset_m[1]])
    task = TaskGeometry(tuple(home), tuple(center), scene.target_diameter_m, spec.iod)
    context = TrialContext(
        expected_driving_damping_ns_per_m=policy.expected_driving_damping,
        depth_target_m=protocol_cfg.depth_target_m,
        dt_s=config.control_period_s,
        max_duration_s=protocol_cfg.max_duration_s + 2.0,
        drilling=scene.workpiece == "drill",
    )
    human = VirtualSubject(subject, task, context, np.random.default_rng(rng.integers(1 << 63)))
    trial = TrialProtocol(protocol_cfg, center, scene.target_diameter_m, np.random.default_rng(rng.integers(1 << 63)))
    n_max = round(protocol_cfg.max_duration_s / config.control_period_s) + 2
    phases = np.zeros(n_max, dtype=np.int8)
    error = ""
    k = 0
    row = testbed.last
    # The cue that switches the drill on, if the trial waits for one (none on the spring, none if it runs already).
    spindle_cue = spec.spindle.switch_on if testbed.has_spindle and not testbed.spindle_running else None
    while True:
        t = testbed.time_s
        force = human.act(t, row, trial.cues)
        running = testbed.step(force)
        row = testbed.last
        if not running:
            error = testbed.stop_reason.describe()
            phases[k] = trial.phase
            k += 1
            break
        fa = row[_FHA]
        phases[k] = trial.update(t, row, human.gripping, math.sqrt(float(fa @ fa)))
        k += 1
        if spindle_cue is not None and not testbed.spindle_running and _spindle_cue_shown(spindle_cue, trial.cues):
            testbed.start_spindle()
        target = policy.update(t, row, trial.cues)
        if target != testbed.damping_target_ns_per_m:
            testbed.set_damping_target(target)
        if trial.done:
            error = trial.failure or ""
            break
        if max_duration_s is not None and t >= max_duration_s:
            error = f"stopped after {max_duration_s:g} s (max_duration_s)"
            break
    signals = pd.DataFrame(testbed.recording_array()[:k].astype(np.float32), columns=list(SIGNAL_COLUMNS))
    signals["t"] = testbed.recording_array()[:k, 0]  # keep time in float64
    signals.insert(1, "phase", phases[:k])
    status = "ok" if not error and trial.t_f is not None else "failed"
    if status == "failed" and not error:
        error = "the trial ended without reaching the target depth"
    tau = lam = np.full(k, np.nan)
    if trial.t_d is not None and trial.t_c is not None:
        speed = np.linalg.norm(testbed.recording_array()[:k, 5:8], axis=1)
        tau, lam = driving_progress(signals["t"].to_numpy(), speed, trial.t_d, trial.t_c)
    signals["tau"] = tau.astype(np.float32)
    signals["lam"] = lam.astype(np.float32)
    for name, values in policy.signals(k).items():
        signals[name] = values
    summary = _summary(spec, status, error, trial, human, testbed, signals)
    summary.update(policy.trial_info(t_contact_s=summary.get("t_c", math.nan)))
    if "phase_pred" in signals:
        summary.update(online_metrics(signals, summary))
    return TrialResult(spec, status, error, summary, signals)


def _spindle_cue_shown(switch_on: str, cues) -> bool:
    """Whether the cue that switches the drill's motor on (``grab`` or ``go``) has been shown."""
    return (cues.grab_s if switch_on == "grab" else cues.go_s) is not None


def online_metrics(signals: pd.DataFrame, summary: dict) -> dict:
    """Online subtask accuracy, weighted F1 and confusion counts (every step), and the online trajectory-progress
    estimate's RMSE and R^2 over the true Driving steps where it was available (the detector said Driving)."""
    from phri_sim.metrics import accuracy, r2, rmse, weighted_f1

    truth = signals["phase"].to_numpy()
    pred = signals["phase_pred"].to_numpy()
    confusion = np.zeros((4, 4), dtype=int)
    np.add.at(confusion, (truth, pred), 1)
    out = {
        "online_accuracy": accuracy(truth, pred),
        "online_weighted_f1": weighted_f1(truth, pred),
        "online_confusion": confusion.ravel().tolist(),
    }
    est = signals["progress_est"].to_numpy(dtype=float)
    lam = signals["lam"].to_numpy(dtype=float)
    sel = (truth == 2) & np.isfinite(est) & np.isfinite(lam)
    driving = int((truth == 2).sum())
    out["estimator_coverage"] = float(sel.sum() / driving) if driving else math.nan
    out["estimator_rmse"] = rmse(lam[sel], est[sel]) if sel.sum() >= 2 else math.nan
    out["estimator_r2"] = r2(lam[sel], est[sel]) if sel.sum() >= 2 else math.nan
    t_adapt, t_c = summary.get("t_adapt", math.nan), summary.get("t_c", math.nan)
    out["adapted_before_contact"] = bool(math.isfinite(t_adapt) and math.isfinite(t_c) and t_adapt < t_c)
    out["adapt_lead_s"] = t_c - t_adapt if math.isfinite(t_adapt) and math.isfinite(t_c) else math.nan
    return out


def _summary(spec, status, error, trial, human, testbed, signals) -> dict:
    nan = math.nan
    summary = {
        **spec.identity(),
        "status": status,
        "error": error,
        "t_grip": trial.t_grip if trial.t_grip is not None else nan,
        "t_d": trial.t_d if trial.t_d is not None else nan,
        "t_c": trial.t_c if trial.t_c is not None else nan,
        "t_f": trial.t_f if trial.t_f is not None else nan,
        "hit": bool(trial.hit) if trial.hit is not None else False,
        "n_reaims": human.n_reaims,
        "n_replans": human.n_replans,
        "duration_s": float(signals["t"].iloc[-1]) if len(signals) else 0.0,
        "steps": len(signals),
    }
    metrics = {"fh_avg_n": nan, "v_avg_mps": nan, "effort_j": nan, "osc_peak": nan}
    if status == "ok":
        t = signals["t"].to_numpy()
        fh = signals[["fh_x", "fh_y", "fh_z"]].to_numpy(dtype=float)
        v = signals[["vx", "vy", "vz"]].to_numpy(dtype=float)
        # The oscillation is the velocity along the drilling direction, the subject's task normal.
        metrics = task_metrics(t, fh, v, trial.t_d, trial.t_c, trial.t_f, axis=human.task.normal).as_dict()
    summary.update(metrics)
    summary["driving_s"] = summary["t_c"] - summary["t_d"]
    summary["contact_s"] = summary["t_f"] - summary["t_c"]
    return summary
