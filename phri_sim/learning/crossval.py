"""Structured k-fold cross-validation of every subtask detector and motion estimator (the paper's section V.C),
and the final models trained on all of Experiment A.

Four categories; each fold holds out all trials of one subject, one L_p, one corner or one IoD, trains every model
on the rest (normalization included) and evaluates it on every held-out trial:

* detectors LSTM, CNN and MLP on windows ending every ``detector_eval_every`` steps of the whole trial, with the
  metrics accuracy, weighted F1, concurrency and fluctuation (changes between windows 20 ms apart: a flicker
  shorter than that is not counted, so the fluctuation is a lower bound of the one at every step);
* estimators, for tau and lambda: LSTM, CNN and GPR (trained), DTW (tau only; a template of the training trials) and
  minimum jerk (no training, so it is computed once per trial and reported in every category), on windows ending
  every ``estimator_eval_every`` steps of Driving and at its last step, with RMSE, R^2, maximum threshold and mistiming.

Training windows are drawn at random steps of the training trials (``detector_windows`` and ``estimator_windows``
per fold, seeded): windows one step apart overlap by 98-99 %, so all of them would add computing time, not
information. Folds run in parallel; each is seeded by the run's seed and its identity only.

Optionally (``estimator_amplitude_augmentation`` > 1; off by default, as the paper's Table III has none), each training
window of the trained estimators (LSTM, CNN, GPR) is scaled in amplitude before normalization, ||V|| and ||A|| by one
factor drawn log-uniformly in [1/a, a] per window: the same movement made over a longer or a shorter path in the same
time, whose progress is the same. It is meant for the folds that extrapolate (a held-out L_p or IoD outside the training
range); ``docs/analysis/estimator_training_study.py`` measures what it does (``docs/results.md`` gives the figures: it
helps a held-out distance, not a held-out target size). The factors come from a generator of their own, so the windows,
the detectors and the evaluation are those of the run without it.

Optionally too (``estimator_time_stretch`` s > 1; off by default), each such window is cut from its trial's Driving
slowed down in time by one factor drawn log-uniformly in [1, s] per window: the window ends at the same moment of the
movement (so its tau and lambda are unchanged), its samples are read off the slowed movement (linear interpolation of
the per-step features), ||V|| divided by the factor and ||A|| by its square. It gives the trained estimators Driving
that lasts longer than any training trial, which is what the fold that holds out the small targets asks of them
(``docs/results.md``). Approximate: the sensors' noise is slowed and scaled with the movement. Its factors have a
generator of their own as well; with both options, a window is stretched first, then scaled.

Optionally too (``detector_force_augmentation`` f > 1; off by default), each training window of the trained detectors
has its ||F_int|| and ||F_h|| multiplied by one factor k drawn log-uniformly in [1, f] per window, ||V|| unchanged: the
same movement under an admittance k times heavier (F_int = m dV/dt + b V with m and b times k) against a workpiece k
times stiffer (F_env with K times k), which takes k times the forces. A ran Driving at b_low, the lowest damping of the
system, so a controller that drives at a higher one (C1 at b_high = 5 b_low; C3 after its adaptation) asks the
detector for pushes harder than any of A's Driving; ``docs/analysis/deployed_models_study.py`` measures what the
augmentation does online (``docs/results.md`` gives the figures). Approximate: a subject pushing against a heavier robot
also moves more slowly, which the augmentation does not show, and the sensors' noise is scaled with the forces. Its
factors have a generator of their own, so the estimators and the evaluation are those of the run without it.

Optionally too (``estimator_onset_jitter_s`` J > 0; off by default), each training window of the trained estimators is
filled from an onset shifted by a time drawn uniformly in [-J, J] per window instead of from the protocol's t_d: online
the window starts where the voted detector first reports Driving, which on new subjects is mostly a little early
(``docs/results.md``, "Why the estimate runs ahead of lambda"), so the estimator sees some of the hold as movement, or,
when late, misses the movement's first samples. An earlier onset lets the window take the hold's own samples; a later
one fills the movement's first samples with zeros (never past the window's end: online the estimator does not run before
the detected onset). The targets stay tau and lambda of the protocol's Driving. J is an a-priori width, the voting
buffer's 0.2 s being the natural one, not fitted to any online run. Its shifts have a generator of their own, so the
windows' ends, the detectors and the evaluation are those of the run without it. It cannot be combined with the time
stretch (a slowed Driving has no hold of its own to read)."""

