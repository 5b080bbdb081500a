"""Malformed model files: each one is a ModelFileError whose one-line message names the file and what is wrong."""

from __future__ import annotations

import hashlib
import io
import json
import math
import pickle
import random
import re
from dataclasses import replace
from pathlib import Path

import pytest
import torch

from phri_sim.errors import ConfigError, ModelFileError
from phri_sim.learning.artifacts import load_model, save_model
from phri_sim.learning.features import DETECTOR_WINDOW, Normalizer
from phri_sim.learning.nets import architecture, build_network
from phri_sim.metrics import SUBTASK_NAMES

N = len(DETECTOR_WINDOW.features)
NORMALIZER = Normalizer((0.5,) * N, (2.0,) * N)


def _save(folder: Path, arch: dict) -> Path:
    torch.manual_seed(0)
    save_model(folder, "detector", build_network(arch), task="subtask", target="phase", window=DETECTOR_WINDOW,
               normalizer=NORMALIZER, arch=arch, classes=list(SUBTASK_NAMES))  # fmt: skip
    return folder


@pytest.fixture(scope="module")
def good(tmp_path_factory) -> Path:
    """A valid detector, the one every test corrupts a copy of."""
    return _save(tmp_path_factory.mktemp("good"), architecture("lstm", N, len(SUBTASK_NAMES), DETECTOR_WINDOW.steps))


@pytest.fixture
def bad(good, tmp_path) -> Path:
    for ext in (".json", ".pt"):
        (tmp_path / f"detector{ext}").write_bytes((good / f"detector{ext}").read_bytes())
    return tmp_path


def _load(folder: Path):
    return load_model(folder, "detector", task="subtask", window=DETECTOR_WINDOW, classes=list(SUBTASK_NAMES))


def _refused(folder: Path, file: str, match: str) -> str:
    with pytest.raises(ModelFileError, match=match) as info:
        _load(folder)
    message = str(info.value)
    assert "\n" not in message and str(folder / file) in message, message
    return message


def _edit(folder: Path, edit) -> None:
    meta = json.loads((folder / "detector.json").read_text())
    edit(meta)
    (folder / "detector.json").write_text(json.dumps(meta))  # NaN and inf come out as JSON's NaN and Infinity


def _weights(folder: Path, data: bytes) -> None:
    """Replace the weights and update their checksum, so that only their content is wrong."""
    (folder / "detector.pt").write_bytes(data)
    _edit(folder, lambda meta: meta.update(weights_sha256=hashlib.sha256(data).hexdigest()))


def _saved(obj, zipfile: bool = True) -> bytes:
    buffer = io.BytesIO()
    torch.save(obj, buffer, _use_new_zipfile_serialization=zipfile)
    return buffer.getvalue()


def test_the_valid_model_loads(good):
    model = _load(good)
    assert model.normalizer == NORMALIZER
    # The weights are the ones saved: the network _save built from seed 0, tensor by tensor.
    torch.manual_seed(0)
    saved = build_network(architecture("lstm", N, len(SUBTASK_NAMES), DETECTOR_WINDOW.steps)).state_dict()
    loaded = model.network.state_dict()
    assert list(loaded) == list(saved)
    for name, tensor in saved.items():
        assert torch.equal(loaded[name], tensor), name


def test_integer_normalization_still_loads(bad):
    _edit(bad, lambda meta: meta["normalization"].update(mean=[0] * N, std=[1] * N))
    assert _load(bad).normalizer == Normalizer((0.0,) * N, (1.0,) * N)


def _norm(key, values):
    return lambda meta: meta["normalization"].update({key: values})


@pytest.mark.parametrize(
    ("edit", "match"),
    [
        pytest.param(_norm("mean", ["a"] * N), 'mean holds "a", not a finite number', id="str"),
        pytest.param(_norm("mean", [math.nan] * N), "mean holds NaN, not a finite number", id="nan"),
        pytest.param(_norm("std", [1.0, math.inf, 1.0]), "std holds Infinity, not a finite number", id="inf"),
        pytest.param(_norm("mean", [-math.inf] * N), "mean holds -Infinity, not a finite number", id="-inf"),
        pytest.param(_norm("mean", [1e39] * N), r"mean holds 1e\+39, not a finite number", id="float32-overflow"),
        pytest.param(_norm("mean", [10**50] * N), "mean holds 10000.*, not a finite number", id="huge-int"),
        pytest.param(_norm("mean", [True] * N), "mean holds true, not a finite number", id="bool"),
        pytest.param(_norm("mean", [None] * N), "mean holds null, not a finite number", id="null"),
        pytest.param(_norm("std", [0.0] * N), "std holds 0.0, not a positive number", id="std-zero"),
        pytest.param(_norm("std", [1.0, -2.0, 1.0]), "std holds -2.0, not a positive number", id="std-negative"),
        pytest.param(_norm("mean", [0.0] * (N - 1)), "has the wrong number of features", id="short"),
        pytest.param(_norm("std", [1.0] * (N + 1)), "has the wrong number of features", id="long"),
        pytest.param(_norm("mean", "0.0"), 'mean is "0.0", expected a list', id="not-a-list"),
        pytest.param(lambda meta: meta["normalization"].pop("std"), "std is null, expected a list", id="no-std"),
        pytest.param(lambda meta: meta.update(normalization=None), "normalization is null, expected", id="null-norm"),
        pytest.param(lambda meta: meta.update(normalization=[0.0]), r"normalization is \[0.0\], expected", id="list"),
    ],
)
def test_malformed_normalization(bad, edit, match):
    _edit(bad, edit)
    _refused(bad, "detector.json", match)


