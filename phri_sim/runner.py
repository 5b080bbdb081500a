"""Collecting an experiment's trials into a run directory (see :mod:`phri_sim.data` for the layout).

Trials run in parallel (all cores by default, or as Ray tasks), each from its own seed, and each trial's signals are
written atomically as soon as it finishes, with its summary in the file's metadata. ``resume`` keeps every finished
trial and runs only the missing ones, so an interrupted run completes to the same dataset as an uninterrupted one.
A trial that fails (protective stop, diverging physics, an exception) is recorded with its reason; the run goes on.
"""

from __future__ import annotations

import json
import math
import shutil
import time
import traceback
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import pandas as pd

from phri_sim._version import __version__
from phri_sim.data import atomic_write_json, atomic_write_parquet, read_json, read_trial_summary
from phri_sim.driving_stats import driving_trial_stats
from phri_sim.errors import DatasetError, PhriSimError
from phri_sim.experiments import CONTROLLERS, ExperimentDef, TrialSpec
from phri_sim.parallel import imap_unordered, ray_session
from phri_sim.paths import cannot_write_in, file_in_the_way
from phri_sim.safety import SafetyLimits
from phri_sim.subjects import SubjectParams, load_subjects
from phri_sim.testbed import TestbedConfig
from phri_sim.trial import run_trial

__all__ = ["CollectionOptions", "CollectionResult", "check_same_run", "check_scenes", "check_writable", "collect"]

_NAN_STATS = {
    "driving_s": math.nan,
    "avg_speed_mps": math.nan,
    "peak_speed_mps": math.nan,
    "peak_time": math.nan,
    "onset_speed_mps": math.nan,
    "contact_speed_mps": math.nan,
    "path_ratio": math.nan,
}


@dataclass(frozen=True)
class CollectionOptions:
    """How to collect.

    Attributes:
        seed: The run's seed; each trial's seed derives from it and the trial's identity.
        workers: Processes (default: all cores).
        backend: ``local`` (process pool) or ``ray``.
        address: Ray cluster address (``ray`` backend; None starts a local instance).
        resume: Finish an interrupted run in the same directory, keeping its finished trials.
        overwrite: Delete an existing run in the directory first.
        progress: Show a progress bar.
        safety: Override the protective-stop thresholds (None: the defaults).
        policy_factory: Builds each trial's damping policy from its spec, by its controller name (None: rule and
            C1 only). Must be picklable; Experiments B and C use :class:`phri_sim.online.OnlinePolicyFactory`,
            whose ``own`` also builds controllers of your own.
        online: The learned controllers' settings (the models' checksums, the update rate and latency), recorded in
            ``run.json`` so that ``--resume`` and ``--skip-existing`` refuse a run made with others (None: no
            learned controller).
    """

    seed: int = 0
    workers: int | None = None
    backend: str = "local"
    address: str | None = None
    resume: bool = False
    overwrite: bool = False
    progress: bool = True
    safety: SafetyLimits | None = None
    policy_factory: object | None = None
    online: dict | None = None


@dataclass
class CollectionResult:
    """What a collection produced."""

    trials: pd.DataFrame
    wall_s: float
    simulated_s: float
    trial_wall_s: float
    skipped: int = 0
    run_info: dict = field(default_factory=dict)

    @property
    def failed(self) -> int:
        return int((self.trials.status != "ok").sum())