from __future__ import annotations

import functools
import hashlib
import math
import time
from dataclasses import asdict, dataclass, replace

import numpy as np
import pandas as pd
import torch

from phri_sim.errors import ConfigError
from phri_sim.learning.baselines import DTWEstimator, GPREstimator, MinimumJerkEstimator
from phri_sim.learning.dataset import TrialArrays
from phri_sim.learning.features import (
    DETECTOR_WINDOW,
    ESTIMATOR_WINDOW,
    SAMPLE_PERIOD_S,
    Normalizer,
    window_indices,
    windows,
)
from phri_sim.learning.nets import architecture, build_network
from phri_sim.learning.training import DETECTOR_TRAINING, ESTIMATOR_TRAINING, predict, train
from phri_sim.metrics import SUBTASK_NAMES, progress_metrics, subtask_metrics
from phri_sim.parallel import imap_unordered

__all__ = [
    "CATEGORIES",
    "CVConfig",
    "cross_validate",
    "cross_validate_detectors",
    "fit_final_models",
    "folds",
    "stale_final_models",
    "with_later_fields",
]

CATEGORIES = ("subject", "lp", "corner", "iod")
DETECTORS = ("LSTM", "CNN", "MLP")
ESTIMATOR_NETS = ("LSTM", "CNN")
TARGETS = {"tau": "t", "lambda": "x"}  # suffixes of the paper's figures
_KIND = {"LSTM": "lstm", "CNN": "cnn", "MLP": "mlp"}
AMPLITUDE_AUGMENTATION_MAX = 3.0
TIME_STRETCH_MAX = 3.0
FORCE_AUGMENTATION_MAX = 10.0
ONSET_JITTER_MAX_S = 1.0


@dataclass(frozen=True)
class CVConfig:
    """Sizes of the cross-validation (defaults: the full run; :meth:`quick` for the quick chain)."""

    detector_windows: int = 8000
    estimator_windows: int = 5000
    detector_eval_every: int = 10
    estimator_eval_every: int = 25
    gpr_train_windows: int = 500
    gpr_restarts: int = 20
    epochs: int = 40
    final_window_factor: float = 2.0
    seed: int = 0
    categories: tuple[str, ...] = CATEGORIES
    estimator_amplitude_augmentation: float = 1.0
    """Largest amplitude factor a of the estimators' training windows (1: none); see the module docstring."""
    estimator_time_stretch: float = 1.0
    """Largest time-stretch factor s of the estimators' training windows (1: none); see the module docstring."""
    detector_force_augmentation: float = 1.0
    """Largest force factor f of the detectors' training windows (1: none); see the module docstring."""
    estimator_onset_jitter_s: float = 0.0
    """Largest shift J [s] of the onset the estimators' training windows are filled from (0: none); see the module
    docstring."""
    final_estimator_window_factor: float | None = 6.0
    """The deployed estimator's training windows as a multiple of ``estimator_windows`` (None: ``final_window_factor``,
    as the detector's). The cross-validation does not use it. 6: the cross-validation's 5000 windows leave the
    estimators under-trained (their validation loss still falls at the 40th epoch), and the deployed model is not held
    to the cross-validation's time budget (``docs/results.md``: its R^2 online in B from 0.84 to 0.94,
    64 s more training)."""

    def __post_init__(self) -> None:
        for name, lowest, largest, meaning in (
            ("estimator_amplitude_augmentation", 1.0, AMPLITUDE_AUGMENTATION_MAX, " (1: none)"),
            ("estimator_time_stretch", 1.0, TIME_STRETCH_MAX, " (1: none)"),
            ("detector_force_augmentation", 1.0, FORCE_AUGMENTATION_MAX, " (1: none)"),
            ("estimator_onset_jitter_s", 0.0, ONSET_JITTER_MAX_S, " s (0: none)"),
            ("final_window_factor", 0.1, 20.0, ""),
            ("final_estimator_window_factor", 0.1, 20.0, ""),
        ):
            v = getattr(self, name)
            if v is None and name == "final_estimator_window_factor":  # None: final_window_factor's
                continue
            if isinstance(v, bool) or not isinstance(v, int | float) or not (lowest <= v <= largest):
                raise ConfigError(f"{name} must be a number in [{lowest:g}, {largest:g}]{meaning}, not {v!r}")
        if self.estimator_onset_jitter_s > 0.0 and self.estimator_time_stretch > 1.0:
            raise ConfigError("estimator_onset_jitter_s and estimator_time_stretch cannot be combined; set one of them")
        unknown = set(self.categories) - set(CATEGORIES)
        if unknown:
            raise ConfigError(f"unknown CV categories {sorted(unknown)}; expected some of {CATEGORIES}")
        if min(self.detector_windows, self.estimator_windows, self.gpr_train_windows) < 20 or self.epochs < 1:
            raise ConfigError("window counts must be at least 20 and epochs at least 1")

    @classmethod
    def quick(cls, seed: int = 0) -> CVConfig:
        """Few epochs and few windows: the quick chain's cross-validation in about a minute on 2 cores."""
        return cls(
            detector_windows=2000,
            estimator_windows=1200,
            detector_eval_every=20,
            estimator_eval_every=50,
            gpr_train_windows=150,
            gpr_restarts=2,
            epochs=3,
            final_window_factor=1.5,
            final_estimator_window_factor=None,  # the detector's 1.5: a smoke run, kept short
            seed=seed,
        )

    def final_window_factor_of(self, which: str) -> float:
        """The training windows of the deployed ``which`` ("detector" or "estimator"), as a multiple of the
        cross-validation's per-fold count."""
        if which == "estimator" and self.final_estimator_window_factor is not None:
            return self.final_estimator_window_factor
        return self.final_window_factor

    def final_training_settings(self, which: str) -> dict:
        """What the deployed ``which`` records of these settings (``training.config`` in its metadata), and what
        :func:`stale_final_models` compares."""
        augmentation = (
            {
                "amplitude_augmentation": self.estimator_amplitude_augmentation,
                "time_stretch": self.estimator_time_stretch,
                "onset_jitter_s": self.estimator_onset_jitter_s,
            }
            if which == "estimator"
            else {"force_augmentation": self.detector_force_augmentation}
        )
        return {"epochs": self.epochs, "window_factor": self.final_window_factor_of(which)} | augmentation


