"""The calibration command: its output, and its errors on bad input."""

from __future__ import annotations

import pytest

from phri_sim.calibrate import main
from phri_sim.driving_stats import TARGETS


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
