"""What changes to the estimators' training set do in the cross-validation folds: amplitude augmentation of the
windows, their time stretch, and more windows.

The CNN-x misses its targets (R^2 >= 0.95, RMSE <= 0.08) only in the L_p and IoD folds, where the held-out condition
lies outside the training range. This script cross-validates an Experiment A run's models again, every setting taken
from the run except the two it varies, and compares the trained estimators with the run's own
``cv_results.parquet``:

* ``--amplitude a``: ``CVConfig.estimator_amplitude_augmentation`` (each training window's ||V|| and ||A|| scaled by a
  factor log-uniform in [1/a, a]; see :mod:`phri_sim.learning.crossval`); 1 for none;
* ``--time-stretch s``: ``CVConfig.estimator_time_stretch`` (each training window cut from its trial's Driving slowed
  down by a factor log-uniform in [1, s], ||V|| divided by it and ||A|| by its square; see
  :mod:`phri_sim.learning.crossval`); 1 for none, the default;
* ``--estimator-windows N``: ``CVConfig.estimator_windows``, the training windows per fold (the run's by default).

::

    python docs/analysis/estimator_training_study.py runs/A --out runs/A-amplitude --amplitude 1.3
    python docs/analysis/estimator_training_study.py runs/A --out runs/A-windows --amplitude 1 --estimator-windows 15000
    python docs/analysis/estimator_training_study.py runs/A --out runs/A-stretch --amplitude 1 --time-stretch 1.8

With the run's number of windows, the windows, seeds and evaluation are the run's (the factors have a generator of
their own), so the detectors' rows must come out identical to the run's: the script checks that, and stops if they do
not (another version of the code made the run). With another number the detectors are trained on other windows too
(one generator draws both) and are not compared. It writes ``OUT/cv_results.parquet`` and ``OUT/study.json`` (its
settings; reused on a second call with the same settings, refused with others, unless ``--overwrite``) and
``OUT/comparison.csv``, and prints per category and per fold the median R^2 and RMSE over held-out trials of every
trained estimator in the run and in the study, and the CNN-x's and LSTM-x's median R^2 over the held-out trials
whose Driving outlasts every training trial's and over the others, where a fold has such trials. About 12 to 20
minutes for the L_p and IoD categories of the full A on 2 cores with the run's windows (every model of a fold is
trained, and minimum jerk is fitted on every trial), about 35 with three times as many estimator windows.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from phri_sim.data import atomic_write_json, atomic_write_parquet, load_run, read_cv_results
from phri_sim.errors import PhriSimError
from phri_sim.learning.crossval import CATEGORIES, CVConfig, cross_validate, with_later_fields
from phri_sim.learning.cv_report import scores_by_driving_duration
from phri_sim.learning.dataset import load_trial_arrays

TRAINED_ESTIMATORS = ("CNN-x", "LSTM-x", "GPR-x", "CNN-t", "LSTM-t", "GPR-t")
"""The estimators the study changes (DTW and minimum jerk are not trained on windows)."""


def study_config(
    run,
    amplitude: float,
    categories: tuple[str, ...],
    estimator_windows: int | None = None,
    time_stretch: float = 1.0,
) -> CVConfig:
    """The run's own cross-validation settings, with ``categories``, the augmentation ``amplitude``, the
    ``time_stretch`` and, if given, ``estimator_windows``."""
    stored = run.summary.get("cross_validation", {}).get("config")
    if not isinstance(stored, dict):
        raise PhriSimError(f"{run.path}: no cross-validation settings in summary.json (an Experiment A run?)")
    names = {f.name for f in dataclasses.fields(CVConfig)}
    kept = {k: v for k, v in stored.items() if k in names and k != "categories"}
    if (
        kept.get("estimator_amplitude_augmentation", 1.0) != 1.0
        or kept.get("estimator_time_stretch", 1.0) != 1.0
        or kept.get("estimator_onset_jitter_s", 0.0) != 0.0
    ):
        raise PhriSimError(f"{run.path}: its cross-validation already augments; compare against a run without")
    changed = {
        "categories": tuple(categories),
        "estimator_amplitude_augmentation": amplitude,
        "estimator_time_stretch": time_stretch,
    }
    if estimator_windows is not None:
        changed["estimator_windows"] = estimator_windows
    return CVConfig(**kept | changed)


def study_results(
    run_dir: Path,
    out: Path,
    amplitude: float,
    categories,
    workers: int | None = None,
    overwrite: bool = False,
    estimator_windows: int | None = None,
    time_stretch: float = 1.0,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(the run's CV results, the study's) for ``categories``; the study's are computed, or read from ``out``.

    Raises:
        PhriSimError: ``run_dir`` is not a cross-validated A run, ``out`` holds a study with other settings, or the
            detectors differ from the run's where they must not.
    """
    run = load_run(run_dir)
    try:
        cfg = study_config(run, amplitude, tuple(categories), estimator_windows, time_stretch)
    except (TypeError, ValueError) as exc:  # ConfigError is a PhriSimError; a field of another version is not
        raise PhriSimError(f"{run.path}: its cross-validation settings do not fit this version: {exc}") from exc
    baseline = read_cv_results(run_dir / "cv_results.parquet")
    same_windows = cfg.estimator_windows == run.summary["cross_validation"]["config"].get("estimator_windows")
    settings = {
        "run": str(Path(run_dir).resolve()),
        "config": dataclasses.asdict(cfg) | {"categories": list(cfg.categories)},
    }
    path, record = out / "cv_results.parquet", out / "study.json"
    if path.is_file() and record.is_file() and not overwrite:
        stored = json.loads(record.read_text())
        if isinstance(stored.get("config"), dict):  # recorded before a field was added: the field's value then
            stored["config"] = with_later_fields(stored["config"])
        if stored != settings:
            raise PhriSimError(f"{out} holds a study with other settings ({record}); --overwrite replaces it")
        study = read_cv_results(path)
        print(f"reusing {path} (--overwrite computes it again)")
    else:
        study, _ = cross_validate(load_trial_arrays(run), cfg, workers=workers)
        out.mkdir(parents=True, exist_ok=True)
        record.unlink(missing_ok=True)  # the settings last: an interrupted write leaves nothing to reuse
        atomic_write_parquet(study, path)
        atomic_write_json(record, settings)
    baseline = baseline[baseline.category.isin(categories)]
    study = study[study.category.isin(categories)]
    if same_windows:
        _check_detectors_match(baseline, study)
    return baseline, study


