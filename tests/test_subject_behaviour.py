"""Statistical properties of the virtual subjects over a seeded batch (deterministic, so they cannot flake)."""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np
import pandas as pd
import pytest

from phri_sim.driving_stats import driving_trial_stats
from phri_sim.experiments import load_experiment
from phri_sim.human import VirtualSubject
from phri_sim.parallel import imap_unordered
from phri_sim.policies import FixedDamping, RuleBasedDetector
from phri_sim.subjects import load_subjects
from phri_sim.trial import run_trial

SUBJECTS = load_subjects()


def _run(job):
    spec, damping = job
    policy = FixedDamping(damping) if damping else None
    r = run_trial(spec, SUBJECTS[spec.subject], policy)
    stats, profile = driving_trial_stats(r.signals, r.summary["t_d"], r.summary["t_c"])
    return {**r.summary, **stats, "damping": damping, "profile_peak": float(np.argmax(profile)) / (len(profile) - 1)}


@pytest.fixture(scope="module")
def batch() -> pd.DataFrame:
    exp = load_experiment("A")
    exp = exp.__class__(**{**exp.__dict__, "corners": ("TL", "BR"), "lp_cm": (12.0, 24.0), "repetitions": 1})
    jobs = [(spec, None) for spec in exp.trials(11)]
    return pd.DataFrame([r for _, r in sorted(imap_unordered(_run, jobs, progress=False))])


def test_every_subject_slower_on_small_targets(batch):
    durations = batch.groupby(["subject", "iod"]).driving_s.mean().unstack()
    assert (durations[5.0] > durations[3.0]).all(), durations


def test_average_speed_grows_with_distance(batch):
    speeds = batch.groupby(["subject", "iod", "lp_cm"]).v_avg_mps.mean().unstack()
    assert (speeds[24.0] > speeds[12.0]).mean() >= 0.9, speeds


def test_speed_peaks_early_and_paths_curve(batch):
    assert batch.peak_time.median() < 0.45
    assert batch.path_ratio.median() > 1.02


def test_higher_damping_more_force_slower_more_effort():
    specs = [s for s in load_experiment("A").trials(5) if s.subject == "S3" and s.iod == 3.0][:4]
    jobs = [(s, b) for s in specs for b in (100.0, 500.0)]
    rows = pd.DataFrame([r for _, r in sorted(imap_unordered(_run, jobs, progress=False))])
    by = rows.groupby("damping")[["fh_avg_n", "v_avg_mps", "effort_j"]].mean()
    assert by.loc[500.0, "fh_avg_n"] > by.loc[100.0, "fh_avg_n"]
    assert by.loc[500.0, "v_avg_mps"] < by.loc[100.0, "v_avg_mps"]
    assert by.loc[500.0, "effort_j"] > by.loc[100.0, "effort_j"]


@dataclass
class _HeavierLateInDriving(RuleBasedDetector):
    """Experiment A's rule, except that the damping rises to b_high ``after_s`` into Driving (as C3 adapts)."""

    after_s: float = 1.0
    _t_driving: float = field(default=math.inf, init=False)

    def update(self, t: float, row: np.ndarray, cues) -> float:
        b = super().update(t, row, cues)
        if self.phase == 2:
            self._t_driving = min(self._t_driving, t)
            if t - self._t_driving >= self.after_s:
                return self._levels.high_ns_per_m
        return b


def test_a_damping_rise_during_driving_slows_the_approach():
    # The subject plans for b_low; when the robot turns noticeably heavier mid-movement it slows down along its plan
    # (the law that sets planned durations) instead of pushing on at the planned pace, which is what the same
    # subject does with that law switched off (damping_slowdown_exponent = 0).
    specs = [s for s in load_experiment("A").trials(3) if s.subject == "S2" and s.iod == 3.0 and s.lp_cm == 24.0][:6]
    subject = SUBJECTS["S2"]
    pushes_on = dataclasses.replace(subject, damping_slowdown_exponent=0.0)
    speeds: dict[str, list[float]] = {"slows": [], "pushes_on": []}
    for spec in specs:
        for key, params in (("slows", subject), ("pushes_on", pushes_on)):
            r = run_trial(spec, params, _HeavierLateInDriving())
            assert r.status == "ok", r.error
            stats, _ = driving_trial_stats(r.signals, r.summary["t_d"], r.summary["t_c"])
            speeds[key].append(stats["contact_speed_mps"])
    # Once noticed, the plan runs at ((1 + JND) b_low / b_high)^(1/4) ~ 0.72 of its pace; scatter between trials.
    assert np.median(speeds["slows"]) < 0.85 * np.median(speeds["pushes_on"]), speeds


