"""The figures of ``docs/results.md`` that the runs' own ``report.md`` and ``summary.json`` do not print, recomputed.

``docs/results.md`` quotes, beside the reports' figures, numbers computed from the runs'
``trials.parquet`` and ``signals/``. This script recomputes them::

    python docs/analysis/results_numbers.py --a runs/A --b runs/B --c runs/C \\
        --b-rates runs/B-rate10 runs/B-rate50 runs/B-rate100 runs/B-rate250 \\
        --b-latencies runs/B-lat50 runs/B-lat100 runs/B-lat250 \\
        --c-variants runs/C-spindle-go runs/C-spindle-grab runs/C-no-vibration runs/C-on-spring

Every option is optional; a section whose runs are not given, or whose folder does not exist, is skipped with a
note. A folder that exists but is not a finished run, or whose trials' controllers are not those of its role
(``--a``: the hard-coded rule only; ``--b``, ``--b-rates``, ``--b-latencies``: C1, C2 and C3; ``--c``,
``--c-variants``: C3 only), is an error (one line on stderr, exit 2). Medians are over the completed trials of a
controller (one value per trial) unless a line says "pooled" (summed over the steps of those trials). Steps are the
2 ms control steps of ``signals/``; "true" subtasks are the protocol's ``phase`` (0 Idle, 1 Tool-Attachment,
2 Driving, 3 Contact), "read as" the voted online subtask ``phase_pred`` as the controller received it; the
estimator's scored steps are the true-Driving steps with an estimate (as in :mod:`phri_sim.online_report`). It
prints, grouped by the page's sections:

* The virtual subjects (``--a``): median path length / straight distance; share of trials whose first touch is
  inside the target; trials re-aimed at least once, split into first-touch misses and others.
* The folds that extrapolate (``--a``, with its ``cv_results.parquet``): the Driving durations per IoD; in each L_p
  and IoD fold, the held-out trials whose Driving lasts longer than any training trial's, and the CNN-x's and the
  LSTM-x's median R^2 on those and on the others, with the Spearman correlation between a held-out trial's Driving
  duration and its R^2.
* B's rate and latency studies (``--b``, ``--b-rates``, ``--b-latencies``): under C2, the time from Contact to the
  damping reaching b_high (median over the trials that reach it, and how many); under C3, the adaptation's lead on
  Contact (median); at every rate, C3's mean estimate error (estimate - lambda) in lambda bins 0.1-0.2 ... 0.4-0.5.
* The estimator's mistiming (``--b``): under C3 and C2, lambda at the last scored step and at the first step where the
  estimate reaches its maximum threshold (medians).
* Detection at high damping (``--a``, ``--b``, ``--c``): A's highest and C1's lowest per-trial average hand force in
  Driving (eq. 6); the share of true Driving read as Contact (C1; C3 before and after the adaptation, in B and C).
* Oscillation (``--b``): the tool's speed at Contact (median per controller); the frequency of the oscillation
  metric's spectrogram maximum and the window it lies in.
* The cost of adapting early (``--b``): lambda and the estimate at C3's adaptation; under C2 and C3 the durations of
  the last quarter of the path and of Driving (medians).
* Drilling (``--c``, ``--c-variants``): Idle read as Tool-Attachment, Tool-Attachment read as Idle and Driving read
  as Contact (pooled); tool speed and hand force while drilling, mean Contact duration, median oscillation peak.
* Estimator online (``--b``, ``--c``): the share of true Driving with an estimate per controller and the share of
  C3's scored steps after the adaptation (pooled); the first estimate of the C3 trials whose Driving was detected
  early (during the hold).

Conventions taken from the code, not copied: b_high is :class:`phri_sim.admittance.DampingLevels`'s default
(``phri_sim.online_report.B_HIGH_NS_PER_M``; the runs use it), the oscillation's axis the default drilling direction of
:class:`phri_sim.human.TaskGeometry` (each trial's spectrogram maximum is checked against its stored ``osc_peak``), the
phase codes those of :class:`phri_sim.protocol.Phase`. Each completed trial's signals are read once (a few seconds for
B's 72 trials).
"""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable
from dataclasses import dataclass, fields
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.stats import spearmanr

