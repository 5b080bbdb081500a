"""The README's main job: the quick A -> B -> C chain, end to end."""

from __future__ import annotations

import numpy as np
import pytest

from phri_sim.data import load_run
from phri_sim.learning.artifacts import load_model
from phri_sim.learning.features import DETECTOR_WINDOW, ESTIMATOR_WINDOW


def test_quick_a_collects_cross_validates_and_trains(quick_runs):
    run = load_run(quick_runs["A"])
    assert (run.trials.status == "ok").all(), run.trials.error[run.trials.status != "ok"].tolist()  # deterministic
    cv = run.cv_results
    assert set(cv.category) == {"subject", "lp", "corner", "iod"}
    assert {"LSTM", "CNN", "MLP", "LSTM-t", "CNN-x", "GPR-x", "DTW-t", "MJ-x"} <= set(cv.model)
    assert np.isfinite(cv.value).mean() > 0.95
    load_model(run.models_dir, "detector", task="subtask", window=DETECTOR_WINDOW)
    load_model(run.models_dir, "estimator", task="progress", window=ESTIMATOR_WINDOW, target="lambda")
    report = (quick_runs["A"] / "report.md").read_text()
    assert "Offline models" in report
    assert "Driving beside the calibration targets" in report


def test_every_held_out_trial_is_scored_once_in_the_fold_of_its_own_condition(quick_runs):
    """Structured k-fold: a trial is tested only in the fold that holds out its subject, L_p, corner or IoD."""
    run = load_run(quick_runs["A"])
    cv = run.cv_results
    own = run.trials.set_index("trial_id")
    condition = {"subject": own.subject, "lp": own.lp_cm.astype(float), "corner": own.corner, "iod": own.iod}
    for category, rows in cv.groupby("category"):
        expected = condition[category].astype(str).reindex(rows.trial_id).to_numpy()
        assert (rows.fold.astype(str).to_numpy() == expected).all(), category
        counts = rows.groupby(["model", "metric", "trial_id"]).size()
        assert (counts == 1).all(), counts[counts != 1].head()
        assert set(rows.trial_id) == set(run.ok_trials.trial_id), category


def test_quick_b_and_c_run_the_models_online(quick_runs):
    from sklearn.metrics import accuracy_score, f1_score

    b, c = load_run(quick_runs["B"]), load_run(quick_runs["C"])
    assert set(b.trials.controller) == {"C1", "C2", "C3"}
    assert set(c.trials.controller) == {"C3"}
    assert set(c.trials.workpiece) == {"drill"}
    for run in (b, c):
        ok = run.ok_trials
        assert len(ok) == len(run.trials), run.trials.error[run.trials.status != "ok"].tolist()
        signals = {t: run.signals(t, columns=["phase", "phase_pred", "progress_est"]) for t in ok.trial_id}
        truth = np.concatenate([s.phase.to_numpy() for s in signals.values()])
        pred = np.concatenate([s.phase_pred.to_numpy() for s in signals.values()])
        assert set(np.unique(pred)) <= {0, 1, 2, 3} and len(np.unique(pred)) >= 3  # the detector reads subtasks
        # The report's pooled figures are those of every step of the recorded signals (sklearn's, on them).
        section = run.summary["online"]
        assert section["accuracy"] == pytest.approx(accuracy_score(truth, pred), rel=1e-12)
        assert section["weighted_f1"] == pytest.approx(f1_score(truth, pred, average="weighted"), rel=1e-9)
        assert np.asarray(section["confusion"]).sum() == len(truth)
        # Under C3 the estimator has an output only while the detector says Driving.
        for trial_id in ok.trial_id[ok.controller == "C3"]:
            s = signals[trial_id]
            has_estimate = np.isfinite(s.progress_est.to_numpy())
            assert has_estimate.any(), trial_id
            assert (s.phase_pred.to_numpy()[has_estimate] == 2).all(), trial_id
        assert "the learned models online" in (run.path / "report.md").read_text()


def test_online_section_scores_the_estimator_before_and_after_the_adaptation(quick_runs):
    # The quick models rarely adapt before Contact, so the figures may be NaN here; their arithmetic is tested on
    # a hand-made run (tests/test_online.py::test_the_report_scores_the_estimator_before_and_after_the_adaptation).
    section = load_run(quick_runs["B"]).summary["online"]
    for key in ("rmse_before_adaptation", "r2_before_adaptation", "rmse_after_adaptation", "after_adaptation_share"):
        assert key in section
    assert "before the adaptation (C3)" in (quick_runs["B"] / "report.md").read_text()
    # The online models' per-trial metrics are compared between controllers as the task metrics are.
    assert {"online_accuracy", "online_weighted_f1", "estimator_rmse", "estimator_r2", "effort_j"} <= {
        t["metric"] for t in section["tests"]
    }
    # ... and so are concurrency, fluctuation, maximum threshold and mistiming, from each trial's signals.
    from phri_sim.online_report import TIMING_METRICS

    assert set(TIMING_METRICS) <= {t["metric"] for t in section["tests"]}
    assert set(TIMING_METRICS) <= set(section["task_metrics"])
    assert "subtask concurrency" in (quick_runs["B"] / "report.md").read_text()
    assert "the paper found no significant difference" in (quick_runs["B"] / "report.md").read_text()


def test_drilling_report_says_when_the_drill_runs(quick_runs):
    c = load_run(quick_runs["C"])
    assert c.info["spindle"]["switch_on"] == "start"
    assert "The drill's motor is switched on at the start of the trial" in (c.path / "report.md").read_text()
    assert load_run(quick_runs["B"]).info["spindle"] is None


