"""The analysis scripts behind figures the docs quote (``docs/analysis``) run, and refuse runs they cannot read."""

from __future__ import annotations

import importlib.util
import json
import math
import shutil
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pandas as pd
import pytest

import phri_sim.trial
from phri_sim.data import load_run
from phri_sim.errors import PhriSimError

ROOT = Path(__file__).resolve().parent.parent


def _script(name: str):
    spec = importlib.util.spec_from_file_location(name, ROOT / "docs" / "analysis" / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look their module up there
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def reach(monkeypatch):
    # With one worker the script records the subjects in this process: put run_trial's class back afterwards.
    monkeypatch.setattr(phri_sim.trial, "VirtualSubject", phri_sim.trial.VirtualSubject)
    return _script("peak_time_from_reach_start")


def test_peak_time_from_reach_start_reads_the_runs_own_trials(reach, quick_runs):
    table = reach.reach_start_table(quick_runs["A"], workers=1, limit=2)
    assert len(table) == 2
    assert (table.t_move < table.t_d).all() and (table.t_d <= table.t_peak).all() and (table.t_peak <= table.t_c).all()
    means, _ = reach.summarize(table)
    assert all(math.isfinite(v) for v in means.to_numpy().ravel())
    assert (means.peak_after_reach_start_s > means.peak_after_onset_s).all()


def test_peak_time_from_reach_start_refuses_what_it_cannot_reproduce(reach, quick_runs, tmp_path, capsys):
    with pytest.raises(PhriSimError, match="hard-coded rule"):
        reach.reach_start_table(quick_runs["B"], workers=1, limit=1)
    # Another seed in run.json: the trials simulated again are not the stored ones.
    copy = tmp_path / "A"
    shutil.copytree(quick_runs["A"], copy)
    info = json.loads((copy / "run.json").read_text())
    (copy / "run.json").write_text(json.dumps(info | {"seed": info["seed"] + 1}))
    assert reach.main([str(copy), "--workers", "1", "--limit", "1"]) == 2
    assert "differ from the stored ones" in capsys.readouterr().err


def test_oscillation_edges_recomputes_the_stored_peaks(quick_runs, tmp_path, capsys):
    edges = _script("oscillation_edges")
    table = edges.edge_table(quick_runs["B"])  # raises where "inside" is not the stored osc_peak
    b = pd.read_parquet(quick_runs["B"] / "trials.parquet")
    assert len(table) == 3 * int((b.status == "ok").sum())
    inside = table[table.edges == "inside"].merge(b[b.status == "ok"], on=["subject", "lp_cm", "corner", "iod", "rep",
                                                                         "controller"])  # fmt: skip
    # every window within Contact: the first centre lies half a window in (1 s, or all of a shorter Contact)
    half_window_s = np.minimum(1.0, inside.t_f - inside.t_c) / 2
    assert (inside.t_peak_s >= half_window_s - 0.01).all()
    assert np.isfinite(table.osc_peak).all() and (table.osc_peak > 0).all()
    assert edges.main([str(quick_runs["B"]), str(quick_runs["C"])]) == 0
    out = capsys.readouterr().out
    assert "C3 vs C2" in out and "zeros:" in out
    # A trial whose stored peak is not what its signals give is refused, with one line and exit status 1.
    copy = shutil.copytree(quick_runs["C"], tmp_path / "C")
    trials = pd.read_parquet(copy / "trials.parquet")
    trials.loc[trials.status == "ok", "osc_peak"] *= 2.0
    trials.to_parquet(copy / "trials.parquet")
    assert edges.main([str(copy)]) == 1
    assert "is not the stored" in capsys.readouterr().err


def test_estimator_onset_rebuilds_the_online_estimates(quick_runs, tmp_path, capsys):
    onset = _script("estimator_onset")
    models = quick_runs["A"] / "models"
    table = onset.onset_table(quick_runs["B"], models=models)  # raises where the rebuilt estimates are not the stored
    assert len(table) and table.trial_id.str.contains("-C3-").all()
    assert np.isfinite(table[["online", "detected_onset", "from_t_d"]].to_numpy()).all()
    # The episodes' onsets by OnlinePolicy's rule: Idle or Tool-Attachment ends one, a flicker to Contact does not.
    phase_pred = np.array([0, 2, 2, 3, 2, 1, 2, 2, 0])
    np.testing.assert_array_equal(onset._episode_onsets(phase_pred), [-1, 1, 1, -1, 1, -1, 6, 6, -1])
    assert onset.main([str(quick_runs["C"]), "--models", str(models)]) == 0
    assert "from_t_d" in capsys.readouterr().out
    # A run with a latency on the models' outputs is refused: its stored phases are not what the estimator saw.
    copy = shutil.copytree(quick_runs["B"], tmp_path / "B")
    info = json.loads((copy / "run.json").read_text())
    info["online"] = {**info["online"], "latency_steps": 50}
    (copy / "run.json").write_text(json.dumps(info))
    assert onset.main([str(copy), "--models", str(models)]) == 1
    assert "latency" in capsys.readouterr().err


def test_results_numbers_recomputes_what_the_reports_store(quick_runs, capsys):
    numbers = _script("results_numbers")
    assert numbers.main(["--a", str(quick_runs["A"]), "--b", str(quick_runs["B"]), "--c", str(quick_runs["C"])]) == 0
    captured = capsys.readouterr()
    out = captured.out
    assert captured.err == ""
    # The tool speed at Contact it reads off the signals is the one each trial's summary stores.
    b = pd.read_parquet(quick_runs["B"] / "trials.parquet")
    for controller in ("C1", "C2", "C3"):
        stored = 1000 * b[(b.controller == controller) & (b.status == "ok")].contact_speed_mps.median()
        label = f"B-quick, {controller}: tool speed ||v|| at the first Contact sample, median [mm/s]"
        assert f"{label}: {stored:.1f}" in out
    a = pd.read_parquet(quick_runs["A"] / "trials.parquet")
    a = a[a.status == "ok"]  # the script reads the completed trials
    assert f"path length / straight distance in Driving: {a.path_ratio.median():.3f}" in out
    assert "== What falls short: drilling (C) ==" in out
    # An IoD fold's training trials are the other target size's: holding out the large targets, the longest training
    # Driving is the small targets' longest; holding out the small ones, it counts those that outlast the large ones'.
    assert a[a.iod == 3].driving_s.max() < a[a.iod == 5].driving_s.max()
    longest_small = a[a.iod == 5].driving_s.max()
    assert f"iod fold 3.0: held-out trials whose Driving outlasts every training trial's ({longest_small:.2f} s)" in out
    held_small = a[a.iod == 5]
    outlast = (held_small.driving_s > a[a.iod == 3].driving_s.max()).sum()
    assert f"Spearman rho(duration, R^2): {outlast} of {len(held_small)};" in out.split("iod fold 5.0")[1]


def test_results_numbers_refuses_a_run_in_the_wrong_role(quick_runs, capsys):
    numbers = _script("results_numbers")
    assert numbers.main(["--b", str(quick_runs["A"])]) == 2
    assert "are not those of B" in capsys.readouterr().err


@pytest.fixture(scope="module")
def amplitude_study(quick_runs, tmp_path_factory):
    study = _script("estimator_training_study")
    out = tmp_path_factory.mktemp("amplitude")
    baseline, results = study.study_results(quick_runs["A"], out, 1.3, ["lp"], workers=2)
    return study, out, baseline, results


def test_estimator_training_study_compares_with_the_runs_own_folds(amplitude_study, quick_runs, capsys):
    study, out, baseline, results = amplitude_study
    assert set(results.category) == {"lp"} and (out / "cv_results.parquet").is_file()
    table = study.compare(baseline, results)
    cnn = baseline[(baseline.model == "CNN-x") & (baseline.category == "lp") & (baseline.metric == "r2")]
    assert table.loc[("CNN-x", "lp", "all"), "r2_run"] == pytest.approx(cnn.value.median())
    # The augmentation changes the trained estimators and nothing the windows do not feed.
    changed = table.xs("all", level="fold").r2_change
    assert (changed.loc[["CNN-x", "LSTM-x", "CNN-t", "LSTM-t"]] != 0).all()
    for model in ("DTW-t", "MJ-x"):
        a = baseline[baseline.model == model].value.to_numpy()
        b = results[results.model == model].value.to_numpy()
        np.testing.assert_allclose(a, b)
    # Called again, it reuses what it wrote and prints the comparison.
    assert study.main([str(quick_runs["A"]), "--out", str(out), "--categories", "lp"]) == 0
    printed = capsys.readouterr().out
    assert "reusing" in printed and "CNN-x, lp folds, study: R^2" in printed
    # The quick run's 12 cm fold has held-out trials that outlast every training trial; the study scores them apart.
    a = load_run(quick_runs["A"]).ok_trials
    outlast = (a[a.lp_cm == 12].driving_s > a[a.lp_cm != 12].driving_s.max()).sum()
    assert outlast > 0
    assert f"CNN-x, lp fold 12.0, the {outlast} held-out trials whose Driving outlasts every training" in printed
    assert (out / "comparison.csv").is_file()


def test_estimator_training_study_refuses_an_uncontrolled_comparison(amplitude_study, quick_runs, tmp_path, capsys):
    study, out, _, _ = amplitude_study
    # Detectors that differ from the run's: another version of the code made the run.
    copy = tmp_path / "A"
    shutil.copytree(quick_runs["A"], copy)
    cv = pd.read_parquet(copy / "cv_results.parquet")
    cv.loc[cv.task == "subtask", "value"] += 0.01
    cv.to_parquet(copy / "cv_results.parquet")
    copy_out = tmp_path / "study"
    shutil.copytree(out, copy_out)
    record = json.loads((copy_out / "study.json").read_text())
    (copy_out / "study.json").write_text(json.dumps(record | {"run": str(copy.resolve())}))
    assert study.main([str(copy), "--out", str(copy_out), "--categories", "lp"]) == 2
    assert "differ from the run's" in capsys.readouterr().err
    assert study.main([str(quick_runs["B"]), "--out", str(tmp_path / "b")]) == 2
    assert "no cross-validation settings" in capsys.readouterr().err
    assert not (tmp_path / "b").exists()
    # A study with other settings in OUT is not reused as if it were this one, nor overwritten.
    before = (out / "cv_results.parquet").read_bytes()
    assert study.main([str(quick_runs["A"]), "--out", str(out), "--categories", "lp", "--amplitude", "1.5"]) == 2
    assert "other settings" in capsys.readouterr().err
    assert (out / "cv_results.parquet").read_bytes() == before


def test_estimator_training_study_takes_the_time_stretch_and_refuses_a_run_that_stretches(quick_runs):
    study = _script("estimator_training_study")
    run = load_run(quick_runs["A"])
    cfg = study.study_config(run, 1.0, ("iod",), None, 1.8)
    assert cfg.estimator_time_stretch == 1.8 and cfg.estimator_amplitude_augmentation == 1.0
    assert cfg.categories == ("iod",) and cfg.epochs == run.summary["cross_validation"]["config"]["epochs"]
    stored = run.summary["cross_validation"]["config"] | {"estimator_time_stretch": 1.8}
    stretched = SimpleNamespace(path=run.path, summary={"cross_validation": {"config": stored}})
    with pytest.raises(PhriSimError, match="already augments"):
        study.study_config(stretched, 1.0, ("iod",))


def _weights_sha(models: Path, name: str) -> str:
    return json.loads((models / f"{name}.json").read_text())["weights_sha256"]


def test_deployed_models_study_without_augmentation_reproduces_the_run(quick_runs, tmp_path):
    study = _script("deployed_models_study")
    out = tmp_path / "f1"
    models = study.study_models(quick_runs["A"], out, study.Changes(), 2, False)
    # f = 1 is the run's recipe: both final models come out bit for bit the run's...
    for name in ("detector", "estimator"):
        assert _weights_sha(models, name) == _weights_sha(quick_runs["A"] / "models", name)
    # ... and so does the LSTM detector in every fold (the detector-only cross-validation is the full one's).
    baseline, rows = study.study_cv(quick_runs["A"], out, study.Changes(), ["corner"], 2)
    keys = ["trial_id", "fold", "metric"]
    a = baseline.set_index(keys).value.sort_index()
    b = rows[rows.model == "LSTM"].set_index(keys).value.sort_index()
    assert len(a) > 0 and a.index.equals(b.index)
    np.testing.assert_array_equal(a.to_numpy(), b.to_numpy())


def test_deployed_models_study_trains_runs_and_compares(quick_runs, tmp_path, capsys):
    study = _script("deployed_models_study")
    out = tmp_path / "f3"
    argv = [str(quick_runs["A"]), "--out", str(out), "--force", "3", "--categories", "corner", "--online", "B"]
    argv += ["--baseline-b", str(quick_runs["B"]), "--workers", "2"]
    assert study.main(argv) == 0
    printed = capsys.readouterr().out
    assert "trained with force augmentation f = 3" in printed
    assert "Experiment B: run with the run's models / with the study's" in printed
    assert "true Driving read as:" in printed and "C3 adapted before Contact" in printed
    assert (out / "cm_regression.png").stat().st_size > 10_000
    # Another detector, the same estimator; B ran with them.
    assert _weights_sha(out / "models", "detector") != _weights_sha(quick_runs["A"] / "models", "detector")
    assert _weights_sha(out / "models", "estimator") == _weights_sha(quick_runs["A"] / "models", "estimator")
    assert load_run(out / "B").summary["online"]["models_sha256"]["detector"] == _weights_sha(
        out / "models", "detector"
    )
    meta = json.loads((out / "models" / "detector.json").read_text())
    assert meta["training"]["config"]["force_augmentation"] == 3.0
    cv = pd.read_parquet(out / "cv_detector.parquet")
    assert set(cv.model) == {"LSTM"} and set(cv.category) == {"corner"}
    # Called again it reuses what it made, and finishes a run that was interrupted (here: before its trials table);
    # with other settings it refuses and keeps it.
    (out / "B" / "trials.parquet").unlink()
    assert study.main(argv) == 0
    printed = capsys.readouterr().out
    assert "reusing" in printed and "kept from the run already there (--resume), none simulated" in printed
    assert (out / "B" / "trials.parquet").is_file()
    before = (out / "models" / "detector.pt").read_bytes()
    assert study.main([*argv[:4], "2", *argv[5:]]) == 2
    assert "other settings" in capsys.readouterr().err
    assert (out / "models" / "detector.pt").read_bytes() == before
    # --overwrite deletes the study's outputs in its folder, nothing else.
    (out / "notes.txt").write_text("mine")
    assert study.main([*argv[:4], "2", "--no-cv", "--online", "--overwrite"]) == 0
    assert (out / "notes.txt").read_text() == "mine"
    assert not (out / "B").exists() and not (out / "cv_detector.parquet").exists()
    assert json.loads((out / "study.json").read_text())["config"]["detector_force_augmentation"] == 2.0


def test_deployed_models_study_refuses_what_it_could_damage_or_misread(quick_runs, tmp_path, capsys):
    study = _script("deployed_models_study")
    a = str(quick_runs["A"])

    def refused(*args, message):
        assert study.main([a, "--force", "2", "--no-cv", *args]) == 2
        assert message in capsys.readouterr().err

    # Not an A run.
    assert study.main([str(quick_runs["B"]), "--out", str(tmp_path / "b"), "--force", "2"]) == 2
    assert "no cross-validation settings" in capsys.readouterr().err
    # An --out that is a run's folder, holds the A run, or is someone else's folder: refused, even with --overwrite.
    refused("--out", str(quick_runs["B"]), "--online", "--overwrite", message="a run's folder")
    assert (quick_runs["B"] / "trials.parquet").is_file()
    refused("--out", str(quick_runs["A"].parent), "--online", "--overwrite", message="which the study reads")
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "B").mkdir()
    refused("--out", str(mine), "--online", "--overwrite", message="no study.json")
    assert (mine / "B").is_dir()
    # A baseline that is another experiment, or B made with other models: refused before anything is trained.
    out = tmp_path / "study"
    refused("--out", str(out), "--online", "B", "--baseline-b", str(quick_runs["C"]), message="not an Experiment B")
    other = tmp_path / "B-other"
    shutil.copytree(quick_runs["B"], other)
    summary = json.loads((other / "summary.json").read_text())
    summary["online"]["models_sha256"]["detector"] = "0" * 64
    (other / "summary.json").write_text(json.dumps(summary))
    refused("--out", str(out), "--online", "B", "--baseline-b", str(other), message="not run with the models")
    assert not out.exists()


