"""The dataset of a run, the contract every later step and every notebook reads.

A run directory ``DIR`` (``runs/<experiment>`` by default) holds:

``DIR/trials.parquet``
    One row per trial: ``trial_id``, ``experiment``, ``subject``, ``lp_cm``, ``corner``, ``iod``,
    ``target_diameter_cm``, ``rep``, ``controller`` (``rule`` in A; ``C1``/``C2``/``C3`` in B and C), ``seed``,
    ``status`` (``ok``/``failed``), ``error``, ``t_grip``, ``t_d``, ``t_c``, ``t_f`` [s], ``hit`` (tip inside the
    target at Contact), ``n_reaims``, the task metrics of the paper's section II.F (``fh_avg_n`` eq. 6,
    ``v_avg_mps`` eq. 7, ``effort_j`` eq. 8, ``osc_peak`` the oscillation at Contact [m/s]), the Driving statistics
    (``driving_s``, ``avg_speed_mps``, ``peak_speed_mps``, ``peak_time``, ``onset_speed_mps``,
    ``contact_speed_mps``, ``path_ratio``), ``speed_profile`` (the speed at 0, 1, ..., 100 % of Driving [m/s]) and,
    in B and C, the online models' metrics (``online_accuracy``, ``online_weighted_f1``, ``online_confusion``,
    ``estimator_rmse``, ``estimator_r2``, ``estimator_coverage``) and under C3 ``t_adapt`` [s] (the adaptation in
    effect when Contact began, see :meth:`phri_sim.online.OnlinePolicy.adaptation_at`), ``adapted_before_contact``
    and ``adapt_lead_s``.
``DIR/signals/<trial_id>.parquet``
    One row per 2 ms control step: ``t``; ``phase`` (ground truth: 0 Idle, 1 Tool-Attachment, 2 Driving,
    3 Contact); ``b`` [Ns/m]; ``x y z`` (tip position, world frame, m); ``vx vy vz`` (measured end-effector
    velocity); ``vref_x..z``; ``fh_x..z`` (hand force as the controller measured it, world frame, N);
    ``fh_applied_x..z`` (what the virtual subject applied); ``fenv_x..z``; ``fint_x..z``; ``depth`` [m];
    ``contact``; ``q1..q7``, ``q_workpiece``; ``tau``, ``lam`` (ground-truth progress, NaN outside Driving). B and C
    add ``phase_pred`` (the voted online subtask) and ``progress_est`` (the online trajectory-progress estimate), as
    they reached the damping law (after any ``--latency-steps``).
    The trial's summary row is also stored in the file's metadata (``phri_sim.summary``), which is what
    ``--resume`` reads.
``DIR/summary.json``, ``DIR/report.md``
    The run's statistics; ``DIR/run.json``: how it was made (experiment, quick, seed, trial ids, package version,
    and on the drilling board the drill's ``spindle`` settings, e.g. ``switch_on``).
``DIR/cv_results.parquet``, ``DIR/models/`` (Experiment A)
    Cross-validation results and the final models (see :mod:`phri_sim.learning`).

Every file is written atomically (a temporary file in the same folder, then a rename), so a killed run leaves no
half-written file. Load a run with :func:`load_run`.
"""

from __future__ import annotations

import json
import os
import uuid
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from phri_sim.errors import DatasetError
from phri_sim.testbed import SIGNAL_COLUMNS

__all__ = [
    "CV_COLUMNS",
    "SIGNAL_SCHEMA",
    "TRIAL_COLUMNS",
    "Run",
    "atomic_write_bytes",
    "atomic_write_json",
    "atomic_write_parquet",
    "load_run",
    "read_cv_results",
    "read_json",
    "read_signals",
    "read_trial_summary",
]

TRIAL_COLUMNS: tuple[str, ...] = (
    "trial_id",
    "experiment",
    "subject",
    "lp_cm",
    "corner",
    "iod",
    "target_diameter_cm",
    "rep",
    "controller",
    "seed",
    "status",
    "error",
    "t_d",
    "t_c",
    "t_f",
    "hit",
    "fh_avg_n",
    "v_avg_mps",
    "effort_j",
    "osc_peak",
)
"""Columns every ``trials.parquet`` has (others may follow)."""