def _collect_trial(job: tuple) -> tuple[dict, float]:
    spec, subject, signals_dir, safety, policy_factory = job
    start = time.perf_counter()
    config = None
    if safety is not None:
        config = TestbedConfig(scene=spec.scene(), safety=safety)
    try:
        policy = policy_factory(spec) if policy_factory is not None else None
        result = run_trial(spec, subject, policy, testbed_config=config)
        summary, signals = result.summary, result.signals
        stats, profile = dict(_NAN_STATS), [math.nan] * 101
        if result.status == "ok":
            stats, profile = driving_trial_stats(signals, summary["t_d"], summary["t_c"])
            profile = [float(v) for v in profile]
        summary = {**summary, **stats, "speed_profile": profile}
    except PhriSimError as exc:
        summary, signals = _failed_summary(spec, f"{type(exc).__name__}: {exc}"), None
    except Exception as exc:  # a bug in one trial must not stop the run: record it
        detail = traceback.format_exception_only(type(exc), exc)[-1].strip()
        summary, signals = _failed_summary(spec, f"exception: {detail}"), None
    if signals is None:
        signals = pd.DataFrame({"t": np.zeros(0)})
    atomic_write_parquet(signals, signals_dir / f"{spec.trial_id}.parquet", metadata=summary)
    return summary, time.perf_counter() - start


def _plain(value):
    return value.item() if hasattr(value, "item") else value.tolist()


def warm_up(spec: TrialSpec | None = None) -> None:
    """Compile (or load from numba's cache) the loop's kernels once, before worker processes fork: 50 ms of
    ``spec`` (default: Experiment A's first trial) with the default subject, under its own controller if that
    needs no trained model (``rule``, ``C1``), else under ``C1``."""
    if spec is None:
        from phri_sim.experiments import load_experiment

        spec = load_experiment("A").trials(0)[0]
    # A controller without trained models; "C1" keeps the id of a C1-C3 trial as long as it was (ids are capped).
    controller = spec.controller if spec.controller in ("rule", "C1") else "C1"
    run_trial(replace(spec, controller=controller), SubjectParams(), max_duration_s=0.05)


def _failed_summary(spec: TrialSpec, error: str) -> dict:
    nan = math.nan
    return {
        **spec.identity(),
        "status": "failed",
        "error": error,
        "t_grip": nan,
        "t_d": nan,
        "t_c": nan,
        "t_f": nan,
        "hit": False,
        "n_reaims": 0,
        "n_replans": 0,
        "duration_s": 0.0,
        "steps": 0,
        "fh_avg_n": nan,
        "v_avg_mps": nan,
        "effort_j": nan,
        "osc_peak": nan,
        "driving_s": nan,
        "contact_s": nan,
        **_NAN_STATS,
        "speed_profile": [nan] * 101,
    }


def _run_info(experiment: ExperimentDef, specs: list[TrialSpec], options: CollectionOptions, quick: bool) -> dict:
    info = {
        "experiment": experiment.name,
        "quick": quick,
        "seed": options.seed,
        "trials": len(specs),
        "trial_ids": [s.trial_id for s in specs],
        "spindle": asdict(experiment.spindle) if experiment.workpiece == "drill" else None,
        "online": options.online,
        "phri_sim_version": __version__,
    }
    own = _own_controllers(experiment, specs, options)
    if own:  # only then: the run.json of a run of the built-in controllers stays as it was
        info["own_controllers"] = own
    return info


_SAME_RUN_KEYS = ("experiment", "quick", "seed", "trial_ids", "spindle", "online", "own_controllers")
"""What must agree between a run in a folder and the one asked for, to resume or skip it."""

_LATER_KEYS = ("online",)
"""Keys that runs of older versions of phri_sim lack in ``run.json`` (not compared there; the summary's copy of the
online settings is, by ``run_experiment``)."""


def _check_folder(out: Path) -> None:
    """Refuse an output path that is, or lies under, a file, or an existing run folder that cannot be written in
    (before anything is deleted or written)."""
    blocking = file_in_the_way(out)
    if blocking is not None:
        where = f"{out} is a file" if blocking == out else f"{out}: {blocking} is a file"
        raise DatasetError(f"{where}, not a folder; choose another --out")
    check_writable(out)