@dataclass
class _UnexpectedlyHeavy(FixedDamping):
    """A fixed damping while the subject expects Experiment A's light robot (b_low) in Driving."""

    expected_ns_per_m: float = 100.0

    @property
    def expected_driving_damping(self) -> float:
        return self.expected_ns_per_m


def test_a_tool_far_behind_the_plan_makes_the_subject_replan_slower():
    # Under an unexpected 1500 Ns/m the tool falls behind the plan; the subject re-plans from where it is, more
    # slowly, instead of pushing at its force limit to catch up, which is what it does when re-planning is made
    # rare (the largest lag allowed before a re-plan, 0.2 m, instead of S3's few centimetres).
    spec = next(s for s in load_experiment("A").trials(0) if s.trial_id == "A-S3-L24-TL-I3-rule-r1")
    rare = dataclasses.replace(SUBJECTS["S3"], replan_lag_m=0.2)
    saturated = {}
    for key, params in (("replans", SUBJECTS["S3"]), ("rarely", rare)):
        r = run_trial(spec, params, _UnexpectedlyHeavy(1500.0))
        assert r.status == "ok", r.error
        saturated[key] = (r.summary["n_replans"], r.summary["driving_s"], _share_at_force_limit(r, params.max_force_n))
    assert saturated["replans"][0] >= 2 and saturated["rarely"][0] <= 1, saturated
    assert saturated["replans"][1] > saturated["rarely"][1], saturated  # slower
    assert saturated["replans"][2] < 0.8 * saturated["rarely"][2], saturated  # less time pushing at the limit


def _share_at_force_limit(result, max_force_n: float) -> float:
    s = result.signals
    driving = (s.phase == 2).to_numpy()
    applied = np.linalg.norm(s[["fh_applied_x", "fh_applied_y", "fh_applied_z"]].to_numpy(float), axis=1)
    return float((applied[driving] > 0.98 * max_force_n).mean())


def test_every_reaim_backs_off_the_surface_before_touching_again():
    # A re-aim starts from the surface; a new touch needs the tip to have been off it for contact_perception_s. This
    # trial's first re-aim used to end in a "new touch" after one step of contact chatter, without backing off, and
    # the subject re-aimed twice at the same spot (n_reaims 2, one lift-off).
    spec = next(s for s in load_experiment("A").trials(0) if s.trial_id == "A-S1-L12-TR-I3-rule-r1")
    r = run_trial(spec, SUBJECTS[spec.subject])
    assert r.status == "ok", r.error
    after = r.signals[r.signals.t > r.summary["t_c"]]
    contact = after.contact.to_numpy() > 0
    edges = np.flatnonzero(np.diff(contact.astype(int)))  # ends of each run of equal values
    runs = np.split(contact, edges + 1)
    perceived = round(SUBJECTS[spec.subject].contact_perception_s / 0.002)
    lift_offs = sum(1 for i, run in enumerate(runs[1:-1], 1) if not run[0] and len(run) >= perceived)
    assert r.summary["n_reaims"] >= 1
    assert lift_offs >= r.summary["n_reaims"], (lift_offs, r.summary["n_reaims"])


def test_after_the_retract_cue_the_subject_pulls_the_tool_back():
    # The testbed's protocol ends a trial at the RETRACT cue; another protocol may go on, and the subject then pulls
    # the tool back along the drilling direction. Held in place here (no robot), the pull grows with the retreat.
    from phri_sim.human import Cues, Mode, TaskGeometry, TrialContext, VirtualSubject
    from phri_sim.testbed import SIGNAL_COLUMNS

    home = (0.5, 0.0, 0.4)
    task = TaskGeometry(home_m=home, target_center_m=(0.68, 0.0, 0.4), target_diameter_m=0.02, iod=4.0)
    human = VirtualSubject(SUBJECTS["S1"], task, TrialContext(), np.random.default_rng(0))
    row = np.zeros(len(SIGNAL_COLUMNS))
    row[[SIGNAL_COLUMNS.index(c) for c in ("x", "y", "z")]] = home
    cues = Cues(grab_s=0.0, retract_s=2.0)
    forces = np.array([human.act(0.002 * k, row, cues).copy() for k in range(2000)])  # 4 s
    assert human.mode == Mode.RETRACTING
    along = forces @ np.array(task.normal)
    assert abs(np.median(along[500:900])) < 2.0  # holding, before the cue [N]
    assert np.median(along[-250:]) < -10.0  # pulling back, against the drilling direction [N]