from phri_sim.data import Run, load_run
from phri_sim.errors import ConfigError, PhriSimError
from phri_sim.figures import ROLE_CONTROLLERS
from phri_sim.human import TaskGeometry
from phri_sim.learning.cv_report import scores_by_driving_duration
from phri_sim.metrics import maximum_threshold, oscillation_spectrogram
from phri_sim.online_report import B_HIGH_NS_PER_M, total_confusion
from phri_sim.protocol import Phase
from phri_sim.testbed import CONTROL_PERIOD_S

IDLE, TOOL, DRIVING, CONTACT = (int(p) for p in (Phase.IDLE, Phase.TOOL_ATTACHMENT, Phase.DRIVING, Phase.CONTACT))
B_HIGH = B_HIGH_NS_PER_M  # the damping C2 and C3 move to in Contact [Ns/m], as the reports take it
NORMAL = np.asarray(next(f.default for f in fields(TaskGeometry) if f.name == "normal"))  # the oscillation's axis
LAST_QUARTER_FROM = 0.75  # lambda at which docs/results.md's "last quarter of the path" starts
DRILLING_DEPTH_M = 0.0005  # "the steps past 0.5 mm of depth"
ERROR_BINS = [0.1, 0.2, 0.3, 0.4, 0.5]  # lambda bins of the estimate's mean error at the rates
SIGNALS = ["t", "phase", "b", "vx", "vy", "vz", "fh_x", "fh_y", "fh_z", "fenv_x", "fenv_y", "fenv_z", "depth", "lam"]
SIGNALS += ["phase_pred", "progress_est"]  # the online runs' columns


# -- reading the runs --------------------------------------------------------------------------------------------------


@dataclass
class Online:
    """An online run (B or C), read once: its completed trials with per-trial facts from their signals, and the
    true-Driving steps of every completed trial."""

    run: Run
    trials: pd.DataFrame
    driving: pd.DataFrame

    @property
    def name(self) -> str:
        return self.run.path.name

    def of(self, controller: str) -> pd.DataFrame:
        return self.trials[self.trials.controller == controller]

    def steps_of(self, controller: str) -> pd.DataFrame:
        return self.driving[self.driving.controller == controller]

    @property
    def setting(self) -> str:
        """The run's model update rate and output latency, from ``run.json``."""
        online = self.run.info.get("online") or {}
        every, latency = int(online.get("update_every_steps", 1)), int(online.get("latency_steps", 0))
        return f"models at {1 / (every * CONTROL_PERIOD_S):g} Hz, latency {1000 * latency * CONTROL_PERIOD_S:g} ms"


def load(path: Path, role: str) -> Run:
    """The run at ``path`` for ``role`` (A, B or C).

    Raises:
        PhriSimError: It is not a finished run, or its controllers are not those of the role.
    """
    run = load_run(path)
    needed, exact, _ = ROLE_CONTROLLERS[
        role
    ]  # the figures' roles: the same runs give the same paragraphs of docs/results.md
    found = set(run.trials.controller.astype(str))
    if not (found == needed if exact else needed <= found):
        raise PhriSimError(f"{path}: its trials' controllers ({', '.join(sorted(found))}) are not those of {role}")
    if run.ok_trials.empty:
        raise PhriSimError(f"{path}: no trial completed")
    return run


def read_online(run: Run) -> Online:
    facts, steps = [], []
    for tr in run.ok_trials.itertuples():
        s = run.signals(tr.trial_id, columns=SIGNALS)
        facts.append(
            {
                "trial_id": tr.trial_id,
                **b_high_facts(s, tr),
                **adaptation_facts(s, tr),
                **contact_facts(s, tr),
                **estimator_facts(s, tr),
                **oscillation_facts(s, tr),
                **drilling_facts(s, tr),
                **early_driving_facts(s, tr),
            }
        )
        steps.append(driving_steps(s, tr))
    trials = run.ok_trials.merge(pd.DataFrame(facts), on="trial_id")
    return Online(run, trials, pd.concat(steps, ignore_index=True))


def _at(s: pd.DataFrame, t: float) -> int:
    """Position of the step at time ``t`` (the first at or after it)."""
    return int(np.searchsorted(s.t.to_numpy(), t - 1e-9))


def _speed(s: pd.DataFrame) -> np.ndarray:
    return np.linalg.norm(s[["vx", "vy", "vz"]].to_numpy(dtype=float), axis=1)


# -- per-trial facts, one function per figure family -------------------------------------------------------------------