def folds(trials: list[TrialArrays], category: str) -> list[tuple[object, np.ndarray]]:
    """``(held-out value, test indices)`` of each fold of ``category``."""
    values = sorted({t.condition(category) for t in trials}, key=str)
    if len(values) < 2:
        raise ConfigError(f"category {category!r} needs at least two distinct values to cross-validate")
    return [(v, np.array([i for i, t in enumerate(trials) if t.condition(category) == v])) for v in values]


def _seed(*parts) -> int:
    return int.from_bytes(hashlib.sha256(":".join(map(str, parts)).encode()).digest()[:4], "little")


# The trials, set in the parent before the worker processes start: forked workers share them, and under the spawn
# start method (no fork, e.g. on Windows) each worker receives them once through its initializer, not per job.
_TRIALS: list[TrialArrays] = []


def _share_trials(trials: list[TrialArrays]) -> None:
    global _TRIALS
    _TRIALS = trials


def _training_sets(
    train_idx: np.ndarray,
    n_det: int,
    n_est: int,
    rng: np.random.Generator,
    amplitude: float = 1.0,
    amplitude_rng: np.random.Generator | None = None,
    stretch: float = 1.0,
    stretch_rng: np.random.Generator | None = None,
    force: float = 1.0,
    force_rng: np.random.Generator | None = None,
    onset_jitter_s: float = 0.0,
    onset_rng: np.random.Generator | None = None,
) -> dict:
    trials = [_TRIALS[i] for i in train_idx]
    det_norm = Normalizer.fit(np.vstack([t.detector[::10] for t in trials]))
    est_norm = Normalizer.fit(np.vstack([t.estimator[t.start : t.stop : 5] for t in trials]))
    per_det = max(1, math.ceil(n_det / len(trials)))
    per_est = max(1, math.ceil(n_est / len(trials)))
    xd, yd, gd, xe, ye_tau, ye_lam, ge = [], [], [], [], [], [], []
    for g, t in enumerate(trials):
        ends = rng.integers(0, len(t.t), per_det)
        if force > 1.0:
            xd.append(_force_scaled_detector_windows(t, ends, det_norm, force, force_rng))
        else:
            xd.append(windows(det_norm(t.detector), ends, DETECTOR_WINDOW, 0))
        yd.append(t.phase[ends])
        gd.append(np.full(per_det, g))
        ends = rng.integers(t.start, t.stop, per_est)
        if stretch > 1.0 or amplitude > 1.0 or onset_jitter_s > 0.0:
            xe.append(
                _augmented_estimator_windows(
                    t, ends, est_norm, amplitude, amplitude_rng, stretch, stretch_rng, onset_jitter_s, onset_rng
                )
            )
        else:
            xe.append(windows(est_norm(t.estimator), ends, ESTIMATOR_WINDOW, t.start))
        ye_tau.append(t.tau[ends])
        ye_lam.append(t.lam[ends])
        ge.append(np.full(per_est, g))
    return {
        "det_norm": det_norm,
        "est_norm": est_norm,
        "xd": np.concatenate(xd),
        "yd": np.concatenate(yd),
        "gd": np.concatenate(gd),
        "xe": np.concatenate(xe),
        "tau": np.concatenate(ye_tau),
        "lambda": np.concatenate(ye_lam),
        "ge": np.concatenate(ge),
        "dtw_sequences": [est_norm(t.estimator[t.start : t.stop]) for t in trials],
    }


