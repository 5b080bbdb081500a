"""Why the online estimate runs ahead of lambda: the detected onset of Driving against the one the estimator trained on.

The figures of ``docs/results.md`` on the estimator's lead come from this script::

    python docs/analysis/estimator_onset.py runs/B runs/C

The estimator trained on windows that start at the protocol's onset of Driving (``t_d``: zeros before it, as
``features.windows``); online they start where the detector's voted output entered Driving (the episode's onset,
``OnlinePolicy``). For every completed trial of the controller (C3 by default) the script rebuilds, from the stored
signals and the run's models, the estimate on each true-Driving step that has one, once from the detected onset
(checked against the stored ``progress_est``: the same windows, the same model) and once from ``t_d``, and prints the
mean error (estimate - lambda) of both over the pooled steps in lambda bins 0.1-0.2 ... 0.4-0.5 (docs/results.md's
measure), their R^2 over the pooled steps, and how far the detected onsets lie from ``t_d``. Runs at the models'
every-step rate without latency only (elsewhere the stored phases are not the ones the estimator saw). A few seconds
per run.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd
from sklearn.metrics import r2_score

from phri_sim.data import load_run
from phri_sim.errors import PhriSimError
from phri_sim.learning.features import ESTIMATOR_WINDOW, SAMPLE_PERIOD_S, Normalizer, estimator_features, windows
from phri_sim.learning.training import predict
from phri_sim.online import OnlineModels

DRIVING = 2
ERROR_BINS = [0.1, 0.2, 0.3, 0.4, 0.5]
_STEP = 5  # every 5th step (10 ms) of Driving: the estimate changes little between them


def _episode_onsets(phase_pred: np.ndarray) -> np.ndarray:
    """The step at which each step's Driving episode began (-1 outside Driving), by ``OnlinePolicy``'s rule: Idle or
    Tool-Attachment ends an episode, a flicker to Contact and back does not."""
    onset, current = np.full(phase_pred.size, -1), -1
    for k, p in enumerate(phase_pred):
        if p == DRIVING and current < 0:
            current = k
        elif p < DRIVING:
            current = -1
        onset[k] = current if p == DRIVING else -1
    return onset


def onset_table(run_dir: str | Path, controller: str = "C3", models: str | Path | None = None) -> pd.DataFrame:
    """One row per scored step (every 10 ms): trial_id, lam, the stored online estimate, the estimate rebuilt from
    the detected onset and from ``t_d``, and the onset's shift from ``t_d`` [steps; negative: detected early].
    ``models``: the run's models folder (default: the one its summary names, relative to the working directory)."""
    run = load_run(run_dir)
    online = run.info.get("online") or {}
    if int(online.get("update_every_steps", 1)) != 1 or int(online.get("latency_steps", 0)) != 0:
        raise PhriSimError(f"{run_dir}: models at a lower rate or with a latency; the script reads every-step runs")
    models_dir = Path(models if models is not None else run.summary.get("online", {}).get("models", "runs/A/models"))
    estimator = OnlineModels.load(models_dir).estimator
    norm = Normalizer(tuple(estimator.normalizer.mean), tuple(estimator.normalizer.std))
    trials = run.ok_trials[run.ok_trials.controller == controller]
    if trials.empty:
        raise PhriSimError(f"{run_dir}: no completed {controller} trial")
    tables = []
    for tr in trials.itertuples():
        s = run.signals(tr.trial_id)
        phase, est = s.phase.to_numpy(), s.progress_est.to_numpy(dtype=float)
        start = int(np.argmax(phase == DRIVING))
        onsets = _episode_onsets(s.phase_pred.to_numpy())
        # the estimate at step k comes from the onset in force at step k - 1 (the vote of step k follows it)
        steps = np.flatnonzero((phase == DRIVING) & np.isfinite(est))[::_STEP]
        steps = steps[onsets[steps - 1] >= 0]
        features = norm(estimator_features(s))
        rebuilt = np.full(steps.size, np.nan)
        for onset in np.unique(onsets[steps - 1]):
            here = onsets[steps - 1] == onset
            rebuilt[here] = predict(
                estimator.network, windows(features, steps[here], ESTIMATOR_WINDOW, onset), "progress"
            )
        from_t_d = predict(estimator.network, windows(features, steps, ESTIMATOR_WINDOW, start), "progress")
        tables.append(
            pd.DataFrame(
                {
                    "trial_id": tr.trial_id,
                    "lam": s.lam.to_numpy(dtype=float)[steps],
                    "online": est[steps],
                    "detected_onset": rebuilt,
                    "from_t_d": from_t_d,
                    "shift_steps": onsets[steps - 1] - start,
                }
            )
        )
    table = pd.concat(tables, ignore_index=True)
    worst = float(np.max(np.abs(table.online - table.detected_onset)))
    if worst > 1e-4:
        raise PhriSimError(f"{run_dir}: the rebuilt estimates differ from the stored ones by up to {worst:.3g}")
    return table


def print_report(name: str, table: pd.DataFrame) -> None:
    bins = pd.cut(table.lam, ERROR_BINS, right=False)
    error = pd.DataFrame(
        {col: (table[col] - table.lam).groupby(bins, observed=False).mean() for col in ("online", "from_t_d")}
    )
    first = table.groupby("trial_id").shift_steps.first()  # each trial's first scored episode
    print(f"## {name}: {table.trial_id.nunique()} trials, {len(table)} steps")
    print("mean estimate error (estimate - lambda) over the pooled steps, by lambda bin:")
    print(error.T.round(3).to_string())
    r2 = {col: r2_score(table.lam, table[col]) for col in ("online", "from_t_d")}
    print(f"R^2 over the pooled steps (every 10 ms): online {r2['online']:.3f}, from t_d {r2['from_t_d']:.3f}")
    ms = 1000 * SAMPLE_PERIOD_S * first
    print(
        f"detected onset - t_d, per trial [ms]: median {ms.median():+.0f}, quartiles {ms.quantile(0.25):+.0f} to "
        f"{ms.quantile(0.75):+.0f}; {int((first < 0).sum())} of {len(first)} detected early"
    )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path, help="online runs (B, C or a variant) at every step, no latency")
    p.add_argument("--controller", default="C3", help="the trials' controller (default C3)")
    p.add_argument("--models", type=Path, default=None, help="the runs' models (default: the folder each run names)")
    args = p.parse_args(argv)
    try:
        for run_dir in args.runs:
            print_report(str(run_dir), onset_table(run_dir, args.controller, args.models))
            print()
    except PhriSimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