def b_high_facts(s: pd.DataFrame, tr) -> dict:
    """Time from Contact to the first step at which the damping is at b_high (NaN if it never gets there)."""
    after = s.iloc[_at(s, tr.t_c) :]
    high = after.t[after.b.to_numpy(dtype=float) >= B_HIGH - 1e-3]
    return {"to_b_high_s": float(high.iloc[0]) - tr.t_c if len(high) else math.nan}


def adaptation_facts(s: pd.DataFrame, tr) -> dict:
    """lambda and the estimate at the step of C3's adaptation (``t_adapt``), if it came before Contact."""
    if tr.controller != "C3" or not getattr(tr, "adapted_before_contact", False):
        return {"lam_at_adapt": math.nan, "est_at_adapt": math.nan}
    row = s.iloc[_at(s, tr.t_adapt)]
    return {"lam_at_adapt": float(row.lam), "est_at_adapt": float(row.progress_est)}


def contact_facts(s: pd.DataFrame, tr) -> dict:
    """The end-effector speed at the first Contact sample (t = t_c)."""
    return {"speed_at_contact_mps": float(_speed(s.iloc[[_at(s, tr.t_c)]])[0])}


def estimator_facts(s: pd.DataFrame, tr) -> dict:
    """On the scored steps: lambda at the last one and at the first one whose estimate reaches the maximum
    threshold (``phri_sim.metrics.maximum_threshold``, where the mistiming is read); the duration from the first step
    with lambda >= 0.75 to Contact."""
    lam, est = s.lam.to_numpy(dtype=float), s.progress_est.to_numpy(dtype=float)
    scored = (s.phase.to_numpy() == DRIVING) & np.isfinite(lam) & np.isfinite(est)
    out = {"lam_last_estimate": math.nan, "lam_at_max_estimate": math.nan}
    if scored.any():
        lam_s, est_s = lam[scored], est[scored]
        out["lam_last_estimate"] = float(lam_s[-1])
        out["lam_at_max_estimate"] = float(lam_s[np.argmax(est_s >= maximum_threshold(est_s))])
    quarter = s.t[lam >= LAST_QUARTER_FROM]
    out["last_quarter_s"] = tr.t_c - float(quarter.iloc[0]) if len(quarter) else math.nan
    return out


def oscillation_facts(s: pd.DataFrame, tr) -> dict:
    """Where the oscillation metric's maximum lies in :func:`phri_sim.metrics.oscillation_spectrogram` of the
    velocity along the drilling direction over Contact: its frequency, the start of its 1 s window (from Contact)
    and the window's index; and the maximum itself, to check it against the trial's ``osc_peak``."""
    v_axis = s[["vx", "vy", "vz"]].to_numpy(dtype=float) @ NORMAL
    try:
        f, t_seg, sxx = oscillation_spectrogram(s.t.to_numpy(), v_axis, tr.t_c, tr.t_f)
    except ConfigError:  # Contact too short for a spectrogram (osc_peak is NaN then)
        return {"osc_f_hz": math.nan, "osc_window_start_s": math.nan, "osc_window": -1, "osc_max": math.nan}
    i, j = np.unravel_index(np.argmax(sxx), sxx.shape)
    half_window = t_seg[0]  # the first window starts at the first Contact sample
    return {
        "osc_f_hz": float(f[i]),
        "osc_window_start_s": float(t_seg[j] - half_window),
        "osc_window": int(j),
        "osc_max": float(sxx[i, j]),
    }


def drilling_facts(s: pd.DataFrame, tr) -> dict:
    """Medians over the Contact steps past 0.5 mm of depth: tool speed ||v||, hand force ||F_h|| (as measured), the
    tool sensor's force ||F_env|| and the feed rate d(depth)/dt."""
    deep = (s.phase.to_numpy() == CONTACT) & (s.depth.to_numpy(dtype=float) > DRILLING_DEPTH_M)
    if not deep.any():
        return dict.fromkeys(("drill_speed_mps", "drill_fh_n", "drill_fenv_n", "drill_feed_mps"), math.nan)
    feed = np.gradient(s.depth.to_numpy(dtype=float), s.t.to_numpy())
    d = s[deep]
    return {
        "drill_speed_mps": float(np.median(_speed(d))),
        "drill_fh_n": float(np.median(np.linalg.norm(d[["fh_x", "fh_y", "fh_z"]].to_numpy(dtype=float), axis=1))),
        "drill_fenv_n": float(
            np.median(np.linalg.norm(d[["fenv_x", "fenv_y", "fenv_z"]].to_numpy(dtype=float), axis=1))
        ),
        "drill_feed_mps": float(np.median(feed[deep])),
    }


