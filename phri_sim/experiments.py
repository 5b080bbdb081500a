"""The experiments of the paper (Table I) as data, and the trials they consist of.

Each experiment is a TOML file in ``experiments/``: the workpiece, the perpendicular distances L_p, the side of the
square whose corners hold the targets, the indices of difficulty, the repetitions, the subjects and the
controllers; a ``[quick]`` table overrides some of them for a small representative run, and on the drilling board
an optional ``[spindle]`` table sets the drill's :class:`~phri_sim.drilling.SpindleConfig` (e.g.
``switch_on = "go"``). Target diameters follow the
paper's eq. (9), W = L_p / (2^IoD - 1) (Table II). Every trial gets a seed derived from the run's seed and the
trial's identity only, so results do not depend on how many workers run them or in which order.
"""

from __future__ import annotations

import hashlib
import itertools
import math
import numbers
import re
import tomllib
from dataclasses import dataclass, field, fields, replace
from pathlib import Path

from phri_sim.drilling import SpindleConfig
from phri_sim.errors import ConfigError
from phri_sim.paths import experiments_dir
from phri_sim.scene import SceneConditions

__all__ = [
    "CONTROLLERS",
    "CORNERS",
    "IOD_RANGE_BITS",
    "LP_RANGE_CM",
    "NAME_MAX_CHARS",
    "SQUARE_MAX_CM",
    "TRIAL_ID_MAX_CHARS",
    "WORKPIECES",
    "ExperimentDef",
    "TrialSpec",
    "corner_offset_m",
    "load_experiment",
    "target_diameter_m",
    "trial_seed",
]

CORNERS = ("TL", "TR", "BL", "BR")
"""Target corners as the subject sees them, looking along the drilling direction (+x; +y is to the left)."""

WORKPIECES = ("spring", "drill")
"""The workpieces: the spring of Experiments A and B, the drilling board of C."""

LP_RANGE_CM = (5.0, 28.0)
"""The perpendicular distances L_p the arm reaches [cm] (as :class:`phri_sim.scene.SceneConditions` allows)."""

IOD_RANGE_BITS = (1.0, 7.0)
"""The indices of difficulty accepted [bits]."""

SQUARE_MAX_CM = 24.0
"""The largest side of the target square [cm] (its corners stay on the 30 cm workpiece)."""

CONTROLLERS = ("rule", "C1", "C2", "C3")
"""``rule``: Experiment A's hard-coded detector. C1: fixed 500 Ns/m. C2: learned detector. C3: detector + estimator.
A definition may also name controllers of its own (letters, digits, ``_``, ``-``, ``.``): they run from Python, with
a policy factory that builds them (:class:`phri_sim.online.OnlinePolicyFactory`'s ``own``), not from
``run_experiment``."""

_KEYS = {
    "name",
    "description",
    "workpiece",
    "lp_cm",
    "square_cm",
    "corners",
    "iod",
    "repetitions",
    "subjects",
    "controllers",
    "quick",
    "spindle",
}
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*")

TRIAL_ID_MAX_CHARS = 160
"""The longest trial id: it names the trial's signals file (file names stop at 255 bytes; the writer adds a
temporary suffix)."""

NAME_MAX_CHARS = 64
"""The longest experiment name: it starts every trial id, which names a signals file (file names stop at 255
bytes)."""
_QUICK_KEYS = {"lp_cm", "corners", "iod", "repetitions", "subjects", "controllers"}


def target_diameter_m(lp_m: float, iod: float) -> float:
    """Target diameter W [m] for perpendicular distance ``lp_m`` [m] and index of difficulty ``iod``, eq. (9)."""
    if not (math.isfinite(lp_m) and math.isfinite(iod) and lp_m > 0 and iod > 0):  # NaN passes "<= 0"
        raise ConfigError(f"L_p = {lp_m!r} m and IoD = {iod!r} bits must be finite and positive")
    return lp_m / (2.0**iod - 1.0)


def corner_offset_m(corner: str, square_m: float) -> tuple[float, float]:
    """(y, z) offset [m] of a corner of a square of side ``square_m`` centred on the tip's home projection."""
    if corner not in CORNERS:
        raise ConfigError(f"unknown corner {corner!r}; expected one of {CORNERS}")
    half = 0.5 * square_m
    y = half if corner[1] == "L" else -half
    z = half if corner[0] == "T" else -half
    return y, z


