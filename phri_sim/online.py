"""The learned models online, inside the 500 Hz loop (Experiments B and C).

Every control step, the subtask detector (the LSTM trained on Experiment A) classifies the window of the last 0.5 s;
its prediction goes into a voting buffer and the most frequent prediction of the last 100 steps (0.2 s) is the
detected subtask (the buffer starts empty, at Idle, and votes over what it holds until it is full; a tie keeps the
detected subtask, or, if that is not among the tied ones, goes to the first of them in subtask order). While the
detected subtask is Driving, the motion estimator (the CNN for trajectory progress) estimates the progress from the
window of Driving data since the detected onset (the start of the current detected Driving episode: a return to Idle
or Tool-Attachment ends an episode, a flicker to Contact does not). The training windows start at the true onset
(the protocol's t_d); online the onset is the detected one, which comes about 50 steps (the vote's majority) after
the detector's first Driving prediction and can come early, during the hold: the estimator reads the elapsed
Driving time from the window's zero padding, so it sees the shift as movement, as the paper's estimator, also
started by its detector, did. Controllers:

* **C1**: fixed b = 500 Ns/m (the models still run, for the online metrics);
* **C2**: the detector alone adapts b: b_med in Idle and Tool-Attachment, b_low in Driving, b_high in Contact;
* **C3**: as C2, and b moves to b_high as soon as the estimated progress reaches the adaptation threshold (0.75).
  The adaptation belongs to its Driving episode: when the episode ends (a false start during the hold, but also a
  slow final approach that the detector reads as Tool-Attachment, as in one C3 trial of B), the adaptation goes
  with it and the next episode starts from a fresh estimate.

Every change goes along the 200 ms cubic. By default both models infer at every step; ``update_every_steps`` runs
them less often (the prediction is held in between) and ``latency_steps`` delays their outputs, to reproduce the
paper's slower online setting and to study it. The latency sits on what the models send back to the controller
(as if they ran on another computer): the detector, the voting buffer and the estimator see the data without delay
and pass the detected onset to one another at once; the damping law gets their outputs ``latency_steps`` later.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from phri_sim._checks import require_numbers
from phri_sim.admittance import DampingLevels, is_damping
from phri_sim.errors import ConfigError, ModelFileError
from phri_sim.experiments import CONTROLLERS
from phri_sim.human import Cues
from phri_sim.learning.artifacts import LoadedModel, load_model
from phri_sim.learning.fast_inference import fast_network
from phri_sim.learning.features import ACCEL_LAG_STEPS, DETECTOR_WINDOW, ESTIMATOR_WINDOW, SAMPLE_PERIOD_S
from phri_sim.metrics import SUBTASK_NAMES
from phri_sim.policies import DampingPolicy

__all__ = ["OnlineConfig", "OnlineModels", "OnlinePolicy", "OnlinePolicyFactory"]

_V, _FH, _FINT = slice(5, 8), slice(11, 14), slice(20, 23)


@dataclass(frozen=True)
class OnlineConfig:
    """Settings of the online pipeline.

    Attributes:
        adaptation_threshold: Estimated trajectory progress at which C3 moves b to b_high.
        vote_steps: Length of the voting buffer in control steps (the paper's 100, i.e. 0.2 s).
        update_every_steps: Run the models every this many control steps (1: at 500 Hz); in between, the last
            prediction is held and voted at every step, so the voting buffer still spans ``vote_steps`` steps, and a
            prediction held for more than half of them wins alone: with 100 vote steps, a single misread at 5 Hz and
            below, two in a row at 10 Hz, six at 50 Hz.
        latency_steps: The models' outputs take effect this many control steps after their input.
        fixed_damping_ns_per_m: C1's damping.
        max_steps: Initial size of the per-step buffers in control steps (they grow for a longer trial).
        backend: ``numba`` (the exported single-window kernels, fast) or ``torch`` (the networks themselves).
        always_estimate: Run the estimator at every update even outside detected Driving (its output is then
            discarded): the worst case, for benchmarking.
    """

    adaptation_threshold: float = 0.75
    vote_steps: int = 100
    update_every_steps: int = 1
    latency_steps: int = 0
    fixed_damping_ns_per_m: float = 500.0
    max_steps: int = 40_000
    backend: str = "numba"
    always_estimate: bool = False

    def __post_init__(self) -> None:
        require_numbers(self)  # a string or a bool is one clear error, not a TypeError later
        if not (0.0 < self.adaptation_threshold <= 1.0):
            raise ConfigError("adaptation_threshold must be in (0, 1]")
        if not is_damping(self.fixed_damping_ns_per_m):
            raise ConfigError(f"fixed_damping_ns_per_m={self.fixed_damping_ns_per_m!r} must be in [1, 10000] Ns/m")
        if not (1 <= self.vote_steps <= 5000):
            raise ConfigError("vote_steps must be in [1, 5000]")
        if not (1 <= self.update_every_steps <= 500):
            raise ConfigError("update_every_steps must be in [1, 500]")
        if not (0 <= self.latency_steps <= 500):
            raise ConfigError("latency_steps must be in [0, 500]")
        if not (1 <= self.max_steps <= 10_000_000):  # 20000 s of trial; its buffers are allocated up front
            raise ConfigError("max_steps must be in [1, 10000000]")
        if self.backend not in ("numba", "torch"):
            raise ConfigError(f"backend must be 'numba' or 'torch', not {self.backend!r}")


@dataclass
class OnlineModels:
    """The two deployed models, loaded and validated."""

    detector: LoadedModel
    estimator: LoadedModel

    @classmethod
    def load(cls, folder: str | Path) -> OnlineModels:
        folder = Path(folder)
        if not folder.is_dir():
            raise ModelFileError(
                f"models folder {folder} not found; train the models with: python -m phri_sim.run_experiment A "
                "(or A --quick), or pass --models DIR"
            )
        torch.set_num_threads(1)
        detector = load_model(folder, "detector", task="subtask", window=DETECTOR_WINDOW, classes=list(SUBTASK_NAMES))
        estimator = load_model(folder, "estimator", task="progress", window=ESTIMATOR_WINDOW, target="lambda")
        return cls(detector, estimator)


_CACHE: dict[str, OnlineModels] = {}


@dataclass(frozen=True)
class OnlinePolicyFactory:
    """Builds each trial's policy from its controller name (picklable; loads the models once per process).

    Attributes:
        models_dir: The deployed models' folder (A's ``models/``).
        config: The online pipeline's settings.
        own: Controllers of your own beside C1, C2 and C3: name -> a callable of no arguments that returns a fresh
            :class:`~phri_sim.policies.DampingPolicy` for each trial (a class, or a module-level function, so that
            the factory stays picklable for the worker processes). Their trials need no models.
    """

    models_dir: str
    config: OnlineConfig = OnlineConfig()
    own: Mapping[str, Callable[[], DampingPolicy]] = field(default_factory=dict, hash=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "own", dict(self.own))  # a copy of its own: checked once, not changed behind it
        clash = sorted(set(self.own) & set(CONTROLLERS))
        if clash:
            raise ConfigError(f"own controllers may not take the names of the built-in ones: {clash}")
        bad = sorted(name for name, make in self.own.items() if not callable(make))
        if bad:
            raise ConfigError(f"own controllers {bad} must map to a callable that returns a DampingPolicy")

    def __call__(self, spec) -> DampingPolicy:
        if spec.controller in self.own:
            return self.own[spec.controller]()
        if self.models_dir not in _CACHE:
            _CACHE[self.models_dir] = OnlineModels.load(self.models_dir)
        return OnlinePolicy(spec.controller, _CACHE[self.models_dir], self.config)


class OnlinePolicy(DampingPolicy):
    """The online detector and estimator, and the damping law of controller C1, C2 or C3."""

    def __init__(self, controller: str, models: OnlineModels, config: OnlineConfig = OnlineConfig()) -> None:
        if controller not in ("C1", "C2", "C3"):
            raise ConfigError(f"online controllers are C1, C2 and C3, not {controller!r}")
        self.name = controller
        self.models = models
        self.config = config
        d, e = models.detector, models.estimator
        self._det_mean = np.asarray(d.normalizer.mean, dtype=np.float32)
        self._det_std = np.asarray(d.normalizer.std, dtype=np.float32)
        self._est_mean = np.asarray(e.normalizer.mean, dtype=np.float32)
        self._est_std = np.asarray(e.normalizer.std, dtype=np.float32)
        self._det_offsets = DETECTOR_WINDOW.downsample * (
            np.arange(DETECTOR_WINDOW.steps) - (DETECTOR_WINDOW.steps - 1)
        )
        self._est_offsets = ESTIMATOR_WINDOW.downsample * (
            np.arange(ESTIMATOR_WINDOW.steps) - (ESTIMATOR_WINDOW.steps - 1)
        )
        self._levels = DampingLevels()
        if config.backend == "numba":
            detector, estimator = fast_network(d.network), fast_network(e.network)
            self._run_detector = lambda w: int(np.argmax(detector(w)))
            self._run_estimator = lambda w: float(estimator(w)[0])
            # Compile (or load from numba's cache) now, so that no trial step pays for it.
            detector(np.zeros((DETECTOR_WINDOW.steps, len(DETECTOR_WINDOW.features)), dtype=np.float32))
            estimator(np.zeros((ESTIMATOR_WINDOW.steps, len(ESTIMATOR_WINDOW.features)), dtype=np.float32))
        else:
            self._run_detector = lambda w: int(torch.argmax(_torch(d.network, w)[0]))
            self._run_estimator = lambda w: float(_torch(e.network, w)[0, 0])

    # -- DampingPolicy ---------------------------------------------------------------------------------------------
    @property
    def expected_driving_damping(self) -> float:
        return self.config.fixed_damping_ns_per_m if self.name == "C1" else self._levels.low_ns_per_m

    def reset(self, levels: DampingLevels) -> float:
        self._levels = levels
        self._allocate(self.config.max_steps)
        self._k = 0
        self._t0 = math.nan  # time of the first step, for the control-period check
        self._counts = np.zeros(4, dtype=np.int64)
        self._votes: deque[int] = deque()
        self._raw = 0
        self._voted = 0
        self._estimate = math.nan
        self._onset: int | None = None
        # What the damping law acts on: the models' outputs, ``latency_steps`` after their input.
        self._pending: deque[tuple[int, int, float]] = deque()
        self._phase_in = 0
        self._estimate_in = math.nan
        self._in_driving = False
        self.adaptations: list[list[float]] = []  # [start, end] in [s] of each adaptation; end NaN while in effect
        self.inference_s = {"detector": 0.0, "estimator": 0.0}
        self.inferences = {"detector": 0, "estimator": 0}
        return self.config.fixed_damping_ns_per_m if self.name == "C1" else levels.med_ns_per_m

    def _check_period(self, k: int, t: float) -> None:
        """The models' windows count 2 ms steps: refuse a testbed that runs at another control period."""
        if k == 0:
            self._t0 = t
        elif not math.isclose(t - self._t0, SAMPLE_PERIOD_S, rel_tol=1e-6):
            raise ConfigError(
                f"the learned controllers run at the models' {1000 * SAMPLE_PERIOD_S:g} ms period; the testbed steps "
                f"every {1000 * (t - self._t0):g} ms"
            )

    def _allocate(self, n: int, keep: int = 0) -> None:
        """Size the per-step buffers to ``n`` steps, keeping the first ``keep`` steps' contents."""
        k = keep
        det, est, vel = np.zeros((n, 3), dtype=np.float32), np.zeros((n, 2), dtype=np.float32), np.zeros((n, 3))
        phase, progress = np.zeros(n, dtype=np.int8), np.full(n, np.nan, dtype=np.float32)
        if k:
            det[:k], est[:k], vel[:k] = self._det[:k], self._est[:k], self._vel[:k]
            phase[:k], progress[:k] = self.phase_pred[:k], self.progress_est[:k]
        self._det, self._est, self._vel, self.phase_pred, self.progress_est = det, est, vel, phase, progress

    def update(self, t: float, row: np.ndarray, cues: Cues) -> float:
        k = self._k
        if k >= len(self._det):
            self._allocate(2 * len(self._det), keep=k)  # a trial longer than max_steps: grow rather than fail
        if k <= 1:
            self._check_period(k, t)
        v = row[_V]
        self._vel[k] = v
        self._det[k] = (math.sqrt(float(v @ v)), float(np.linalg.norm(row[_FINT])), float(np.linalg.norm(row[_FH])))
        lag = ACCEL_LAG_STEPS
        acc = float(np.linalg.norm(v - self._vel[k - lag])) / (lag * SAMPLE_PERIOD_S) if k >= lag else 0.0
        self._est[k] = (self._det[k, 0], acc)
        if k == lag:  # the first steps take the first difference, as offline (features.acceleration_magnitude)
            self._est[:lag, 1] = acc
        cfg = self.config
        # The models' side: detector, voting buffer and estimator on the data up to this step.
        if k % cfg.update_every_steps == 0:
            driving = self._voted == 2 and self._onset is not None
            self._raw = self._detect(k)
            self._estimate = self._estimate_progress(k) if driving else math.nan
            if cfg.always_estimate and not driving:
                self._estimate_progress(k, onset=max(k - 1000, 0))
        self._vote(self._raw)
        if self._voted == 2 and self._onset is None:
            self._onset = k
        elif self._voted < 2 and self._onset is not None:
            # Back to Idle or Tool-Attachment: that Driving was a false detection, so the next one starts afresh
            # (a stale onset would feed the estimator the whole hold as "Driving" and adapt at once). A flicker to
            # Contact and back keeps the onset: the movement goes on.
            self._onset = None
        if self._voted != 2:
            self._estimate = math.nan
        # The controller's side: the outputs reach the damping law latency_steps later (models on another
        # computer: one delay on what they send back, none between the detector and the estimator).
        if cfg.latency_steps:
            self._pending.append((k + cfg.latency_steps, self._voted, self._estimate))
            while self._pending and self._pending[0][0] <= k:
                _, self._phase_in, self._estimate_in = self._pending.popleft()
        else:
            self._phase_in, self._estimate_in = self._voted, self._estimate
        if self._phase_in == 2:
            self._in_driving = True
        elif self._phase_in < 2 and self._in_driving:
            self._in_driving = False
            if self.t_adapt is not None:  # the false episode's adaptation goes with it
                self.adaptations[-1][1] = t
        self.phase_pred[k] = self._phase_in
        self.progress_est[k] = self._estimate_in
        self._k = k + 1
        return self._damping(t)

    # -- the pipeline ------------------------------------------------------------------------------------------------
    def _detect(self, k: int) -> int:
        idx = np.maximum(k + self._det_offsets, 0)
        window = (self._det[idx] - self._det_mean) / self._det_std
        start = _now()
        label = self._run_detector(window)
        self.inference_s["detector"] += _now() - start
        self.inferences["detector"] += 1
        return label

    def _estimate_progress(self, k: int, onset: int | None = None) -> float:
        onset = self._onset if onset is None else onset
        idx = k + self._est_offsets
        window = (self._est[np.maximum(idx, onset)] - self._est_mean) / self._est_std
        # Before the detected onset: zeros in normalized units, as in the training windows (features.windows).
        window[idx < onset] = 0.0
        start = _now()
        out = self._run_estimator(window)
        self.inference_s["estimator"] += _now() - start
        self.inferences["estimator"] += 1
        return out

    def _vote(self, prediction: int) -> None:
        self._votes.append(prediction)
        self._counts[prediction] += 1
        if len(self._votes) > self.config.vote_steps:
            self._counts[self._votes.popleft()] -= 1
        best = int(np.argmax(self._counts))
        if self._counts[best] > self._counts[self._voted]:  # ties keep the current subtask
            self._voted = best

    def _damping(self, t: float) -> float:
        levels = self._levels
        if self.name == "C1":
            return self.config.fixed_damping_ns_per_m
        phase = self._phase_in
        if phase == 3:
            return levels.high_ns_per_m
        if phase == 2:
            if self.name == "C3" and (
                self.t_adapt is not None
                or (math.isfinite(self._estimate_in) and self._estimate_in >= self.config.adaptation_threshold)
            ):
                if self.t_adapt is None:
                    self.adaptations.append([t, math.nan])
                return levels.high_ns_per_m
            return levels.low_ns_per_m
        return levels.med_ns_per_m

    def signals(self, n: int) -> dict[str, np.ndarray]:
        """The online outputs of the first ``n`` steps, as extra signal columns."""
        done = min(n, self._k)  # the steps the policy updated
        phase = np.zeros(n, dtype=self.phase_pred.dtype)
        progress = np.full(n, np.nan, dtype=self.progress_est.dtype)
        phase[:done], progress[:done] = self.phase_pred[:done], self.progress_est[:done]
        if 0 < done < n:  # the step a trial stopped on got no update: the outputs in force then hold
            phase[done:], progress[done:] = phase[done - 1], progress[done - 1]
        return {"phase_pred": phase, "progress_est": progress}

    @property
    def t_adapt(self) -> float | None:
        """Start of the adaptation in effect now in [s] (None: not adapted, or that adaptation was undone): the
        control state, read from :attr:`adaptations`."""
        if self.adaptations and math.isnan(self.adaptations[-1][1]):
            return self.adaptations[-1][0]
        return None

    def adaptation_at(self, t_contact_s: float) -> float:
        """The C3 adaptation that counts for a Contact at ``t_contact_s`` [s]: the one in effect then (started
        before it, not undone by a return to Idle or Tool-Attachment before it); else the first one after it; else
        NaN. With ``t_contact_s`` NaN (no Contact): the one in effect at the end of the trial, else NaN."""
        if not self.adaptations:
            return math.nan
        if not math.isfinite(t_contact_s):
            start, end = self.adaptations[-1]
            return start if math.isnan(end) else math.nan
        for start, end in self.adaptations:
            if start < t_contact_s and not end <= t_contact_s:  # an end of NaN: still in effect
                return start
        return next((start for start, _ in self.adaptations if start >= t_contact_s), math.nan)

    def trial_info(self, t_contact_s: float = math.nan) -> dict:
        """Per-trial facts of the online pipeline for the trial's summary: ``t_adapt`` (see :meth:`adaptation_at`)
        and the models' mean inference times in [us]."""
        return {
            "t_adapt": self.adaptation_at(t_contact_s),
            "detector_us": 1e6 * self.inference_s["detector"] / max(self.inferences["detector"], 1),
            "estimator_us": 1e6 * self.inference_s["estimator"] / max(self.inferences["estimator"], 1),
        }


def _now() -> float:
    return time.perf_counter()


def _torch(network, window: np.ndarray):
    with torch.inference_mode():
        return network(torch.from_numpy(np.ascontiguousarray(window, dtype=np.float32)[None]))
