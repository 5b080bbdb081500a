"""Property tests over every registered scenario: each experiment definition (``experiments/*.toml`` and
``experiments/studies/*.toml``) under each of its controllers, its first trial. Every signal is finite and in range,
the subject reaches its depth, and MuJoCo raises no warning of any kind during the trial. The same seed gives the
same data: checked by running again the scenarios of the three kinds of loop (A's rule, the online models of B, the
drilling board of C), as each run of an online scenario takes seconds; ``tests/test_runner.py`` checks that the
number of workers does not matter."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import phri_sim.trial as trial_module
from phri_sim.admittance import DampingLevels
from phri_sim.experiments import load_experiment
from phri_sim.online import OnlinePolicyFactory
from phri_sim.paths import experiments_dir
from phri_sim.subjects import load_subjects
from phri_sim.trial import run_trial

DEFINITIONS = sorted([*experiments_dir().glob("*.toml"), *(experiments_dir() / "studies").glob("*.toml")])
SCENARIOS = [
    (path, controller) for path in DEFINITIONS for controller in dict.fromkeys(load_experiment(path).controllers)
]


RUN_TWICE = {("A", "rule"), ("B", "C3"), ("C", "C3")}


def test_every_definition_is_covered():
    names = {p.stem for p in DEFINITIONS}
    assert {"A", "B", "C", "C-spindle-go", "C-spindle-grab", "C-no-vibration", "C-on-spring"} <= names
    assert {c for _, c in SCENARIOS} == {"rule", "C1", "C2", "C3"}


@pytest.fixture
def testbeds(monkeypatch) -> list:
    """Every testbed a trial builds, to read its simulation's warnings afterwards."""
    made = []

    class Recorded(trial_module.Testbed):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            made.append(self)

    monkeypatch.setattr(trial_module, "Testbed", Recorded)
    return made


def _run(path: Path, controller: str, models: Path):
    spec = next(s for s in load_experiment(path).trials(0) if s.controller == controller)
    policy = OnlinePolicyFactory(str(models))(spec) if controller in ("C2", "C3") else None
    return run_trial(spec, load_subjects()[spec.subject], policy)


@pytest.mark.parametrize(("path", "controller"), SCENARIOS, ids=[f"{p.stem}-{c}" for p, c in SCENARIOS])
def test_scenario_is_deterministic_finite_in_range_and_warning_free(path, controller, quick_runs, testbeds):
    models = quick_runs["A"] / "models"
    first = _run(path, controller, models)
    assert first.status == "ok", first.error
    if (path.stem, controller) in RUN_TWICE:
        again = _run(path, controller, models)
        timing = {"detector_us", "estimator_us"}  # measured wall time, not data
        assert first.summary.keys() == again.summary.keys()
        for key in first.summary.keys() - timing:
            x, y = first.summary[key], again.summary[key]
            assert x == y or (x != x and y != y), key  # NaN == NaN here
        assert first.signals.equals(again.signals)
    s = first.signals
    numeric = s.drop(columns=[c for c in ("tau", "lam", "progress_est") if c in s]).to_numpy(dtype=float)
    assert np.isfinite(numeric).all()
    levels = DampingLevels()
    assert s.b.between(levels.low_ns_per_m - 1e-9, levels.high_ns_per_m + 1e-9).all()
    assert set(np.unique(s.contact)) <= {0.0, 1.0} and set(np.unique(s.phase)) == {0, 1, 2, 3}
    for col in ("tau", "lam"):
        finite = s[col].dropna()
        assert len(finite) > 0 and finite.between(0.0, 1.0).all()
    assert s.depth.min() >= 0.0 and s.depth.max() < 0.02  # a 4 mm hole; the board is 10 mm thick
    assert s.depth.max() >= 0.0038  # every scenario's subject reaches its depth
    summary = first.summary
    assert 0 < summary["t_d"] < summary["t_c"] < summary["duration_s"] + 1e-9
    assert len(testbeds) == (2 if (path.stem, controller) in RUN_TWICE else 1)
    for testbed in testbeds:
        assert testbed.sim.all_warnings() == {}, testbed.sim.all_warnings()