def check_writable(out: Path) -> None:
    """Refuse an existing run folder, or a folder in it that ``--overwrite`` empties (``signals/``, ``models/``; not
    a link, which goes without what it points to), in which no file can be written (a read-only mount, say): before
    ``--overwrite`` deletes, ``--resume`` runs trials or ``--skip-existing`` writes the report.

    Raises:
        DatasetError: With the reason, e.g. "Read-only file system".
    """
    inner = [out / name for name in _RUN_FILES if not (out / name).is_symlink()]
    for folder in (out, *inner):
        reason = cannot_write_in(folder)  # None for a file or a folder not there
        if reason is not None:
            raise DatasetError(f"{folder}: cannot write in it ({reason}); choose another --out")


def _previous_run(run_json: Path) -> dict:
    """The ``run.json`` of the run already in a folder."""
    if run_json.exists() and not run_json.is_file():
        raise DatasetError(f"{run_json} is not a file; --overwrite starts the run over")
    if not run_json.is_file():
        raise DatasetError(f"{run_json} is missing: remove the run's files, or choose another --out")
    try:
        return read_json(run_json)
    except DatasetError as exc:
        raise DatasetError(f"{exc}; --overwrite starts the run over") from None


def _refuse_another_run(out: Path, info: dict, advice: str) -> None:
    """Refuse when the run described by ``out/run.json`` is not the one described by ``info``."""
    previous = _previous_run(out / "run.json")
    for key in _SAME_RUN_KEYS:
        if key in _LATER_KEYS and key not in previous:
            continue
        if previous.get(key) != info.get(key):
            raise DatasetError(
                f"{out} holds a different run ({_difference(key, previous.get(key), info[key])}); {advice}, or "
                "choose another --out"
            )


def _difference(key: str, previous, asked) -> str:
    """What differs between a run's ``run.json`` value of ``key`` and the one asked for, for a message."""
    if key == "online" and isinstance(previous, dict) and isinstance(asked, dict):
        if previous.get("models_sha256") != asked.get("models_sha256"):
            return "it was run with other models: their weights' checksums differ"
        for name, value in asked.items():
            if previous.get(name) != value:
                return f"it was run with {name} = {previous.get(name)}, not {value}"
    return f"{key} differs"


def check_same_run(out: Path, experiment: ExperimentDef, options: CollectionOptions, quick: bool) -> None:
    """Refuse when the run in ``out`` is not the one these options would collect (another experiment, seed, ...).

    Raises:
        DatasetError: It differs, or its ``run.json`` is missing or unreadable.
    """
    info = _run_info(experiment, experiment.trials(options.seed), options, quick)
    _refuse_another_run(out, info, "use the same options as that run")


_RUN_FILES = ("signals", "trials.parquet", "summary.json", "report.md", "cv_results.parquet", "models", "run.json")
"""What ``--overwrite`` deletes from a run's folder (one with a ``run.json``)."""


def _run_parts(out: Path) -> list[str]:
    """The data a run writes that lie in ``out`` (a folder with them holds a run, whether its run.json is there)."""
    parts = [name for name in ("trials.parquet", "summary.json", "cv_results.parquet") if (out / name).exists()]
    return parts + (["signals/"] if any((out / "signals").glob("*.parquet")) else [])


def check_scenes(specs: list[TrialSpec]) -> None:
    """Build every scene the trials need once (a broken scene file must fail before ``--overwrite`` deletes)."""
    from phri_sim.scene import build_model

    for scene in {spec.workpiece: spec.scene() for spec in specs}.values():
        build_model(scene)


def _check_out(out: Path, info: dict, options: CollectionOptions) -> None:
    """Refuse an output folder the options cannot use: a file, a run that is neither resumed nor overwritten, or
    a run's data without its ``run.json`` (which run they are, and so what ``--overwrite`` may delete, is unknown)."""
    _check_folder(out)
    has_run_json, parts = (out / "run.json").exists(), _run_parts(out)
    if not has_run_json and parts:
        raise DatasetError(
            f"{out} holds a run's data ({', '.join(parts)}) but no run.json, so it cannot be resumed and "
            "--overwrite does not know what to delete: remove them, or choose another --out"
        )
    if has_run_json and not options.overwrite:
        if options.resume:
            _refuse_another_run(out, info, "resume it with the same options")
            read_json(out / "summary.json")  # a corrupt one fails now, not after the trials have run
        else:
            raise DatasetError(f"{out} already holds a run: pass --resume to finish it, or --overwrite to start over")


