"""The motion estimators that are not neural networks: minimum jerk, dynamic time warping and Gaussian processes.

* :class:`MinimumJerkEstimator` (eq. 4): at each evaluation time, ``scipy.optimize.least_squares`` fits
  p(t') = p_f (10 s^3 - 15 s^4 + 6 s^5), s = t'/T_d, to the tip's displacement since the onset of Driving (every
  10th step), estimating p_f and T_d; tau = t'/T_d and lambda = ||p(t')|| / ||p_f||, both capped at 1. No training.
  T_d is bounded below by the time elapsed plus 0.1 s, since Driving is known to be still going on (without that
  bound the fit mostly returns "the movement ends now").
* :class:`DTWEstimator` (tau only): the template is the average of the training trials' Driving feature sequences
  (||V||, ||A||, normalized), each resampled to 100 points; the Driving data so far (every 20th step, and the newest)
  is matched to it
  with ``dtw-python``'s open-end alignment (asymmetric step pattern), and tau is where the match ends in the template.
* :class:`GPREstimator`: scikit-learn's ``GaussianProcessRegressor`` with a Matern kernel (nu = 0.5, length scale
  1.0, bounds 1e-20 to 1e5), alpha = 0.5 and 20 optimizer restarts, on the flattened estimator window (125 x 2
  values). Exact GPR stores and inverts an n x n kernel matrix, so it is trained on ``max_train`` windows drawn at
  random from the training windows (500 by default: a 500 x 500 kernel, and each of the 21 optimizer runs takes
  seconds on one core).
"""

from __future__ import annotations

import math
import warnings

import numpy as np
from scipy.optimize import least_squares

from phri_sim.errors import ConfigError

__all__ = ["DTWEstimator", "GPREstimator", "MinimumJerkEstimator", "min_jerk"]


def min_jerk(s: np.ndarray) -> np.ndarray:
    """10 s^3 - 15 s^4 + 6 s^5 on [0, 1], 1 beyond."""
    s = np.clip(s, 0.0, 1.0)
    return s**3 * (10.0 - 15.0 * s + 6.0 * s * s)