SIGNAL_SCHEMA: tuple[str, ...] = ("t", "phase", *SIGNAL_COLUMNS[1:], "tau", "lam")
"""Columns every signals file has, in order (B and C append ``phase_pred`` and ``progress_est``)."""

_SUMMARY_KEY = b"phri_sim.summary"


def atomic_write_bytes(path: str | Path, data: bytes) -> Path:
    """Write ``data`` to ``path`` atomically (temporary file in the same folder, fsync, rename), with the permissions
    a plain ``open()`` would give it."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # os.open lets the kernel apply the umask to 0666, as open() does (mkstemp's 0600 would hide a run from the other
    # users of a shared machine); O_EXCL and a random name keep two writers apart
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_BINARY", 0), 0o666)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def atomic_write_json(path: str | Path, obj) -> Path:
    """Write ``obj`` as indented JSON, atomically."""
    return atomic_write_bytes(path, (json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n").encode())


def _json_default(value):
    if hasattr(value, "item"):
        return value.item()
    if hasattr(value, "tolist"):
        return value.tolist()
    raise TypeError(f"not JSON serializable: {type(value).__name__}")


def atomic_write_parquet(df: pd.DataFrame, path: str | Path, metadata: dict | None = None) -> Path:
    """Write ``df`` as Parquet (zstd, with page checksums), atomically, with optional JSON ``metadata`` stored in
    the schema."""
    table = pa.Table.from_pandas(df, preserve_index=False)
    if metadata is not None:
        meta = dict(table.schema.metadata or {})
        meta[_SUMMARY_KEY] = json.dumps(metadata, sort_keys=True, default=_json_default).encode()
        table = table.replace_schema_metadata(meta)
    sink = pa.BufferOutputStream()
    # Page CRCs: a file damaged on disk is refused when read (the readers verify them), not loaded as other values.
    pq.write_table(table, sink, compression="zstd", write_page_checksum=True)
    return atomic_write_bytes(path, sink.getvalue().to_pybytes())


def read_trial_summary(path: str | Path) -> dict:
    """The summary row stored in a signals file's metadata."""
    try:
        meta = pq.read_schema(path).metadata or {}
    except (OSError, pa.ArrowInvalid) as exc:
        raise DatasetError(f"{path}: not a readable Parquet file ({exc})") from exc
    if _SUMMARY_KEY not in meta:
        raise DatasetError(f"{path}: no phri_sim summary in its metadata")
    try:
        summary = json.loads(meta[_SUMMARY_KEY])
    except (ValueError, RecursionError) as exc:  # bad JSON or UTF-8, nesting too deep
        raise DatasetError(f"{path}: its stored summary is not valid JSON ({exc})") from None
    if not isinstance(summary, dict):
        raise DatasetError(f"{path}: its stored summary is a {type(summary).__name__}, not a table")
    return summary


def read_signals(path: str | Path, columns: list[str] | None = None) -> pd.DataFrame:
    """One trial's signals, checked against :data:`SIGNAL_SCHEMA`."""
    try:
        df = pd.read_parquet(path, columns=columns, page_checksum_verification=True)
    except (OSError, pa.ArrowInvalid) as exc:
        raise DatasetError(f"{path}: cannot read signals ({exc})") from exc
    wanted = columns if columns is not None else SIGNAL_SCHEMA
    missing = [c for c in wanted if c not in df.columns]
    if missing:
        raise DatasetError(f"{path}: missing signal columns {missing}")
    return df