def _check_detectors_match(baseline: pd.DataFrame, study: pd.DataFrame) -> None:
    keys = ["trial_id", "category", "model", "metric"]
    a = baseline[baseline.task == "subtask"].set_index(keys).value.sort_index()
    b = study[study.task == "subtask"].set_index(keys).value.sort_index()
    if not (a.index.equals(b.index) and np.allclose(a.to_numpy(), b.to_numpy(), rtol=0, atol=1e-12, equal_nan=True)):
        raise PhriSimError(
            "the detectors' results differ from the run's: it was made by another version of the code or other "
            "settings, so the comparison would not isolate the estimators' training"
        )


def compare(baseline: pd.DataFrame, study: pd.DataFrame) -> pd.DataFrame:
    """Median R^2 and RMSE over held-out trials of the run (``*_run``) and the study (``*_study``) and their change,
    per trained estimator, category and fold (fold ``all`` pools a category's folds)."""
    rows = []
    for label, frame in (("run", baseline), ("study", study)):
        f = frame[frame.model.isin(TRAINED_ESTIMATORS) & frame.metric.isin(["r2", "rmse"])]
        for by in (["model", "category", "metric"], ["model", "category", "fold", "metric"]):
            med = f.groupby(by).value.median().reset_index()
            rows.append(med.assign(fold=med.get("fold", "all"), variant=label))
    long = pd.concat(rows)
    table = long.pivot_table(index=["model", "category", "fold"], columns=["metric", "variant"], values="value")
    table.columns = [f"{m}_{v}" for m, v in table.columns]
    for m in ("r2", "rmse"):
        table[f"{m}_change"] = table[f"{m}_study"] - table[f"{m}_run"]
    return table[[f"{m}_{v}" for m in ("r2", "rmse") for v in ("run", "study", "change")]]


