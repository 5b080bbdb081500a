"""Saving and loading the trained models, with the metadata that makes them safe to deploy.

A model is two files in a models folder: ``<name>.pt`` (the network's weights, a plain ``state_dict`` loaded with
``torch.load(weights_only=True)``, so loading never runs code from the file) and ``<name>.json`` (its metadata: task,
classes, window and features, the constants the features are computed with (control period, acceleration lag),
normalization, architecture, training record, package version and the SHA-256 of the weights). :func:`load_model`
checks all of it against what the caller expects and raises :class:`~phri_sim.errors.ModelFileError` with the reason
and the command that makes a fresh model.
"""

from __future__ import annotations

import hashlib
import io
import json
import pickle
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import torch
from torch import nn

from phri_sim._version import __version__
from phri_sim.data import atomic_write_bytes, atomic_write_json
from phri_sim.errors import ConfigError, ModelFileError
from phri_sim.learning.features import ACCEL_LAG_STEPS, SAMPLE_PERIOD_S, Normalizer, WindowSpec
from phri_sim.learning.nets import ARCHITECTURES, build_network, parameter_shapes

__all__ = ["LoadedModel", "load_model", "save_model", "weights_checksums"]

_FORMAT = 1
FEATURE_CONSTANTS = {"sample_period_s": SAMPLE_PERIOD_S, "acceleration_lag_steps": ACCEL_LAG_STEPS}
"""How the per-step features are computed, beyond the window's names: a model trained on features computed otherwise
would load and then read its input wrongly. A model that does not record them (made before they were recorded) was
computed with these values, which have not changed since the first version."""
_HINT = "train fresh models with: python -m phri_sim.run_experiment A (or --quick), then pass --models DIR/models"


@dataclass
class LoadedModel:
    """A network ready to infer, with what it expects."""

    network: nn.Module
    meta: dict
    window: WindowSpec
    normalizer: Normalizer

    @property
    def task(self) -> str:
        return self.meta["task"]


def save_model(
    folder: str | Path,
    name: str,
    network: nn.Module,
    *,
    task: str,
    target: str,
    window: WindowSpec,
    normalizer: Normalizer,
    arch: dict,
    classes: list[str] | None = None,
    training: dict | None = None,
    data: dict | None = None,
) -> Path:
    """Write ``<name>.pt`` and ``<name>.json`` into ``folder`` (atomically); returns the weights' path."""
    folder = Path(folder)
    buffer = io.BytesIO()
    torch.save({k: v.detach().cpu() for k, v in network.state_dict().items()}, buffer)
    weights = buffer.getvalue()
    path = atomic_write_bytes(folder / f"{name}.pt", weights)
    meta = {
        "format": _FORMAT,
        "name": name,
        "task": task,
        "target": target,
        "classes": classes,
        "window": window.as_dict(),
        "feature_constants": FEATURE_CONSTANTS,
        "normalization": normalizer.as_dict(),
        "architecture": arch,
        "training": training or {},
        "data": data or {},
        "phri_sim_version": __version__,
        "torch_version": torch.__version__,
        "weights_sha256": hashlib.sha256(weights).hexdigest(),
    }
    atomic_write_json(folder / f"{name}.json", meta)
    return path


def weights_checksums(folder: str | Path, names: Sequence[str] = ("detector", "estimator")) -> dict[str, str] | None:
    """The weights' SHA-256 that the metadata of the models ``names`` in ``folder`` record (their ``.json`` only: the
    weights themselves are neither read nor checked, as :func:`load_model` does), or None if one cannot be read."""
    try:
        return {n: json.loads((Path(folder) / f"{n}.json").read_text())["weights_sha256"] for n in names}
    except (OSError, ValueError, TypeError, KeyError):
        return None


