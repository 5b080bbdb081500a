"""Run an experiment of the paper: ``python -m phri_sim.run_experiment {A,B,C,quick}``.

* ``A``: collect the training data (800 trials; rule-based damping adaptation), cross-validate every subtask
  detector and motion estimator, and train the final models into ``DIR/models``.
* ``B``: the learned models online on the spring, three controllers (72 trials).
* ``C``: the learned models online on the drilling board, C3 (24 trials).
* ``quick``: the quick A -> B -> C chain (``--quick`` of each), ending with the report.
* any other definition in ``experiments/`` (``C-spindle-go``: C with the drill switched on at GO), or the path of a
  ``.toml`` definition: with the learned controllers run online as B and C are; named ``A`` (as ``experiments/A.toml``
  by its path), collected, cross-validated and trained as A is; otherwise collected.

Results go to ``--out`` (default ``runs/<experiment>``, or ``runs/<experiment>-quick`` with ``--quick``); see
:mod:`phri_sim.data` for what is in it. Usage errors print one line and exit with code 2.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import sys
import tempfile
from pathlib import Path

from phri_sim._cli import OneLineParser, names_list
from phri_sim.errors import ConfigError, DatasetError, PhriSimError
from phri_sim.experiments import CONTROLLERS, ExperimentDef, load_experiment
from phri_sim.parallel import BACKENDS, MAX_WORKERS_PER_CORE, default_workers
from phri_sim.paths import experiments_dir, file_in_the_way
from phri_sim.report import collection_summary, rewrite_report, update_summary
from phri_sim.runner import CollectionOptions, check_same_run, check_scenes, check_writable, collect

__all__ = ["main"]


def _parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        # The package's console script runs the same main(): name it as the user typed it.
        prog="phri-sim" if Path(sys.argv[0]).name == "phri-sim" else "python -m phri_sim.run_experiment",
        description="Run an experiment of the paper (A, B, C, the quick chain, or another definition).",
    )
    p.add_argument(
        "experiment",
        help="A, B, C, quick, another definition in experiments/ (C-spindle-go), or the path of a definition (.toml)",
    )
    p.add_argument("--quick", action="store_true", help="a small representative subset, with few epochs for A's models")
    p.add_argument("--out", type=Path, default=None, help="run directory (default runs/<experiment>[-quick])")
    p.add_argument("--seed", type=int, default=0, help="run seed (default 0)")
    p.add_argument(
        "--workers", type=int, default=None, help=f"parallel processes (default: all cores, {default_workers()})"
    )
    p.add_argument("--resume", action="store_true", help="finish an interrupted run, keeping its finished trials")
    p.add_argument("--overwrite", action="store_true", help="delete an existing run in --out first")
    p.add_argument("--rerun", type=Path, default=None, metavar="FILE.rrd", help="also write a Rerun recording")
    p.add_argument(
        "--rerun-trials",
        type=str,
        default=None,
        help="with --rerun, the trials to record: a number (the first N) or comma-separated trial ids (default 3)",
    )
    p.add_argument("--backend", choices=BACKENDS, default="local", help="local process pool (default) or Ray tasks")
    p.add_argument("--address", type=str, default=None, help="Ray cluster address (with --backend ray)")
    p.add_argument(
        "--models",
        type=Path,
        default=None,
        help="trained models for B and C (default runs/A/models, with --quick runs/A-quick/models)",
    )
    p.add_argument(
        "--skip-existing",
        action="store_true",
        help="skip stages whose results already exist in --out (collection, cross-validation, models)",
    )
    p.add_argument(
        "--update-every",
        type=int,
        default=1,
        metavar="STEPS",
        help="B and C: run the online models every STEPS control steps (default 1: at 500 Hz)",
    )
    p.add_argument(
        "--latency-steps",
        type=int,
        default=0,
        metavar="STEPS",
        help="B and C: delay the models' outputs by STEPS control steps (default 0)",
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bars")
    return p


def _default_out(experiment: str, quick: bool) -> Path:
    return Path("runs") / (f"{experiment}-quick" if quick else experiment)


def _explicit_rerun_ids(args) -> list[str] | None:
    """The trial ids of ``--rerun-trials``, or None when it gives a number of trials (a usage error for a list
    that names nothing, holds an empty id or names one twice)."""
    if re.fullmatch(r"\s*[0-9]+\s*", args.rerun_trials):  # str.isdigit() takes "²", which int() refuses
        return None
    return names_list(_parser(), "--rerun-trials", args.rerun_trials, "A-S1-L12-TL-I3-rule-r1,A-S2-L12-TL-I3-rule-r1")


def _check_rerun_trials(args, experiments) -> None:
    """Refuse unknown ``--rerun-trials`` ids before anything runs (not after a collection of many minutes)."""
    ids = args.rerun_ids
    if args.rerun is None or ids is None:
        return
    known = {spec.trial_id for experiment in experiments for spec in experiment.trials(args.seed)}
    unknown = [i for i in ids if i not in known]
    if unknown:
        raise PhriSimError(f"--rerun-trials: unknown trial ids {unknown}")


def _check_rerun_path(path: Path, recordings: list[Path]) -> None:
    """Refuse a recording path that cannot be written, before the collection (not after it): its folder is created
    and a scratch file written and removed there; and each of the ``recordings`` it gives (one per experiment in the
    quick chain) must be a ``.rrd`` name that is free or holds a recording (never a run's data file)."""
    from phri_sim.rerun_log import check_recording_path

    if path.is_dir():
        raise PhriSimError(f"--rerun {path}: is a folder; give a file name such as trials.rrd")
    for recording in recordings:
        try:
            check_recording_path(recording)
        except ConfigError as exc:
            raise PhriSimError(f"--rerun {exc}") from None
    blocking = file_in_the_way(path.parent)
    if blocking is not None:
        raise PhriSimError(f"--rerun {path}: {blocking} is a file, not a folder")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, probe = tempfile.mkstemp(dir=path.parent, prefix=".rerun-probe-")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise PhriSimError(f"--rerun {path}: cannot write there ({exc.strerror or exc})") from None


def _rerun_path(args, folder: str, quick: bool) -> Path:
    """``--rerun`` itself, or in the quick chain one recording per experiment beside it (rec-A-quick.rrd, ...)."""
    path = Path(args.rerun)
    if args.experiment != "quick":
        return path
    return path.with_name(f"{path.stem}-{_default_out(folder, quick).name}{path.suffix or '.rrd'}")


def _write_rerun(args, out: Path, experiment, folder: str, quick: bool) -> None:
    from phri_sim.data import load_run
    from phri_sim.rerun_log import write_recording

    run = load_run(out)
    ok = set(run.ok_trials.trial_id)
    ids = args.rerun_ids
    if ids is None:
        ids = list(run.ok_trials.trial_id[: int(args.rerun_trials)])
        if int(args.rerun_trials) > len(ids):
            print(f"Rerun recording: {args.rerun_trials} trials asked, {len(ids)} completed; recording those")
    else:
        here = set(run.trials.trial_id)
        ids = [i for i in ids if i in here]  # in the quick chain, this experiment's ones
        failed = [i for i in ids if i not in ok]
        if failed:
            print(f"Rerun recording: trials {failed} failed and have no signals; left out")
        ids = [i for i in ids if i in ok]
    if not ids:
        return
    specs = {s.trial_id: s for s in experiment.trials(args.seed)}
    try:
        rows = run.trials.set_index("trial_id", drop=False)
        trials = ((i, specs[i].scene(), run.signals(i), rows.loc[i].to_dict()) for i in ids)
        path = write_recording(_rerun_path(args, folder, quick), trials)
    except (OSError, RuntimeError, ConfigError) as exc:  # a full disk, the SDK failing, Rerun disabled (RERUN=off)
        raise PhriSimError(f"the Rerun recording was not written ({exc}); the run's data are kept") from None
    print(f"Rerun recording of {len(ids)} trials: {path} (open it with: rerun {path})")


def _folder(name: str) -> str:
    """The run folder's name: a definition's name (``T.v2`` -> runs/T.v2), or a ``.toml`` file's name without the
    suffix (a variant of C named "C" in its file must not land in runs/C)."""
    path = Path(str(name))
    return path.stem if path.suffix == ".toml" else path.name


def run_collection(
    args, experiment: ExperimentDef, folder: str, quick: bool, policy_factory=None, online: dict | None = None
) -> Path:
    """Collect ``experiment`` (already reduced to its quick subset when ``quick``) into its run folder; ``online``:
    the learned controllers' settings, recorded in ``run.json``."""
    name = experiment.name
    out = args.out if args.out is not None else _default_out(folder, quick)
    file_in_the_way(out)  # a path the file system cannot hold is one line, before any file in it is looked at
    options = CollectionOptions(
        seed=args.seed,
        workers=args.workers,
        backend=args.backend,
        address=args.address,
        resume=args.resume,
        overwrite=args.overwrite,
        progress=not args.no_progress,
        policy_factory=policy_factory,
        online=online,
    )
    if args.skip_existing and (out / "trials.parquet").is_file():
        check_same_run(out, experiment, options, quick)  # skipping must not pass another run off as this one
        check_writable(out)  # the report, and the stages after this one, write in it
        from phri_sim.data import load_run

        run = load_run(out)
        _refuse_no_completed_trial(name, out, run.trials)
        missing = [i for i in run.ok_trials.trial_id if not run.signals_path(i).is_file()]
        if missing:  # trials.parquet alone does not make a run complete
            raise PhriSimError(
                f"{out}: {len(missing)} completed trials have no signals file (e.g. {missing[0]}); finish the run "
                "with --resume"
            )
        print(f"Experiment {name}: collection exists in {out}, skipped (--skip-existing)")
        try:  # from the stored summary: this version's report of the data that are there
            if not rewrite_report(out):
                print(
                    f"note: {out / 'summary.json'} has no collection section: report.md left as it is", file=sys.stderr
                )
        except DatasetError as exc:  # the data are there; only the report could not be rendered again
            print(f"note: {exc}", file=sys.stderr)
    else:
        _collect_and_summarize(experiment, out, options, quick)
    if args.rerun is not None:  # from the data just collected or, with the collection skipped, those already there
        _write_rerun(args, out, experiment, folder, quick)
    return out


def _collect_and_summarize(experiment: ExperimentDef, out: Path, options: CollectionOptions, quick: bool) -> None:
    """The collection stage: the trials, the collection section of ``summary.json`` and the line that reports it."""
    name = experiment.name
    result = collect(experiment, out, options, quick=quick)
    summary = collection_summary(
        result.trials,
        result.wall_s,
        result.simulated_s,
        result.trial_wall_s,
        options.workers or default_workers(),
        result.skipped,
    )
    update_summary(out, "collection", summary, {"experiment": name, "quick": quick, "seed": options.seed})
    t = summary["trials"]
    if summary["timing"]["trials_run"] == 0:
        timing = "all kept from the run already there (--resume), none simulated"
    else:
        timing = f"wall {result.wall_s:.1f} s, real-time factor {summary['timing']['real_time_factor']:.1f}"
    print(
        f"Experiment {name}: {t['ok']} of {t['total']} trials completed, {t['failed']} failed; {timing}; "
        f"dataset in {out}"
    )
    _refuse_no_completed_trial(name, out, result.trials)


def _refuse_no_completed_trial(name: str, out: Path, trials) -> None:
    """A run with nothing to learn from or report on is not a success: an error that names the commonest reason."""
    if len(trials) and not (trials.status == "ok").any():
        reasons = trials.error.fillna("").astype(str).value_counts()
        raise PhriSimError(
            f"no trial of {name} completed (most often: {reasons.index[0][:120]!r}, {reasons.iloc[0]} trials); the "
            f"failed trials are recorded in {out / 'trials.parquet'}"
        )


def run_learning(args, out: Path, quick: bool) -> None:
    """Experiment A's offline stage: cross-validation of every model, then the final models in ``out/models``."""
    import time

    from phri_sim.data import atomic_write_parquet, load_run, read_cv_results
    from phri_sim.learning.crossval import CVConfig, cross_validate, fit_final_models, stale_final_models
    from phri_sim.learning.cv_report import cv_section
    from phri_sim.learning.dataset import load_trial_arrays
    from phri_sim.online import OnlineModels

    cfg = CVConfig.quick(args.seed) if quick else CVConfig(seed=args.seed)
    cv_path, models = out / "cv_results.parquet", out / "models"
    have_cv = cv_path.is_file()
    have_models = (models / "detector.json").is_file() and (models / "estimator.json").is_file()
    # --skip-existing skips what exists and can be used: a damaged file is made again, and says so.
    reused = None
    if args.skip_existing and have_cv:
        reused = _usable(cv_path, read_cv_results, "cross-validation results", "computing them again")
        have_cv = reused is not None
    if args.skip_existing and have_models:

        def current_models(path: Path) -> OnlineModels:
            """The models, loaded, if this version would train them so (else they are trained again)."""
            loaded = OnlineModels.load(path)
            stale = stale_final_models({"detector": loaded.detector.meta, "estimator": loaded.estimator.meta}, cfg)
            if stale:
                raise PhriSimError(f"not this version's: {stale}")
            return loaded

        have_models = _usable(models, current_models, "models", "training them again") is not None
    if args.skip_existing and have_cv and have_models:
        print(f"Experiment A: cross-validation and models exist in {out}, skipped (--skip-existing)")
        return
    run = load_run(out)
    trials = load_trial_arrays(run)
    if args.skip_existing and have_cv:
        # Reused: its timings, wall time included, are those of the run that computed it, not of this load.
        previous = run.summary.get("cross_validation", {})
        results, timings = reused, previous.get("raw_timings", [])
        cv_s = previous.get("seconds", {}).get("cv_s", float("nan"))
        print(f"Experiment A: cross-validation exists in {out}, reused (--skip-existing)")
    else:
        start = time.perf_counter()
        results, timings = cross_validate(trials, cfg, workers=args.workers, progress=not args.no_progress)
        atomic_write_parquet(results, cv_path)
        cv_s = time.perf_counter() - start
    start = time.perf_counter()
    final = fit_final_models(
        trials, cfg, models, workers=args.workers, run_info={"run": str(out), "seed": args.seed, "quick": quick}
    )
    final_s = time.perf_counter() - start
    seconds = {
        "cv_s": cv_s,
        "final_s": final_s,
        "detector_eval_ms": 2 * cfg.detector_eval_every,
        "estimator_eval_ms": 2 * cfg.estimator_eval_every,
    }
    section = cv_section(results, timings, final, seconds)
    section["raw_timings"] = timings
    section["config"] = cfg.__dict__ | {"categories": list(cfg.categories)}
    update_summary(out, "cross_validation", section)
    met = sum(t["met"] for t in section["targets"])
    print(
        f"Experiment A: cross-validation in {cv_s:.0f} s ({len(results)} metric rows), final models in "
        f"{final_s:.0f} s ({models}); {met} of {len(section['targets'])} targets met; see {out / 'report.md'}"
    )


def _usable(path: Path, load, what: str, then: str):
    """``load(path)``; None, with a line that says why and what happens ``then``, when it fails."""
    try:
        return load(path)
    except PhriSimError as exc:
        print(f"Experiment A: the {what} in {path} cannot be used ({exc}); {then} (--skip-existing)")
        return None


_MODEL_NAMES = ("detector", "estimator")
"""The two files of a models folder that B and C deploy."""


def _online_settings(args, models: Path) -> dict:
    """What ``run.json`` records of the learned controllers: the models' weights' checksums (None if they cannot be
    read: loading them then fails), the update rate and the latency."""
    from phri_sim.learning.artifacts import weights_checksums  # torch: only for the runs that deploy models

    return {
        "models_sha256": weights_checksums(models, _MODEL_NAMES),
        "update_every_steps": args.update_every,
        "latency_steps": args.latency_steps,
    }


def _check_online_settings(
    args, out: Path, experiment: ExperimentDef, quick: bool, models: Path, settings: dict
) -> None:
    """With ``--skip-existing``, refuse a run in ``out`` that is another run, or whose models were others or ran at
    another update rate or latency than asked (checked before the models are loaded). A run of an older version,
    whose ``run.json`` lacks the online settings (``settings``, from :func:`_online_settings`), is checked against
    its summary's copy of them."""
    from phri_sim.data import read_json

    file_in_the_way(out)  # a path the file system cannot hold is one line, before any file in it is looked at
    if not (args.skip_existing and (out / "trials.parquet").is_file()):
        return
    check_same_run(out, experiment, CollectionOptions(seed=args.seed, online=settings), quick)
    summary = read_json(out / "summary.json")
    online = summary.get("online", {})
    stored = online.get("online_config", {}) if isinstance(online, dict) else {}
    for key, asked in (("update_every_steps", args.update_every), ("latency_steps", args.latency_steps)):
        if key in stored and stored[key] != asked:
            raise PhriSimError(
                f"{out} was run with {key} = {stored[key]}, not {asked}: give the same option, or another --out"
            )
    # The models by their weights' checksums (a path may name them differently); unreadable ones fail at loading.
    stored_sums, asked_sums = online.get("models_sha256"), settings["models_sha256"]
    if isinstance(stored_sums, dict) and asked_sums is not None and stored_sums != asked_sums:
        raise PhriSimError(
            f"{out} was run with other models ({online.get('models')}) than those in {models}: give the same "
            "--models, or another --out"
        )


def _check_models_survive(
    args, models: Path, out: Path, where: str = "--out", fix: str = "choose another --out, or copy"
) -> None:
    """Refuse ``--overwrite`` of a run in ``out`` when the models to deploy lie in ``out/models``: it would empty
    that folder, models included, and then run every trial without them. ``where`` names ``out`` in the message,
    ``fix`` starts its advice. (``quick`` checks B's and C's folders; A's own models, its default, are the ones it
    trains again.)"""
    inside = Path(models).resolve().is_relative_to((Path(out) / "models").resolve())
    if args.overwrite and inside and (Path(out) / "run.json").exists():
        raise PhriSimError(
            f"--models {models} lies inside {where} {out}, which --overwrite empties (its models/ included): "
            f"{fix} the models elsewhere first"
        )


def run_online(args, experiment: ExperimentDef, folder: str, quick: bool) -> Path:
    """Experiment B or C (or a variant): the models from A online; then the report section."""
    from phri_sim.data import load_run
    from phri_sim.online import OnlineConfig, OnlineModels, OnlinePolicyFactory
    from phri_sim.online_report import online_section

    models = args.models if args.models is not None else _default_out("A", quick) / "models"
    settings = _online_settings(args, models)  # read once: checked here, recorded in run.json by the collection
    out = args.out if args.out is not None else _default_out(folder, quick)
    _check_online_settings(args, out, experiment, quick, models, settings)
    loaded = OnlineModels.load(models)  # fail early, with the reason and the command that makes them
    _check_models_survive(args, models, out)
    config = OnlineConfig(update_every_steps=args.update_every, latency_steps=args.latency_steps)
    factory = OnlinePolicyFactory(str(models), config)
    out = run_collection(args, experiment, folder, quick, policy_factory=factory, online=settings)
    title = experiment.name
    section = online_section(load_run(out), title, args.update_every, args.latency_steps)
    section["models"] = str(models)
    section["models_sha256"] = {n: getattr(loaded, n).meta["weights_sha256"] for n in _MODEL_NAMES}
    section["online_config"] = {
        "adaptation_threshold": config.adaptation_threshold,
        "vote_steps": config.vote_steps,
        "update_every_steps": config.update_every_steps,
        "latency_steps": config.latency_steps,
        "backend": config.backend,
    }
    update_summary(out, "online", section)
    print(
        f"Experiment {title}: online subtask accuracy {100 * section.get('accuracy', float('nan')):.1f} %, "
        f"estimator R^2 {section.get('r2', float('nan')):.3f} ({section.get('estimator_trials', 'all')} trials); "
        f"see {out / 'report.md'}"
    )
    return out


class _Terminated(KeyboardInterrupt):
    """SIGTERM, taken the way Ctrl-C is: the workers are stopped and the finished trials kept."""


def _interrupted_by_sigterm(signum, frame) -> None:
    raise _Terminated


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    if args.workers is not None and args.workers < 1:
        _parser().error("--workers must be at least 1")
    cap = MAX_WORKERS_PER_CORE * default_workers()
    if args.backend == "local" and args.workers is not None and args.workers > cap:
        _parser().error(f"--workers {args.workers}: at most {cap} on this machine ({default_workers()} cores)")
    if args.rerun_trials is not None and args.rerun is None:
        _parser().error("--rerun-trials needs --rerun FILE.rrd")
    args.rerun_trials = args.rerun_trials if args.rerun_trials is not None else "3"
    if args.resume and args.overwrite:
        _parser().error("--resume and --overwrite exclude each other")
    if args.skip_existing and args.overwrite:
        _parser().error("--skip-existing and --overwrite exclude each other")
    if args.seed < 0:
        _parser().error(f"--seed must be at least 0, not {args.seed}")
    if args.address and args.backend != "ray":
        _parser().error("--address needs --backend ray")
    if not (1 <= args.update_every <= 500) or not (0 <= args.latency_steps <= 500):
        _parser().error("--update-every must be in [1, 500] and --latency-steps in [0, 500]")
    try:
        known = sorted(p.stem for p in experiments_dir().glob("*.toml"))
    except PhriSimError as exc:  # PHRI_SIM_DATA naming no folder, say
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.experiment not in (*known, "quick") and not args.experiment.endswith(".toml"):
        _parser().error(
            f"unknown experiment {args.experiment!r}: expected {', '.join(known)}, quick or a .toml definition"
        )
    args.rerun_ids = _explicit_rerun_ids(args)  # parsed once; None: a number of trials
    if args.rerun_ids is None and int(args.rerun_trials) < 1:
        _parser().error("--rerun-trials names no trial: give a number of trials (at least 1) or trial ids")
    if args.experiment == "quick" and args.out is not None:
        _parser().error("--out does not apply to quick: it writes runs/A-quick, runs/B-quick and runs/C-quick")
    installed, previous_sigterm = False, None
    try:
        previous_sigterm = signal.signal(signal.SIGTERM, _interrupted_by_sigterm)
        installed = True
    except ValueError:  # called from another thread than the main one: leave the signal alone
        pass
    try:
        names = ("A", "B", "C") if args.experiment == "quick" else (args.experiment,)
        quick = args.quick or args.experiment == "quick"
        definitions = [load_experiment(n) for n in names]
        definitions = [d.quick() for d in definitions] if quick else definitions
        for d in definitions:
            own = [c for c in d.controllers if c not in CONTROLLERS]
            if own:
                raise PhriSimError(
                    f"experiment {d.name}: controllers {own} are not among {', '.join(CONTROLLERS)}; a controller of "
                    "your own runs from Python, with phri_sim.runner.collect and a policy factory that builds it "
                    "(README, 'Your own controller')"
                )
            if "rule" in d.controllers and set(d.controllers) & {"C2", "C3"}:
                raise PhriSimError(
                    f"experiment {d.name}: controller 'rule' (Experiment A's hard-coded adaptation) cannot run "
                    "beside the learned controllers C2/C3; put it in a definition of its own"
                )
        online = args.experiment in ("quick", "B", "C") or any(set(d.controllers) & {"C2", "C3"} for d in definitions)
        if not online and (args.models is not None or args.update_every != 1 or args.latency_steps != 0):
            raise PhriSimError(
                f"--models, --update-every and --latency-steps set the learned controllers (C2, C3), which "
                f"{definitions[0].name} does not run"
            )
        _check_rerun_trials(args, definitions)
        if args.rerun is not None:
            from phri_sim.rerun_log import check_recording_possible

            _check_rerun_path(Path(args.rerun), [_rerun_path(args, n, quick) for n in names])
            check_recording_possible()  # the SDK installed and enabled: found out now, not after the collection
        # Each definition is read once, here; the stages get the parsed (and, for quick, reduced) experiment.
        if args.experiment == "quick":
            a, b, c = definitions
            if args.models is not None:  # B and C deploy these instead of A's: checked before A runs
                from phri_sim.online import OnlineModels

                OnlineModels.load(Path(args.models))
                for name in ("B", "C"):  # not found out at B's stage, after A has been overwritten
                    _check_models_survive(args, Path(args.models), _default_out(name, True), f"{name}'s run", "copy")
            for d in definitions:  # C's drilling board too, before A and B are overwritten
                check_scenes(d.trials(args.seed))
            out = run_collection(args, a, "A", True)
            run_learning(args, out, True)
            run_online(args, b, "B", True)
            run_online(args, c, "C", True)
            print(f"Reports: {', '.join(str(_default_out(n, True) / 'report.md') for n in 'ABC')}")
            print(
                "The quick chain checks that every stage runs; its figures are not results (few trials, models "
                "trained for a few epochs). The full runs' results are in the README."
            )
        elif online:  # B, C or a variant of them: the learned models online
            run_online(args, definitions[0], _folder(args.experiment), args.quick)
        elif definitions[0].name == "A":  # A, or a definition that keeps A's name: the offline stage as well
            out = run_collection(args, definitions[0], _folder(args.experiment), args.quick)
            run_learning(args, out, args.quick)
        else:
            run_collection(args, definitions[0], _folder(args.experiment), args.quick)
    except PhriSimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        print("interrupted: finished trials are kept; finish with --resume", file=sys.stderr)
        return 143 if isinstance(exc, _Terminated) else 130  # the shells' codes for SIGTERM and SIGINT
    finally:
        if installed:
            signal.signal(signal.SIGTERM, previous_sigterm if previous_sigterm is not None else signal.SIG_DFL)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
