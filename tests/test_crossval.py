"""The cross-validation's training sets: the optional augmentations of the estimators' and the detectors' windows."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pytest

import phri_sim.learning.crossval as crossval
from phri_sim.data import load_run
from phri_sim.errors import ConfigError
from phri_sim.learning.crossval import CVConfig
from phri_sim.learning.dataset import load_trial_arrays
from phri_sim.learning.features import DETECTOR_WINDOW, ESTIMATOR_WINDOW, window_indices, windows


@pytest.mark.parametrize("value", [0.5, 0.99, 3.5, math.nan, True, "1.3", None])
def test_amplitude_augmentation_out_of_range_is_refused(value):
    with pytest.raises(ConfigError, match="estimator_amplitude_augmentation"):
        CVConfig(estimator_amplitude_augmentation=value)


def test_amplitude_augmentation_defaults_to_none():
    assert CVConfig().estimator_amplitude_augmentation == 1.0
    assert CVConfig.quick().estimator_amplitude_augmentation == 1.0
    assert CVConfig(estimator_amplitude_augmentation=3).estimator_amplitude_augmentation == 3


@pytest.fixture(scope="module")
def trials(quick_runs):
    return load_trial_arrays(load_run(quick_runs["A"]))


def _sets(trials, amplitude):
    crossval._share_trials(trials)
    try:
        idx = np.arange(len(trials))
        return crossval._training_sets(
            idx, 400, 300, np.random.default_rng(7), amplitude, np.random.default_rng(8) if amplitude > 1 else None
        )
    finally:
        crossval._share_trials([])


def test_amplitude_augmentation_scales_each_estimator_window_by_one_factor(trials):
    plain, scaled = _sets(trials, 1.0), _sets(trials, 1.5)
    # The same windows at the same steps: detectors, targets and normalization are untouched.
    for key in ("xd", "yd", "gd", "tau", "lambda", "ge"):
        np.testing.assert_array_equal(plain[key], scaled[key])
    assert plain["est_norm"] == scaled["est_norm"]
    mean, std = (np.asarray(v, dtype=np.float64) for v in (plain["est_norm"].mean, plain["est_norm"].std))
    padded = plain["xe"] == 0.0
    np.testing.assert_array_equal(scaled["xe"][padded], 0.0)
    raw_plain = plain["xe"].astype(np.float64) * std + mean
    raw_scaled = scaled["xe"].astype(np.float64) * std + mean
    factors = []
    for w in range(len(raw_plain)):
        real = ~padded[w].any(axis=1) & (raw_plain[w] > 1e-3).all(axis=1)  # skip samples too small for a ratio
        ratio = raw_scaled[w][real] / raw_plain[w][real]
        if ratio.size:
            np.testing.assert_allclose(ratio, ratio.flat[0], rtol=2e-3)  # one factor for the window and both features
            factors.append(ratio.flat[0])
    factors = np.asarray(factors)
    assert len(factors) > 0.9 * len(raw_plain)
    assert factors.min() >= 1 / 1.5 - 1e-3 and factors.max() <= 1.5 + 1e-3
    # Log-uniform: about as many windows scaled up as down, and the factors spread over the range.
    assert 0.35 < np.mean(factors > 1.0) < 0.65
    assert factors.min() < 0.75 and factors.max() > 1.35


def test_scaled_windows_against_an_independent_construction(trials):
    t = trials[0]
    ends = np.array([t.start, t.start + 40, t.stop - 1])
    norm = crossval.Normalizer.fit(t.estimator[t.start : t.stop])
    got = crossval._augmented_estimator_windows(t, ends, norm, 2.0, np.random.default_rng(3))
    factor = np.exp(np.random.default_rng(3).uniform(-math.log(2.0), math.log(2.0), len(ends)))
    idx = window_indices(ends, ESTIMATOR_WINDOW)
    for k in range(len(ends)):
        for j, i in enumerate(idx[k]):
            expected = (
                np.zeros(2)
                if i < t.start
                else (t.estimator[i] * factor[k] - np.asarray(norm.mean)) / np.asarray(norm.std)
            )
            np.testing.assert_allclose(got[k, j], expected, rtol=1e-5, atol=1e-5)
    # With a factor of 1 the construction is the plain windows'.
    plain = windows(norm(t.estimator), ends, ESTIMATOR_WINDOW, t.start)
    one = crossval._augmented_estimator_windows(t, ends, norm, 1.0 + 1e-12, np.random.default_rng(3))
    np.testing.assert_allclose(one, plain, atol=1e-5)


@pytest.mark.parametrize("value", [0.9, 3.5, math.nan, True, "1.8"])
def test_time_stretch_out_of_range_is_refused(value):
    with pytest.raises(ConfigError, match="estimator_time_stretch"):
        CVConfig(estimator_time_stretch=value)


def _plain_and_augmented(trials, **augmentation):
    """The training sets of all ``trials`` without and with ``augmentation``, from the same window draws."""
    crossval._share_trials(trials)
    try:
        idx = np.arange(len(trials))
        plain = crossval._training_sets(idx, 400, 300, np.random.default_rng(7))
        return plain, crossval._training_sets(idx, 400, 300, np.random.default_rng(7), **augmentation)
    finally:
        crossval._share_trials([])


def test_time_stretch_changes_only_the_estimator_windows(trials):
    plain, slowed = _plain_and_augmented(trials, stretch=1.8, stretch_rng=np.random.default_rng(9))
    # The same windows' moments: detectors, targets (tau and lambda of the same moment) and normalization untouched.
    for key in ("xd", "yd", "gd", "tau", "lambda", "ge"):
        np.testing.assert_array_equal(plain[key], slowed[key])
    assert plain["est_norm"] == slowed["est_norm"]
    # At the same moment the slowed movement has lasted longer: its window holds no more padding than the window of
    # the movement as made, and in most windows less.
    padding_slowed = (slowed["xe"] == 0.0).all(axis=2).sum(axis=1)
    padding_plain = (plain["xe"] == 0.0).all(axis=2).sum(axis=1)
    assert (padding_slowed <= padding_plain).all()
    assert np.mean(padding_slowed < padding_plain) > 0.5
    assert not np.array_equal(plain["xe"], slowed["xe"])


def test_stretched_windows_against_an_independent_construction(trials):
    t = trials[0]
    ends = np.array([t.start, t.start + 40, t.start + 300, t.stop - 1])
    norm = crossval.Normalizer.fit(t.estimator[t.start : t.stop])
    got = crossval._augmented_estimator_windows(t, ends, norm, 1.0, None, 2.0, np.random.default_rng(3))
    factor = np.exp(np.random.default_rng(3).uniform(0.0, math.log(2.0), len(ends)))
    spacing = ESTIMATOR_WINDOW.downsample
    for k, end in enumerate(ends):
        s = factor[k]
        for j in range(ESTIMATOR_WINDOW.steps):
            slowed_step = (end - t.start) * s - spacing * (ESTIMATOR_WINDOW.steps - 1 - j)
            if slowed_step < 0:
                expected = np.zeros(2)
            else:
                # The movement as made, at time slowed_step / s after the onset, between two recorded steps.
                u = slowed_step / s
                lo = math.floor(u)
                hi = min(lo + 1, t.stop - t.start - 1)
                w = u - lo
                v, a = (1 - w) * t.estimator[t.start + lo] + w * t.estimator[t.start + hi]
                expected = (np.array([v / s, a / s**2]) - np.asarray(norm.mean)) / np.asarray(norm.std)
            np.testing.assert_allclose(got[k, j], expected, rtol=1e-4, atol=1e-4)
    # With a factor of 1 the construction is the plain windows'.
    plain = windows(norm(t.estimator), ends, ESTIMATOR_WINDOW, t.start)
    one = crossval._augmented_estimator_windows(t, ends, norm, 1.0, None, 1.0 + 1e-12, np.random.default_rng(3))
    np.testing.assert_allclose(one, plain, atol=1e-5)


def test_final_models_record_their_augmentation(trials, tmp_path):
    cfg = CVConfig(
        detector_windows=100,
        estimator_windows=100,
        gpr_train_windows=20,
        gpr_restarts=0,
        epochs=1,
        final_window_factor=1.0,
        estimator_amplitude_augmentation=1.2,
        estimator_time_stretch=1.5,
        detector_force_augmentation=2.5,
    )
    crossval.fit_final_models(trials, cfg, tmp_path, workers=1)
    config = json.loads((tmp_path / "estimator.json").read_text())["training"]["config"]
    assert config["amplitude_augmentation"] == 1.2 and config["time_stretch"] == 1.5
    detector = json.loads((tmp_path / "detector.json").read_text())["training"]["config"]
    assert "time_stretch" not in detector and detector["force_augmentation"] == 2.5
    assert "force_augmentation" not in config
    assert config["window_factor"] == 6.0 and detector["window_factor"] == 1.0  # the estimator's own default
    metas = {n: json.loads((tmp_path / f"{n}.json").read_text()) for n in ("detector", "estimator")}
    assert crossval.stale_final_models(metas, cfg) is None
    more = replace(cfg, final_estimator_window_factor=3.0)
    assert crossval.stale_final_models(metas, more) == "the estimator was trained with window_factor = 6.0, not 3.0"
    assert "force_augmentation = 2.5, not 1.0" in crossval.stale_final_models(
        metas, replace(cfg, detector_force_augmentation=1.0)
    )
    del metas["detector"]["training"]["config"]["window_factor"]
    assert crossval.stale_final_models(metas, cfg) == "the detector records no window_factor (an older version's model)"


def test_deployed_estimator_trains_on_more_windows_than_the_detector_by_default():
    full, quick = CVConfig(), CVConfig.quick()
    assert (full.final_window_factor_of("detector"), full.final_window_factor_of("estimator")) == (2.0, 6.0)
    assert quick.final_window_factor_of("detector") == quick.final_window_factor_of("estimator") == 1.5
    same = CVConfig(final_estimator_window_factor=None)
    assert same.final_window_factor_of("estimator") == same.final_window_factor == 2.0


@pytest.mark.parametrize("value", [0.9, 10.5, math.nan, True, "2", None])
def test_force_augmentation_out_of_range_is_refused(value):
    with pytest.raises(ConfigError, match="detector_force_augmentation"):
        CVConfig(detector_force_augmentation=value)


@pytest.mark.parametrize("name", ["final_window_factor", "final_estimator_window_factor"])
@pytest.mark.parametrize("value", [0.0, 25.0, math.nan, True, "2"])
def test_final_window_factors_out_of_range_are_refused(name, value):
    with pytest.raises(ConfigError, match=name):
        CVConfig(**{name: value})


def test_force_augmentation_defaults_to_none():
    assert CVConfig().detector_force_augmentation == 1.0
    assert CVConfig.quick().detector_force_augmentation == 1.0


def test_force_augmentation_scales_only_the_detector_forces(trials):
    plain, pushed = _plain_and_augmented(trials, force=4.0, force_rng=np.random.default_rng(11))
    # The same windows at the same steps: estimators, labels and normalization untouched.
    for key in ("xe", "tau", "lambda", "ge", "yd", "gd"):
        np.testing.assert_array_equal(plain[key], pushed[key])
    assert plain["det_norm"] == pushed["det_norm"]
    mean, std = (np.asarray(v, dtype=np.float64) for v in (plain["det_norm"].mean, plain["det_norm"].std))
    raw_plain = plain["xd"].astype(np.float64) * std + mean
    raw_pushed = pushed["xd"].astype(np.float64) * std + mean
    speed = DETECTOR_WINDOW.features.index("speed_mps")
    np.testing.assert_allclose(raw_pushed[:, :, speed], raw_plain[:, :, speed], atol=1e-6)
    factors = []
    for w in range(len(raw_plain)):
        forces = raw_plain[w][:, [1, 2]]
        real = (forces > 0.05).all(axis=1)  # skip samples too small for a ratio (Idle reads about 0 N)
        ratio = raw_pushed[w][:, [1, 2]][real] / forces[real]
        if ratio.size:
            np.testing.assert_allclose(ratio, ratio.flat[0], rtol=2e-3)  # one factor for the window and both forces
            factors.append(ratio.flat[0])
    factors = np.asarray(factors)
    assert len(factors) > 0.5 * len(raw_plain)
    assert factors.min() >= 1.0 - 1e-3 and factors.max() <= 4.0 + 1e-3
    # Log-uniform in [1, 4]: about half the windows above the geometric middle, 2.
    assert 0.35 < np.mean(factors > 2.0) < 0.65
    assert factors.min() < 1.3 and factors.max() > 3.3


def test_force_scaled_windows_against_an_independent_construction(trials):
    t = trials[0]
    ends = np.array([0, 5, len(t.t) // 2, len(t.t) - 1])  # the first two reach back before the trial
    norm = crossval.Normalizer.fit(t.detector)
    got = crossval._force_scaled_detector_windows(t, ends, norm, 3.0, np.random.default_rng(5))
    factor = np.exp(np.random.default_rng(5).uniform(0.0, math.log(3.0), len(ends)))
    idx = window_indices(ends, DETECTOR_WINDOW)
    for k in range(len(ends)):
        for j, i in enumerate(idx[k]):
            v, f_int, f_h = t.detector[max(i, 0)]  # edge padding: the trial's first sample
            expected = (np.array([v, f_int * factor[k], f_h * factor[k]]) - np.asarray(norm.mean)) / np.asarray(
                norm.std
            )
            np.testing.assert_allclose(got[k, j], expected, rtol=1e-5, atol=1e-5)
    # With a factor of 1 the construction is the plain windows'.
    plain = windows(norm(t.detector), ends, DETECTOR_WINDOW, 0)
    one = crossval._force_scaled_detector_windows(t, ends, norm, 1.0 + 1e-12, np.random.default_rng(5))
    np.testing.assert_allclose(one, plain, atol=1e-5)


@pytest.mark.parametrize("value", [-0.1, 1.5, math.nan, True, "0.2", None])
def test_onset_jitter_out_of_range_is_refused(value):
    with pytest.raises(ConfigError, match="estimator_onset_jitter_s"):
        CVConfig(estimator_onset_jitter_s=value)


def test_onset_jitter_defaults_to_none_and_does_not_combine_with_the_time_stretch():
    assert CVConfig().estimator_onset_jitter_s == 0.0 == CVConfig.quick().estimator_onset_jitter_s
    with pytest.raises(ConfigError, match="cannot be combined"):
        CVConfig(estimator_onset_jitter_s=0.2, estimator_time_stretch=1.5)


def test_onset_jitter_changes_only_the_estimator_windows(trials):
    plain, jittered = _plain_and_augmented(trials, onset_jitter_s=0.2, onset_rng=np.random.default_rng(9))
    for key in ("xd", "yd", "gd", "tau", "lambda", "ge"):
        np.testing.assert_array_equal(plain[key], jittered[key])
    assert plain["est_norm"] == jittered["est_norm"]
    changed = ~np.all(plain["xe"] == jittered["xe"], axis=(1, 2))
    assert 0.5 < changed.mean() < 1.0  # a window that starts 8 s after the onset does not reach back to it


def test_jittered_windows_against_an_independent_construction(trials):
    t = trials[0]
    ends = np.array([t.start, t.start + 10, t.start + 60, t.start + 300, t.stop - 1])
    norm = crossval.Normalizer.fit(t.estimator[t.start : t.stop])
    jitter_s = 0.2
    got = crossval._augmented_estimator_windows(t, ends, norm, 1.0, None, 1.0, None, jitter_s, np.random.default_rng(3))
    shifts = np.random.default_rng(3).uniform(-jitter_s, jitter_s, len(ends))
    spacing = ESTIMATOR_WINDOW.downsample
    mean, std = np.asarray(norm.mean), np.asarray(norm.std)
    for k, end in enumerate(ends):
        # The onset the fill starts from: shifted, whole steps, never past the window's end.
        onset = min(t.start + round(shifts[k] / 0.002), end)
        for j in range(ESTIMATOR_WINDOW.steps):
            step = end - spacing * (ESTIMATOR_WINDOW.steps - 1 - j)
            expected = np.zeros(2) if step < onset else (t.estimator[step] - mean) / std
            np.testing.assert_allclose(got[k, j], expected, rtol=1e-5, atol=1e-5)
    # The shifts reach both ways: some window reads the hold before t_d, some zeroes movement after it.
    idx = window_indices(ends, ESTIMATOR_WINDOW)
    plain = windows(norm(t.estimator), ends, ESTIMATOR_WINDOW, t.start)
    assert np.any(got[idx < t.start] != 0.0) and np.any((got == 0.0).all(axis=-1) & (idx >= t.start))
    assert not np.array_equal(got, plain)


def test_a_model_made_before_the_onset_jitter_existed_is_current_only_without_it():
    metas = {
        "detector": {"training": {"config": {"epochs": 40, "window_factor": 2.0, "force_augmentation": 1.0}}},
        "estimator": {
            "training": {
                "config": {"epochs": 40, "window_factor": 6.0, "amplitude_augmentation": 1.0, "time_stretch": 1.0}
            }
        },
    }
    cfg = CVConfig()
    assert crossval.stale_final_models(metas, cfg) is None
    jittered = replace(cfg, estimator_onset_jitter_s=0.2)
    assert (
        crossval.stale_final_models(metas, jittered)
        == "the estimator records no onset_jitter_s (an older version's model)"
    )
    metas["estimator"]["training"]["config"]["onset_jitter_s"] = 0.2
    assert crossval.stale_final_models(metas, jittered) is None
    assert crossval.stale_final_models(metas, cfg) == "the estimator was trained with onset_jitter_s = 0.2, not 0.0"


def test_a_configuration_recorded_before_the_onset_jitter_reads_as_todays_default():
    import dataclasses

    today = dataclasses.asdict(CVConfig())
    recorded = {k: v for k, v in today.items() if k != "estimator_onset_jitter_s"}
    assert crossval.with_later_fields(recorded) == today
    jittered = dataclasses.asdict(CVConfig(estimator_onset_jitter_s=0.2))
    assert crossval.with_later_fields(jittered) == jittered  # a recorded value is kept