_FORCE_FEATURES = [DETECTOR_WINDOW.features.index(name) for name in ("fint_n", "fh_n")]


def _force_scaled_detector_windows(
    t: TrialArrays, ends: np.ndarray, norm: Normalizer, force: float, rng: np.random.Generator
) -> np.ndarray:
    """Detector windows ending at ``ends`` with ||F_int|| and ||F_h|| multiplied by a factor log-uniform in
    [1, ``force``] per window, before normalization (edge padding repeats the scaled first sample)."""
    raw = windows(t.detector, ends, DETECTOR_WINDOW, 0)
    factor = np.exp(rng.uniform(0.0, math.log(force), len(ends))).astype(np.float32)
    raw[:, :, _FORCE_FEATURES] *= factor[:, None, None]
    return norm(raw)


def _augmented_estimator_windows(
    t: TrialArrays,
    ends: np.ndarray,
    norm: Normalizer,
    amplitude: float,
    amplitude_rng: np.random.Generator | None,
    stretch: float = 1.0,
    stretch_rng: np.random.Generator | None = None,
    onset_jitter_s: float = 0.0,
    onset_rng: np.random.Generator | None = None,
) -> np.ndarray:
    """Estimator windows ending at ``ends``: read off the trial's Driving slowed down by a factor log-uniform in
    [1, ``stretch``] per window if ``stretch`` > 1 (:func:`_slowed_raw_windows`), or filled from an onset shifted by
    up to ``onset_jitter_s`` either way if that is > 0 (:func:`_jittered_onsets`), then scaled by a factor log-uniform
    in [1/amplitude, amplitude] per window if ``amplitude`` > 1, before normalization; samples before the (shifted)
    onset of Driving keep the padding value 0 (see :mod:`.features`)."""
    if stretch > 1.0:
        raw, before = _slowed_raw_windows(t, ends, stretch, stretch_rng)
    else:
        onsets = _jittered_onsets(t, ends, onset_jitter_s, onset_rng) if onset_jitter_s > 0.0 else t.start
        raw = windows(t.estimator, ends, ESTIMATOR_WINDOW, onsets)
        before = window_indices(ends, ESTIMATOR_WINDOW) < np.reshape(onsets, (-1, 1))
    if amplitude > 1.0:
        factor = np.exp(amplitude_rng.uniform(-math.log(amplitude), math.log(amplitude), len(ends))).astype(np.float32)
        raw = raw * factor[:, None, None]
    out = norm(raw)
    out[before] = 0.0
    return out


def _jittered_onsets(t: TrialArrays, ends: np.ndarray, jitter_s: float, rng: np.random.Generator) -> np.ndarray:
    """Per window ending at ``ends``: the step its fill starts from, the onset of Driving shifted by a time uniform in
    [-``jitter_s``, ``jitter_s``], kept within the trial and at or before the window's end."""
    shift = np.rint(rng.uniform(-jitter_s, jitter_s, len(ends)) / SAMPLE_PERIOD_S).astype(np.int64)
    return np.clip(t.start + shift, 0, np.asarray(ends, dtype=np.int64))