def test_deployed_models_study_reads_an_older_runs_estimator_windows(quick_runs):
    """A run that does not record the estimator's window factor predates it: its estimator was trained on the
    detector's factor, whatever this version's default; a run that records it keeps its own."""
    study = _script("deployed_models_study")
    run = load_run(quick_runs["A"])
    stored = run.summary["cross_validation"]["config"]
    assert study.study_config(run, study.Changes()).final_estimator_window_factor == stored.get(
        "final_estimator_window_factor"
    )
    older = {k: v for k, v in stored.items() if k != "final_estimator_window_factor"}
    old_run = SimpleNamespace(
        path=run.path, summary={"cross_validation": {"config": older | {"final_window_factor": 2.0}}}
    )
    cfg = study.study_config(old_run, study.Changes())
    assert cfg.final_estimator_window_factor is None and cfg.final_window_factor_of("estimator") == 2.0
    assert (
        study.study_config(old_run, study.Changes(estimator_window_factor=6.0)).final_window_factor_of("estimator")
        == 6.0
    )


def test_deployed_models_study_trains_the_estimator_on_more_windows(quick_runs, tmp_path, capsys):
    study = _script("deployed_models_study")
    out = tmp_path / "k3"
    assert study.main([str(quick_runs["A"]), "--out", str(out), "--estimator-window-factor", "3", "--online"]) == 0
    assert "cross-validation: skipped (f = 1: the run's)" in capsys.readouterr().out
    # The detector is the run's, bit for bit; the estimator was trained on three times the CV's windows.
    assert _weights_sha(out / "models", "detector") == _weights_sha(quick_runs["A"] / "models", "detector")
    assert _weights_sha(out / "models", "estimator") != _weights_sha(quick_runs["A"] / "models", "estimator")
    cv_windows = load_run(quick_runs["A"]).summary["cross_validation"]["config"]["estimator_windows"]
    trained = json.loads((out / "models" / "estimator.json").read_text())["training"]["windows"]
    assert 3 * cv_windows <= trained < 3 * cv_windows + 100  # rounded up per trial
    assert not (out / "cv_detector.parquet").exists()