def test_the_planned_target_moves_at_the_speed_it_asks_for_while_lining_up():
    # Lining up over the aim near the surface, the plan's clock runs slowly; once the robot feels heavier than planned
    # (rate < 1) the target must still move along the normal at the velocity it feeds forward. The clock used to
    # advance at 0.1 of real time, ignoring the rate, while the velocity was scaled by it (1/rate too fast a target).
    from phri_sim.human import _S_BHAT, Cues, Mode, TaskGeometry, TrialContext, VirtualSubject
    from phri_sim.testbed import SIGNAL_COLUMNS

    subject = dataclasses.replace(SUBJECTS["S1"], replan_lag_m=0.2)  # no re-plan while held still
    home = (0.5, 0.0, 0.4)
    task = TaskGeometry(home_m=home, target_center_m=(0.68, 0.0, 0.4), target_diameter_m=0.02, iod=4.0)
    normal = np.array(task.normal)
    human = VirtualSubject(subject, task, TrialContext(), np.random.default_rng(0))
    row = np.zeros(len(SIGNAL_COLUMNS))
    xyz = [SIGNAL_COLUMNS.index(c) for c in ("x", "y", "z")]
    row[xyz] = home
    cues = Cues(grab_s=0.0, go_s=1.5)
    for k in range(2000):  # GRAB at 0 s, GO at 1.5 s: Driving a reaction time later
        if human.mode == Mode.DRIVING:
            break
        human.act(0.002 * k, row, cues)
    assert human.mode == Mode.DRIVING
    # Hold the tip 5 mm in front of the surface, 3 radii to the side of the aim, and make the robot feel heavy.
    row[xyz] = np.array(task.target_center_m) - 0.005 * normal + np.array([0.0, 0.03, 0.0])
    human._hs[_S_BHAT] = 500.0
    human._b_slow = 500.0
    targets = []
    # Record the target instead of computing the force: the hand-force kernel, which would adapt the damping
    # estimate to what the (still) tool feels, never runs, so the felt pace stays that of 500 Ns/m.
    human._apply = lambda kind, vision, p, v, *rest: targets.append((p @ normal, v @ normal)) or np.zeros(3)
    for j in range(1500):  # 3 s
        human.act(0.002 * (k + j), row, cues)
    assert human._aligning and human.n_replans == 0
    along_m, feed_mps = np.array(targets[500:]).T  # the last 2 s, long enough for the plan's index to move
    moved_m, fed_m = along_m[-1] - along_m[0], float(np.sum(feed_mps[1:]) * 0.002)
    assert fed_m > 1e-4, fed_m  # the clock does run: the test measures something
    assert moved_m == pytest.approx(fed_m, rel=0.1), (moved_m, fed_m)


@pytest.mark.parametrize("decay_per_m", [0.0, 16.0])
def test_a_longer_reach_peaks_earlier_in_its_course_by_profile_decay_per_m(decay_per_m):
    # The primary movement's decay exponent b grows by profile_decay_per_m per metre beyond 0.2 m, so a long reach
    # peaks earlier in its course than a short one; at 0 both have the same shape. (Without it the peak's share of
    # Driving grew with L_p two to three times as much as in the paper's subjects: operators/README.md.)
    from phri_sim.human import TaskGeometry, TrialContext, VirtualSubject

    subject = dataclasses.replace(
        SUBJECTS["S3"],
        profile_rise=3.0,  # a and b of operators/README.md's example, apart from b's floor at 0.2 m
        profile_decay=3.4,
        profile_sd=0.0,
        profile_decay_per_m=decay_per_m,
        approach_speed_large_mps=0.002,
        approach_speed_small_mps=0.002,
        curvature=0.0,
    )
    centre = np.array([0.68, 0.0, 0.4])
    task = TaskGeometry(home_m=(0.5, 0.0, 0.4), target_center_m=tuple(centre), target_diameter_m=0.02, iod=3.0)
    peak_share = {}
    for distance_m in (0.12, 0.2, 0.3):
        human = VirtualSubject(subject, task, TrialContext(), np.random.default_rng(0))
        start = centre - np.array([0.0, distance_m, 0.0])  # across the normal: the slow approach adds no speed
        plan = human._make_plan(0.0, start, 4.0, 0, centre)
        speed = np.linalg.norm(plan.vel, axis=1)
        peak_share[distance_m] = float(np.argmax(speed)) * human.dt / 4.0
    b_short = subject.profile_decay + decay_per_m * (0.12 - 0.2)
    b_long = subject.profile_decay + decay_per_m * (0.3 - 0.2)
    a = subject.profile_rise
    # Without corrections the primary spans 95 % of the plan and peaks at (a-1)/(a+b-2) of it, b no lower than a.
    expected = {d: 0.95 * (a - 1) / (a + max(b, a) - 2) for d, b in ((0.12, b_short), (0.3, b_long))}
    assert peak_share[0.12] == pytest.approx(expected[0.12], abs=0.01), peak_share
    assert peak_share[0.3] == pytest.approx(expected[0.3], abs=0.01), peak_share
    if decay_per_m:
        assert peak_share[0.3] < peak_share[0.2] - 0.03 and peak_share[0.2] <= peak_share[0.12], peak_share
    else:
        assert peak_share[0.3] == pytest.approx(peak_share[0.12], abs=0.005), peak_share