def _slowed_raw_windows(
    t: TrialArrays, ends: np.ndarray, stretch: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Unnormalized estimator windows ending at the moments ``ends`` of the trial's Driving, read off that Driving
    slowed down by a factor log-uniform in [1, ``stretch``] per window, and the mask of their samples before its
    onset."""
    factor = np.exp(rng.uniform(0.0, math.log(stretch), len(ends)))
    driving = t.estimator[t.start : t.stop].astype(np.float64)
    offsets = window_indices(np.zeros(1, dtype=np.int64), ESTIMATOR_WINDOW)[0]
    at = (ends - t.start)[:, None] * factor[:, None] + offsets[None, :]  # slowed steps since the onset
    source = np.maximum(at, 0.0) / factor[:, None]  # the same moments of the movement as it was made
    steps = np.arange(len(driving))
    speed = np.interp(source, steps, driving[:, 0]) / factor[:, None]
    accel = np.interp(source, steps, driving[:, 1]) / factor[:, None] ** 2
    return np.stack([speed, accel], axis=-1).astype(np.float32), at < 0


def _train_net(name: str, task: str, x, y, groups, cfg: CVConfig, seed: int) -> tuple[torch.nn.Module, dict]:
    window = DETECTOR_WINDOW if task == "subtask" else ESTIMATOR_WINDOW
    outputs = len(SUBTASK_NAMES) if task == "subtask" else 1
    arch = architecture(_KIND[name], len(window.features), outputs, window.steps)
    torch.manual_seed(seed)
    net = build_network(arch)
    config = DETECTOR_TRAINING if task == "subtask" else ESTIMATOR_TRAINING
    history = train(net, x, y, groups, task, replace(config, epochs=cfg.epochs), seed)
    return net, {
        "arch": arch,
        "seconds": history.seconds,
        "epochs": history.epochs_run,
        "best_epoch": history.best_epoch,
        "val_loss": history.val_loss[history.best_epoch],
        "windows": len(x),
        "device": history.device,
    }


def _timed_predict(net, x, task) -> tuple[np.ndarray, float]:
    start = time.perf_counter()
    out = predict(net, x, task)
    return out, time.perf_counter() - start


def _fold_training_sets(category: str, value, test_idx: np.ndarray, cfg: CVConfig) -> tuple[int, dict]:
    """The fold's seed and its training sets (every model's windows, from the trials outside ``test_idx``)."""
    fold_seed = _seed(cfg.seed, category, value)
    rng = np.random.default_rng(fold_seed)
    test = set(test_idx.tolist())
    train_idx = np.array([i for i in range(len(_TRIALS)) if i not in test])
    data = _training_sets(
        train_idx,
        cfg.detector_windows,
        cfg.estimator_windows,
        rng,
        cfg.estimator_amplitude_augmentation,
        np.random.default_rng(_seed(cfg.seed, category, value, "amplitude")),
        cfg.estimator_time_stretch,
        np.random.default_rng(_seed(cfg.seed, category, value, "stretch")),
        cfg.detector_force_augmentation,
        np.random.default_rng(_seed(cfg.seed, category, value, "force")),
        cfg.estimator_onset_jitter_s,
        np.random.default_rng(_seed(cfg.seed, category, value, "onset")),
    )
    return fold_seed, data


def _train_detectors(names, data: dict, cfg: CVConfig, fold_seed: int, nets: dict, timing: dict) -> None:
    for name in names:  # each seeded by its place in DETECTORS, whichever of them are trained
        nets[("subtask", name)], timing[f"{name} subtask"] = _train_net(
            name, "subtask", data["xd"], data["yd"], data["gd"], cfg, fold_seed + DETECTORS.index(name)
        )


def _detector_rows(t: TrialArrays, names, nets: dict, data: dict, category, value, cfg, infer: dict) -> list[dict]:
    """The detectors' metrics on one held-out trial (and their inference times into ``infer``)."""
    ends = np.arange(0, len(t.t), cfg.detector_eval_every)
    xd = windows(data["det_norm"](t.detector), ends, DETECTOR_WINDOW, 0)
    rows: list[dict] = []
    for name in names:
        probs, secs = _timed_predict(nets[("subtask", name)], xd, "subtask")
        infer.setdefault(f"{name} subtask", []).append(secs / len(xd))
        m = subtask_metrics(t.t[ends], t.phase[ends], probs.argmax(axis=1)).as_dict()
        rows += [_row(t, category, value, "subtask", name, k, v) for k, v in m.items()]
    return rows