def trial_seed(run_seed: int, trial_id: str) -> int:
    """A 63-bit seed from the run's seed and the trial's identity (stable across machines and Python versions)."""
    digest = hashlib.sha256(f"{int(run_seed)}:{trial_id}".encode()).digest()
    return int.from_bytes(digest[:8], "little") >> 1


@dataclass(frozen=True)
class TrialSpec:
    """One trial: who, where, which target, which controller, and its seed.

    Attributes:
        experiment: Name of the experiment (starts the trial id, which names the trial's files).
        subject: Name of the virtual subject (``operators/subjects.toml``).
        lp_cm: Perpendicular distance L_p from the tip's home to the workpiece [cm], in [5, 30].
        corner: Corner of the target square, one of :data:`CORNERS`.
        iod: Index of difficulty of the target [bits], in [1, 7]; with L_p it sets the target's diameter.
        rep: Repetition, from 1.
        controller: ``rule``, ``C1``, ``C2``, ``C3`` or a name of your own (with your own policy).
        workpiece: ``spring`` or ``drill``.
        square_cm: Side of the target square [cm], in (0, 24].
        seed: The trial's random seed (0 or more); :meth:`ExperimentDef.trials` derives it from the run's seed.
        spindle: The drill's spindle (used on the drilling board only).

    Raises:
        ConfigError: A value out of range or of the wrong type.
    """

    experiment: str
    subject: str
    lp_cm: float
    corner: str
    iod: float
    rep: int
    controller: str
    workpiece: str
    square_cm: float
    seed: int = 0
    spindle: SpindleConfig = field(default_factory=SpindleConfig)

    def __post_init__(self) -> None:
        for key in ("experiment", "subject", "controller"):
            value = getattr(self, key)
            if not (isinstance(value, str) and _NAME.fullmatch(value)):
                raise ConfigError(
                    f"trial {key} must be letters, digits, '_', '-' or '.' (it is in the trial id), not {value!r}"
                )
        for key, (lo, hi) in (("lp_cm", LP_RANGE_CM), ("iod", IOD_RANGE_BITS), ("square_cm", (0.0, SQUARE_MAX_CM))):
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, numbers.Real) or not lo <= value <= hi:
                raise ConfigError(f"trial {key} = {value!r} must be a number in [{lo:g}, {hi:g}]")
        if self.square_cm == 0:
            raise ConfigError("trial square_cm must be more than 0")
        if self.corner not in CORNERS:
            raise ConfigError(f"trial corner must be one of {CORNERS}, not {self.corner!r}")
        if self.workpiece not in WORKPIECES:
            raise ConfigError(f"trial workpiece must be 'spring' or 'drill', not {self.workpiece!r}")
        for key, lo, hi in (("rep", 1, 100), ("seed", 0, 2**63 - 1)):  # a seed is stored as int64
            value = getattr(self, key)
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) or not lo <= value <= hi:
                raise ConfigError(f"trial {key} must be an integer in [{lo}, {hi}], not {value!r}")
        if not isinstance(self.spindle, SpindleConfig):
            raise ConfigError(f"trial spindle must be a SpindleConfig, not {type(self.spindle).__name__}")
        if len(self.trial_id) > TRIAL_ID_MAX_CHARS:  # it names a file, with a temporary suffix while written
            raise ConfigError(
                f"trial id {self.trial_id[:40]}... has {len(self.trial_id)} characters, at most "
                f"{TRIAL_ID_MAX_CHARS}: shorten the experiment's or the subject's name"
            )

    @property
    def trial_id(self) -> str:
        lp = f"{self.lp_cm:g}".replace(".", "p")
        iod = f"{self.iod:g}".replace(".", "p")
        return f"{self.experiment}-{self.subject}-L{lp}-{self.corner}-I{iod}-{self.controller}-r{self.rep}"

    @property
    def target_diameter_cm(self) -> float:
        return 100.0 * target_diameter_m(self.lp_cm / 100.0, self.iod)

    def identity(self) -> dict:
        """The trial's identity and conditions, as the first columns of its summary row."""
        return {
            "trial_id": self.trial_id,
            "experiment": self.experiment,
            "subject": self.subject,
            "lp_cm": self.lp_cm,
            "corner": self.corner,
            "iod": self.iod,
            "target_diameter_cm": self.target_diameter_cm,
            "rep": self.rep,
            "controller": self.controller,
            "workpiece": self.workpiece,
            "seed": self.seed,
        }

    def scene(self) -> SceneConditions:
        """The scene conditions of this trial."""
        return SceneConditions(
            workpiece=self.workpiece,  # type: ignore[arg-type]
            lp_m=self.lp_cm / 100.0,
            target_offset_m=corner_offset_m(self.corner, self.square_cm / 100.0),
            target_diameter_m=target_diameter_m(self.lp_cm / 100.0, self.iod),
        )