@dataclass
class Run:
    """A run directory, loaded.

    Attributes:
        path: The directory.
        trials: ``trials.parquet`` as a DataFrame (one row per trial).
        summary: ``summary.json`` (empty if absent).
        info: ``run.json`` (how the run was made; empty if absent).
    """

    path: Path
    trials: pd.DataFrame = field(repr=False)  # a notebook cell showing a run must not print every trial
    summary: dict = field(repr=False)
    info: dict = field(repr=False)

    @property
    def ok_trials(self) -> pd.DataFrame:
        """The trials that completed."""
        return self.trials[self.trials.status == "ok"]

    def signals_path(self, trial_id: str) -> Path:
        return self.path / "signals" / f"{trial_id}.parquet"

    def signals(self, trial_id: str, columns: list[str] | None = None) -> pd.DataFrame:
        """The signals of one trial."""
        path = self.signals_path(trial_id)
        if not path.is_file():
            raise DatasetError(f"no signals for trial {trial_id!r} in {self.path}")
        return read_signals(path, columns)

    def iter_signals(
        self, columns: list[str] | None = None, only_ok: bool = True
    ) -> Iterator[tuple[str, pd.DataFrame]]:
        """``(trial_id, signals)`` for every (completed) trial, in the order of ``trials``."""
        table = self.ok_trials if only_ok else self.trials
        for trial_id in table.trial_id:
            yield trial_id, self.signals(trial_id, columns)

    @property
    def cv_results(self) -> pd.DataFrame:
        """``cv_results.parquet`` (Experiment A, after cross-validation)."""
        path = self.path / "cv_results.parquet"
        if not path.is_file():
            raise DatasetError(f"{self.path} has no cv_results.parquet; run `python -m phri_sim.run_experiment A`")
        return read_cv_results(path)

    @property
    def models_dir(self) -> Path:
        return self.path / "models"


CV_COLUMNS: tuple[str, ...] = ("trial_id", "category", "fold", "task", "model", "metric", "value")
"""The columns of ``cv_results.parquet``: one row per held-out trial x model x CV category x metric."""


def read_cv_results(path: str | Path) -> pd.DataFrame:
    """``cv_results.parquet``, checked to hold :data:`CV_COLUMNS`.

    Raises:
        DatasetError: It cannot be read or lacks a column.
    """
    return _read_table(
        Path(path),
        CV_COLUMNS,
        "not a readable Parquet file ({exc}); `run_experiment A --skip-existing` makes it again",
        lambda missing: f"not cross-validation results (no column {', '.join(missing)})",
    )


def _read_table(path: Path, columns, unreadable: str, lacking) -> pd.DataFrame:
    """The Parquet table at ``path``, which must hold ``columns``; else a DatasetError naming the file, with
    ``unreadable`` (formatted with the reader's ``exc``) or ``lacking(missing columns)``."""
    try:
        df = pd.read_parquet(path, page_checksum_verification=True)  # older files: no CRCs to check
    except (OSError, pa.ArrowInvalid) as exc:
        raise DatasetError(f"{path}: {unreadable.format(exc=exc)}") from None
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise DatasetError(f"{path}: {lacking(missing)}")
    return df


def load_run(path: str | Path) -> Run:
    """Load a run directory written by ``python -m phri_sim.run_experiment``.

    Raises:
        DatasetError: if the directory or its ``trials.parquet`` is missing or does not follow the schema.
    """
    path = Path(path)
    trials_path = path / "trials.parquet"
    if not trials_path.is_file():
        raise DatasetError(f"{path} is not a finished run: no trials.parquet (run python -m phri_sim.run_experiment)")
    trials = _read_table(trials_path, TRIAL_COLUMNS, "cannot read ({exc})", lambda cols: f"missing columns {cols}")
    # The file's columns are in alphabetical order; the table reads best with the trial's identity first.
    trials = trials[[*TRIAL_COLUMNS, *(c for c in trials.columns if c not in TRIAL_COLUMNS)]]
    return Run(path=path, trials=trials, summary=read_json(path / "summary.json"), info=read_json(path / "run.json"))


def read_json(path: str | Path) -> dict:
    """A run's JSON file (``summary.json``, ``run.json``) as a dict; ``{}`` if there is none.

    Raises:
        DatasetError: The file cannot be read, is not valid JSON, or holds no JSON object.
    """
    p = Path(path)
    if not p.is_file():
        return {}
    try:
        value = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:  # Recursion: nested too deep
        hint = (
            "; it holds only figures derived from the trials: delete it and run again with --resume to make it anew "
            "(for an A run that computes the cross-validation again)"
            if p.name == "summary.json"
            else ""
        )
        raise DatasetError(f"{p}: not readable as JSON ({exc}){hint}") from exc
    if not isinstance(value, dict):
        raise DatasetError(f"{p}: not a run's JSON file (a JSON {type(value).__name__}, not an object)")
    return value
