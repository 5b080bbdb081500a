"""The calibration command: its output, and its errors on bad input."""

from __future__ import annotations

import pandas as pd
import pytest

from phri_sim.calibrate import main
from phri_sim.driving_stats import PROFILE_POINTS, TARGETS


def test_calibrate_prints_every_target_beside_a_measurement(capsys):
    assert main(["--reps", "1", "--subjects", "S2", "--workers", "1", "--no-progress"]) == 0
    out = capsys.readouterr().out
    for target in TARGETS:
        line = next(line for line in out.splitlines() if target.description in line)
        spread = target.key.startswith("subject_duration_small")  # one subject: no spread between subjects
        assert "measured" in line and (("[n/a]" in line) if spread else ("[ok ]" in line or "[OUT]" in line))
    assert "32 trials, 0 failed" in out


def test_unknown_subject_is_one_clear_error(capsys):
    assert main(["--subjects", "S1,NOBODY", "--no-progress"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["error: unknown subjects: NOBODY"]


@pytest.mark.parametrize("argv", [["--reps", "0"], ["--reps", "101"], ["--workers", "0"], ["--reps", "two"]])
def test_out_of_range_arguments_exit_non_zero(argv, capsys):
    with pytest.raises(SystemExit) as exc:
        main(argv)
    assert exc.value.code == 2
    assert "error" in capsys.readouterr().err


def test_calibrate_writes_its_trials_tables_and_figure_to_a_new_folder(tmp_path, capsys):
    out = tmp_path / "cal"
    assert main(["--reps", "1", "--subjects", "S1,S5", "--workers", "1", "--no-progress", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    names = {"trials.parquet", "targets.csv", "per_subject.csv", "comparison.csv", "driving_stats.png"}
    assert {p.name for p in out.iterdir()} == names
    trials = pd.read_parquet(out / "trials.parquet")
    assert len(trials) == 64 and set(trials.subject) == {"S1", "S5"}
    assert {len(profile) for profile in trials.speed_profile} == {PROFILE_POINTS}
    # the tables are those printed: S1 beside red, S5 beside blue, and the spread of these two subjects
    comparison = pd.read_csv(out / "comparison.csv")
    assert sorted(zip(comparison.subject, comparison.colour, strict=True))[::2] == [("S1", "red"), ("S5", "blue")]
    targets = pd.read_csv(out / "targets.csv").set_index("key")
    fastest = targets.loc["subject_duration_small_fastest", "measured"]
    assert f"measured {float(fastest):11.2f}" in printed


def test_calibrate_refuses_an_out_folder_that_holds_anything(tmp_path, capsys):
    (tmp_path / "kept.txt").write_text("an earlier result")
    with pytest.raises(SystemExit) as exc:
        main(["--reps", "1", "--subjects", "S1", "--out", str(tmp_path)])
    assert exc.value.code == 2
    assert "not a new or empty folder" in capsys.readouterr().err
    assert (tmp_path / "kept.txt").read_text() == "an earlier result"
    assert [p.name for p in tmp_path.iterdir()] == ["kept.txt"]


def test_files_are_written_with_the_permissions_open_would_give(tmp_path):
    from phri_sim.data import atomic_write_bytes

    # mkstemp's 0600 would hide a run from the other users of a shared machine; under the usual umask 022 a plain
    # open() gives 0644
    plain = tmp_path / "plain"
    plain.write_bytes(b"x")
    written = atomic_write_bytes(tmp_path / "atomic", b"x")
    assert oct(written.stat().st_mode & 0o777) == oct(plain.stat().st_mode & 0o777)