def _detector_fold_job(job: tuple) -> tuple[list[dict], dict]:
    """One fold of :func:`cross_validate_detectors`: the named detectors only."""
    category, value, test_idx, cfg, names = job
    torch.set_num_threads(1)
    fold_seed, data = _fold_training_sets(category, value, test_idx, cfg)
    timing: dict = {}
    nets: dict = {}
    _train_detectors(names, data, cfg, fold_seed, nets, timing)
    infer: dict[str, list[float]] = {}
    rows: list[dict] = []
    for i in test_idx:
        rows += _detector_rows(_TRIALS[i], names, nets, data, category, value, cfg, infer)
    for key, values in infer.items():
        timing.setdefault(key, {})["inference_us_per_window"] = 1e6 * float(np.mean(values))
    return rows, {"category": category, "fold": str(value), "models": timing}


def _fold_job(job: tuple) -> tuple[list[dict], dict]:
    category, value, test_idx, cfg = job
    torch.set_num_threads(1)
    fold_seed, data = _fold_training_sets(category, value, test_idx, cfg)
    timing: dict = {}
    nets = {}
    _train_detectors(DETECTORS, data, cfg, fold_seed, nets, timing)
    for k, name in enumerate(ESTIMATOR_NETS):
        for j, target in enumerate(TARGETS):
            nets[(target, name)], timing[f"{name} {target}"] = _train_net(
                name, "progress", data["xe"], data[target], data["ge"], cfg, fold_seed + 10 + 2 * k + j
            )
    gprs = {}
    for j, target in enumerate(TARGETS):
        start = time.perf_counter()
        gprs[target] = GPREstimator(cfg.gpr_train_windows, cfg.gpr_restarts, fold_seed + 20 + j).fit(
            data["xe"], data[target]
        )
        timing[f"GPR {target}"] = {
            "seconds": time.perf_counter() - start,
            "windows": cfg.gpr_train_windows,
            "length_scale": gprs[target].length_scale,
        }
    start = time.perf_counter()
    dtw = DTWEstimator().fit(data["dtw_sequences"])
    timing["DTW tau"] = {"seconds": time.perf_counter() - start, "sequences": len(data["dtw_sequences"])}
    infer: dict[str, list[float]] = {}
    rows: list[dict] = []
    for i in test_idx:
        t = _TRIALS[i]
        rows += _detector_rows(t, DETECTORS, nets, data, category, value, cfg, infer)
        ends = _driving_ends(t, cfg.estimator_eval_every)
        norm_est = data["est_norm"](t.estimator)
        xe = windows(norm_est, ends, ESTIMATOR_WINDOW, t.start)
        truth = {"tau": t.tau[ends], "lambda": t.lam[ends]}
        for target in TARGETS:
            for name in ESTIMATOR_NETS:
                est, secs = _timed_predict(nets[(target, name)], xe, "progress")
                infer.setdefault(f"{name} {target}", []).append(secs / len(xe))
                rows += _progress_rows(t, category, value, target, name, truth[target], est)
            start = time.perf_counter()
            est = gprs[target].predict(xe)
            infer.setdefault(f"GPR {target}", []).append((time.perf_counter() - start) / len(xe))
            rows += _progress_rows(t, category, value, target, "GPR", truth[target], est)
        start = time.perf_counter()
        est = dtw.estimate_trial(norm_est, t.start, ends)
        infer.setdefault("DTW tau", []).append((time.perf_counter() - start) / len(ends))
        rows += _progress_rows(t, category, value, "tau", "DTW", truth["tau"], est)
    for key, values in infer.items():
        timing.setdefault(key, {})["inference_us_per_window"] = 1e6 * float(np.mean(values))
    return rows, {"category": category, "fold": str(value), "models": timing}


def _mj_job(job: tuple) -> tuple[list[dict], dict]:
    indices, cfg = job
    estimator = MinimumJerkEstimator()
    rows: list[dict] = []
    start = time.perf_counter()
    count = 0
    for i in indices:
        t = _TRIALS[i]
        ends = _driving_ends(t, cfg.estimator_eval_every)
        tau, lam = estimator.estimate_trial(t.xyz, t.start, ends)
        count += len(ends)
        for category in cfg.categories:
            value = t.condition(category)
            rows += _progress_rows(t, category, value, "tau", "MJ", t.tau[ends], tau)
            rows += _progress_rows(t, category, value, "lambda", "MJ", t.lam[ends], lam)
    return rows, {
        "category": "all",
        "fold": "MJ",
        "models": {"MJ": {"inference_us_per_window": 1e6 * (time.perf_counter() - start) / max(count, 1)}},
    }