def _prepare(out: Path, info: dict, options: CollectionOptions) -> None:
    """The run folder, ready for the trials (``--overwrite``: emptied first); checked by :func:`_check_out`."""
    run_json = out / "run.json"
    if options.overwrite and run_json.exists():
        # Everything derived from the old data goes too: stale cross-validation results or models beside new
        # trials would be read as this run's.
        for name in _RUN_FILES:
            target = out / name
            if target.is_dir() and not target.is_symlink():
                shutil.rmtree(target)
            else:  # a file, or a link (to a models folder elsewhere, say): the link goes, not what it points to
                target.unlink(missing_ok=True)
    try:
        (out / "signals").mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        reason = exc.strerror or exc
        raise DatasetError(f"{out}: cannot create the run folder ({reason}); choose another --out") from None
    for stale in [*out.glob(".*.tmp"), *(out / "signals").glob(".*.tmp")]:  # left by a killed atomic writer
        if stale.is_file():
            stale.unlink()
    atomic_write_json(run_json, info)


def collect(
    experiment: ExperimentDef,
    out_dir: str | Path,
    options: CollectionOptions = CollectionOptions(),
    *,
    quick: bool = False,
    subjects: dict[str, SubjectParams] | None = None,
) -> CollectionResult:
    """Run (or finish) every trial of ``experiment`` into ``out_dir`` and write ``trials.parquet``."""
    out = Path(out_dir)
    specs = experiment.trials(options.seed)
    subjects = subjects or load_subjects()
    missing = sorted({s.subject for s in specs} - set(subjects))
    if missing:
        raise PhriSimError(f"experiment {experiment.name} names unknown subjects: {', '.join(missing)}")
    info = _run_info(experiment, specs, options, quick)  # checks the controllers of your own, if any
    _try_own_controllers(experiment, specs, subjects, options)
    # Nothing that can fail for a reason of its own may run after the old run is deleted: the folder, the backend,
    # the scene files and the loop's kernels are checked first.
    _check_out(out, info, options)
    with ray_session(options.backend, options.address):  # the backend checked and Ray up, or refused, first
        check_scenes(specs)
        warm_up(specs[0])  # this experiment's scene and kernels (not A's definition, which may be broken or gone)
        _prepare(out, info, options)
        return _collect_prepared(experiment, out, specs, subjects, info, options)


def _first_trial_of_own(specs: list[TrialSpec]) -> dict[str, TrialSpec]:
    """Each controller of the user's own (not in :data:`~phri_sim.experiments.CONTROLLERS`), with its first trial."""
    return {s.controller: s for s in reversed(specs) if s.controller not in CONTROLLERS}


def _own_controllers(experiment: ExperimentDef, specs: list[TrialSpec], options: CollectionOptions) -> dict:
    """The controllers of the user's own and the classes of their policies (``{"mine": "module.Class"}``, recorded in
    ``run.json``: a resume with another class under the same name is another run).

    Checked on one trial of each, before anything is deleted or run (not as a failed trial each, or a worker that
    cannot unpickle its job, after the collection started): a policy factory must build each, as a
    :class:`~phri_sim.policies.DampingPolicy`, and must pickle (the worker processes receive it).
    """
    import pickle

    from phri_sim.policies import DampingPolicy

    own = _first_trial_of_own(specs)
    if not own:
        return {}
    if options.policy_factory is None:
        raise PhriSimError(
            f"experiment {experiment.name}: controllers {sorted(own)} are your own: give CollectionOptions a "
            "policy_factory that builds them (phri_sim.online.OnlinePolicyFactory(..., own={...}))"
        )
    try:
        pickle.dumps(options.policy_factory)
    except (pickle.PicklingError, TypeError, AttributeError) as exc:
        raise PhriSimError(
            f"experiment {experiment.name}: the policy factory cannot be sent to the worker processes ({exc}); "
            "build your controllers with a module-level class or function, not a lambda or a local one"
        ) from None
    classes = {}
    for name, spec in sorted(own.items()):
        policy = options.policy_factory(spec)
        if not isinstance(policy, DampingPolicy):
            raise PhriSimError(
                f"experiment {experiment.name}: the policy factory gave {type(policy).__name__} for controller "
                f"{name!r}, not a phri_sim.DampingPolicy"
            )
        classes[name] = f"{type(policy).__module__}.{type(policy).__qualname__}"
    return classes