def test_quick_chain_writes_one_recording_per_experiment(quick_runs):
    root = quick_runs["A"].parent.parent
    for name in "ABC":
        path = root / f"rec-{name}-quick.rrd"
        assert path.is_file() and path.stat().st_size > 10_000, path
    assert not (root / "rec.rrd").exists()


def test_skip_existing_refuses_another_model_setting(quick_runs, capsys, tmp_path):
    import json
    import shutil

    from phri_sim.run_experiment import main

    before = (quick_runs["B"] / "summary.json").read_bytes()
    args = ["B", "--quick", "--out", str(quick_runs["B"]), "--skip-existing", "--no-progress"]
    args += ["--models", str(quick_runs["A"] / "models")]
    assert main([*args, "--update-every", "50"]) == 2
    assert "update_every_steps = 1, not 50" in capsys.readouterr().err
    other = tmp_path / "other-models"  # the same folder, elsewhere, with another detector's checksum
    shutil.copytree(quick_runs["A"] / "models", other)
    meta = json.loads((other / "detector.json").read_text())
    meta["weights_sha256"] = "0" * 64
    (other / "detector.json").write_text(json.dumps(meta))
    args[-1] = str(other)
    assert main(args) == 2
    assert "was run with other models" in capsys.readouterr().err
    assert (quick_runs["B"] / "summary.json").read_bytes() == before
    args[-1] = str(quick_runs["A"] / "models")  # the run's own settings: skipped, its report rewritten the same
    assert main(args) == 0
    again = json.loads((quick_runs["B"] / "summary.json").read_text())["online"]
    first = json.loads(before)["online"]
    assert again["accuracy"] == first["accuracy"] and again["models_sha256"] == first["models_sha256"]


def test_resume_refuses_another_model_setting(quick_runs, capsys, tmp_path):
    """``run.json`` records the learned controllers' settings: a resumed run cannot mix trials run with others."""
    import json
    import shutil

    from phri_sim.run_experiment import main

    copy = tmp_path / "B"
    shutil.copytree(quick_runs["B"], copy)
    for name in ("trials.parquet", "summary.json", "report.md"):  # as if interrupted: run.json and signals stay
        (copy / name).unlink()
    before = sorted(p.name for p in (copy / "signals").iterdir())
    models = ["--models", str(quick_runs["A"] / "models")]
    args = ["B", "--quick", "--out", str(copy), "--resume", "--no-progress", *models]
    assert main([*args, "--update-every", "250"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "it was run with update_every_steps = 1, not 250" in err[0], err
    assert main([*args, "--latency-steps", "5"]) == 2
    assert "it was run with latency_steps = 0, not 5" in capsys.readouterr().err
    assert sorted(p.name for p in (copy / "signals").iterdir()) == before
    # A run of an older version has no online settings in run.json: --skip-existing checks its summary's copy.
    old = tmp_path / "B-old"
    shutil.copytree(quick_runs["B"], old)
    info = json.loads((old / "run.json").read_text())
    del info["online"]
    (old / "run.json").write_text(json.dumps(info))
    skip = ["B", "--quick", "--out", str(old), "--skip-existing", "--no-progress"]
    assert main([*skip, *models, "--update-every", "50"]) == 2
    assert "was run with update_every_steps = 1, not 50" in capsys.readouterr().err


def test_reused_cross_validation_keeps_its_wall_time(quick_runs, tmp_path):
    """--skip-existing with the cross-validation done and the models missing retrains the models only; the report
    keeps the wall time of the run that cross-validated (it read 0 s, the time to load the results)."""
    import shutil

    from phri_sim.run_experiment import main

    copy = tmp_path / "A"
    shutil.copytree(quick_runs["A"], copy)
    shutil.rmtree(copy / "models")
    cv_s = load_run(copy).summary["cross_validation"]["seconds"]["cv_s"]
    assert cv_s > 1.0
    assert main(["A", "--quick", "--out", str(copy), "--skip-existing", "--no-progress"]) == 0
    again = load_run(copy)
    assert again.summary["cross_validation"]["seconds"]["cv_s"] == cv_s
    assert f"Cross-validation wall time {cv_s:.0f} s" in (copy / "report.md").read_text()
    assert (copy / "models" / "detector.pt").read_bytes() == (quick_runs["A"] / "models" / "detector.pt").read_bytes()


def test_skip_existing_trains_again_models_of_other_settings(quick_runs, tmp_path, capsys):
    """--skip-existing keeps models only when they record the settings this version trains them with: a model of
    another window factor (as the deployed estimator's before its default changed) is trained again, the
    cross-validation reused; models that fit are skipped."""
    import json
    import shutil

    from phri_sim.run_experiment import main

    copy = tmp_path / "A"
    shutil.copytree(quick_runs["A"], copy)
    meta_path = copy / "models" / "estimator.json"
    meta = json.loads(meta_path.read_text())
    meta["training"]["config"]["window_factor"] = 2.0
    meta_path.write_text(json.dumps(meta))
    assert main(["A", "--quick", "--out", str(copy), "--skip-existing", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "the estimator was trained with window_factor = 2.0, not 1.5); training them again" in out
    assert "cross-validation exists in" in out and "reused" in out
    for name in ("detector.pt", "estimator.pt"):
        assert (copy / "models" / name).read_bytes() == (quick_runs["A"] / "models" / name).read_bytes()
    assert main(["A", "--quick", "--out", str(copy), "--skip-existing", "--no-progress"]) == 0
    assert "cross-validation and models exist" in capsys.readouterr().out