def _driving_ends(t: TrialArrays, every: int) -> np.ndarray:
    """The steps at which the estimators are scored: every ``every``-th step of Driving from its onset, and its
    last step (without it a perfect estimate would peak up to ``every`` steps before Contact, a floor under the
    mistiming and a ceiling on the maximum threshold)."""
    ends = np.arange(t.start, t.stop, every)
    if ends.size and ends[-1] != t.stop - 1:
        ends = np.append(ends, t.stop - 1)
    return ends


def _row(t: TrialArrays, category: str, value, task: str, model: str, metric: str, v: float) -> dict:
    suffix = "" if task == "subtask" else f"-{TARGETS[task]}"
    return {
        "trial_id": t.trial_id,
        "category": category,
        "fold": str(value),
        "task": task,
        "model": model + suffix,
        "metric": metric,
        "value": float(v),
    }


def _progress_rows(t, category, value, target, model, truth, est) -> list[dict]:
    m = progress_metrics(truth, est).as_dict()
    return [_row(t, category, value, target, model, k, v) for k, v in m.items()]


def cross_validate(
    trials: list[TrialArrays], cfg: CVConfig, *, workers: int | None = None, progress: bool = True
) -> tuple[pd.DataFrame, list[dict]]:
    """Run every fold of every category; returns (one row per trial x model x category x metric, timings)."""
    jobs = [("fold", j) for j in _fold_jobs(trials, cfg)]
    chunks = np.array_split(np.arange(len(trials)), max(1, math.ceil(len(trials) / 50)))
    return _run_jobs(trials, jobs + [("mj", (c, cfg)) for c in chunks], workers, progress)


def cross_validate_detectors(
    trials: list[TrialArrays],
    cfg: CVConfig,
    names: tuple[str, ...] = ("LSTM",),
    *,
    workers: int | None = None,
    progress: bool = True,
) -> tuple[pd.DataFrame, list[dict]]:
    """The detectors ``names`` alone (some of ``DETECTORS``), fold by fold as :func:`cross_validate` trains and scores
    them: the same windows, seeds and rows, in a fraction of its time (no estimator is trained)."""
    unknown = set(names) - set(DETECTORS)
    if unknown or not names:
        raise ConfigError(f"detectors must be some of {DETECTORS}, not {tuple(names)!r}")
    jobs = [("detectors", (*j, tuple(names))) for j in _fold_jobs(trials, cfg)]
    return _run_jobs(trials, jobs, workers, progress)


def _fold_jobs(trials: list[TrialArrays], cfg: CVConfig) -> list[tuple]:
    jobs = [
        (category, value, test_idx, cfg) for category in cfg.categories for value, test_idx in folds(trials, category)
    ]
    jobs.sort(key=lambda j: -(len(trials) - len(j[2])))  # biggest training sets first
    return jobs


def _run_jobs(trials: list[TrialArrays], jobs: list[tuple], workers, progress) -> tuple[pd.DataFrame, list[dict]]:
    global _TRIALS
    _TRIALS = trials
    rows: list[dict] = []
    timings: list[dict] = []
    for _, (r, timing) in sorted(
        imap_unordered(
            _dispatch,
            jobs,
            workers=workers,
            desc="cross-validation",
            unit="job",
            progress=progress,
            initializer=functools.partial(_share_trials, trials),
        ),
        key=lambda item: item[0],
    ):
        rows += r
        timings.append(timing)
    _TRIALS = []
    order = {tid: k for k, tid in enumerate(t.trial_id for t in trials)}
    frame = pd.DataFrame(rows)
    frame["_order"] = frame.trial_id.map(order)
    frame = frame.sort_values(["category", "task", "model", "metric", "_order"], kind="stable").drop(columns="_order")
    return frame.reset_index(drop=True), timings


_JOBS = {"fold": _fold_job, "detectors": _detector_fold_job, "mj": _mj_job}


def _dispatch(job):
    kind, payload = job
    return _JOBS[kind](payload)


