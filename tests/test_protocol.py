"""The trial protocol: phases in order, one label per step, consistent times and progress, determinism."""

from __future__ import annotations

import numpy as np
import pytest

from phri_sim.experiments import load_experiment
from phri_sim.protocol import Phase, ProtocolConfig, driving_progress
from phri_sim.subjects import load_subjects
from phri_sim.trial import run_trial

SUBJECTS = load_subjects()


def _specs(n: int, seed: int = 0):
    specs = load_experiment("A").trials(seed)
    return [specs[i] for i in np.linspace(0, len(specs) - 1, n).astype(int)]


@pytest.fixture(scope="module")
def results():
    return [run_trial(spec, SUBJECTS[spec.subject]) for spec in _specs(6)]


def test_trials_complete(results):
    for r in results:
        assert r.status == "ok", r.error


def test_phases_in_order_one_label_per_step(results):
    for r in results:
        phase = r.signals.phase.to_numpy()
        assert len(phase) == len(r.signals)
        assert set(np.unique(phase)) == {0, 1, 2, 3}
        assert np.all(np.diff(phase) >= 0), "phases must never go back"
        assert phase[0] == Phase.IDLE and phase[-1] == Phase.CONTACT


def test_event_times_are_consistent(results):
    for r in results:
        s, t = r.summary, r.signals.t.to_numpy()
        assert s["t_grip"] < s["t_d"] < s["t_c"] < s["t_f"]
        phase = r.signals.phase.to_numpy()
        # Tool-Attachment ends at the very step Driving begins; Driving ends at the first touch.
        assert t[np.argmax(phase == Phase.DRIVING)] == pytest.approx(s["t_d"])
        assert t[np.argmax(phase == Phase.CONTACT)] == pytest.approx(s["t_c"])
        assert t[-1] == pytest.approx(s["t_f"])
        assert r.signals.depth.iloc[-1] >= 0.004 - 1e-7
        assert r.signals.contact.iloc[np.argmax(phase == Phase.CONTACT)] == 1


def test_progress_rises_from_zero_to_one(results):
    for r in results:
        driving = r.signals[r.signals.phase == Phase.DRIVING]
        tau, lam = driving.tau.to_numpy(dtype=float), driving.lam.to_numpy(dtype=float)
        assert tau[0] == pytest.approx(0.0, abs=1e-6)
        assert lam[0] == pytest.approx(0.0, abs=1e-6)
        assert tau[-1] == pytest.approx(1.0, abs=2e-3)
        assert lam[-1] == pytest.approx(1.0, abs=2e-3)
        steps = np.diff(tau)
        np.testing.assert_allclose(steps, steps.mean(), rtol=1e-3)  # linear in time
        assert np.all(np.diff(lam) >= 0)
        outside = r.signals[r.signals.phase != Phase.DRIVING]
        assert outside.tau.isna().all() and outside.lam.isna().all()


def test_driving_progress_reference():
    t = np.arange(0, 3, 0.5)
    tau, lam = driving_progress(t, np.array([0.0, 1.0, 1.0, 3.0, 0.0, 0.0]), 0.5, 2.0)
    np.testing.assert_allclose(tau[1:4], [0, 1 / 3, 2 / 3])
    # trapezoid lengths from 0.5 s: 0, 0.5, 1.5, ... of a total 2.25 at 2.0 s
    np.testing.assert_allclose(lam[1:4], [0, 0.5 / 2.25, 1.5 / 2.25])
    assert np.isnan(tau[0]) and np.isnan(tau[4])


def test_same_seed_same_trial_different_seed_differs():
    spec = _specs(1)[0]
    a = run_trial(spec, SUBJECTS[spec.subject])
    b = run_trial(spec, SUBJECTS[spec.subject])
    np.testing.assert_array_equal(a.signals.to_numpy(), b.signals.to_numpy())
    other = load_experiment("A").trials(1)[0]
    assert other.trial_id == spec.trial_id and other.seed != spec.seed
    c = run_trial(other, SUBJECTS[spec.subject])
    assert len(c.signals) != len(a.signals) or not np.array_equal(c.signals.to_numpy(), a.signals.to_numpy())


def test_drill_switched_on_at_go_runs_only_from_the_go_cue():
    from dataclasses import replace

    from phri_sim.drilling import SpindleConfig
    from phri_sim.policies import FixedDamping

    spec = load_experiment("C").trials(0)[0]
    subject, policy = SUBJECTS[spec.subject], FixedDamping(300.0)
    runs = {
        when: run_trial(replace(spec, spindle=SpindleConfig(switch_on=when)), subject, policy)
        for when in ("start", "go")
    }
    for r in runs.values():
        assert r.status == "ok", r.error
    s = runs["go"].signals
    fenv = np.linalg.norm(s[["fenv_x", "fenv_y", "fenv_z"]].to_numpy(), axis=1)
    idle = s.phase.to_numpy() == Phase.IDLE
    go_s = runs["go"].summary["t_grip"] + ProtocolConfig().hold_s
    after_go = (s.t.to_numpy() > go_s + 0.05) & (s.phase.to_numpy() < Phase.CONTACT)
    assert fenv[idle].mean() < 0.12  # sensor noise only
    assert fenv[after_go].mean() > 0.2  # the spindle's unbalance on top
    start = runs["start"].signals
    fenv_start = np.linalg.norm(start[["fenv_x", "fenv_y", "fenv_z"]].to_numpy(), axis=1)
    assert fenv_start[start.phase.to_numpy() == Phase.IDLE].mean() > 0.2