class MinimumJerkEstimator:
    """Eq. (4) fitted online to the Driving trajectory so far; no training.

    Args:
        every: Use every ``every``-th control step of the trajectory so far in the fit.
        dt_s: Control period [s].
    """

    def __init__(self, every: int = 10, dt_s: float = 0.002) -> None:
        self.every = every
        self.dt_s = dt_s

    def estimate_trial(self, xyz: np.ndarray, start: int, ends: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(tau, lambda) estimates at steps ``ends`` of one trial, Driving starting at step ``start``.

        Each fit starts from the previous one (the estimates are sequential in time, as online).
        """
        p0 = xyz[start]
        tau = np.zeros(len(ends))
        lam = np.zeros(len(ends))
        guess = None
        for k, end in enumerate(ends):
            idx = np.arange(start, end + 1, self.every)
            if idx[-1] != end:
                idx = np.append(idx, end)
            t = (idx - start) * self.dt_s
            p = xyz[idx] - p0
            elapsed = t[-1]
            if elapsed <= 0.0 or len(idx) < 3:
                continue
            if guess is None:
                guess = np.concatenate([2.0 * p[-1] + 1e-4, [max(2.0 * elapsed, 0.5)]])

            def residual(theta, t=t, p=p):
                return (np.outer(min_jerk(t / theta[3]), theta[:3]) - p).ravel()

            lower_t = elapsed + 0.1
            guess[3] = min(max(guess[3], lower_t + 1e-3), 60.0)
            fit = least_squares(residual, guess, bounds=([-2, -2, -2, lower_t], [2, 2, 2, 60.0]), max_nfev=50)
            guess = fit.x.copy()
            tau[k] = min(elapsed / fit.x[3], 1.0)
            norm = float(np.linalg.norm(fit.x[:3]))
            lam[k] = min(float(np.linalg.norm(p[-1])) / norm, 1.0) if norm > 1e-9 else 0.0
        return tau, lam


class DTWEstimator:
    """Partial (open-end) DTW against an average Driving template; estimates time progress only.

    Args:
        template_points: Length the training sequences are resampled to before averaging.
        every: Use every ``every``-th control step of the Driving data so far.
    """

    def __init__(self, template_points: int = 100, every: int = 20) -> None:
        self.template_points = template_points
        self.every = every
        self.template: np.ndarray | None = None

    def fit(self, sequences: list[np.ndarray]) -> DTWEstimator:
        """Average the (normalized) Driving feature sequences of the training trials, each resampled."""
        if not sequences:
            raise ConfigError("DTW needs at least one training sequence")
        grid = np.linspace(0.0, 1.0, self.template_points)
        resampled = []
        for seq in sequences:
            u = np.linspace(0.0, 1.0, len(seq))
            resampled.append(np.column_stack([np.interp(grid, u, seq[:, j]) for j in range(seq.shape[1])]))
        self.template = np.mean(resampled, axis=0)
        return self

    def estimate_trial(self, features: np.ndarray, start: int, ends: np.ndarray) -> np.ndarray:
        """tau estimates at steps ``ends``, matching ``features[start:end+1]`` (normalized) to the template.

        The query takes every ``every``-th step from ``start`` and ``end`` itself, so that it always holds the newest
        sample (without it the newest could be up to ``every - 1`` steps old, and the last estimate of Driving would
        not see its end)."""
        from dtw import dtw

        if self.template is None:
            raise ConfigError("fit the DTW template first")
        out = np.zeros(len(ends))
        last = self.template_points - 1
        for k, end in enumerate(ends):
            idx = np.arange(start, end + 1, self.every)
            if idx[-1] != end:  # always the newest sample, as the minimum-jerk fit
                idx = np.append(idx, end)
            query = features[idx]
            if len(query) < 2:
                continue
            alignment = dtw(query, self.template, step_pattern="asymmetric", open_end=True, distance_only=False)
            out[k] = alignment.index2[-1] / last
        return out


class GPREstimator:
    """Gaussian process regression on flattened windows, with the paper's kernel and settings.

    Args:
        max_train: Windows kept for training (drawn at random).
        restarts: Optimizer restarts (the paper's 20).
        seed: Seeds the subsampling and the optimizer restarts.
    """

    def __init__(self, max_train: int = 500, restarts: int = 20, seed: int = 0) -> None:
        self.max_train = max_train
        self.restarts = restarts
        self.seed = seed
        self.model = None

    def fit(self, x: np.ndarray, y: np.ndarray) -> GPREstimator:
        from sklearn.exceptions import ConvergenceWarning
        from sklearn.gaussian_process import GaussianProcessRegressor
        from sklearn.gaussian_process.kernels import Matern

        rng = np.random.default_rng(self.seed)
        if len(x) > self.max_train:
            keep = rng.choice(len(x), self.max_train, replace=False)
            x, y = x[keep], y[keep]
        kernel = Matern(length_scale=1.0, length_scale_bounds=(1e-20, 1e5), nu=0.5)
        self.model = GaussianProcessRegressor(
            kernel=kernel, alpha=0.5, n_restarts_optimizer=self.restarts, random_state=int(rng.integers(1 << 31))
        )
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ConvergenceWarning)
            self.model.fit(x.reshape(len(x), -1).astype(np.float64), np.asarray(y, dtype=np.float64))
        return self

    def predict(self, x: np.ndarray) -> np.ndarray:
        if self.model is None:
            raise ConfigError("fit the GPR first")
        return self.model.predict(x.reshape(len(x), -1).astype(np.float64))

    @property
    def length_scale(self) -> float:
        return float(self.model.kernel_.length_scale) if self.model is not None else math.nan