def early_driving_facts(s: pd.DataFrame, tr) -> dict:
    """Whether the subtask read at the step before the true onset of Driving is Driving (its detected episode began
    during the hold), how long before ``t_d`` that episode began (it ends at a step read as Idle or Tool-Attachment,
    as in :mod:`phri_sim.online`), and the estimate at the first scored step."""
    k = _at(s, tr.t_d)
    t, pred, est = s.t.to_numpy(), s.phase_pred.to_numpy(), s.progress_est.to_numpy(dtype=float)
    early = bool(k > 0 and pred[k - 1] == DRIVING)
    not_driving = np.flatnonzero(pred[:k] < DRIVING)
    onset = not_driving[-1] + 1 if not_driving.size else 0
    scored = np.flatnonzero((s.phase.to_numpy() == DRIVING) & np.isfinite(est) & np.isfinite(s.lam.to_numpy()))
    return {
        "driving_read_early": early,
        "read_onset_lead_s": float(tr.t_d - t[onset]) if early else math.nan,
        "first_estimate": float(est[scored[0]]) if scored.size else math.nan,
    }


def driving_steps(s: pd.DataFrame, tr) -> pd.DataFrame:
    """The trial's true-Driving steps: time, lambda, estimate, subtask read, whether it is scored, and for C3 with an
    adaptation whether the step lies before or after it (as the report splits them: t < t_adapt is before)."""
    d = s[s.phase == DRIVING]
    out = pd.DataFrame(
        {
            "trial_id": tr.trial_id,
            "controller": tr.controller,
            "t": d.t.to_numpy(),
            "lam": d.lam.to_numpy(dtype=float),
            "est": d.progress_est.to_numpy(dtype=float),
            "pred": d.phase_pred.to_numpy(),
        }
    )
    out["scored"] = np.isfinite(out.lam) & np.isfinite(out.est)
    t_adapt = getattr(tr, "t_adapt", math.nan)
    has_split = tr.controller == "C3" and math.isfinite(t_adapt)
    out["split"] = np.where(out.t < t_adapt, "before", "after") if has_split else None
    return out


# -- printing ----------------------------------------------------------------------------------------------------------


def line(label: str, value: str) -> None:
    print(f"  {label}: {value}")


def _pct(x: float) -> str:
    return f"{100 * x:.1f} %" if math.isfinite(x) else "n/a"


def _of(values: pd.Series) -> str:
    return f"({values.notna().sum()} of {len(values)})"


def _share(mask: pd.Series) -> float:
    """The share of True in a boolean Series (NaN if empty)."""
    return float(mask.mean()) if len(mask) else math.nan


def _median(values: pd.Series, scale: float = 1.0, fmt: str = ".2f") -> str:
    m = values.median()
    return f"{scale * m:{fmt}}" if pd.notna(m) else "n/a"


def _range(values: pd.Series, scale: float = 1.0, fmt: str = ".2f") -> str:
    return f"{scale * values.min():{fmt}}-{scale * values.max():{fmt}}" if values.notna().any() else "n/a"


# -- the figures, one function per family ------------------------------------------------------------------------------


def subjects_paths(a: Run) -> None:
    ok = a.ok_trials
    reaimed = ok[ok.n_reaims >= 1]
    line(
        f"A, median over the {len(ok)} trials of path length / straight distance in Driving",
        f"{ok.path_ratio.median():.3f}",
    )
    line(
        "A, share of trials whose first touch is inside the target (hit)",
        f"{_pct(ok.hit.astype(bool).mean())} ({ok.hit.astype(bool).sum()} of {len(ok)})",
    )
    line(
        "A, trials re-aimed at least once (n_reaims >= 1): all, first touch outside the target, first touch inside",
        f"{len(reaimed)}, {(~reaimed.hit.astype(bool)).sum()}, {reaimed.hit.astype(bool).sum()}",
    )
    line("A, trials re-aimed more than once", f"{(ok.n_reaims > 1).sum()}")