_OWN_TRY_S = 0.5
"""How long a controller of your own is tried on its first trial before the collection [s]."""


def _try_own_controllers(
    experiment: ExperimentDef, specs: list[TrialSpec], subjects: dict[str, SubjectParams], options: CollectionOptions
) -> None:
    """Run the first :data:`_OWN_TRY_S` of one trial of each controller of your own: a policy that raises, or returns
    a damping that is not one, is refused now, not found as every one of its trials failed after the collection.
    (That half second is the Idle phase: what the policy does later is not tried.)"""
    for name, spec in sorted(_first_trial_of_own(specs).items()):
        try:
            run_trial(spec, subjects[spec.subject], options.policy_factory(spec), max_duration_s=_OWN_TRY_S)
        except Exception as exc:  # the user's code: whatever it raises
            raise PhriSimError(
                f"experiment {experiment.name}: controller {name!r} fails in the first {_OWN_TRY_S:g} s of trial "
                f"{spec.trial_id}: {type(exc).__name__}: {exc}"
            ) from None


def _collect_prepared(
    experiment: ExperimentDef,
    out: Path,
    specs: list[TrialSpec],
    subjects: dict[str, SubjectParams],
    info: dict,
    options: CollectionOptions,
) -> CollectionResult:
    """:func:`collect` once the run folder is ready: the trials not done yet, then ``trials.parquet``."""
    signals_dir = out / "signals"
    done: dict[str, dict] = {}
    if options.resume:
        for spec in specs:
            path = signals_dir / f"{spec.trial_id}.parquet"
            if path.is_file():
                try:
                    summary = read_trial_summary(path)
                except DatasetError:
                    continue  # unreadable: run it again
                # The trial's own record, complete: another trial's, or one without a status, is run again.
                same = summary.get("seed") == spec.seed and summary.get("trial_id") == spec.trial_id
                if same and summary.get("status") in ("ok", "failed"):
                    done[spec.trial_id] = summary
    todo = [s for s in specs if s.trial_id not in done]
    jobs = [(s, subjects[s.subject], signals_dir, options.safety, options.policy_factory) for s in todo]
    start = time.perf_counter()
    trial_wall = 0.0
    for i, (summary, wall) in imap_unordered(
        _collect_trial,
        jobs,
        workers=options.workers,
        backend=options.backend,
        address=options.address,
        desc=f"experiment {experiment.name}",
        unit="trial",
        progress=options.progress,
    ):
        # The same JSON round trip as the summary stored in the signals file: resumed and fresh rows are identical.
        done[todo[i].trial_id] = json.loads(json.dumps(summary, sort_keys=True, default=_plain))
        trial_wall += wall
    wall_s = time.perf_counter() - start
    rows = [done[s.trial_id] for s in specs]
    trials = pd.DataFrame(rows)
    atomic_write_parquet(trials, out / "trials.parquet")
    simulated = float(trials.loc[trials.trial_id.isin([s.trial_id for s in todo]), "duration_s"].sum())
    return CollectionResult(trials, wall_s, simulated, trial_wall, skipped=len(specs) - len(todo), run_info=info)