def test_a_drilling_subject_feeds_at_its_own_pace_below_its_force_cap():
    # On the board the bit cuts at a feed that grows with the thrust; the spring's internal model (force per depth)
    # had pushed every subject to its force cap, so that its feed was the cap's (2-2.8 times the subject's pace) and
    # hardly varied. The subject now regulates its push by its feed: near its own pace, well below the cap.
    specs = {s.subject: s for s in load_experiment("C").trials(0) if s.corner == "TL" and s.rep == 1}
    assert set(specs) == {"S6", "S7", "S8"}
    for subject, spec in sorted(specs.items()):
        params = SUBJECTS[subject]
        r = run_trial(spec, params, FixedDamping(500.0))
        assert r.status == "ok", r.error
        s = r.signals
        cutting = (s.t > r.summary["t_c"]) & (s.depth > 0.0005)
        feed_mps, thrust_n = float(np.median(s.vx[cutting])), float(np.median(-s.fenv_x[cutting]))
        assert 0.6 < feed_mps / params.push_speed_mps < 1.3, (subject, feed_mps)
        assert thrust_n < 0.75 * params.max_force_n, (subject, thrust_n)
        assert s.depth.max() >= 0.004
        # It keeps its pace to the depth: no easing off once its plan's time is up (a bit that bit late then
        # stalled short of 4 mm, below the cutting threshold).
        middle = cutting & (s.depth > 0.001) & (s.depth < 0.003)
        last = cutting & (s.depth > 0.0035)
        assert np.median(-s.fenv_x[last]) > 0.9 * np.median(-s.fenv_x[middle]), subject


@dataclass
class _HeavierOnceSlow(RuleBasedDetector):
    """Experiment A's rule, except that the damping rises to b_high once the tool, past its peak speed in Driving,
    has slowed below ``below_mps``: a rise in the slow final approach."""

    below_mps: float = 0.012
    t_rise: float = field(default=math.inf, init=False)
    _peak_mps: float = field(default=0.0, init=False)

    def update(self, t: float, row: np.ndarray, cues) -> float:
        b = super().update(t, row, cues)
        if self.phase == 2:
            speed = float(np.linalg.norm(row[5:8]))  # the row's velocity (testbed.SIGNAL_COLUMNS)
            self._peak_mps = max(self._peak_mps, speed)
            if self.t_rise == math.inf and self._peak_mps > 0.03 and speed < self.below_mps:
                self.t_rise = t
        return self._levels.high_ns_per_m if t >= self.t_rise and self.phase >= 2 else b


def test_a_damping_rise_in_the_slow_final_approach_is_felt(monkeypatch):
    # A slow movement tells the damping less, but what the subject feels must not freeze there: C3 adapts in the
    # final approach, which for small targets runs at 1-1.5 cm/s, and b_high slows it to a few mm/s. (Before the
    # felt damping was weighted rather than gated at 1.5 cm/s, it stayed at b_low, about 85 Ns/m, in these trials.)
    felt: list[tuple[float, float]] = []
    act = VirtualSubject.act

    def recording_act(self, t, row, cues):
        out = act(self, t, row, cues)
        felt.append((t, self.damping_estimate_ns_per_m))
        return out

    monkeypatch.setattr(VirtualSubject, "act", recording_act)
    specs = [s for s in load_experiment("A").trials(4) if s.iod == 5.0 and s.lp_cm == 12.0][::10][:5]
    reached = []
    for spec in specs:
        felt.clear()
        policy = _HeavierOnceSlow()
        r = run_trial(spec, SUBJECTS[spec.subject], policy)
        assert r.status == "ok", r.error
        t_c = r.summary["t_c"]
        if not policy.t_rise < t_c - 0.8:  # the rise must leave the subject time to feel it
            continue
        at_rise = [b for t, b in felt if t < policy.t_rise][-1]
        at_contact = [b for t, b in felt if t < t_c][-1]
        # Every trial learns (frozen, it stayed near b_low); lining up at under 3 mm/s, where a movement tells the
        # damping least, learns slowest (S2 at A-S2-L12-BL-I5-r1: about 89 -> 257 Ns/m over 2.7 s of lining up).
        assert at_contact > max(2.5 * at_rise, 200.0), (spec.trial_id, policy.t_rise, t_c, at_rise, at_contact)
        reached.append(at_contact)
    assert len(reached) >= 3
    assert np.median(reached) > 0.6 * 500.0, reached
