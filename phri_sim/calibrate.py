"""Calibration of the virtual subjects: ``python -m phri_sim.calibrate``.

Runs a batch of Experiment A trials (every subject, L_p, corner and IoD; ``--reps`` repetitions) and prints the
Driving statistics beside the targets of ``shared/reference/calibration.md``: duration, average and peak speed per
L_p and target size, normalized time of the peak, speed at onset and at Contact, path length over straight distance,
per subject, and each of S1-S5 beside the paper's subject it plays. The spread between subjects (the fastest and the
slowest on small targets) is that of the subjects run: with ``--subjects`` naming a few, it is not the paper's five.
See ``operators/README.md`` for how the subjects' parameters were chosen with it.
"""

from __future__ import annotations

import io
import numbers
import os
import shutil
import sys
import uuid
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from phri_sim._cli import OneLineParser, names_list
from phri_sim.data import atomic_write_bytes, atomic_write_parquet
from phri_sim.driving_stats import calibration_table, driving_trial_stats, format_calibration, subject_comparison
from phri_sim.errors import ConfigError, PhriSimError
from phri_sim.experiments import load_experiment
from phri_sim.parallel import MAX_WORKERS_PER_CORE, default_workers, imap_unordered
from phri_sim.paths import cannot_write_in, file_in_the_way
from phri_sim.subjects import load_subjects
from phri_sim.trial import run_trial

__all__ = ["CalibrationResult", "calibrate", "main", "write_calibration"]


@dataclass(frozen=True)
class CalibrationResult:
    """What a calibration batch measured.

    Attributes:
        targets: One row per calibration target (key, description, target, measured, ok, source).
        per_subject: Means per subject, IoD and L_p (duration [s], average speed [cm/s], peak time [%]).
        trials: One row per completed trial: subject, IoD, L_p [cm], corner, repetition, the Driving statistics of
            :func:`phri_sim.driving_stats.driving_trial_stats` (speeds in m/s), ``n_reaims``, ``hit`` and
            ``speed_profile`` (the time-normalized speed profile [m/s], one list per trial).
        counts: ``trials`` run, ``failed``, ``reaims`` and ``missed_first_touch``.
    """

    targets: pd.DataFrame
    per_subject: pd.DataFrame
    trials: pd.DataFrame
    counts: dict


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
) -> CalibrationResult:
    """Run the calibration batch: ``reps`` repetitions of every condition of ``experiment`` for ``subjects``.

    Raises:
        ConfigError: ``reps`` or ``seed`` out of range, ``subjects`` not a list of known names.
        PhriSimError: Every trial failed.
    """
    for key, value, lo, hi in (("reps", reps, 1, 100), ("seed", seed, 0, 2**63 - 1)):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not lo <= value <= hi:
            raise ConfigError(f"{key} must be an integer in [{lo}, {hi}], not {value!r}")
    if isinstance(subjects, str):  # "S1" would be read as the subjects S and 1
        raise ConfigError(f"subjects must be a list of names, such as [{subjects!r}], not a string")
    exp = load_experiment(experiment)
    known = load_subjects()
    names = subjects or list(exp.subjects)
    unknown = [n for n in names if n not in known]
    if unknown:
        raise ConfigError(f"unknown subjects: {', '.join(unknown)}")
    exp = exp.__class__(**{**exp.__dict__, "subjects": tuple(names), "repetitions": reps})
    specs = exp.trials(seed)
    jobs = [(spec, known[spec.subject]) for spec in specs]
    rows, profiles, failed = [], [], []
    results = sorted(imap_unordered(_one, jobs, workers=workers, desc="calibration", unit="trial", progress=progress))
    for _, (summary, stats, profile) in results:
        if stats is None:
            failed.append(summary)
            continue
        rows.append(
            {
                "subject": summary["subject"],
                "iod": summary["iod"],
                "lp_cm": summary["lp_cm"],
                "corner": summary["corner"],
                "rep": summary["rep"],
                **stats,
                "n_reaims": summary["n_reaims"],
                "hit": summary["hit"],
            }
        )
        profiles.append(profile)
    if not rows:  # nothing to compute the statistics from (a subject file whose subjects all stop, say)
        first = failed[0] if failed else {}
        raise PhriSimError(
            f"all {len(specs)} calibration trials failed, e.g. {first.get('trial_id', '?')}: "
            f"{first.get('error') or 'no reason recorded'}"
        )
    stats = pd.DataFrame(rows)
    targets, per = calibration_table(stats, np.array(profiles))
    counts = {
        "trials": len(specs),
        "failed": len(failed),
        "reaims": int(stats.n_reaims.sum()),
        "missed_first_touch": int((~stats.hit).sum()),
    }
    trials = stats.assign(speed_profile=[profile.tolist() for profile in profiles])
    return CalibrationResult(targets, per, trials, counts)