def hand_force_extremes(a: Run | None, b: Online | None) -> None:
    if a is not None:
        line(
            "A, highest per-trial average hand force in Driving (fh_avg_n, eq. 6) [N]",
            f"{a.ok_trials.fh_avg_n.max():.2f}",
        )
    if b is not None:
        line(
            f"{b.name}, C1, lowest per-trial average hand force in Driving (fh_avg_n) [N]",
            f"{b.of('C1').fh_avg_n.min():.2f}",
        )


def extrapolating_folds(a: Run) -> None:
    if not (a.path / "cv_results.parquet").is_file():
        line("A, the folds that extrapolate", f"skipped: {a.path} has no cv_results.parquet")
        return
    ok = a.ok_trials
    for iod, g in ok.groupby("iod"):
        line(
            f"A, IoD {iod:g}: Driving duration, median and longest [s]",
            f"{g.driving_s.median():.2f}, {g.driving_s.max():.2f}",
        )
    cv = a.cv_results
    for model in ("CNN-x", "LSTM-x"):
        _extrapolating_folds_of(scores_by_driving_duration(cv, ok, model, "r2", ("lp", "iod")), model)


def _extrapolating_folds_of(table: pd.DataFrame, model: str) -> None:
    for (category, fold), held in table.groupby(["category", "fold"], sort=False):
        longer = held.outlasts
        rho = spearmanr(held.driving_s, held.value).statistic if len(held) > 2 else math.nan
        line(
            f"A, {model}, {category} fold {fold}: held-out trials whose Driving outlasts every training trial's "
            f"({held.longest_training_s.iloc[0]:.2f} s); median R^2 on those, on the others; Spearman "
            "rho(duration, R^2)",
            f"{longer.sum()} of {len(held)}; {_median(held.value[longer], fmt='.3f')}, "
            f"{_median(held.value[~longer], fmt='.3f')}; {rho:.2f}",
        )


def b_high_time(r: Online) -> None:
    t = r.of("C2").to_b_high_s
    line(
        f"{r.name} ({r.setting}), C2: time from Contact to the damping at b_high ({B_HIGH:g} Ns/m), median over the C2 "
        "trials that reach it before the trial ends [s]",
        f"{_median(t)} {_of(t)}",
    )


def adaptation_lead(r: Online) -> None:
    lead = r.of("C3").adapt_lead_s
    line(
        f"{r.name} ({r.setting}), C3: adaptation before Contact (t_c - t_adapt), median over the C3 trials with an "
        "adaptation [s]",
        f"{_median(lead)} {_of(lead)}",
    )


def adaptation_progress(r: Online) -> None:
    c3 = r.of("C3")
    lam = c3.lam_at_adapt
    line(
        f"{r.name}, C3: lambda at the adaptation (step t = t_adapt), median and range over the trials adapted before "
        "Contact",
        f"{_median(lam)}, {_range(lam)} {_of(lam)}",
    )
    line(f"{r.name}, C3: the estimate at the adaptation, median", _median(c3.est_at_adapt))


def contact_speed(r: Online) -> None:
    for c in ("C1", "C2", "C3"):
        line(
            f"{r.name}, {c}: tool speed ||v|| at the first Contact sample, median [mm/s]",
            _median(r.of(c).speed_at_contact_mps, 1000, ".1f"),
        )


def driving_read_as_contact(r: Online) -> None:
    """Pooled over the steps: the share of true Driving that the controller received as Contact."""
    for c in ("C1", "C2", "C3"):
        steps = r.steps_of(c)
        if len(steps):
            line(
                f"{r.name}, {c}: share of true-Driving steps read as Contact, pooled",
                _pct(_share(steps.pred == CONTACT)),
            )
    c3 = r.steps_of("C3")
    n = c3[c3.split.notna()].trial_id.nunique()
    for part in ("before", "after"):
        steps = c3[c3.split == part]
        line(
            f"{r.name}, C3: share of true-Driving steps {part} the adaptation (t {'<' if part == 'before' else '>='} "
            f"t_adapt) read as Contact, pooled over the {n} trials with an adaptation",
            _pct(_share(steps.pred == CONTACT)),
        )