@dataclass(frozen=True)
class ExperimentDef:
    """An experiment of Table I."""

    name: str
    description: str
    workpiece: str
    lp_cm: tuple[float, ...]
    square_cm: float
    corners: tuple[str, ...]
    iod: tuple[float, ...]
    repetitions: int
    subjects: tuple[str, ...]
    controllers: tuple[str, ...]
    quick_overrides: dict
    spindle: SpindleConfig = field(default_factory=SpindleConfig)

    def __post_init__(self) -> None:
        where = f"experiment {self.name!r}"
        # The name starts every trial id, which names a file in the run's signals/ folder.
        if not (isinstance(self.name, str) and _NAME.fullmatch(self.name)):
            raise ConfigError(
                f"{where}: name must be letters, digits, '_', '-' or '.', and start with a letter, digit or '_' "
                "(it starts every trial id)"
            )
        if len(self.name) > NAME_MAX_CHARS:
            raise ConfigError(
                f"experiment {self.name[:20]!r}...: name has {len(self.name)} characters, at most {NAME_MAX_CHARS} "
                "(it starts every trial id, a file name)"
            )
        if self.workpiece not in WORKPIECES:
            raise ConfigError(f"{where}: workpiece must be 'spring' or 'drill', not {self.workpiece!r}")
        if self.workpiece != "drill" and self.spindle != SpindleConfig():
            raise ConfigError(f"{where}: a [spindle] table needs workpiece = 'drill'")
        for key, values in (("lp_cm", self.lp_cm), ("iod", self.iod), ("square_cm", (self.square_cm,))):
            for value in values:
                if isinstance(value, bool) or not isinstance(value, int | float):
                    raise ConfigError(f"{where}: {key} must hold numbers, not {value!r}")
        for lp in self.lp_cm:
            if not LP_RANGE_CM[0] <= lp <= LP_RANGE_CM[1]:
                raise ConfigError(f"{where}: L_p = {lp!r} cm is outside [5, 30] cm")
        if not 0.0 < self.square_cm <= SQUARE_MAX_CM:
            raise ConfigError(f"{where}: square_cm = {self.square_cm!r} must be in (0, 24] cm")
        for iod in self.iod:
            if not IOD_RANGE_BITS[0] <= iod <= IOD_RANGE_BITS[1]:
                raise ConfigError(f"{where}: IoD = {iod!r} is outside [1, 7] bits")
        bad = [c for c in self.corners if c not in CORNERS]
        if bad or not self.corners:
            raise ConfigError(f"{where}: corners must be a non-empty list of {CORNERS}, got {list(self.corners)}")
        bad = [c for c in self.controllers if not (isinstance(c, str) and _NAME.fullmatch(c))]
        if bad or not self.controllers:
            raise ConfigError(
                f"{where}: controllers must be a non-empty list of {CONTROLLERS} or names of your own (letters, "
                f"digits, '_', '-' or '.'), got {bad or list(self.controllers)}"
            )
        if isinstance(self.repetitions, bool) or not (
            isinstance(self.repetitions, int) and 1 <= self.repetitions <= 100
        ):
            raise ConfigError(f"{where}: repetitions must be an integer in [1, 100]")
        if not self.subjects or not all(isinstance(s, str) and s for s in self.subjects):
            raise ConfigError(f"{where}: subjects must be a non-empty list of names")
        for lp in self.lp_cm:
            for iod in self.iod:
                w = 100.0 * target_diameter_m(lp / 100.0, iod)
                if not (0.1 <= w <= 10.0):
                    raise ConfigError(f"{where}: L_p = {lp} cm with IoD {iod} gives an unusable target of {w:.3g} cm")
        for key in ("lp_cm", "corners", "iod", "subjects", "controllers"):
            values = getattr(self, key)
            if len(set(values)) != len(values):
                raise ConfigError(f"{where}: {key} lists a value twice (two trials would share one id)")
        # The ids print L_p and IoD with "%g": values that differ only past its sixth digit would share a file.
        for key in ("lp_cm", "iod"):
            printed = [f"{v:g}" for v in getattr(self, key)]
            if len(set(printed)) != len(printed):
                raise ConfigError(
                    f"{where}: {key} holds values that print alike in the trial ids ({', '.join(printed)}); "
                    "make them differ in their first six digits"
                )

    def quick(self) -> ExperimentDef:
        """The small representative subset run by ``--quick``."""
        fields = {k: tuple(v) if isinstance(v, list) else v for k, v in self.quick_overrides.items()}
        return replace(self, **fields, quick_overrides={})

    def trials(self, run_seed: int) -> list[TrialSpec]:
        """All trials, in a fixed order, each with its derived seed."""
        specs = []
        for subject, controller, lp, corner, iod, rep in itertools.product(
            self.subjects, self.controllers, self.lp_cm, self.corners, self.iod, range(1, self.repetitions + 1)
        ):
            spec = TrialSpec(
                self.name,
                subject,
                float(lp),
                corner,
                float(iod),
                rep,
                controller,
                self.workpiece,
                float(self.square_cm),
                spindle=self.spindle,
            )
            specs.append(replace(spec, seed=trial_seed(run_seed, spec.trial_id)))
        return specs