def write_calibration(result: CalibrationResult, out: str | Path) -> list[Path]:
    """Write a calibration batch to the folder ``out`` (created): ``trials.parquet`` (:attr:`CalibrationResult.trials`),
    ``targets.csv``, ``per_subject.csv``, ``comparison.csv`` (each subject beside the paper's,
    :func:`phri_sim.driving_stats.subject_comparison`) and ``driving_stats.png`` (as the paper's ``Many_Plots.png``,
    with the paper's means). The files are written together or not at all: into a hidden folder beside ``out``,
    which then takes its place (``out`` must be new or empty). Returns the paths written.

    Raises:
        OSError: A file could not be written; nothing is left behind.
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    scratch = out.with_name(f".{out.name}.{uuid.uuid4().hex}.tmp")
    scratch.mkdir()
    try:
        names = [p.name for p in _write_calibration_files(result, scratch)]
        os.replace(scratch, out)  # onto a new or empty folder: atomic, and refused onto one that holds files
    except BaseException:
        shutil.rmtree(scratch, ignore_errors=True)
        raise
    return [out / name for name in names]


def _write_calibration_files(result: CalibrationResult, out: Path) -> list[Path]:
    import matplotlib.pyplot as plt

    from phri_sim.plotting import plot_driving_stats

    paths = [atomic_write_parquet(result.trials, out / "trials.parquet")]
    for name, table in (
        ("targets", result.targets),
        ("per_subject", result.per_subject),
        ("comparison", subject_comparison(result.per_subject)),
    ):
        buffer = io.StringIO()
        table.to_csv(buffer, index=False)
        paths.append(atomic_write_bytes(out / f"{name}.csv", buffer.getvalue().encode()))
    figure = plot_driving_stats(result.trials.assign(status="ok"))
    try:
        buffer = io.BytesIO()
        figure.savefig(buffer, format="png", dpi=110)
    finally:
        plt.close(figure)
    paths.append(atomic_write_bytes(out / "driving_stats.png", buffer.getvalue()))
    return paths


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(prog="python -m phri_sim.calibrate", description=__doc__.splitlines()[0])
    parser.add_argument("--reps", type=int, default=1, help="repetitions per condition (default 1)")
    parser.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    parser.add_argument("--workers", type=int, default=None, help=f"processes (default {default_workers()})")
    parser.add_argument("--subjects", type=str, default=None, help="comma-separated subset (default: A's five)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar (logs, CI)")
    parser.add_argument(
        "--out", type=Path, default=None, help="also write the trials, tables and figure to this new or empty folder"
    )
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
    if args.out is not None:
        _check_out(parser, args.out)
    try:
        result = calibrate(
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
    except KeyboardInterrupt:
        print("interrupted: nothing written", file=sys.stderr)
        return 130
    counts = result.counts
    # The table first: a batch of many minutes is on the screen even if --out cannot be written after all.
    print(format_calibration(result.targets, result.per_subject))
    print(
        f"\n{counts['trials']} trials, {counts['failed']} failed; first touch outside the circle in "
        f"{counts['missed_first_touch']}, {counts['reaims']} re-aims in all"
    )
    if subjects is not None and set(subjects) != set(load_experiment("A").subjects):
        print(
            "note: --subjects picks other subjects than A's five: the statistics pooled over subjects, and the "
            "spread between them, are not comparable with the paper's (each subject's own row is)"
        )
    if args.out is not None:
        try:
            written = write_calibration(result, args.out)
        except OSError as exc:
            why = exc.strerror or exc
            print(f"error: --out {args.out}: not written ({why}); nothing was left there", file=sys.stderr)
            return 2
        print(f"wrote {', '.join(p.name for p in written)} in {args.out}")
    return 0


def _check_out(parser: OneLineParser, out: Path) -> None:
    """Refuse an ``--out`` the batch could not be written to, before the batch (not after it)."""
    if out.is_file() or (out.is_dir() and any(out.iterdir())):
        parser.error(f"--out {out}: not a new or empty folder (nothing is overwritten)")
    blocking = file_in_the_way(out)
    if blocking is not None:
        parser.error(f"--out {out}: {blocking} is a file, not a folder")
    # The files are written in a folder beside out (created with the folders above it if need be).
    existing = next(p for p in out.absolute().parents if p.exists())
    why = cannot_write_in(existing)
    if why:
        parser.error(f"--out {out}: cannot write in {existing} ({why})")


if __name__ == "__main__":
    raise SystemExit(main())