def print_outlasting(trials: pd.DataFrame, baseline: pd.DataFrame, study: pd.DataFrame) -> None:
    """Per fold, the CNN-x's and LSTM-x's median R^2 in the run and in the study over the held-out trials whose Driving
    outlasts every training trial's, and over the others (:func:`scores_by_driving_duration`)."""
    for model in ("CNN-x", "LSTM-x"):
        run, new = (scores_by_driving_duration(f, trials, model) for f in (baseline, study))
        for (category, fold), held in run.groupby(["category", "fold"], sort=False):
            if not held.outlasts.any():
                continue
            other = new[(new.category == category) & (new.fold == fold)].set_index("trial_id").value
            longer, rest = held[held.outlasts], held[~held.outlasts]
            print(
                f"{model}, {category} fold {fold}, the {len(longer)} held-out trials whose Driving outlasts every "
                f"training trial's: R^2 run {longer.value.median():.3f}, study "
                f"{other.reindex(longer.trial_id).median():.3f}; the other {len(rest)}: run {rest.value.median():.3f}, "
                f"study {other.reindex(rest.trial_id).median():.3f}"
            )


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", type=Path, help="an Experiment A run folder with its cv_results.parquet (e.g. runs/A)")
    p.add_argument("--out", type=Path, required=True, help="folder for the study's results")
    p.add_argument("--amplitude", type=float, default=1.3, help="largest amplitude factor a, 1 for none (default 1.3)")
    p.add_argument(
        "--time-stretch", type=float, default=1.0, help="largest time-stretch factor s, 1 for none (default)"
    )
    p.add_argument("--estimator-windows", type=int, default=None, help="training windows per fold (default: the run's)")
    p.add_argument("--categories", nargs="+", choices=CATEGORIES, default=["lp", "iod"])
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--overwrite", action="store_true", help="compute the study again even if OUT has it")
    args = p.parse_args(argv)
    try:
        baseline, study = study_results(
            args.run,
            args.out,
            args.amplitude,
            args.categories,
            args.workers,
            args.overwrite,
            args.estimator_windows,
            args.time_stretch,
        )
    except PhriSimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    table = compare(baseline, study)
    table.to_csv(args.out / "comparison.csv")
    config = json.loads((args.out / "study.json").read_text())["config"]
    print(
        f"\nestimators of {args.run} (run) and trained with amplitude augmentation a = "
        f"{config['estimator_amplitude_augmentation']:g}, time stretch s = {config['estimator_time_stretch']:g}, on "
        f"{config['estimator_windows']} windows per fold (study)"
    )
    print("(median over held-out trials; fold 'all' pools the category's folds)\n")
    with pd.option_context("display.width", 200, "display.max_rows", 200, "display.max_columns", 20):
        print(table.round(4))
    print_outlasting(load_run(args.run).ok_trials, baseline, study)
    cnn = table.loc["CNN-x"].xs("all", level="fold")
    for category, row in cnn.iterrows():
        for variant in ("run", "study"):
            r2, rmse = row[f"r2_{variant}"], row[f"rmse_{variant}"]
            verdict = "met" if r2 >= 0.95 and rmse <= 0.08 else "missed"
            print(f"CNN-x, {category} folds, {variant}: R^2 {r2:.3f}, RMSE {rmse:.4f} -> targets {verdict}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