def _as_tuple(value, key: str, source: Path) -> tuple:
    if not isinstance(value, list) or not value:
        raise ConfigError(f"{source}: {key!r} must be a non-empty list")
    return tuple(value)


def _spindle(table, source: Path) -> SpindleConfig:
    """A :class:`SpindleConfig` from an experiment's ``[spindle]`` table (absent: the defaults)."""
    if table is None:
        return SpindleConfig()
    if not isinstance(table, dict):
        raise ConfigError(f"{source}: 'spindle' must be a table")
    known = {f.name: f for f in fields(SpindleConfig)}
    unknown = set(table) - set(known)
    if unknown:
        raise ConfigError(f"{source}: unknown [spindle] keys: {', '.join(sorted(unknown))}; known: {', '.join(known)}")
    for key, value in table.items():
        want_text = key == "switch_on"
        if isinstance(value, bool) or not isinstance(value, str if want_text else int | float):
            raise ConfigError(f"{source}: spindle.{key} must be {'a string' if want_text else 'a number'}")
    try:
        return SpindleConfig(**{k: v if k == "switch_on" else float(v) for k, v in table.items()})
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def load_experiment(name_or_path: str | Path) -> ExperimentDef:
    """Load ``experiments/<name>.toml`` (or a path to such a file)."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = experiments_dir() / f"{name_or_path}.toml"
    if not path.is_file():
        if Path(name_or_path).suffix == ".toml":
            what = "is a folder" if path.is_dir() else "does not exist"
            raise ConfigError(f"experiment definition {path} {what}")
        known = sorted(p.stem for p in experiments_dir().glob("*.toml"))
        raise ConfigError(f"unknown experiment {str(name_or_path)!r}; known: {', '.join(known)}")
    try:
        with path.open("rb") as f:
            doc = tomllib.load(f)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: malformed TOML: {exc}") from None
    unknown = set(doc) - _KEYS
    if unknown:
        raise ConfigError(f"{path}: unknown keys: {', '.join(sorted(unknown))}")
    missing = _KEYS - {"quick", "description", "spindle"} - set(doc)
    if missing:
        raise ConfigError(f"{path}: missing keys: {', '.join(sorted(missing))}")
    if not isinstance(doc.get("description", ""), str):
        raise ConfigError(f"{path}: description must be a string, not {doc['description']!r}")
    quick = doc.get("quick", {})
    if not isinstance(quick, dict) or set(quick) - _QUICK_KEYS:
        raise ConfigError(f"{path}: [quick] may only override {sorted(_QUICK_KEYS)}")
    for key, value in quick.items():
        if key != "repetitions":
            _as_tuple(value, f"quick.{key}", path)
    return ExperimentDef(
        name=doc["name"],
        description=str(doc.get("description", "")),
        workpiece=doc["workpiece"],
        lp_cm=_as_tuple(doc["lp_cm"], "lp_cm", path),
        square_cm=doc["square_cm"],
        corners=_as_tuple(doc["corners"], "corners", path),
        iod=_as_tuple(doc["iod"], "iod", path),
        repetitions=doc["repetitions"],
        subjects=_as_tuple(doc["subjects"], "subjects", path),
        controllers=_as_tuple(doc["controllers"], "controllers", path),
        quick_overrides=dict(quick),
        spindle=_spindle(doc.get("spindle"), path),
    )