def fit_final_models(
    trials: list[TrialArrays], cfg: CVConfig, folder, *, workers: int | None = None, run_info: dict | None = None
) -> dict:
    """Train the deployed LSTM detector and CNN trajectory-progress estimator on all trials; save them."""
    global _TRIALS
    _TRIALS = trials
    jobs = [("detector", cfg, str(folder), run_info or {}), ("estimator", cfg, str(folder), run_info or {})]
    share = functools.partial(_share_trials, trials)
    done = dict(r for _, r in imap_unordered(_final_job, jobs, workers=workers, progress=False, initializer=share))
    _TRIALS = []
    return {which: done[which] for which in ("detector", "estimator")}  # not in the order the jobs finished


FIELDS_SINCE = {"estimator_onset_jitter_s": 0.0}
"""``CVConfig`` fields added after runs and studies were recorded, with the value every earlier one had: a stored
configuration without them is read with these (:func:`with_later_fields`)."""


def with_later_fields(config: dict) -> dict:
    """A stored ``CVConfig`` as a dict (``dataclasses.asdict``), with the fields added since filled in as
    :data:`FIELDS_SINCE` says: so that a record made before a field existed compares equal to today's."""
    return {**FIELDS_SINCE, **config}


_RECORDED_SINCE = {"onset_jitter_s": 0.0}
"""Settings the deployed models record only since a later version, with the value every earlier model was trained
with: such a model is not stale for a configuration that asks for that value."""


def stale_final_models(metas: dict[str, dict], cfg: CVConfig) -> str | None:
    """Why the deployed models with metadata ``metas`` ({"detector": ..., "estimator": ...}) are not those ``cfg``
    trains (the first setting that differs, or that they do not record), or None when they are."""
    for which, meta in metas.items():
        recorded = (meta.get("training") or {}).get("config") or {}
        for key, asked in cfg.final_training_settings(which).items():
            if key not in recorded and key in _RECORDED_SINCE and asked == _RECORDED_SINCE[key]:
                continue  # a model made before the setting existed was trained without it
            if key not in recorded:
                return f"the {which} records no {key} (an older version's model)"
            if recorded[key] != asked:
                return f"the {which} was trained with {key} = {recorded[key]!r}, not {asked!r}"
    return None


def _final_job(job) -> tuple[str, dict]:
    from phri_sim.learning.artifacts import save_model

    which, cfg, folder, run_info = job
    torch.set_num_threads(1)
    seed = _seed(cfg.seed, "final", which)
    rng = np.random.default_rng(seed)
    data = _training_sets(  # each model's job draws from its own generator: the other model's count does not matter
        np.arange(len(_TRIALS)),
        int(cfg.final_window_factor_of("detector") * cfg.detector_windows),
        int(cfg.final_window_factor_of(which) * cfg.estimator_windows),
        rng,
        cfg.estimator_amplitude_augmentation,
        np.random.default_rng(_seed(seed, "amplitude")),
        cfg.estimator_time_stretch,
        np.random.default_rng(_seed(seed, "stretch")),
        cfg.detector_force_augmentation,
        np.random.default_rng(_seed(seed, "force")),
        cfg.estimator_onset_jitter_s,
        np.random.default_rng(_seed(seed, "onset")),
    )
    info = {"trials": len(_TRIALS), "run": run_info}
    # The deployed pair: the LSTM subtask detector and the CNN trajectory-progress estimator.
    if which == "detector":
        kind, task, target, x, y, groups = "LSTM", "subtask", "phase", data["xd"], data["yd"], data["gd"]
        window, norm, classes, training = DETECTOR_WINDOW, data["det_norm"], list(SUBTASK_NAMES), DETECTOR_TRAINING
    else:
        kind, task, target, x, y, groups = "CNN", "progress", "lambda", data["xe"], data["lambda"], data["ge"]
        window, norm, classes, training = ESTIMATOR_WINDOW, data["est_norm"], None, ESTIMATOR_TRAINING
    net, record = _train_net(kind, task, x, y, groups, cfg, seed)
    save_model(
        folder,
        which,
        net,
        task=task,
        target=target,
        window=window,
        normalizer=norm,
        arch=record["arch"],
        classes=classes,
        training={**record, "config": asdict(training) | cfg.final_training_settings(which)},
        data=info,
    )
    return which, record
