"""The experiment runner and its dataset: schema, determinism across workers and backends, kill and resume,
recorded failures, and one-line usage errors."""

from __future__ import annotations

import json
import math
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from phri_sim.data import (
    CV_COLUMNS,
    SIGNAL_SCHEMA,
    TRIAL_COLUMNS,
    load_run,
    read_cv_results,
    read_trial_summary,
)
from phri_sim.experiments import load_experiment
from phri_sim.paths import experiments_dir
from phri_sim.run_experiment import main
from phri_sim.runner import CollectionOptions, collect
from phri_sim.safety import SafetyLimits

TINY = """name = "T"
description = "a tiny test experiment"
workpiece = "spring"
lp_cm = [12, 20]
square_cm = 15
corners = ["TL", "BR"]
iod = [3]
repetitions = {reps}
subjects = ["S1"]
controllers = ["rule"]
"""


@pytest.fixture(scope="module")
def definition(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("def") / "T.toml"
    path.write_text(TINY.format(reps=2))  # 8 trials
    return path


def _run_cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "phri_sim.run_experiment", *args], capture_output=True, text=True, timeout=600
    )


def _files(run_dir: Path) -> dict[str, bytes]:
    files = {"trials.parquet": (run_dir / "trials.parquet").read_bytes()}
    for path in sorted((run_dir / "signals").glob("*.parquet")):
        files[path.name] = path.read_bytes()
    return files


@pytest.fixture(scope="module")
def reference(definition, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("runs") / "one_worker"
    assert main([str(definition), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    return out


def test_dataset_schema(reference):
    run = load_run(reference)
    assert len(run.trials) == 8
    assert all(c in run.trials.columns for c in TRIAL_COLUMNS)
    assert set(run.trials.status) == {"ok"}
    assert (run.trials.controller == "rule").all()
    for trial_id, signals in run.iter_signals():
        assert list(signals.columns[: len(SIGNAL_SCHEMA)]) == list(SIGNAL_SCHEMA)
        assert signals.t.dtype == np.float64
        assert set(signals.phase.unique()) == {0, 1, 2, 3}
        assert signals.t.diff().dropna().round(6).eq(0.002).all()
        assert read_trial_summary(run.signals_path(trial_id))["trial_id"] == trial_id
    assert run.summary["collection"]["trials"]["ok"] == 8
    assert "Driving" in (reference / "report.md").read_text()


def test_two_workers_give_identical_files(definition, reference, tmp_path):
    out = tmp_path / "two"
    assert main([str(definition), "--out", str(out), "--workers", "2", "--no-progress"]) == 0
    assert _files(out) == _files(reference)


def test_kill_then_resume_gives_identical_files(definition, reference, tmp_path):
    out = tmp_path / "killed"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "phri_sim.run_experiment",
            str(definition),
            "--out",
            str(out),
            "--workers",
            "1",
            "--no-progress",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and len(list((out / "signals").glob("*.parquet"))) < 3:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    finished = len(list((out / "signals").glob("*.parquet")))
    assert 3 <= finished < 8, "the run must be killed mid-way"
    assert not (out / "trials.parquet").exists()
    result = _run_cli(str(definition), "--out", str(out), "--workers", "2", "--resume", "--no-progress")
    assert result.returncode == 0, result.stderr
    assert _files(out) == _files(reference)
    assert load_run(out).summary["collection"]["timing"]["trials_resumed"] == finished
    assert not list((out / "signals").glob(".*"))  # no temporary files left


def test_resume_of_a_finished_run_reports_no_throughput(definition, reference, tmp_path):
    """Every trial kept: nothing was simulated, so no real-time factor (it read 0.0)."""
    out = tmp_path / "finished"
    shutil.copytree(reference, out)
    result = _run_cli(str(definition), "--out", str(out), "--resume", "--no-progress")
    assert result.returncode == 0, result.stderr
    assert "all kept from the run already there (--resume), none simulated" in result.stdout
    timing = load_run(out).summary["collection"]["timing"]
    assert timing["trials_run"] == 0 and timing["trials_resumed"] == 8
    assert math.isnan(timing["real_time_factor"])
    assert (
        "No trial simulated: all 8 were kept from the run already there (--resume)." in (out / "report.md").read_text()
    )


def test_forced_failure_is_recorded_and_the_run_completes(definition, tmp_path):
    experiment = load_experiment(definition)
    # A 3 cm/s speed limit stops every trial early in Driving.
    options = CollectionOptions(workers=1, progress=False, safety=SafetyLimits(max_speed_m_per_s=0.03))
    result = collect(experiment, tmp_path / "fail", options)
    assert result.failed == len(result.trials) == 8
    assert result.trials.error.str.contains("speed").all()
    run = load_run(tmp_path / "fail")
    assert len(run.trials) == 8
    signals = run.signals(run.trials.trial_id.iloc[0])
    assert len(signals) > 0  # the failed trial's signals are kept for inspection


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["Z"], "unknown experiment 'Z'"),
        (["A", "--workers", "0"], "--workers must be at least 1"),
        (["A", "--bogus"], "unrecognized arguments: --bogus"),
        (["A", "--resume", "--overwrite"], "exclude each other"),
        (["A", "--seed", "x"], "--seed: invalid int value"),
        (["A", "--address", "1.2.3.4:6379"], "--address needs --backend ray"),
        (["quick", "--out", "somewhere"], "--out does not apply to quick"),
        (["A", "--workers", "100000"], "--workers 100000: at most"),
        (["A", "--rerun-trials", "2"], "--rerun-trials needs --rerun"),
        (["A", "--rerun", "x.rrd", "--rerun-trials", "\u00b2"], "unknown trial ids"),
    ],
)
def test_usage_errors_one_line_exit_2(args, message):
    result = _run_cli(*args)
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error:") and message in lines[0], lines[0]


