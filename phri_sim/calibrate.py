"""Calibration of the virtual subjects: ``python -m phri_sim.calibrate``.

Runs a batch of Experiment A trials (every subject, L_p, corner and IoD; ``--reps`` repetitions) and prints the
Driving statistics beside the targets of ``shared/reference/calibration.md``: duration, average and peak speed per
L_p and target size, normalized time of the peak, speed at onset and at Contact, path length over straight distance,
per subject, and each of S1-S5 beside the paper's subject it plays. The spread between subjects (the fastest and the
slowest on small targets) is that of the subjects run: with ``--subjects`` naming a few, it is not the paper's five.
See ``operators/README.md`` for how the subjects' parameters were chosen with it.
"""

from __future__ import annotations

import sys

import numpy as np
import pandas as pd

from phri_sim._cli import OneLineParser, names_list
from phri_sim.driving_stats import calibration_table, driving_trial_stats, format_calibration
from phri_sim.errors import PhriSimError
from phri_sim.experiments import load_experiment
from phri_sim.parallel import MAX_WORKERS_PER_CORE, default_workers, imap_unordered
from phri_sim.subjects import load_subjects
from phri_sim.trial import run_trial

__all__ = ["calibrate", "main"]


def _one(job):
    spec, subject = job
    result = run_trial(spec, subject)
    if result.status != "ok":
        return result.summary, None, None
    stats, profile = driving_trial_stats(result.signals, result.summary["t_d"], result.summary["t_c"])
    return result.summary, stats, profile


def calibrate(
    experiment: str = "A",
    reps: int = 1,
    seed: int = 0,
    workers: int | None = None,
    subjects: list[str] | None = None,
    progress: bool = True,
) -> tuple[pd.DataFrame, pd.DataFrame, dict]:
    """Run the calibration batch; returns (targets table, per-subject table, counts)."""
    exp = load_experiment(experiment)
    known = load_subjects()
    names = subjects or list(exp.subjects)
    unknown = [n for n in names if n not in known]
    if unknown:
        raise PhriSimError(f"unknown subjects: {', '.join(unknown)}")
    exp = exp.__class__(**{**exp.__dict__, "subjects": tuple(names), "repetitions": reps})
    specs = exp.trials(seed)
    jobs = [(spec, known[spec.subject]) for spec in specs]
    rows, profiles, failed = [], [], 0
    results = sorted(imap_unordered(_one, jobs, workers=workers, desc="calibration", unit="trial", progress=progress))
    for _, (summary, stats, profile) in results:
        if stats is None:
            failed += 1
            continue
        rows.append(
            {
                "subject": summary["subject"],
                "iod": summary["iod"],
                "lp_cm": summary["lp_cm"],
                **stats,
                "n_reaims": summary["n_reaims"],
                "hit": summary["hit"],
            }
        )
        profiles.append(profile)
    stats = pd.DataFrame(rows)
    targets, per = calibration_table(stats, np.array(profiles))
    counts = {
        "trials": len(specs),
        "failed": failed,
        "reaims": int(stats.n_reaims.sum()),
        "missed_first_touch": int((~stats.hit).sum()),
    }
    return targets, per, counts


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(prog="python -m phri_sim.calibrate", description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=1, help="repetitions per condition (default 1)")
    parser.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    parser.add_argument("--workers", type=int, default=None, help=f"processes (default {default_workers()})")
    parser.add_argument("--subjects", type=str, default=None, help="comma-separated subset (default: A's five)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar (logs, CI)")
    args = parser.parse_args(argv)
    if not 1 <= args.reps <= 100 or (args.workers is not None and args.workers < 1):
        parser.error("--reps must be in [1, 100] and --workers at least 1")
    if args.seed < 0:
        parser.error(f"--seed must be at least 0, not {args.seed}")
    cap = MAX_WORKERS_PER_CORE * default_workers()
    if args.workers is not None and args.workers > cap:
        parser.error(f"--workers {args.workers}: at most {cap} on this machine ({default_workers()} cores)")
    # "--subjects ," or "" must not be read as a subject named "" (nor fall back to all subjects)
    subjects = None if args.subjects is None else names_list(parser, "--subjects", args.subjects, "S1,S2")
    try:
        targets, per, counts = calibrate(
            "A",
            args.reps,
            args.seed,
            args.workers,
            subjects,
            progress=not args.no_progress,
        )
    except PhriSimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(format_calibration(targets, per))
    print(
        f"\n{counts['trials']} trials, {counts['failed']} failed; first touch outside the circle in "
        f"{counts['missed_first_touch']}, {counts['reaims']} re-aims in all"
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