def estimate_coverage(r: Online) -> None:
    for c in ("C1", "C2", "C3"):
        steps = r.steps_of(c)
        if len(steps):
            line(
                f"{r.name}, {c}: share of true-Driving steps with an estimate (read as Driving), pooled (mean of the "
                "trials' estimator_coverage, as report.md)",
                f"{_pct(_share(steps.scored))} ({_pct(r.of(c).estimator_coverage.mean())})",
            )
    steps = r.steps_of("C3")
    scored = steps[steps.scored & steps.split.notna()]
    line(
        f"{r.name}, C3: share of the scored steps at or after the adaptation, pooled over the trials with one",
        _pct(_share(scored.split == "after")),
    )


def approach_durations(r: Online) -> None:
    for c in ("C2", "C3"):
        g = r.of(c)
        line(
            f"{r.name}, {c}: last quarter of the path (first step with lambda >= {LAST_QUARTER_FROM:g} to Contact) "
            "and Driving (t_c - t_d), medians [s]",
            f"{_median(g.last_quarter_s)} of {_median(g.driving_s)}",
        )


def estimator_end(r: Online) -> None:
    for c in ("C3", "C2"):
        g = r.of(c)
        line(
            f"{r.name}, {c}: lambda at the last scored step, and at the first scored step where the estimate reaches "
            "its maximum threshold, medians",
            f"{_median(g.lam_last_estimate)}, {_median(g.lam_at_max_estimate)} {_of(g.lam_last_estimate)}",
        )


def oscillation_frequency(r: Online) -> None:
    mismatch = (r.trials.osc_max - r.trials.osc_peak).abs() > 1e-6 * r.trials.osc_peak.abs().max()
    if mismatch.any():
        print(f"  warning: {mismatch.sum()} trials' spectrogram maximum differs from their osc_peak")
    for c in ("C1", "C2", "C3"):
        g = r.of(c)
        line(
            f"{r.name}, {c}: frequency of the oscillation spectrogram's maximum, median [Hz]; start of its 1 s window "
            "after Contact, median [s]; share of trials whose maximum lies in the first window",
            f"{_median(g.osc_f_hz)}; {_median(g.osc_window_start_s)}; {_pct(_share(g.osc_window == 0))} "
            f"({(g.osc_window == 0).sum()} of {len(g)})",
        )


def estimate_error_bins(r: Online) -> None:
    steps = r.steps_of("C3")
    scored = steps[steps.scored]
    error = (scored.est - scored.lam).groupby(pd.cut(scored.lam, ERROR_BINS, right=False), observed=False).mean()
    line(
        f"{r.name} ({r.setting}), C3: mean estimate error (estimate - lambda) over the pooled scored steps in lambda "
        + ", ".join(f"{iv.left:g}-{iv.right:g}" for iv in error.index),
        ", ".join(f"{v:+.3f}" for v in error),
    )


def c_confusion(r: Online) -> None:
    m = total_confusion(r.run.ok_trials).astype(float)
    rows = m / m.sum(axis=1, keepdims=True)
    name = f"{r.name} ({_spindle(r.run)})"
    line(
        f"{name}: true Idle read as Tool-Attachment, pooled (share of Idle; of all steps)",
        f"{_pct(rows[IDLE, TOOL])}; {_pct(m[IDLE, TOOL] / m.sum())}",
    )
    line(f"{name}: true Idle read as Idle, pooled", _pct(rows[IDLE, IDLE]))
    line(f"{name}: true Tool-Attachment (the hold, grip to Driving onset) read as Idle, pooled", _pct(rows[TOOL, IDLE]))
    line(f"{name}: true Driving read as Contact, pooled", _pct(rows[DRIVING, CONTACT]))


def _spindle(run: Run) -> str:
    spindle = run.info.get("spindle")
    return f"drill on at {spindle.get('switch_on')}" if isinstance(spindle, dict) else "no drill"


def drilling(r: Online) -> None:
    t = r.trials
    speed = t.drill_speed_mps
    line(
        f"{r.name}: tool speed ||v|| while drilling, median over the trials of the per-trial median over the Contact "
        "steps past 0.5 mm of depth, and range of the per-trial medians [mm/s]",
        f"{_median(speed, 1000, '.1f')} ({_range(speed, 1000, '.1f')}) {_of(speed)}",
    )
    line(f"{r.name}: feed rate d(depth)/dt there, same medians [mm/s]", _median(t.drill_feed_mps, 1000, ".1f"))
    line(f"{r.name}: hand force ||F_h|| (measured) there, same medians [N]", _median(t.drill_fh_n, 1, ".1f"))
    line(f"{r.name}: tool-sensor force ||F_env|| there, same medians [N]", _median(t.drill_fenv_n, 1, ".1f"))
    line(f"{r.name}: Contact duration (t_f - t_c), mean over the trials [s]", f"{t.contact_s.mean():.2f}")
    line(f"{r.name}: oscillation peak at Contact (osc_peak), median [mm/s]", _median(t.osc_peak, 1000))


