"""Training the networks as the paper's Table III says.

Minibatches of 128 (detector) and 64 (estimator), Adam from a learning rate of 1e-4 decaying by 0.95 per epoch,
40 epochs, 5 % of the training set held out for validation with a patience of 10 epochs (the best epoch's weights are
kept), and L1 and L2 penalties of 1e-4 on the estimator's weights. The validation split is by trial, so overlapping
windows of one trial never sit on both sides. Seeded: the same data and seed give the same weights on the CPU at a
fixed number of torch threads (shown by this project's tests and runs, whose training jobs each use one thread;
another thread count changes the last digits); on a GPU, cuDNN's LSTM and convolution kernels are not
bit-reproducible, so weights trained there differ from run to run in their last digits. Uses a GPU when one is
present, the CPU otherwise. A training whose loss turns non-finite is an error, not a model.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import nn

from phri_sim.errors import ConfigError

__all__ = [
    "DETECTOR_TRAINING",
    "ESTIMATOR_TRAINING",
    "TrainConfig",
    "TrainHistory",
    "default_device",
    "predict",
    "train",
]


@dataclass(frozen=True)
class TrainConfig:
    """Training hyperparameters (Table III)."""

    batch_size: int
    learning_rate: float = 1e-4
    lr_decay: float = 0.95
    epochs: int = 40
    validation_fraction: float = 0.05
    patience: int = 10
    l1: float = 0.0
    l2: float = 0.0

    def __post_init__(self) -> None:
        if self.batch_size < 1 or self.epochs < 1 or self.patience < 1:
            raise ConfigError("batch_size, epochs and patience must be positive")
        if not (0.0 < self.validation_fraction < 0.5):
            raise ConfigError("validation_fraction must be in (0, 0.5)")
        if not (0.0 < self.learning_rate < 1.0 and 0.0 < self.lr_decay <= 1.0):
            raise ConfigError("learning_rate must be in (0, 1) and lr_decay in (0, 1]")


DETECTOR_TRAINING = TrainConfig(batch_size=128)
ESTIMATOR_TRAINING = TrainConfig(batch_size=64, l1=1e-4, l2=1e-4)


@dataclass
class TrainHistory:
    """What happened in training."""

    train_loss: list[float] = field(default_factory=list)
    val_loss: list[float] = field(default_factory=list)
    best_epoch: int = 0
    seconds: float = 0.0
    device: str = "cpu"

    @property
    def epochs_run(self) -> int:
        return len(self.train_loss)


def default_device() -> torch.device:
    """CUDA when available, else the CPU."""
    return torch.device("cuda" if torch.cuda.is_available() else "cpu")


def _penalty(model: nn.Module, l1: float, l2: float) -> torch.Tensor:
    total = torch.zeros(())
    if l1 == 0.0 and l2 == 0.0:
        return total
    for name, param in model.named_parameters():
        if "weight" in name:
            if l1:
                total = total + l1 * param.abs().sum()
            if l2:
                total = total + l2 * param.pow(2).sum()
    return total


def train(
    model: nn.Module,
    x: np.ndarray,
    y: np.ndarray,
    groups: np.ndarray,
    task: str,
    config: TrainConfig,
    seed: int,
    device: torch.device | None = None,
) -> TrainHistory:
    """Train ``model`` in place on windows ``x`` (n, steps, features) with targets ``y``.

    Args:
        groups: Trial of each window; the validation split holds out whole trials (so at least two are needed).
        task: ``"subtask"`` (cross-entropy on class labels) or ``"progress"`` (mean squared error).
        seed: Seeds the validation split and the shuffling. The weight initialization is the caller's: seed torch
            before building the model.

    Raises:
        ConfigError: Fewer than 10 windows, mismatched lengths, an unknown task, or windows of a single trial.
    """
    if task not in ("subtask", "progress"):
        raise ConfigError(f"unknown task {task!r}")
    if len(x) != len(y) or len(x) != len(groups) or len(x) < 10:
        raise ConfigError("need at least 10 windows, with one target and one group each")
    device = device or default_device()
    rng = np.random.default_rng(seed)
    trials = np.unique(groups)
    if len(trials) < 2:
        # A window-level split would put overlapping windows of the one trial on both sides (or none in validation,
        # whose loss then read 0.0 and stopped training at the patience with the first epoch's weights).
        raise ConfigError("need the windows of at least 2 trials: the validation split holds out whole trials")
    n_val = min(max(1, round(config.validation_fraction * len(trials))), len(trials) - 1)
    val_trials = rng.choice(trials, size=n_val, replace=False)
    is_val = np.isin(groups, val_trials)
    xt = torch.as_tensor(x[~is_val], dtype=torch.float32, device=device)
    xv = torch.as_tensor(x[is_val], dtype=torch.float32, device=device)
    if task == "subtask":
        yt = torch.as_tensor(y[~is_val], dtype=torch.long, device=device)
        yv = torch.as_tensor(y[is_val], dtype=torch.long, device=device)
        loss_fn: nn.Module = nn.CrossEntropyLoss()
    else:
        yt = torch.as_tensor(y[~is_val], dtype=torch.float32, device=device)[:, None]
        yv = torch.as_tensor(y[is_val], dtype=torch.float32, device=device)[:, None]
        loss_fn = nn.MSELoss()
    model.to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=config.learning_rate)
    scheduler = torch.optim.lr_scheduler.ExponentialLR(optimizer, gamma=config.lr_decay)
    history = TrainHistory(device=str(device))
    best_state, best_val, stale = None, float("inf"), 0
    start = time.perf_counter()
    for epoch in range(config.epochs):
        model.train()
        order = torch.as_tensor(rng.permutation(len(xt)), device=device)
        total, count = 0.0, 0
        for i in range(0, len(order), config.batch_size):
            batch = order[i : i + config.batch_size]
            loss = loss_fn(model(xt[batch]), yt[batch])
            objective = loss + _penalty(model, config.l1, config.l2).to(device)
            optimizer.zero_grad(set_to_none=True)
            objective.backward()
            optimizer.step()
            total += float(loss.detach()) * len(batch)
            count += len(batch)
        scheduler.step()
        model.eval()
        with torch.inference_mode():
            val = 0.0
            for i in range(0, len(xv), 4096):
                val += float(loss_fn(model(xv[i : i + 4096]), yv[i : i + 4096])) * len(xv[i : i + 4096])
            val /= max(len(xv), 1)
        history.train_loss.append(total / max(count, 1))
        history.val_loss.append(val)
        if not (np.isfinite(history.train_loss[-1]) and np.isfinite(val)):
            # A diverged or NaN-fed training: its weights would be saved and deployed without a word otherwise.
            raise ConfigError(
                f"training diverged at epoch {epoch + 1}: training loss {history.train_loss[-1]:g}, validation loss "
                f"{val:g} (non-finite inputs or targets?)"
            )
        if val < best_val:
            best_val, stale, history.best_epoch = val, 0, epoch
            best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        else:
            stale += 1
            if stale >= config.patience:
                break
    if best_state is not None:
        model.load_state_dict(best_state)
    history.seconds = time.perf_counter() - start
    model.to("cpu")
    return history


def predict(model: nn.Module, x: np.ndarray, task: str, batch: int = 4096) -> np.ndarray:
    """Class probabilities (n, classes) for ``subtask``, or estimates (n,) for ``progress``."""
    model.eval()
    device = next(model.parameters()).device
    out = []
    with torch.inference_mode():
        for i in range(0, len(x), batch):
            y = model(torch.as_tensor(x[i : i + batch], dtype=torch.float32, device=device))
            out.append(torch.softmax(y, dim=1) if task == "subtask" else y[:, 0])
    if not out:
        return np.zeros((0, 4)) if task == "subtask" else np.zeros(0)
    return torch.cat(out).cpu().numpy()