MANY_PLOTS_FIGURE = ROOT.parent / "shared" / "reference" / "Many_Plots.png"


@pytest.mark.skipif(
    not MANY_PLOTS_FIGURE.exists(), reason="needs ../shared/reference/Many_Plots.png beside the checkout"
)
def test_the_many_plots_table_is_what_the_figure_shows():
    from phri_sim.driving_stats import MANY_PLOTS, MANY_PLOTS_L_P_CM

    read = _script("digitize_many_plots").digitize(MANY_PLOTS_FIGURE)
    index = {"duration_s": 0, "avg_speed_cms": 1, "peak_time_pct": 2}
    tolerance = {"duration_s": 0.015, "avg_speed_cms": 0.015, "peak_time_pct": 0.1}
    hidden = []
    for (quantity, colour, iod), values in read.items():
        table = MANY_PLOTS[(colour, iod)][index[quantity]]
        for lp, value, expected in zip(MANY_PLOTS_L_P_CM, values, table, strict=True):
            if value is None:
                hidden.append((quantity, colour, iod, lp))
            else:
                assert value == pytest.approx(expected, abs=tolerance[quantity]), (quantity, colour, iod, lp)
    assert len(read) == 3 * 5 * 2
    assert hidden == [("avg_speed_cms", "cyan", 3.0, 24.0)]  # the one value read by eye


def test_the_digitizer_refuses_a_file_that_is_not_the_figure(tmp_path, capsys):
    bad = tmp_path / "Many_Plots.png"
    bad.write_bytes(b"not a png")
    assert _script("digitize_many_plots").main([str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: cannot read")