def early_driving_start(r: Online) -> None:
    c3 = r.of("C3")
    early = c3[c3.driving_read_early].sort_values("read_onset_lead_s")
    pairs = ", ".join(f"{x.read_onset_lead_s:.2f} s: {x.first_estimate:.2f}" for x in early.itertuples())
    line(
        f"{r.name}, C3: trials whose Driving was read before its true onset (read as Driving at the step before t_d), "
        "each as how long before t_d that read Driving began: the first estimate (at the first scored step)",
        f"{len(early)} of {len(c3)}" + (f" ({pairs})" if pairs else ""),
    )
    line(f"{r.name}, C3: the other trials' first estimate, median", _median(c3[~c3.driving_read_early].first_estimate))


# -- main --------------------------------------------------------------------------------------------------------------


def heading(title: str, *runs) -> bool:
    """Print a paragraph's heading; False (with a note) when none of the runs its figures need is there."""
    print(f"\n== {title} ==")
    if not any(runs):  # None, or an empty list of runs
        print("  (skipped: none of its runs is given or there)")
        return False
    return True


def print_figures(a: Run | None, b: Online | None, c: Online | None, rates, latencies, variants) -> None:
    bs, cs = [r for r in (b,) if r is not None], [r for r in (c,) if r is not None]
    if heading("The virtual subjects (A)", a):
        subjects_paths(a)
    if heading("The estimators in the folds that extrapolate (A)", a):
        extrapolating_folds(a)
    if heading("B at other model update rates and latencies (the paragraphs under their tables)", b, rates, latencies):
        for r in bs + rates:
            b_high_time(r)
            adaptation_lead(r)
            estimate_error_bins(r)
        for r in latencies:
            b_high_time(r)
    if heading("Concurrency ... mistiming (the paragraph under the B and C figures)", b):
        estimator_end(b)
    if heading("What falls short: detection at high damping in Driving", a, b, c):
        hand_force_extremes(a, b)
        for r in bs + cs:
            driving_read_as_contact(r)
    if heading("What falls short: oscillation", b):
        contact_speed(b)
        oscillation_frequency(b)
    if heading("What falls short: the cost of adapting early", b):
        adaptation_progress(b)
        approach_durations(b)
    if heading("What falls short: drilling (C)", c, variants):
        for r in cs + variants:
            c_confusion(r)
        for r in cs + variants:
            drilling(r)
    if heading("What falls short: estimator online", b, c):
        for r in bs + cs:
            estimate_coverage(r)
            early_driving_start(r)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--a", type=Path, help="Experiment A's run (e.g. runs/A)")
    p.add_argument("--b", type=Path, help="Experiment B's run (e.g. runs/B)")
    p.add_argument("--c", type=Path, help="Experiment C's run (e.g. runs/C)")
    p.add_argument("--b-rates", type=Path, nargs="*", default=[], help="B at other model update rates")
    p.add_argument("--b-latencies", type=Path, nargs="*", default=[], help="B at latencies of the models' outputs")
    p.add_argument("--c-variants", type=Path, nargs="*", default=[], help="C's sensitivity studies")
    args = p.parse_args(argv)
    try:
        a = _maybe(args.a, "A", lambda run: run)
        b = _maybe(args.b, "B", read_online)
        c = _maybe(args.c, "C", read_online)
        rates, latencies, variants = (
            [r for r in (_maybe(x, role, read_online) for x in paths) if r is not None]
            for paths, role in ((args.b_rates, "B"), (args.b_latencies, "B"), (args.c_variants, "C"))
        )
    except PhriSimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print_figures(a, b, c, rates, latencies, variants)
    return 0


def _maybe(path: Path | None, role: str, read: Callable[[Run], object]):
    """The run at ``path`` read by ``read``, or None (with a note) when no path is given or the folder is not there."""
    if path is None:
        return None
    if not path.exists():
        print(f"note: {path} is not there; its figures are skipped")
        return None
    return read(load(path, role))


if __name__ == "__main__":
    sys.exit(main())