def load_model(
    folder: str | Path,
    name: str,
    *,
    task: str,
    window: WindowSpec,
    target: str | None = None,
    classes: list[str] | None = None,
) -> LoadedModel:
    """Load and validate ``<name>`` from ``folder``.

    Raises:
        ModelFileError: missing, corrupt or mismatched files (wrong task, target, classes, window or features,
            weights that do not match their checksum or their architecture).
    """
    folder = Path(folder)
    meta_path, weights_path = folder / f"{name}.json", folder / f"{name}.pt"
    for p in (meta_path, weights_path):
        if not p.is_file():
            raise ModelFileError(f"model file {p} not found; {_HINT}")
    try:
        meta = json.loads(meta_path.read_text())
    except OSError as exc:  # no permission, a file that vanished, an I/O error
        raise ModelFileError(f"{meta_path} is not readable ({_reason(exc)}); {_HINT}") from exc
    except (ValueError, RecursionError) as exc:  # bad JSON or UTF-8, numbers too long, nesting too deep
        raise ModelFileError(f"{meta_path} is corrupt ({exc}); {_HINT}") from exc
    if not isinstance(meta, dict):
        raise ModelFileError(f"{meta_path} is corrupt (expected a JSON object, found {_short(meta)}); {_HINT}")
    expected = {"task": task, "window": window.as_dict()}
    if target is not None:
        expected["target"] = target
    if classes is not None:
        expected["classes"] = classes
    if meta.get("format") != _FORMAT:
        raise ModelFileError(f"{meta_path}: unsupported model format {meta.get('format')!r}; {_HINT}")
    for key, value in expected.items():
        if meta.get(key) != value:
            raise ModelFileError(f"{meta_path}: {key} is {meta.get(key)!r}, expected {value!r}; {_HINT}")
    constants = meta.get("feature_constants", FEATURE_CONSTANTS)
    if constants != FEATURE_CONSTANTS:
        raise ModelFileError(
            f"{meta_path}: its features were computed with {_short(constants)}, this version computes them with "
            f"{FEATURE_CONSTANTS}; {_HINT}"
        )
    arch = meta.get("architecture")
    if not isinstance(arch, dict):
        raise ModelFileError(f"{meta_path}: architecture is {_short(arch)}, expected a JSON object; {_HINT}")
    if arch.get("kind") in ARCHITECTURES:  # a key the network does not read would be ignored, not checked
        unknown = sorted(set(arch) - {"kind", "features", "outputs", "steps", *ARCHITECTURES[arch["kind"]]})
        if unknown:
            raise ModelFileError(
                f"{meta_path}: architecture has keys that a network of kind {arch['kind']!r} does not have: "
                f"{unknown}; {_HINT}"
            )
    # A network shaped for other windows would load, then fail (or misread its input) at the first inference.
    n = len(window.features)
    if arch.get("features") != n or arch.get("steps", window.steps) != window.steps:
        raise ModelFileError(
            f"{meta_path}: architecture is for {_short(arch.get('features'))} features and "
            f"{_short(arch.get('steps'))} steps, expected the window's {n} and {window.steps}; {_HINT}"
        )
    # A detector with another number of outputs than classes would index its classes wrongly; an estimator has one.
    per_class = isinstance(meta.get("classes"), list)
    outputs = len(meta["classes"]) if per_class else 1
    if arch.get("outputs") != outputs:
        raise ModelFileError(
            f"{meta_path}: architecture has {_short(arch.get('outputs'))} outputs, expected {outputs} "
            f"({'one per class' if per_class else 'one progress value'}); {_HINT}"
        )
    normalizer = _normalizer(meta_path, meta.get("normalization"), n)
    try:
        weights = weights_path.read_bytes()
    except OSError as exc:
        raise ModelFileError(f"{weights_path} is not readable ({_reason(exc)}); {_HINT}") from exc
    if hashlib.sha256(weights).hexdigest() != meta.get("weights_sha256"):
        raise ModelFileError(f"{weights_path} does not match the checksum in {meta_path.name} (corrupt?); {_HINT}")
    if not weights:
        raise ModelFileError(f"{weights_path} is empty; {_HINT}")
    try:
        state = torch.load(io.BytesIO(weights), map_location="cpu", weights_only=True)
    except pickle.UnpicklingError as exc:
        # Not torch's message: it suggests weights_only=False, which would run code from the file.
        raise ModelFileError(
            f"{weights_path} is corrupt or not a plain state_dict of tensors (the weights-only loader refused it); "
            f"{_HINT}"
        ) from exc
    except Exception as exc:
        # On a malformed file torch.load raises almost anything (RuntimeError, EOFError, IndexError, struct.error,
        # KeyError, AssertionError...); with weights_only nothing from the file ran, so each means a corrupt file.
        raise ModelFileError(f"{weights_path} is not a readable weights file ({_reason(exc)}); {_HINT}") from exc
    try:
        # The shapes first: sizes in the metadata that the weights do not have must fail before they allocate.
        expected_shapes = parameter_shapes(arch)
        stored_shapes = {k: tuple(getattr(v, "shape", ())) for k, v in state.items()} if isinstance(state, dict) else {}
        if stored_shapes != expected_shapes:
            raise ValueError("the weights' tensors do not have the shapes of the architecture in the metadata")
        non_finite = sorted(k for k, v in state.items() if v.is_floating_point() and not bool(torch.isfinite(v).all()))
        if non_finite:  # a diverged training's weights: every output NaN, and argmax reads "Idle" forever
            raise ValueError(f"non-finite weights in {', '.join(non_finite[:3])}")
        network = build_network(arch)
        network.load_state_dict(state, strict=True)
    except (RuntimeError, KeyError, TypeError, ValueError, AttributeError, ConfigError) as exc:
        raise ModelFileError(
            f"{weights_path} cannot be loaded into its architecture ({_reason(exc)}); {_HINT}"
        ) from exc
    network.eval()
    return LoadedModel(network, meta, window, normalizer)


def _normalizer(meta_path: Path, norm, n: int) -> Normalizer:
    """The checked normalization of a model's metadata: ``n`` finite means and positive stds."""
    if not isinstance(norm, dict):
        raise ModelFileError(
            f"{meta_path}: normalization is {_short(norm)}, expected an object with mean and std; {_HINT}"
        )
    vectors = []
    for key in ("mean", "std"):
        values = norm.get(key)
        if not isinstance(values, list):
            raise ModelFileError(f"{meta_path}: normalization {key} is {_short(values)}, expected a list; {_HINT}")
        if len(values) != n:
            raise ModelFileError(
                f"{meta_path}: normalization has the wrong number of features ({len(values)} {key} values for "
                f"{n} features); {_HINT}"
            )
        for v in values:
            # NaN, inf or a value past float32 (where the normalizer runs) would turn every window into garbage.
            if isinstance(v, bool) or not isinstance(v, int | float) or not abs(v) < 1e38:
                raise ModelFileError(
                    f"{meta_path}: normalization {key} holds {_short(v)}, not a finite number; {_HINT}"
                )
            if key == "std" and v <= 0:
                raise ModelFileError(
                    f"{meta_path}: normalization std holds {_short(v)}, not a positive number; {_HINT}"
                )
        vectors.append(tuple(float(v) for v in values))
    return Normalizer(*vectors)


def _short(value) -> str:
    """A JSON value as it reads in the file, cut to fit in a one-line message."""
    text = json.dumps(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _reason(exc: Exception) -> str:
    """An exception's message on one short line (torch's span lines and can list every key of a state_dict)."""
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text if len(text) <= 200 else text[:197] + "..."
