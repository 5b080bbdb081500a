"""What changes to the deployed models' training do offline and online: a force augmentation of the subtask
detector's training windows, and more training windows for the motion estimator.

* ``--force f``: ``CVConfig.detector_force_augmentation`` (:mod:`phri_sim.learning.crossval`). A ran Driving at b_low =
  100 Ns/m, the lowest damping of the system. C1 drives at b_high = 500 Ns/m and C3 does after its adaptation, and there
  the subjects push harder than in any of A's Driving; the LSTM detector reads part of that Driving as Contact
  (docs/results.md, "Detection at high damping in Driving"). The augmentation multiplies each detector training window's
  ||F_int|| and ||F_h|| by a factor log-uniform in [1, f]: the same movement under a k times heavier admittance against
  a k times stiffer workpiece. 1 (the default) for none.
* ``--estimator-window-factor k``: ``CVConfig.final_estimator_window_factor``, the deployed estimator's training
  windows as a multiple of the cross-validation's ``estimator_windows`` (the run's by default: 6 for a run made since
  that became the default, the detector's ``final_window_factor``, 2, for one made before). A's cross-validation shows
  its estimators under-trained on 5000 windows (docs/results.md).
* ``--estimator-onset-jitter J``: ``CVConfig.estimator_onset_jitter_s``, the deployed estimator's training windows
  filled from an onset shifted by up to J seconds either way (:mod:`phri_sim.learning.crossval`): online the window
  starts where the voted detector first reports Driving, not at the protocol's onset (docs/results.md, "Why the estimate
  runs ahead of lambda"). 0 (the default) for none.

For an Experiment A run and those settings the script

1. trains the deployed pair again on all of A (``OUT/models``); a model whose training the settings do not change
   (the detector with f = 1, the estimator with the run's window factor) must come out bit for bit the run's: the
   script checks that, and stops if it does not (another version of the code made the run);
2. unless ``--no-cv`` or f = 1, cross-validates the LSTM detector again in ``--categories`` (all four by default)
   with f and compares it with the run's ``cv_results.parquet`` (``OUT/cv_detector.parquet``); the window factor
   concerns the deployed estimator only, which the cross-validation does not train;
3. runs Experiments B and C (``--online``) with those models (``OUT/B``, ``OUT/C``; ``run_experiment --models
   OUT/models``; their quick subsets for a quick A) and compares them with the runs made with the run's models
   (``--baseline-b``, ``--baseline-c``, default ``runs/B`` and ``runs/C``, or ``runs/B-quick`` and ``runs/C-quick``).

::

    python docs/analysis/deployed_models_study.py runs/A --out runs/A-force5 --force 5
    python docs/analysis/deployed_models_study.py runs/A --out runs/A-estimator2 --estimator-window-factor 2
    python docs/analysis/deployed_models_study.py runs/A --out runs/A-onset-jitter --estimator-onset-jitter 0.2 --no-cv

It prints, offline, the LSTM detector's median accuracy, weighted F1, concurrency and fluctuation per category in
the run and in the study; online, for each experiment, the pooled accuracy and weighted F1 (per controller too), the
confusion matrix's rows in both, the estimator's R^2 over C3's scored steps and before the adaptation, the C3 trials
adapted before Contact, the median time from the onset of Driving to the detector's first Driving in C3's trials
(negative: before the onset, where the estimator starts counting) and the number of those trials where it came more
than 0.5 s early, and the effort and oscillation reductions; it draws the confusion matrices and regressions of both
(``--figure``, default ``OUT/cm_regression.png``).
``OUT/study.json`` records the settings: a second call with the same ones reuses the models, the cross-validation and
the runs (an interrupted B or C is finished), one with others is refused unless ``--overwrite``, which deletes the
study's own outputs in OUT (:data:`STUDY_OUTPUTS`) and nothing else. An OUT that is a run's folder, holds the A
run or a baseline, or holds files but no ``study.json`` is refused, and so is a baseline not made with the A run's
models and seed, before anything is trained. On the full A and 2 cores: about 40 s for the models (2 min for the
estimator with k = 6), 3 min for the detector's cross-validation and 1.5 min for B and C. On an error it prints one
line and exits with code 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from phri_sim.data import atomic_write_json, atomic_write_parquet, load_run, read_cv_results
from phri_sim.errors import PhriSimError
from phri_sim.learning.artifacts import weights_checksums
from phri_sim.learning.crossval import (
    CATEGORIES,
    CVConfig,
    cross_validate_detectors,
    fit_final_models,
    with_later_fields,
)
from phri_sim.learning.dataset import load_trial_arrays
from phri_sim.metrics import SUBTASK_NAMES

DETECTOR_METRICS = ("accuracy", "weighted_f1", "concurrency", "fluctuation_hz")
DRIVING = SUBTASK_NAMES.index("Driving")
EARLY_S = 0.5
"""A C3 trial whose Driving the controller received more than this before its onset [s] is counted apart: its
estimator counts that much of the hold as movement."""


@dataclass(frozen=True)
class Changes:
    """What the study changes in the deployed models' training."""

    force: float = 1.0
    """``CVConfig.detector_force_augmentation`` (1: none)."""
    estimator_window_factor: float | None = None
    """``CVConfig.final_estimator_window_factor`` (None: the run's)."""
    onset_jitter_s: float = 0.0
    """``CVConfig.estimator_onset_jitter_s`` in [s] (0: none)."""

    @property
    def detector_changed(self) -> bool:
        return self.force != 1.0

    @property
    def estimator_changed(self) -> bool:
        return self.estimator_window_factor is not None or self.onset_jitter_s != 0.0

    def label(self, cfg: CVConfig | None = None) -> str:
        parts = [f"detector with forces x [1, {self.force:g}]"] if self.detector_changed else []
        if self.estimator_window_factor is not None:
            windows = f" x {cfg.estimator_windows}" if cfg else " x the CV's"
            parts.append(f"estimator on {self.estimator_window_factor:g}{windows} windows")
        if self.onset_jitter_s:
            parts.append(f"estimator's onset shifted by up to {self.onset_jitter_s:g} s")
        return ", ".join(parts) or "the run's settings"