def test_existing_run_is_not_overwritten(reference):
    before = _files(reference)
    result = _run_cli(str(reference.parent / "missing.toml"), "--out", str(reference))
    assert result.returncode == 2
    result = _run_cli("A", "--quick", "--out", str(reference))
    assert result.returncode == 2
    assert "--resume" in result.stderr
    assert _files(reference) == before


def test_overwrite_removes_what_the_old_data_produced(definition, reference, tmp_path):
    out = tmp_path / "again"
    assert main([str(definition), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
    (out / "models").mkdir()
    (out / "models" / "detector.pt").write_bytes(b"old")
    (out / "cv_results.parquet").write_bytes(b"old")
    assert main([str(definition), "--out", str(out), "--workers", "1", "--no-progress", "--overwrite"]) == 0
    assert not (out / "models").exists() and not (out / "cv_results.parquet").exists()
    assert _files(out) == _files(reference)


def test_ray_backend_gives_identical_files(definition, reference, tmp_path):
    pytest.importorskip("ray")
    out = tmp_path / "ray"
    code = main([str(definition), "--out", str(out), "--backend", "ray", "--no-progress"])
    assert code == 0
    assert _files(out) == _files(reference)


def _recorded_trials(rrd: Path) -> set[str]:
    import rerun.chunk as rc

    paths = rc.RrdReader(rrd).store().schema().entity_paths()
    return {p.split("/")[2] for p in paths if p.startswith("/trials/")}


def test_rerun_recording_from_the_cli(definition, reference, tmp_path, capsys):
    out = tmp_path / "rr"
    rrd = tmp_path / "trials.rrd"
    args = [str(definition), "--out", str(out), "--workers", "2", "--no-progress", "--rerun", str(rrd)]
    assert main([*args, "--rerun-trials", "2"]) == 0
    # The recording holds the first two completed trials, and recording changes nothing in the data (written by
    # two workers here, by one for the reference).
    first_two = set(load_run(out).ok_trials.trial_id[:2])
    assert len(first_two) == 2 and _recorded_trials(rrd) == first_two
    assert _files(out) == _files(reference)
    # With the collection skipped, the recording asked for is written from the data already there.
    again = tmp_path / "again.rrd"
    capsys.readouterr()
    assert main([*args[:-1], str(again), "--rerun-trials", "3", "--skip-existing"]) == 0
    assert "skipped" in capsys.readouterr().out
    assert _recorded_trials(again) == set(load_run(out).ok_trials.trial_id[:3])
    assert _files(out) == _files(reference)


def test_resume_refuses_a_run_made_with_another_spindle(tmp_path):
    from phri_sim.data import atomic_write_json
    from phri_sim.errors import DatasetError
    from phri_sim.runner import _run_info

    c, variant = load_experiment("C").quick(), load_experiment("C-spindle-go").quick()
    assert [s.trial_id for s in c.trials(0)] == [s.trial_id for s in variant.trials(0)]
    out = tmp_path / "c"
    out.mkdir()
    # An interrupted quick C run (its run.json), resumed with the drill switched on at GO instead.
    atomic_write_json(out / "run.json", _run_info(c, c.trials(0), CollectionOptions(), True))
    with pytest.raises(DatasetError, match="spindle differs"):
        collect(variant, out, CollectionOptions(resume=True, progress=False), quick=True)


def test_bad_spindle_table_is_one_line_exit_2(tmp_path):
    path = tmp_path / "C-bad.toml"
    text = (experiments_dir() / "C.toml").read_text().replace('switch_on = "start"', 'switch_on = "never"')
    path.write_text(text)
    result = _run_cli(str(path), "--out", str(tmp_path / "out"))
    assert result.returncode == 2
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "switch_on" in lines[0], result.stderr
    assert not (tmp_path / "out").exists()


def test_definitions_and_trial_ids_are_checked_before_anything_runs(definition, tmp_path, capsys):
    mixed = tmp_path / "mixed.toml"
    mixed.write_text(TINY.format(reps=1).replace('controllers = ["rule"]', 'controllers = ["rule", "C3"]'))
    assert main([str(mixed), "--out", str(tmp_path / "m"), "--no-progress"]) == 2
    assert "'rule'" in capsys.readouterr().err
    assert not (tmp_path / "m").exists()
    rrd = tmp_path / "x.rrd"
    code = main([str(definition), "--out", str(tmp_path / "r"), "--rerun", str(rrd), "--rerun-trials", "T-nope"])
    assert code == 2
    assert "unknown trial ids" in capsys.readouterr().err
    assert not (tmp_path / "r").exists() and not rrd.exists()


def _run_bytes(run_dir: Path) -> dict[str, bytes]:
    """Every file of a run, for checking that a refused command left it as it was."""
    return {str(p.relative_to(run_dir)): p.read_bytes() for p in sorted(run_dir.rglob("*")) if p.is_file()}


def test_skip_existing_refuses_a_folder_that_holds_another_run(reference, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # no runs/ here: the refusal must come before the models are looked for
    other = tmp_path / "U.toml"
    other.write_text(TINY.format(reps=2).replace('name = "T"', 'name = "U"'))
    before = _run_bytes(reference)
    assert main([str(other), "--out", str(reference), "--skip-existing", "--no-progress"]) == 2
    assert "holds a different run (experiment differs)" in capsys.readouterr().err
    assert main(["C", "--quick", "--out", str(reference), "--skip-existing", "--no-progress"]) == 2
    assert "different run" in capsys.readouterr().err
    assert _run_bytes(reference) == before


def test_skip_existing_renders_the_report_again_from_the_stored_summary(definition, reference, tmp_path, capsys):
    """A report rendered by an older version is brought up to date from ``summary.json``; the data stay as they
    are."""
    copy = tmp_path / "copy"
    shutil.copytree(reference, copy)
    (copy / "report.md").write_text("an older version's report")
    before = {k: v for k, v in _run_bytes(copy).items() if k != "report.md"}
    assert main([str(definition), "--out", str(copy), "--skip-existing", "--no-progress"]) == 0
    assert (copy / "report.md").read_bytes() == (reference / "report.md").read_bytes()
    assert {k: v for k, v in _run_bytes(copy).items() if k != "report.md"} == before
    # A summary this version cannot render (an older version's, say) leaves the report as it was, with a note.
    summary = json.loads((copy / "summary.json").read_text())
    del summary["collection"]["timing"]
    (copy / "summary.json").write_text(json.dumps(summary))
    (copy / "report.md").write_text("an older version's report")
    assert main([str(definition), "--out", str(copy), "--skip-existing", "--no-progress"]) == 0
    assert "report.md is kept as it was" in capsys.readouterr().err
    assert (copy / "report.md").read_text() == "an older version's report"


def test_out_that_is_a_file_and_unreadable_run_json_are_one_line_errors(definition, reference, tmp_path, capsys):
    a_file = tmp_path / "notes.txt"
    a_file.write_text("keep me")
    for out in (a_file, a_file / "sub"):
        assert main([str(definition), "--out", str(out), "--no-progress"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "is a file, not a folder" in err[0], err
    assert a_file.read_text() == "keep me"
    broken = tmp_path / "broken"
    broken.mkdir()
    for text, message in (("{not json", "not readable as JSON"), ("[1, 2]", "not a run's JSON file")):
        (broken / "run.json").write_text(text)
        assert main([str(definition), "--out", str(broken), "--resume", "--no-progress"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and message in err[0] and "--overwrite starts the run over" in err[0], err
        assert (broken / "run.json").read_text() == text


def test_an_unreachable_ray_cluster_costs_nothing(definition, reference, tmp_path, capsys):
    pytest.importorskip("ray")
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(reference, copy)
    before = _run_bytes(copy)
    args = [str(definition), "--out", str(copy), "--overwrite", "--backend", "ray", "--address", "127.0.0.1:1"]
    assert main([*args, "--no-progress"]) == 2  # port 1: nothing listens there
    assert "cannot reach the Ray cluster" in capsys.readouterr().err
    assert _run_bytes(copy) == before


def test_a_ray_that_cannot_start_costs_nothing(definition, reference, tmp_path, capsys, monkeypatch):
    # No Ray instance runs here: address "auto" passes the port check (there is no port to knock on) and fails only
    # in ray.init, which now comes before --overwrite deletes anything.
    pytest.importorskip("ray")
    import shutil

    monkeypatch.delenv("RAY_ADDRESS", raising=False)
    copy = tmp_path / "copy"
    shutil.copytree(reference, copy)
    before = _run_bytes(copy)
    args = [str(definition), "--out", str(copy), "--overwrite", "--backend", "ray", "--address", "auto"]
    assert main([*args, "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot start or join Ray at auto" in err[0], err
    assert _run_bytes(copy) == before


@pytest.mark.parametrize(
    ("option", "mount"), [("--overwrite", ""), ("--resume", ""), ("--skip-existing", ""), ("--overwrite", "models")]
)
def test_a_run_folder_that_cannot_be_written_in_costs_nothing(definition, reference, tmp_path, capsys, option, mount):
    # A read-only mount, faked: no file can be created in the copy, or in its models/ alone, which --overwrite would
    # empty after signals/ and the tables (root passes permission bits, so no chmod).
    import shutil
    import tempfile

    copy = tmp_path / "copy"
    shutil.copytree(reference, copy)
    (copy / "models").mkdir()
    (copy / "models" / "detector.json").write_text("{}")
    before = _run_bytes(copy)
    real = tempfile.TemporaryFile
    read_only_folder = (copy / mount).resolve()

    def read_only(*args, dir=None, **kwargs):
        if dir is not None and Path(dir).resolve().is_relative_to(read_only_folder):
            raise OSError(30, "Read-only file system")
        return real(*args, dir=dir, **kwargs)

    with pytest.MonkeyPatch.context() as m:
        m.setattr(tempfile, "TemporaryFile", read_only)
        assert main([str(definition), "--out", str(copy), option, "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot write in it (Read-only file system)" in err[0], err
    assert _run_bytes(copy) == before


def test_a_rerun_path_that_cannot_be_written_is_refused_first(definition, tmp_path, capsys):
    a_file = tmp_path / "f"
    a_file.write_text("")
    code = main([str(definition), "--out", str(tmp_path / "r"), "--rerun", str(a_file / "x.rrd"), "--no-progress"])
    assert code == 2
    assert "is a file, not a folder" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()
    # A folder that cannot be created (/proc refuses even root): refused before the collection, not after it.
    code = main([str(definition), "--out", str(tmp_path / "r"), "--rerun", "/proc/phri-sim/x.rrd", "--no-progress"])
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--rerun /proc/phri-sim/x.rrd: cannot write there" in err[0], err
    assert not (tmp_path / "r").exists()


def test_a_rerun_path_onto_a_runs_data_or_without_rrd_is_refused_first(definition, reference, tmp_path, capsys):
    """``--rerun runs/X/trials.parquet`` used to replace the run's trial table with a recording."""
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(reference, copy)
    before = _files(copy)
    for target, says in ((copy / "trials.parquet", ".rrd"), (tmp_path / "trials", ".rrd")):
        code = main([str(definition), "--out", str(copy), "--skip-existing", "--rerun", str(target), "--no-progress"])
        assert code == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and f"--rerun {target}: a Rerun recording's name must end in {says}" in err[0], err
    notes = tmp_path / "notes.rrd"
    notes.write_bytes(b"not a recording")
    code = main([str(definition), "--out", str(copy), "--skip-existing", "--rerun", str(notes), "--no-progress"])
    assert code == 2
    assert "exists and is not a Rerun recording" in capsys.readouterr().err
    assert _files(copy) == before and notes.read_bytes() == b"not a recording"


def test_an_out_folder_that_cannot_be_created_is_one_line(definition, capsys):
    assert main([str(definition), "--out", "/proc/phri-sim-run", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "/proc/phri-sim-run: cannot create the run folder" in err[0], err


def test_a_definition_name_with_a_dot_names_its_own_folder():
    from phri_sim.run_experiment import _folder

    assert _folder("T.v2") == "T.v2"  # not runs/T (a "C.v2" must not write into runs/C)
    assert _folder("experiments/studies/C-on-spring.toml") == "C-on-spring"
    assert _folder("C-spindle-go") == "C-spindle-go"


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (('name = "T"', 'name = "x/y"'), "name must be letters"),
        (('name = "T"', 'name = ""'), "name must be letters"),
        (('name = "T"', "name = { a = 1 }"), "name must be letters"),
        (("repetitions = 1", "repetitions = true"), "repetitions must be an integer"),
        (('subjects = ["S1"]', 'subjects = ["S1", "S1"]'), "subjects lists a value twice"),
        (("lp_cm = [12, 20]", "lp_cm = [12, 12.0]"), "lp_cm lists a value twice"),
        (("lp_cm = [12, 20]", 'lp_cm = ["12"]'), "lp_cm must hold numbers, not '12'"),
        (("square_cm = 15", 'square_cm = "15"'), "square_cm must hold numbers, not '15'"),
        (("square_cm = 15", "square_cm = true"), "square_cm must hold numbers, not True"),
        # Two trials would share one id (and one signals file): the ids print L_p with %g.
        (("lp_cm = [12, 20]", "lp_cm = [12, 12.0000001]"), "print alike in the trial ids (12, 12)"),
        (('name = "T"', f'name = "{"T" * 65}"'), "name has 65 characters, at most 64"),
        (('description = "a tiny test experiment"', "description = 3"), "description must be a string, not 3"),
    ],
)
def test_bad_definitions_are_one_line_errors(edit, message, tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(TINY.format(reps=1).replace(*edit))
    assert main([str(path), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not (tmp_path / "out").exists()


def test_a_definition_that_is_not_text_is_a_one_line_error(tmp_path, capsys):
    path = tmp_path / "binary.toml"
    path.write_bytes(b'name = "\xff\xfe"\n\x00\x01')
    assert main([str(path), "--out", str(tmp_path / "out"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "malformed TOML" in err[0], err


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--rerun", "x.rrd", "--rerun-trials", "0"], "--rerun-trials names no trial"),
        (["--rerun", "x.rrd", "--rerun-trials", " , "], "--rerun-trials ' , ' names nothing"),
        (["--rerun", "x.rrd", "--rerun-trials", "T-1,,T-2"], "has an empty name"),
        (["--rerun", "x.rrd", "--rerun-trials", "T-1,T-1"], "names one twice"),
        (["--update-every", "50"], "which T does not run"),
        (["--latency-steps", "5"], "which T does not run"),
        (["--models", "somewhere"], "which T does not run"),
    ],
)
def test_options_that_would_be_ignored_are_refused(definition, extra, message, tmp_path, capsys):
    """Flags for the learned controllers on a rule-only definition, and an empty trial list, are refused up front."""
    try:
        code = main([str(definition), "--out", str(tmp_path / "out"), "--no-progress", *extra])
    except SystemExit as exc:  # argparse's usage errors
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert not (tmp_path / "out").exists()


def test_a_definition_named_a_runs_the_offline_stage_too(tmp_path, monkeypatch):
    # experiments/A.toml given by its path, or a variant that keeps A's name, collects, cross-validates and trains
    # the final models, as `A` does (with --overwrite, collecting alone would delete the old models and make none).
    import phri_sim.run_experiment as cli

    learned: list[Path] = []
    monkeypatch.setattr(cli, "run_learning", lambda args, out, quick: learned.append(out))
    for name, expected in (("A", 1), ("T", 0)):
        path = tmp_path / f"{name}-tiny.toml"
        path.write_text(TINY.format(reps=1).replace('name = "T"', f'name = "{name}"'))
        out = tmp_path / f"out-{name}"
        assert main([str(path), "--out", str(out), "--workers", "1", "--no-progress"]) == 0
        assert learned == [out] * expected and len(load_run(out).trials) == 4
        learned.clear()


def _copy_run(reference: Path, out: Path) -> dict[str, bytes]:
    shutil.copytree(reference, out)
    return _files(out)


def _broken_data(tmp_path: Path, monkeypatch, file: str, edit) -> None:
    """PHRI_SIM_DATA pointing at a copy of the assets with ``file`` edited; the scene caches cleared."""
    from phri_sim import paths, scene

    data = tmp_path / "data"
    shutil.copytree(paths.assets_dir(), data / "assets")
    path = data / "assets" / "iiwa7" / file
    path.write_text(edit(path.read_text()))
    monkeypatch.setenv("PHRI_SIM_DATA", str(data))
    scene._base_spec.cache_clear()
    scene.home_tip_position.cache_clear()


@pytest.fixture
def clear_scene_caches():
    from phri_sim import scene

    yield
    scene._base_spec.cache_clear()
    scene.home_tip_position.cache_clear()


@pytest.mark.parametrize(
    ("file", "edit", "message"),
    [
        # the robot file, which both scenes include: no `home` keyframe
        ("iiwa7.xml", lambda xml: xml.replace('<key name="home"', '<key name="elsewhere"'), "no keyframe named 'home'"),
        # a truncated file: MuJoCo's parse error spans several lines, the message one
        ("iiwa7.xml", lambda xml: xml[: len(xml) // 2], "cannot load"),
    ],
)
def test_a_broken_scene_fails_before_overwrite_deletes_the_run(
    definition, reference, file, edit, message, tmp_path, capsys, monkeypatch, clear_scene_caches
):
    """A scene file that cannot be used is one line, and the run in --out is intact."""
    _broken_data(tmp_path, monkeypatch, file, edit)
    out = tmp_path / "run"
    before = _copy_run(reference, out)
    assert main([str(definition), "--out", str(out), "--no-progress", "--overwrite"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err
    assert _files(out) == before and (out / "run.json").is_file()


def test_a_broken_drilling_scene_fails_before_overwrite_deletes(
    reference, tmp_path, capsys, monkeypatch, clear_scene_caches
):
    """The spring scene is fine; the drilling board's lacks its target (the trials and the warm-up need it)."""
    _broken_data(tmp_path, monkeypatch, "scene_drill.xml", lambda xml: xml.replace('name="target"', 'name="aim"'))
    drill = tmp_path / "D.toml"
    drill.write_text(TINY.format(reps=1).replace('"spring"', '"drill"').replace("square_cm = 15", "square_cm = 7"))
    out = tmp_path / "run"
    before = _copy_run(reference, out)
    assert main([str(drill), "--out", str(out), "--no-progress", "--overwrite"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "scene_drill.xml has no geom named 'target'" in err[0], err
    assert _files(out) == before


def test_a_run_without_its_run_json_is_not_overwritten(definition, reference, tmp_path, capsys):
    """Without run.json nothing says which run the data are, so no option may delete or extend them."""
    out = tmp_path / "run"
    before = _copy_run(reference, out)
    (out / "run.json").unlink()
    for flags in ([], ["--resume"], ["--overwrite"]):
        assert main([str(definition), "--out", str(out), "--no-progress", "--seed", "1", *flags]) == 2
        err = capsys.readouterr().err
        assert "holds a run's data (trials.parquet, summary.json, signals/) but no run.json" in err, (flags, err)
        assert _files(out) == before
    # The signals alone are a run's data too, and so are A's cross-validation results (beside another run's
    # trials they would be reused as this run's by --skip-existing).
    for name in ("trials.parquet", "summary.json", "report.md"):
        (out / name).unlink(missing_ok=True)
    assert main([str(definition), "--out", str(out), "--no-progress", "--overwrite"]) == 2
    assert "holds a run's data (signals/) but no run.json" in capsys.readouterr().err
    shutil.rmtree(out / "signals")
    (out / "cv_results.parquet").write_bytes(b"A's")
    assert main([str(definition), "--out", str(out), "--no-progress", "--skip-existing"]) == 2
    assert "holds a run's data (cv_results.parquet) but no run.json" in capsys.readouterr().err


def test_a_folder_without_a_run_is_used_and_what_it_holds_is_kept(definition, reference, tmp_path, capsys):
    """A folder with other things in it (a models folder, notes) is not a run: the run goes there, and they stay."""
    out = tmp_path / "mine"
    (out / "models").mkdir(parents=True)
    (out / "models" / "weights.bin").write_bytes(b"mine")
    (out / "notes.txt").write_text("mine")
    assert main([str(definition), "--out", str(out), "--no-progress", "--workers", "1"]) == 0
    assert (out / "models" / "weights.bin").read_bytes() == b"mine"
    assert (out / "notes.txt").read_text() == "mine"
    assert _files(out) == _files(reference)
    # Now the folder holds a run (this one): --overwrite starts it over, and a run's models/ goes with it.
    assert main([str(definition), "--out", str(out), "--no-progress", "--workers", "1", "--overwrite"]) == 0
    assert not (out / "models").exists() and (out / "notes.txt").read_text() == "mine"
    assert _files(out) == _files(reference)


def test_a_run_json_that_is_a_folder_is_named_as_such(definition, tmp_path, capsys):
    out = tmp_path / "run"
    (out / "run.json").mkdir(parents=True)
    assert main([str(definition), "--out", str(out), "--no-progress", "--resume"]) == 2
    assert "run.json is not a file; --overwrite starts the run over" in capsys.readouterr().err


def test_a_stored_record_that_is_not_the_trials_own_is_run_again_on_resume(definition, reference, tmp_path):
    import pyarrow.parquet as pq

    from phri_sim.errors import DatasetError

    out = tmp_path / "run"
    before = _copy_run(reference, out)
    victim = sorted((out / "signals").glob("*.parquet"))[0]
    table = pq.read_table(victim)
    pq.write_table(table.replace_schema_metadata({b"phri_sim.summary": b'{"seed": 12,'}), victim)
    with pytest.raises(DatasetError, match="its stored summary is not valid JSON"):
        read_trial_summary(victim)
    # A record that is valid JSON with the trial's seed but no status is not a finished trial either.
    second = sorted((out / "signals").glob("*.parquet"))[1]
    record = read_trial_summary(second)
    del record["status"]
    pq.write_table(
        pq.read_table(second).replace_schema_metadata({b"phri_sim.summary": json.dumps(record).encode()}), second
    )
    # Nor is a complete record, with the trial's seed, that names another trial (a file copied over it, say).
    third = sorted((out / "signals").glob("*.parquet"))[2]
    record = read_trial_summary(third) | {"trial_id": victim.stem}
    pq.write_table(
        pq.read_table(third).replace_schema_metadata({b"phri_sim.summary": json.dumps(record).encode()}), third
    )
    scalar = out / "scalar.parquet"
    pq.write_table(table.replace_schema_metadata({b"phri_sim.summary": b"[1, 2]"}), scalar)
    with pytest.raises(DatasetError, match="its stored summary is a list, not a table"):
        read_trial_summary(scalar)
    scalar.unlink()
    assert main([str(definition), "--out", str(out), "--no-progress", "--workers", "1", "--resume"]) == 0
    assert _files(out) == before


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--seed", "-1"], "--seed must be at least 0"),
        (["--skip-existing", "--overwrite"], "--skip-existing and --overwrite exclude each other"),
    ],
)
def test_more_usage_errors(definition, argv, message, tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main([str(definition), "--out", str(tmp_path / "out"), *argv])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0], err


def test_skip_existing_makes_damaged_results_again(reference, tmp_path, monkeypatch, capsys):
    """``A --skip-existing`` skips the cross-validation and the final models only when they can be read: a damaged
    ``cv_results.parquet`` is computed again, damaged models trained again, and each says so."""
    import argparse

    import pandas as pd

    import phri_sim.learning.crossval as crossval
    import phri_sim.learning.cv_report as cv_report
    import phri_sim.learning.dataset as dataset
    import phri_sim.run_experiment as cli
    from phri_sim.errors import DatasetError

    out = tmp_path / "A"
    shutil.copytree(reference, out)
    (out / "cv_results.parquet").write_bytes(b"PAR1 damaged")
    (out / "models").mkdir()
    for name in ("detector", "estimator"):
        (out / "models" / f"{name}.json").write_text("{}")
        (out / "models" / f"{name}.pt").write_bytes(b"")
    with pytest.raises(DatasetError, match=r"cv_results\.parquet: not a readable Parquet file"):
        _ = load_run(out).cv_results
    shutil.copy(out / "trials.parquet", tmp_path / "not_cv.parquet")  # readable, but not CV results
    with pytest.raises(DatasetError, match=r"not cross-validation results \(no column category, fold, task"):
        read_cv_results(tmp_path / "not_cv.parquet")
    ran = []
    monkeypatch.setattr(dataset, "load_trial_arrays", lambda run: [])
    monkeypatch.setattr(
        crossval, "cross_validate", lambda *a, **k: ran.append("cv") or (pd.DataFrame({c: [1] for c in CV_COLUMNS}), [])
    )
    monkeypatch.setattr(crossval, "fit_final_models", lambda *a, **k: ran.append("final") or {})
    monkeypatch.setattr(cv_report, "cv_section", lambda *a, **k: {"targets": [], "markdown": ""})
    args = argparse.Namespace(seed=0, workers=1, no_progress=True, skip_existing=True)
    cli.run_learning(args, out, quick=False)
    assert ran == ["cv", "final"]
    printed = capsys.readouterr().out
    assert "the cross-validation results in" in printed and "computing them again" in printed
    assert "the models in" in printed and "training them again" in printed
    assert len(load_run(out).cv_results) == 1


def test_a_run_whose_every_trial_failed_is_an_error(definition, tmp_path, capsys, monkeypatch):
    import phri_sim.runner as runner
    from phri_sim.errors import PhriSimError

    def broken(*args):
        raise PhriSimError("a broken statistic")

    monkeypatch.setattr(runner, "driving_trial_stats", broken)
    out = tmp_path / "out"
    assert main([str(definition), "--out", str(out), "--workers", "1", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no trial of T completed (most often: 'PhriSimError: a broken statistic', 8" in err[0]
    assert len(load_run(out).trials) == 8  # recorded, for inspection
    assert main([str(definition), "--out", str(out), "--no-progress", "--skip-existing"]) == 2
    assert "no trial of T completed" in capsys.readouterr().err


def test_quick_checks_the_models_it_was_given_before_a_runs(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(["quick", "--models", str(tmp_path / "nothing"), "--no-progress"]) == 2
    assert "models folder" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()  # A-quick was not collected


def test_a_corrupt_summary_fails_a_resume_before_any_trial_runs(definition, reference, tmp_path, capsys):
    out = tmp_path / "run"
    before = _copy_run(reference, out)
    (out / "summary.json").write_text('{"collection": ')
    victim = sorted((out / "signals").glob("*.parquet"))[0]
    victim.unlink()
    assert main([str(definition), "--out", str(out), "--no-progress", "--resume"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "summary.json: not readable as JSON" in err[0], err
    assert "delete it and run again with --resume" in err[0]
    assert not victim.exists()  # nothing ran
    assert {k: v for k, v in _files(out).items() if k != victim.name} == {
        k: v for k, v in before.items() if k != victim.name
    }
    # What the message says works: the summary is derived data, made anew by the resume.
    (out / "summary.json").unlink()
    assert main([str(definition), "--out", str(out), "--no-progress", "--resume"]) == 0
    assert _files(out) == before
    assert json.loads((out / "summary.json").read_text())["collection"]["trials"]["ok"] == 8


def test_skip_existing_refuses_a_run_with_a_missing_signals_file(definition, reference, tmp_path, capsys):
    out = tmp_path / "run"
    before = _copy_run(reference, out)
    victim = sorted((out / "signals").glob("*.parquet"))[0]
    victim.unlink()
    assert main([str(definition), "--out", str(out), "--no-progress", "--skip-existing"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "1 completed trials have no signals file" in err[0] and "--resume" in err[0], err
    assert main([str(definition), "--out", str(out), "--no-progress", "--resume"]) == 0
    assert _files(out) == before


def _die(_job):
    os._exit(3)  # a worker killed from outside (SIGKILL, the OOM killer) leaves the pool the same way


def test_a_worker_that_dies_is_one_line_not_a_traceback():
    from phri_sim.errors import PhriSimError
    from phri_sim.parallel import imap_unordered

    with pytest.raises(PhriSimError, match=r"a worker process died \(killed, or out of memory\?\)"):
        list(imap_unordered(_die, [1, 2, 3], workers=2, progress=False))


def test_a_custom_definition_runs_without_experiment_a(definition, tmp_path, monkeypatch):
    """The loop's warm-up runs the experiment being collected, not A's definition (which may be broken or gone)."""
    from phri_sim import paths

    data = tmp_path / "data"
    shutil.copytree(paths.experiments_dir(), data / "experiments")
    (data / "experiments" / "A.toml").unlink()
    monkeypatch.setenv("PHRI_SIM_DATA", str(data))
    assert main([str(definition), "--out", str(tmp_path / "out"), "--no-progress", "--workers", "1"]) == 0


def test_quick_builds_every_scene_before_it_overwrites_anything(tmp_path, capsys, monkeypatch, clear_scene_caches):
    _broken_data(tmp_path, monkeypatch, "scene_drill.xml", lambda xml: xml.replace('name="target"', 'name="aim"'))
    monkeypatch.chdir(tmp_path)
    assert main(["quick", "--no-progress"]) == 2
    assert "scene_drill.xml has no geom named 'target'" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()  # A's and B's quick runs were not started


def test_an_out_path_the_file_system_cannot_hold_is_one_line(definition, tmp_path, capsys):
    from phri_sim import figures

    for flags in ([], ["--skip-existing"]):
        assert main([str(definition), "--out", str(tmp_path / ("x" * 300)), "--no-progress", *flags]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "not a usable path (File name too long)" in err[0], err
    with pytest.raises(SystemExit) as exc:
        figures.main(["--out", str(tmp_path / ("x" * 300))])
    assert exc.value.code == 2 and "not a usable path" in capsys.readouterr().err


def test_overwrite_removes_a_link_in_the_run_not_what_it_points_to(definition, reference, tmp_path):
    out = tmp_path / "run"
    _copy_run(reference, out)
    elsewhere = tmp_path / "models_elsewhere"
    elsewhere.mkdir()
    (elsewhere / "detector.pt").write_bytes(b"kept")
    (out / "models").symlink_to(elsewhere, target_is_directory=True)
    assert main([str(definition), "--out", str(out), "--no-progress", "--workers", "1", "--overwrite"]) == 0
    assert not (out / "models").exists() and (elsewhere / "detector.pt").read_bytes() == b"kept"
    assert _files(out) == _files(reference)


def test_a_resume_removes_what_a_killed_atomic_writer_left(definition, reference, tmp_path):
    out = tmp_path / "run"
    before = _copy_run(reference, out)
    left = [out / ".trials.parquet.k3j2.tmp", out / "signals" / ".A-x.parquet.9f.tmp"]
    for path in left:
        path.write_bytes(b"half a file")
    assert main([str(definition), "--out", str(out), "--no-progress", "--resume"]) == 0
    assert not any(path.exists() for path in left)
    assert _files(out) == before


_SIGTERM_PROBE = """
import os, signal, sys, threading, time
import multiprocessing
from phri_sim.parallel import imap_unordered
from phri_sim.run_experiment import _Terminated, _interrupted_by_sigterm

def slow(x):
    time.sleep(20)
    return x

if __name__ == "__main__":
    signal.signal(signal.SIGTERM, _interrupted_by_sigterm)
    threading.Timer(2.0, os.kill, (os.getpid(), signal.SIGTERM)).start()
    start = time.monotonic()
    try:
        list(imap_unordered(slow, list(range(4)), workers=2, progress=False))
    except _Terminated:
        print("terminated after", round(time.monotonic() - start, 1), "s; workers left",
              len(multiprocessing.active_children()))
"""


def test_sigterm_stops_the_workers_at_once_instead_of_waiting_for_their_jobs(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text(_SIGTERM_PROBE)
    out = subprocess.run([sys.executable, str(probe)], capture_output=True, text=True, timeout=120)
    line = out.stdout.strip()
    assert line.startswith("terminated after") and line.endswith("workers left 0"), out.stdout + out.stderr
    assert float(line.split()[2]) < 12.0  # the 20 s jobs were not waited for


def test_main_restores_the_sigterm_handler_it_installed(definition, tmp_path):
    before = signal.getsignal(signal.SIGTERM)
    assert main([str(definition), "--out", str(tmp_path / "run"), "--no-progress", "--workers", "1"]) == 0
    assert signal.getsignal(signal.SIGTERM) is before
