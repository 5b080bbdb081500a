"""Sliding windows and features, as in the paper's Table III.

* **Subtask detector**: 0.5 s windows downsampled by 4, i.e. 63 samples at 8 ms spacing ending at the current step,
  of ||V|| [m/s], ||F_int|| [N] and ||F_h|| [N] (measured); four classes.
* **Motion estimator**: 8 s windows downsampled by 32, i.e. 125 samples at 64 ms spacing ending at the current step,
  of ||V|| and ||A|| within Driving; one output (time progress tau or trajectory progress lambda).
  A is the measured velocity's backward difference over 8 steps (16 ms), so it is causal and the same online.

Filling a window that reaches back before its data:

* a detector window that starts before the trial repeats the trial's first sample (the robot is at rest, hand off,
  before a trial starts, so that is what the sensors read);
* an estimator window that starts before the onset of Driving is filled with zeros *after* normalization, i.e.
  with each feature's training mean, a constant that carries no motion: the estimator only sees data from the start
  of Driving, as it does online, where it starts when the detector reports Driving. The length of that constant
  part tells the model how long Driving has lasted so far.

Normalization (z-score per feature) is fitted on training trials only (:class:`Normalizer`), over real samples;
windows are cut from the normalized per-step features (so the padding value above is 0), offline and online alike.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

from phri_sim.errors import ConfigError

__all__ = [
    "DETECTOR_WINDOW",
    "ESTIMATOR_WINDOW",
    "SAMPLE_PERIOD_S",
    "Normalizer",
    "WindowSpec",
    "detector_features",
    "estimator_features",
    "window_indices",
    "windows",
]

SAMPLE_PERIOD_S = 0.002
"""The period of the data the models are trained on and run at, in [s]: the 500 Hz control loop's."""

ACCEL_LAG_STEPS = 8
"""Backward difference of the velocity used for the acceleration magnitude, in control steps (16 ms)."""


@dataclass(frozen=True)
class WindowSpec:
    """A sliding window: ``steps`` samples, ``downsample`` control steps apart, ending at the current step."""

    name: str
    seconds: float
    downsample: int
    steps: int
    features: tuple[str, ...]
    padding: str  # "edge" or "zero"

    def __post_init__(self) -> None:
        if self.padding not in ("edge", "zero"):
            raise ConfigError(f"padding must be 'edge' or 'zero', not {self.padding!r}")
        if self.steps < 1 or self.downsample < 1:
            raise ConfigError("steps and downsample must be positive")

    @property
    def span_steps(self) -> int:
        """Control steps from the window's first sample to its last."""
        return self.downsample * (self.steps - 1)

    def as_dict(self) -> dict:
        return {
            "name": self.name,
            "seconds": self.seconds,
            "downsample": self.downsample,
            "steps": self.steps,
            "features": list(self.features),
            "padding": self.padding,
        }


DETECTOR_WINDOW = WindowSpec("subtask", 0.5, 4, 63, ("speed_mps", "fint_n", "fh_n"), "edge")
ESTIMATOR_WINDOW = WindowSpec("progress", 8.0, 32, 125, ("speed_mps", "accel_mps2"), "zero")


def _norm3(df: pd.DataFrame, prefix: str) -> np.ndarray:
    cols = (
        [f"{prefix}x", f"{prefix}y", f"{prefix}z"] if prefix == "v" else [f"{prefix}_x", f"{prefix}_y", f"{prefix}_z"]
    )
    return np.linalg.norm(df[cols].to_numpy(dtype=np.float64), axis=1)


def detector_features(signals: pd.DataFrame) -> np.ndarray:
    """Per-step detector features (n, 3): ||V||, ||F_int||, ||F_h|| (float32)."""
    return np.column_stack([_norm3(signals, "v"), _norm3(signals, "fint"), _norm3(signals, "fh")]).astype(np.float32)


def acceleration_magnitude(velocity: np.ndarray, dt_s: float = SAMPLE_PERIOD_S) -> np.ndarray:
    """||A|| from velocity vectors (n, 3): backward difference over :data:`ACCEL_LAG_STEPS` steps (causal)."""
    lag = ACCEL_LAG_STEPS
    acc = np.zeros(len(velocity))
    if len(velocity) > lag:
        acc[lag:] = np.linalg.norm(velocity[lag:] - velocity[:-lag], axis=1) / (lag * dt_s)
        acc[:lag] = acc[lag]
    return acc


def estimator_features(signals: pd.DataFrame) -> np.ndarray:
    """Per-step estimator features (n, 2): ||V|| and ||A|| (float32)."""
    v = signals[["vx", "vy", "vz"]].to_numpy(dtype=np.float64)
    return np.column_stack([np.linalg.norm(v, axis=1), acceleration_magnitude(v)]).astype(np.float32)


def window_indices(ends: np.ndarray, spec: WindowSpec) -> np.ndarray:
    """Step indices (m, steps) of the windows ending at ``ends``, oldest first (may be negative or before a start)."""
    offsets = spec.downsample * (np.arange(spec.steps) - (spec.steps - 1))
    return np.asarray(ends, dtype=np.int64)[:, None] + offsets[None, :]


def windows(features: np.ndarray, ends: np.ndarray, spec: WindowSpec, start: int | np.ndarray = 0) -> np.ndarray:
    """Windows (m, steps, F) of per-step ``features`` ending at the steps ``ends``.

    Samples before ``start`` (the trial's first step, or the onset of Driving; one for all windows, or one per window)
    are filled according to ``spec.padding``: the first sample (``edge``) or 0 (``zero``; pass normalized features,
    see the module docstring).
    """
    idx = window_indices(ends, spec)
    start = np.asarray(start, dtype=np.int64).reshape(-1, 1)  # (1, 1) for all windows, or (m, 1)
    if np.any(idx[:, -1] >= len(features)) or np.any(idx[:, -1:] < start):
        raise ConfigError("window ends must lie between the start and the end of the data")
    before = idx < start
    out = features[np.maximum(idx, start)]
    if spec.padding == "zero":
        out[before] = 0.0
    return out


@dataclass(frozen=True)
class Normalizer:
    """Per-feature z-score, fitted on training data."""

    mean: tuple[float, ...]
    std: tuple[float, ...]

    @classmethod
    def fit(cls, samples: np.ndarray) -> Normalizer:
        """Fit on real (unpadded) per-step samples (n, F)."""
        samples = np.asarray(samples, dtype=np.float64)
        if samples.ndim != 2 or len(samples) < 2:
            raise ConfigError("need at least two samples to fit a normalizer")
        if not np.isfinite(samples).all():
            raise ConfigError(f"cannot fit a normalizer on non-finite samples ({int((~np.isfinite(samples)).sum())})")
        std = samples.std(axis=0)
        std[std < 1e-9] = 1.0
        return cls(tuple(float(v) for v in samples.mean(axis=0)), tuple(float(v) for v in std))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        return ((x - np.asarray(self.mean, dtype=np.float32)) / np.asarray(self.std, dtype=np.float32)).astype(
            np.float32
        )

    def as_dict(self) -> dict:
        return {"mean": list(self.mean), "std": list(self.std)}