def study_config(run, changes: Changes) -> CVConfig:
    """The run's own cross-validation settings with ``changes``."""
    stored = run.summary.get("cross_validation", {}).get("config")
    if not isinstance(stored, dict):
        raise PhriSimError(f"{run.path}: no cross-validation settings in summary.json (an Experiment A run?)")
    names = {f.name for f in dataclasses.fields(CVConfig)}
    kept = {k: v for k, v in stored.items() if k in names}
    # A run that does not record it predates the option: its estimator was trained on the detector's factor.
    kept.setdefault("final_estimator_window_factor", None)
    if kept.get("detector_force_augmentation", 1.0) != 1.0:
        raise PhriSimError(f"{run.path}: its detector was already trained with a force augmentation")
    changed = {"categories": tuple(kept.get("categories", CATEGORIES)), "detector_force_augmentation": changes.force}
    if kept.get("estimator_onset_jitter_s", 0.0) != 0.0:
        raise PhriSimError(f"{run.path}: its estimator was already trained with an onset jitter")
    if changes.estimator_window_factor is not None:
        changed["final_estimator_window_factor"] = changes.estimator_window_factor
    if changes.onset_jitter_s:
        changed["estimator_onset_jitter_s"] = changes.onset_jitter_s
    try:
        return CVConfig(**kept | changed)
    except (TypeError, ValueError) as exc:  # ConfigError is a PhriSimError; a field of another version is not
        raise PhriSimError(f"{run.path}: its cross-validation settings do not fit this version: {exc}") from exc