@pytest.mark.parametrize(
    ("value", "match"),
    [
        ("lstm", 'architecture is "lstm", expected a JSON object'),
        (None, "architecture is null, expected a JSON object"),
        (["lstm", 3], r'architecture is \["lstm", 3\], expected a JSON object'),
    ],
    ids=["string", "null", "list"],
)
def test_architecture_of_the_wrong_type(bad, value, match):
    _edit(bad, lambda meta: meta.update(architecture=value))
    _refused(bad, "detector.json", match)


@pytest.mark.parametrize(
    ("arch", "match"),
    [
        (
            architecture("lstm", N + 1, len(SUBTASK_NAMES), DETECTOR_WINDOW.steps),
            f"architecture is for {N + 1} features",
        ),
        (architecture("cnn", N, len(SUBTASK_NAMES), 50), "architecture is for 3 features and 50 steps"),
        (
            architecture("lstm", N, len(SUBTASK_NAMES) + 1, DETECTOR_WINDOW.steps),
            f"architecture has {len(SUBTASK_NAMES) + 1} outputs, expected {len(SUBTASK_NAMES)} \\(one per class\\)",
        ),
    ],
    ids=["features", "steps", "outputs"],
)
def test_architecture_for_another_window(tmp_path, arch, match):
    """Weights that match their architecture, but not the window the model is deployed on."""
    _refused(_save(tmp_path, arch), "detector.json", match)


@pytest.mark.parametrize(
    ("text", "match"),
    [
        ("[1, 2]", r"is corrupt \(expected a JSON object, found \[1, 2\]\)"),
        ("null", r"is corrupt \(expected a JSON object, found null\)"),
        ('"detector"', r'is corrupt \(expected a JSON object, found "detector"\)'),
        ("3", r"is corrupt \(expected a JSON object, found 3\)"),
        ("[" * 100_000, "is corrupt"),  # nested too deep for the JSON parser
        ('{"format": 1' + "0" * 5000 + "}", "is corrupt"),  # past Python's digit limit for integers
    ],
    ids=["list", "null", "string", "number", "deep", "long-int"],
)
def test_metadata_that_is_not_an_object(bad, text, match):
    (bad / "detector.json").write_text(text)
    _refused(bad, "detector.json", match)


@pytest.mark.parametrize(
    "data",
    [
        pickle.dumps({"a": [1, 2]}, protocol=4),  # a pickle, not a torch file
        pickle.dumps(Path("x"), protocol=2),  # a global the weights-only loader refuses
        bytes(random.Random(0).randrange(256) for _ in range(5000)),
    ],
    ids=["pickle", "global", "random"],
)
@pytest.mark.filterwarnings("ignore:Detected pickle protocol")  # torch's note on the plain pickle, beside the point
def test_weights_the_safe_loader_refuses(bad, data):
    _weights(bad, data)
    message = _refused(bad, "detector.pt", re.escape(f"{bad / 'detector.pt'} is corrupt or not a plain state_dict"))
    assert "weights_only=False" not in message  # torch's advice would run code from the file


def test_empty_weights(bad):
    _weights(bad, b"")
    _refused(bad, "detector.pt", "detector.pt is empty")


def test_truncated_weights(bad):
    _weights(bad, (bad / "detector.pt").read_bytes()[:1000])
    _refused(bad, "detector.pt", r"is not a readable weights file \(PytorchStreamReader failed")


def test_weights_that_do_not_fit_the_architecture(bad):
    _weights(bad, _saved({1: torch.zeros(1)}))  # keys that are not names
    _refused(bad, "detector.pt", "cannot be loaded into its architecture")
    _weights(bad, _saved(build_network(architecture("cnn", N, len(SUBTASK_NAMES), DETECTOR_WINDOW.steps)).state_dict()))
    _refused(bad, "detector.pt", r"into its architecture \(the weights' tensors do not have the shapes")


def test_sizes_the_weights_do_not_have_fail_before_they_allocate(bad, monkeypatch):
    """A hidden size edited in the metadata (the checksum covers the weights only) is refused from the shapes,
    before the network is built: a hidden size of 20000 would take gigabytes."""
    from phri_sim.learning import artifacts

    built = []
    monkeypatch.setattr(artifacts, "build_network", lambda arch: built.append(arch))
    _edit(bad, lambda meta: meta["architecture"].update(hidden=20000))
    _refused(bad, "detector.pt", "the weights' tensors do not have the shapes of the architecture")
    assert built == []


