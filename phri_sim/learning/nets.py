"""The neural networks: LSTM, 1D-CNN and MLP, each as a subtask classifier (4 logits) or a progress regressor (one
output without activation, as in the paper).

The paper's Fig. 4 gives its architectures only as a picture; these are small networks of the same families, sized
so that both deployed models (LSTM detector, CNN estimator) infer within a fraction of the 2 ms control period on one
CPU core. Every network is rebuilt from its ``arch`` dict, which is saved with its weights.
"""

from __future__ import annotations

import torch
from torch import nn

from phri_sim.errors import ConfigError

__all__ = ["ARCHITECTURES", "build_network", "parameter_shapes"]

ARCHITECTURES: dict[str, dict] = {
    "lstm": {"hidden": 32, "head": 32},
    "cnn": {"channels": (16, 32, 32), "kernels": (7, 5, 5), "head": 32},
    "mlp": {"hidden": (64, 32)},
}
"""Default sizes of each kind of network."""


class LSTMNet(nn.Module):
    """One LSTM layer over the window; its last output through a small dense head."""

    def __init__(self, features: int, outputs: int, hidden: int = 32, head: int = 32) -> None:
        super().__init__()
        self.lstm = nn.LSTM(features, hidden, batch_first=True)
        self.head = nn.Sequential(nn.Linear(hidden, head), nn.ReLU(), nn.Linear(head, outputs))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out, _ = self.lstm(x)
        return self.head(out[:, -1])


class CNNNet(nn.Module):
    """1D convolutions over time (ReLU, max-pooling after all but the last), flattened, then a dense head.

    Flattening (rather than global pooling) keeps where in the window things happened, which progress needs.
    """

    def __init__(
        self, features: int, outputs: int, steps: int, channels=(16, 32, 32), kernels=(7, 5, 5), head: int = 32
    ) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        width, length = features, steps
        for i, (c, k) in enumerate(zip(channels, kernels, strict=True)):
            layers += [nn.Conv1d(width, c, k), nn.ReLU()]
            width, length = c, length - k + 1
            if i < len(channels) - 1:
                layers.append(nn.MaxPool1d(2))
                length //= 2
        if length < 1:
            raise ConfigError(f"a window of {steps} steps is too short for kernels {kernels}")
        self.conv = nn.Sequential(*layers)
        self.head = nn.Sequential(nn.Flatten(), nn.Linear(width * length, head), nn.ReLU(), nn.Linear(head, outputs))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.conv(x.transpose(1, 2)))


class MLPNet(nn.Module):
    """The earlier study's multilayer perceptron (Guler et al. 2022): the flattened window through dense layers."""

    def __init__(self, features: int, outputs: int, steps: int, hidden=(64, 32)) -> None:
        super().__init__()
        layers: list[nn.Module] = [nn.Flatten()]
        width = features * steps
        for h in hidden:
            layers += [nn.Linear(width, h), nn.ReLU()]
            width = h
        layers.append(nn.Linear(width, outputs))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


def keras_init(module: nn.Module) -> nn.Module:
    """Initialize as Keras does by default (the paper trained with TensorFlow): Glorot-uniform kernels, orthogonal
    recurrent kernels, zero biases and a forget-gate bias of 1 (``unit_forget_bias``)."""
    for name, param in module.named_parameters():
        if "weight_hh" in name:
            for gate in param.data.chunk(4, dim=0):
                nn.init.orthogonal_(gate)
        elif "weight" in name and param.dim() >= 2:
            nn.init.xavier_uniform_(param)
        elif "bias" in name:
            nn.init.zeros_(param)
            if "lstm" in name and "bias_ih" in name:
                hidden = param.shape[0] // 4
                param.data[hidden : 2 * hidden] = 1.0
    return module


def build_network(arch: dict) -> nn.Module:
    """A network from its architecture dict: ``kind``, ``features``, ``outputs``, ``steps`` and the kind's sizes.

    Weights are initialized with :func:`keras_init` (seed torch first for reproducible weights).
    """
    return keras_init(_build(arch))


def parameter_shapes(arch: dict) -> dict[str, tuple[int, ...]]:
    """The shape of every tensor in the state dict of the network ``arch`` describes, built on the meta device.

    Nothing is allocated, so a file's metadata can be checked against its weights before a network of the sizes it
    names is built (a hidden size of 20000 would take gigabytes).
    """
    with torch.device("meta"):
        return {k: tuple(v.shape) for k, v in _build(arch).state_dict().items()}


def _build(arch: dict) -> nn.Module:
    kind = arch.get("kind")
    try:
        if kind == "lstm":
            return LSTMNet(arch["features"], arch["outputs"], arch.get("hidden", 32), arch.get("head", 32))
        if kind == "cnn":
            return CNNNet(
                arch["features"],
                arch["outputs"],
                arch["steps"],
                tuple(arch.get("channels", (16, 32, 32))),
                tuple(arch.get("kernels", (7, 5, 5))),
                arch.get("head", 32),
            )
        if kind == "mlp":
            return MLPNet(arch["features"], arch["outputs"], arch["steps"], tuple(arch.get("hidden", (64, 32))))
    except KeyError as exc:
        raise ConfigError(f"architecture {arch} lacks {exc}") from exc
    raise ConfigError(f"unknown network kind {kind!r}; expected one of {sorted(ARCHITECTURES)}")


def architecture(kind: str, features: int, outputs: int, steps: int) -> dict:
    """The default architecture dict of a kind of network for a window shape."""
    if kind not in ARCHITECTURES:
        raise ConfigError(f"unknown network kind {kind!r}; expected one of {sorted(ARCHITECTURES)}")
    return {"kind": kind, "features": features, "outputs": outputs, "steps": steps, **ARCHITECTURES[kind]}