def _checksums(models: Path) -> dict[str, str]:
    """The deployed pair's weights' checksums in ``models`` (:func:`weights_checksums`), or an error saying why not."""
    sums = weights_checksums(models)
    if sums is None:
        raise PhriSimError(f"{models}: the models' metadata (detector.json, estimator.json) cannot be read")
    return sums


STUDY_OUTPUTS = ("study.json", "models", "cv_detector.parquet", "B", "C", "cm_regression.png")
"""What the study writes into OUT: all that ``--overwrite`` deletes there."""


def _read_settings(record: Path) -> dict:
    try:
        return json.loads(record.read_text())
    except (OSError, ValueError) as exc:
        raise PhriSimError(f"{record} cannot be read ({exc}); --overwrite starts the study again") from exc


def _check_out(run_dir: Path, out: Path, baselines: list[Path]) -> None:
    """Refuse an OUT that is a file or a run's folder, or that holds the A run or a baseline."""
    if out.exists() and not out.is_dir():
        raise PhriSimError(f"--out {out} is a file, not a folder")
    if (out / "run.json").exists():
        raise PhriSimError(f"--out {out} is a run's folder: give the study a folder of its own")
    for inside in [Path(run_dir), *baselines]:
        if inside.resolve().is_relative_to(out.resolve()):
            raise PhriSimError(f"--out {out} holds {inside}, which the study reads: give a folder of its own")


def study_models(
    run_dir: Path, out: Path, changes: Changes, workers: int | None, overwrite: bool, baselines: list[Path] = ()
) -> Path:
    """``OUT/models``: the deployed pair trained on all of A with the run's settings and ``changes``.

    ``OUT/study.json`` (its settings) is written first: OUT is the study's folder from then on. A second call with the
    same settings reuses the models (or trains them, if they are not complete); one with other settings is refused.
    ``overwrite`` deletes :data:`STUDY_OUTPUTS` in a study's folder first, nothing else; a folder that holds files but
    no ``study.json`` is not a study's and is refused.

    Raises:
        PhriSimError: not an A run with models; ``out`` is a file or a run's folder, holds the run or a baseline, is
            not a study's folder, holds a study with other settings; a model whose training ``changes`` leave alone
            does not come out the run's.
    """
    run = load_run(run_dir)
    cfg = study_config(run, changes)
    unchanged = [
        n for n, c in (("detector", changes.detector_changed), ("estimator", changes.estimator_changed)) if not c
    ]
    run_sums = _checksums(Path(run_dir) / "models")  # before anything is deleted or trained
    _check_out(run_dir, out, list(baselines))
    settings = {
        "run": str(Path(run_dir).resolve()),
        "config": dataclasses.asdict(cfg) | {"categories": list(cfg.categories)},
    }
    record, models = out / "study.json", out / "models"
    if not record.is_file() and out.is_dir() and any(out.iterdir()):
        raise PhriSimError(f"--out {out} holds files but no study.json, so it is not a study's folder: give another")
    if record.is_file() and overwrite:
        for name in STUDY_OUTPUTS:
            path = out / name
            if path.is_dir() and not path.is_symlink():
                shutil.rmtree(path)
            else:
                path.unlink(missing_ok=True)
    elif record.is_file():
        stored = _read_settings(record)
        if isinstance(stored.get("config"), dict):  # a study recorded before a field was added: the field's value then
            stored["config"] = with_later_fields(stored["config"])
        if stored != settings:
            raise PhriSimError(f"{out} holds a study with other settings ({record}); --overwrite replaces it")
        if (models / "detector.json").is_file() and (models / "estimator.json").is_file():
            print(f"reusing {models} (--overwrite trains them again)")
            return models
    out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(record, settings)
    shutil.rmtree(models, ignore_errors=True)  # what an interrupted training left
    fit_final_models(
        load_trial_arrays(run),
        cfg,
        models,
        workers=workers,
        run_info={"run": str(run_dir), "seed": cfg.seed, "quick": bool(run.summary.get("quick", False))},
    )
    trained = _checksums(models)
    for name in unchanged:
        if trained[name] != run_sums[name]:
            shutil.rmtree(models)  # not to be reused
            raise PhriSimError(
                f"the {name} trained in {models} differs from {Path(run_dir) / 'models'}: the run was made by another "
                "version of the code or with other settings, so the study would not isolate what it changes"
            )
    return models