def test_architecture_keys_the_network_does_not_read(bad):
    _edit(bad, lambda meta: meta["architecture"].update(dropout=0.5))
    _refused(bad, "detector.json", r"architecture has keys that a network of kind 'lstm' does not have: \['dropout'\]")


def test_truncations_and_byte_flips_never_escape_as_another_exception(good, bad):
    """Whatever torch.load raises on a damaged file (EOFError, IndexError, struct.error, KeyError...) is reported."""
    rng = random.Random(1)
    messages = []
    state = torch.load(good / "detector.pt", weights_only=True)
    for original in (_saved(state), _saved(state, zipfile=False)):
        damaged = [original[:n] for n in range(0, len(original), max(1, len(original) // 60))]
        for _ in range(60):
            flipped = bytearray(original)
            for _ in range(rng.randint(1, 3)):
                flipped[rng.randrange(len(flipped))] = rng.randrange(256)
            damaged.append(bytes(flipped))
        for data in damaged:
            _weights(bad, data)
            try:
                _load(bad)
            except ModelFileError as exc:  # anything else fails the test
                messages.append(str(exc))
    assert messages
    assert all("\n" not in m and str(bad / "detector.pt") in m for m in messages), messages


@pytest.mark.parametrize("file", ["detector.json", "detector.pt"])
def test_a_file_that_cannot_be_read(bad, monkeypatch, file):
    """An I/O error (no permission, a vanished file) is a ModelFileError; chmod would not do as root, as in CI."""
    read_text, read_bytes = Path.read_text, Path.read_bytes

    def refuse(method):
        def read(self, *args, **kwargs):
            if self.name == file:
                raise PermissionError(13, "Permission denied", str(self))
            return method(self, *args, **kwargs)

        return read

    monkeypatch.setattr(Path, "read_text", refuse(read_text))
    monkeypatch.setattr(Path, "read_bytes", refuse(read_bytes))
    message = _refused(bad, file, "is not readable")
    assert "Permission denied" in message


def test_training_refuses_the_windows_of_a_single_trial():
    """The validation split holds out whole trials: one trial cannot be split without leaking its windows."""
    import numpy as np

    from phri_sim.learning.training import DETECTOR_TRAINING, train

    torch.manual_seed(0)
    x = np.random.default_rng(0).normal(size=(40, 63, 3)).astype(np.float32)
    y = np.arange(40) % 4
    net = build_network(architecture("mlp", 3, 4, 63))
    with pytest.raises(ConfigError, match="at least 2 trials"):
        train(net, x, y, np.zeros(40, dtype=int), "subtask", DETECTOR_TRAINING, seed=0)
    history = train(net, x, y, np.arange(40) // 10, "subtask", replace(DETECTOR_TRAINING, epochs=1), seed=0)
    assert history.epochs_run == 1


def test_non_finite_weights_are_refused(good, bad):
    state = torch.load(io.BytesIO((good / "detector.pt").read_bytes()), weights_only=True)
    name = sorted(state)[0]
    state[name] = state[name].clone()
    state[name].view(-1)[0] = math.nan
    _weights(bad, _saved(state))  # the checksum matches: only the content is wrong
    _refused(bad, "detector.pt", rf"into its architecture \(non-finite weights in {re.escape(name)}\)")


def test_features_computed_otherwise_are_refused_and_an_older_record_is_read_as_todays(good, bad):
    _edit(bad, lambda meta: meta.pop("feature_constants"))
    assert _load(bad).meta.get("feature_constants") is None  # made before the constants were recorded
    _edit(bad, lambda meta: meta.update(feature_constants={"sample_period_s": 0.001, "acceleration_lag_steps": 8}))
    _refused(bad, "detector.json", "its features were computed with")
    assert json.loads((good / "detector.json").read_text())["feature_constants"] == {
        "sample_period_s": 0.002,
        "acceleration_lag_steps": 8,
    }


def test_training_that_diverges_is_an_error_not_a_model():
    import numpy as np

    from phri_sim.learning.training import ESTIMATOR_TRAINING, train

    x = np.random.default_rng(0).normal(size=(40, 125, 2)).astype(np.float32)
    x[3, 5, 0] = np.nan  # one NaN input poisons the loss
    net = build_network(architecture("cnn", 2, 1, 125))
    with pytest.raises(ConfigError, match="training diverged at epoch 1"):
        train(net, x, np.linspace(0, 1, 40), np.arange(40) // 10, "progress", replace(ESTIMATOR_TRAINING, epochs=2), 0)


def test_a_normalizer_is_not_fitted_on_non_finite_samples():
    import numpy as np

    samples = np.ones((10, 3))
    samples[4, 1] = np.inf
    with pytest.raises(ConfigError, match="non-finite samples"):
        Normalizer.fit(samples)
