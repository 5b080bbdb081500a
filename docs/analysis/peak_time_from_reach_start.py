"""When Driving's speed peaks, counted from the onset of Driving and from the subject's own start of the reach.

The figures of ``docs/results.md`` and ``operators/README.md`` on the peak-time pattern come from this script::

    python docs/analysis/peak_time_from_reach_start.py runs/A

Driving begins, in the data, when the hand force passes the hard-coded detector's threshold (``t_d``); the subject
starts its planned reach earlier (``VirtualSubject.t_move``), which no run stores. The script simulates a
collection run's completed trials again, with the run's seeds, reads ``t_move`` off each trial's subject and checks
that every trial's ``t_d`` is the stored one (same code, same seeds: the same trial). It prints, per target size and
L_p, the means over trials of: the durations of Driving and of the reach (from its start to Contact), the onset's lag
behind the reach's start, the time of the peak speed after the onset and after the reach's start [s], and the peak's
share [%] of Driving and of the reach; then, per subject and target size, how much later that share is at the largest
L_p than at the smallest. About 4 minutes for Experiment A's 800 trials on 2 cores.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

import phri_sim.trial
from phri_sim.data import load_run
from phri_sim.errors import PhriSimError
from phri_sim.experiments import load_experiment
from phri_sim.parallel import imap_unordered
from phri_sim.subjects import load_subjects

_SUBJECTS: list = []  # the subject of the trial being run, in each worker process


class _RecordedSubject(phri_sim.trial.VirtualSubject):
    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        _SUBJECTS[:] = [self]


def _record_subjects() -> None:
    phri_sim.trial.VirtualSubject = _RecordedSubject  # run_trial builds its subject from this name


def _one(job) -> dict:
    spec, params = job
    result = phri_sim.trial.run_trial(spec, params)
    s, sig = result.summary, result.signals
    t = np.asarray(sig["t"])
    speed = np.linalg.norm(np.column_stack([sig["vx"], sig["vy"], sig["vz"]]), axis=1)
    driving = (t >= s["t_d"]) & (t <= s["t_c"])
    t_peak = float(t[driving][np.argmax(speed[driving])])
    t_move = _SUBJECTS[0].t_move
    return {"trial_id": spec.trial_id, "t_d": s["t_d"], "t_c": s["t_c"], "t_move": t_move, "t_peak": t_peak}


def reach_start_table(run_dir: str | Path, workers: int = 2, limit: int | None = None) -> pd.DataFrame:
    """One row per completed trial of the collection run in ``run_dir`` (the first ``limit`` if given): subject,
    IoD, L_p, ``t_d``, ``t_c``, ``t_move`` and ``t_peak`` in [s].

    Raises:
        PhriSimError: The run is not a collection under the hard-coded rule, or a trial simulated again differs
            from the stored one (another version of the code).
    """
    run = load_run(run_dir)
    ok = run.ok_trials
    if ok.empty or set(ok.controller) != {"rule"}:
        raise PhriSimError(f"{run_dir}: needs completed trials under the hard-coded rule (an Experiment A run)")
    experiment = load_experiment(str(run.info["experiment"]))
    experiment = experiment.quick() if run.info.get("quick") else experiment
    wanted = list(ok.trial_id)[:limit]
    specs = {s.trial_id: s for s in experiment.trials(int(run.info["seed"]))}
    subjects = load_subjects()
    jobs = [(specs[i], subjects[specs[i].subject]) for i in wanted]
    rows = [row for _, row in imap_unordered(_one, jobs, workers=workers, initializer=_record_subjects, desc="trials")]
    table = pd.DataFrame(rows).set_index("trial_id").loc[wanted]
    stored = ok.set_index("trial_id").loc[wanted]
    if not np.allclose(table.t_d, stored.t_d):
        raise PhriSimError(f"{run_dir}: the trials simulated again differ from the stored ones (another version?)")
    return stored[["subject", "iod", "lp_cm"]].join(table).reset_index()


def summarize(table: pd.DataFrame) -> tuple[pd.DataFrame, pd.Series]:
    """Means per (IoD, L_p) of the times and shares above, and the per-subject shift of the reach's peak share."""
    d = table.assign(
        driving_s=table.t_c - table.t_d,
        reach_s=table.t_c - table.t_move,
        onset_lag_s=table.t_d - table.t_move,
        peak_after_onset_s=table.t_peak - table.t_d,
        peak_after_reach_start_s=table.t_peak - table.t_move,
    )
    d["peak_share_of_driving_pct"] = 100 * d.peak_after_onset_s / d.driving_s
    d["peak_share_of_reach_pct"] = 100 * d.peak_after_reach_start_s / d.reach_s
    columns = [c for c in d.columns if c.endswith(("_s", "_pct"))]
    means = d.groupby(["iod", "lp_cm"])[columns].mean()
    per = d.groupby(["subject", "iod", "lp_cm"]).peak_share_of_reach_pct.mean().unstack()
    shift = (per[per.columns.max()] - per[per.columns.min()]).rename("reach share later at the largest L_p [points]")
    return means, shift


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", type=Path, help="an Experiment A run folder (e.g. runs/A)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--limit", type=int, default=None, help="only the first N completed trials")
    args = p.parse_args(argv)
    try:
        table = reach_start_table(args.run, args.workers, args.limit)
    except PhriSimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    means, shift = summarize(table)
    with pd.option_context("display.width", 200, "display.max_columns", 20):
        print(f"{len(table)} trials of {args.run}\n\n{means.round(2)}\n\n{shift.round(1)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