def study_cv(
    run_dir: Path, out: Path, changes: Changes, categories, workers: int | None
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(the run's LSTM detector rows, the study's) in ``categories``; the study's are computed or read from ``out``
    (call :func:`study_models` first: it checks ``out``'s settings)."""
    run = load_run(run_dir)
    baseline = read_cv_results(Path(run_dir) / "cv_results.parquet")
    baseline = baseline[(baseline.model == "LSTM") & baseline.category.isin(categories)]
    path = out / "cv_detector.parquet"
    study = read_cv_results(path) if path.is_file() else None
    if study is None or not set(categories) <= set(study.category):
        cfg = dataclasses.replace(study_config(run, changes), categories=tuple(categories))
        study, _ = cross_validate_detectors(load_trial_arrays(run), cfg, ("LSTM",), workers=workers)
        atomic_write_parquet(study, path)
    else:
        print(f"reusing {path}")
    return baseline, study[study.category.isin(categories)]


def compare_cv(baseline: pd.DataFrame, study: pd.DataFrame) -> pd.DataFrame:
    """Median over held-out trials of each detector metric, per category: run, study and change."""
    med = {
        label: f[f.metric.isin(DETECTOR_METRICS)].groupby(["category", "metric"]).value.median()
        for label, f in (("run", baseline), ("study", study))
    }
    table = pd.DataFrame(med)
    table["change"] = table["study"] - table["run"]
    return table


def run_online(name: str, models: Path, out: Path, seed: int, workers: int | None, quick: bool = False) -> Path:
    """Experiment ``name`` (its quick subset if ``quick``) with ``models`` and ``seed`` in ``out``: made, finished if
    it was interrupted, or kept if it is complete (``run_experiment`` refuses one made with other models)."""
    from phri_sim.run_experiment import main as run_experiment

    argv = [name, "--models", str(models), "--out", str(out), "--seed", str(seed), "--no-progress"]
    argv += ["--quick"] if quick else []
    if (out / "trials.parquet").is_file():
        argv.append("--skip-existing")  # complete: kept (refused if made with other models)
    elif (out / "run.json").is_file():
        argv.append("--resume")  # interrupted: finished
    if workers is not None:
        argv += ["--workers", str(workers)]
    if run_experiment(argv) != 0:
        raise PhriSimError(f"Experiment {name} with {models} failed (the line above says why)")
    return out


def check_baseline(path: Path, name: str, run_dir: Path, seed: int) -> None:
    """Refuse a baseline that is not ``name`` run with the A run's models and seed."""
    run = load_run(path)
    online = run.summary.get("online")
    if not isinstance(online, dict) or run.summary.get("experiment") != name:
        raise PhriSimError(f"{path}: not an Experiment {name} run with the learned models")
    if online.get("models_sha256") != _checksums(Path(run_dir) / "models"):
        raise PhriSimError(f"{path} was not run with the models of {run_dir}: it cannot be the study's baseline")
    if run.summary.get("seed") != seed:
        raise PhriSimError(f"{path} was run with seed {run.summary.get('seed')}, the A run with {seed}")


def detection_onset_s(run) -> list[float]:
    """Per completed C3 trial, the first step the controller received Driving minus the onset of Driving [s]
    (negative: before the onset); NaN where Driving was never received."""
    out = []
    for trial_id in run.ok_trials.query("controller == 'C3'").trial_id:
        s = run.signals(trial_id, ["t", "phase", "phase_pred"])
        truth = np.flatnonzero(s.phase.to_numpy() == DRIVING)
        read = np.flatnonzero(s.phase_pred.to_numpy() == DRIVING)
        out.append(float(s.t.iloc[read[0]] - s.t.iloc[truth[0]]) if read.size and truth.size else float("nan"))
    return out


def online_figures(run_dir: Path) -> dict:
    """The figures the study compares, from a B or C run's ``summary.json`` and signals."""
    run = load_run(run_dir)
    online = run.summary.get("online")
    if not isinstance(online, dict) or "confusion" not in online:
        raise PhriSimError(f"{run_dir}: no online section in summary.json (a B or C run?)")
    confusion = np.asarray(online["confusion"], dtype=float)
    rows = confusion / np.maximum(confusion.sum(axis=1, keepdims=True), 1)
    reductions = online.get("reductions", {})
    onset = detection_onset_s(run)
    tests = {(t["metric"], t["a"], t["b"]): t for t in online.get("tests", [])}
    osc = tests.get(("osc_peak", "C2", "C3"), {})
    return {
        "accuracy": online["accuracy"],
        "weighted_f1": online["weighted_f1"],
        "by_controller": {c["controller"]: c["accuracy"] for c in online.get("by_controller", [])},
        "confusion_rows": rows,
        "r2": online.get("r2"),
        "r2_before_adaptation": online.get("r2_before_adaptation"),
        "adapted": f"{online.get('adapted_trials')} of {online.get('c3_trials_reaching_contact')}",
        "onset_s": float(np.nanmedian(onset)),
        "early_trials": int(np.sum(np.asarray(onset) < -EARLY_S)),
        "effort": reductions.get("effort_reduction_c3_vs_c1", {}).get("median"),
        "oscillation": reductions.get("oscillation_reduction_c3_vs_c2", {}).get("median"),
        "oscillation_p": osc.get("p_bonferroni"),
    }


def print_online(name: str, base: dict, new: dict) -> None:
    def missing(v) -> bool:
        return v is None or (isinstance(v, float) and np.isnan(v))

    def pct(v):
        return "-" if missing(v) else f"{100 * v:.1f} %"

    def num(v, spec=".3f"):
        return "-" if missing(v) else format(v, spec)

    print(f"\nExperiment {name}: run with the run's models / with the study's")
    print(f"  accuracy (pooled)        {pct(base['accuracy'])} / {pct(new['accuracy'])}")
    print(f"  weighted F1              {base['weighted_f1']:.3f} / {new['weighted_f1']:.3f}")
    for c in base["by_controller"]:
        print(f"  accuracy under {c}        {pct(base['by_controller'][c])} / {pct(new['by_controller'].get(c))}")
    for i, true in enumerate(SUBTASK_NAMES):
        cells = ", ".join(
            f"{read} {100 * base['confusion_rows'][i, j]:.1f} / {100 * new['confusion_rows'][i, j]:.1f} %"
            for j, read in enumerate(SUBTASK_NAMES)
        )
        print(f"  true {true} read as: {cells}")
    print(f"  estimator R^2 (C3)       {num(base['r2'])} / {num(new['r2'])}")
    print(f"  ... before the adaptation {num(base['r2_before_adaptation'])} / {num(new['r2_before_adaptation'])}")
    print(f"  C3 adapted before Contact {base['adapted']} / {new['adapted']}")
    print(f"  C3 Driving received, from its onset (median) {base['onset_s']:+.3f} / {new['onset_s']:+.3f} s")
    print(f"  C3 trials with Driving received > {EARLY_S:g} s early {base['early_trials']} / {new['early_trials']}")
    if base["effort"] is not None:
        print(f"  effort, C3 vs C1         -{pct(base['effort'])} / -{pct(new['effort'])}")
        print(
            f"  oscillation, C3 vs C2    -{pct(base['oscillation'])} (p_Bonf {num(base['oscillation_p'], '.2g')}) / "
            f"-{pct(new['oscillation'])} (p_Bonf {num(new['oscillation_p'], '.2g')})"
        )


def draw_figure(pairs: list[tuple[str, Path, Path]], label: str, path: Path) -> Path:
    """The confusion matrices and regressions of each experiment with the run's models and with the study's, one row
    each (``pairs``: name, baseline run, study run), written to ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    from phri_sim.plotting import plot_cm_regression_compare

    runs = {}
    for name, baseline, new in pairs:
        runs[f"{name}, the run's models"] = load_run(baseline)
        runs[f"{name}, {label}"] = load_run(new)
    fig = plot_cm_regression_compare(runs)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    return path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", type=Path, help="an Experiment A run folder with its models and cv_results.parquet")
    p.add_argument("--out", type=Path, required=True, help="folder for the study's models and runs")
    p.add_argument("--force", type=float, default=1.0, help="largest force factor f of the detector (default 1: none)")
    p.add_argument(
        "--estimator-window-factor",
        type=float,
        default=None,
        help="the deployed estimator's windows as a multiple of the CV's (default: the run's)",
    )
    p.add_argument(
        "--estimator-onset-jitter",
        type=float,
        default=0.0,
        metavar="J",
        help="the deployed estimator's onset shifted by up to J seconds in training (default 0: none)",
    )
    p.add_argument("--categories", nargs="+", choices=CATEGORIES, default=list(CATEGORIES))
    p.add_argument("--no-cv", action="store_true", help="skip the detector's cross-validation")
    p.add_argument(
        "--online", nargs="*", choices=["B", "C"], default=["B", "C"], help="experiments to run (default B C)"
    )
    p.add_argument("--baseline-b", type=Path, default=None, help="B with the run's models (default runs/B[-quick])")
    p.add_argument("--baseline-c", type=Path, default=None, help="C with the run's models (default runs/C[-quick])")
    p.add_argument("--figure", type=Path, default=None, help="the figure's path (default OUT/cm_regression.png)")
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--overwrite", action="store_true", help="start the study in OUT again")
    args = p.parse_args(argv)
    if args.workers is not None and args.workers < 1:
        p.error("--workers must be at least 1")
    try:
        a = load_run(args.run)
        changes = Changes(args.force, args.estimator_window_factor, args.estimator_onset_jitter)
        cfg = study_config(a, changes)  # an A run that was cross-validated, before its baselines are looked for
        quick, seed = bool(a.summary.get("quick", False)), int(a.summary.get("seed", 0))  # a quick A: quick B and C
        given = {"B": args.baseline_b, "C": args.baseline_c}
        baselines = {n: given[n] or Path("runs") / (f"{n}-quick" if quick else n) for n in args.online}
        for name, path in baselines.items():  # before anything is trained
            check_baseline(path, name, args.run, seed)
        models = study_models(args.run, args.out, changes, args.workers, args.overwrite, list(baselines.values()))
        if args.no_cv or not changes.detector_changed:
            print("the detector's cross-validation: skipped" + ("" if args.no_cv else " (f = 1: the run's)"))
        else:
            table = compare_cv(*study_cv(args.run, args.out, changes, args.categories, args.workers))
            print(f"\nLSTM detector of {args.run} (run) and trained with force augmentation f = {args.force:g} (study)")
            print("(median over held-out trials)\n")
            with pd.option_context("display.width", 200, "display.max_rows", 100):
                print(table.round(4))
        pairs = []
        for name, baseline in baselines.items():
            new = run_online(name, models, args.out / name, seed, args.workers, quick)
            print_online(name, online_figures(baseline), online_figures(new))
            pairs.append((name, baseline, new))
        if pairs:
            figure = draw_figure(pairs, changes.label(cfg), args.figure or args.out / "cm_regression.png")
            print(f"\nfigure: {figure}")
    except PhriSimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
