"""Where phri_sim finds its data folders (``assets/``, ``operators/``, ``experiments/``).

In a source checkout they sit at the repository's top level, beside ``phri_sim/``. A wheel carries copies of them
inside the package, under ``phri_sim/_data/`` (see ``[tool.hatch.build.targets.wheel.force-include]`` in
``pyproject.toml``), so a non-editable install finds them too. ``PHRI_SIM_DATA`` overrides both.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from phri_sim.errors import ConfigError, ModelFileError

__all__ = ["assets_dir", "cannot_write_in", "data_dir", "experiments_dir", "file_in_the_way", "operators_dir"]

_PACKAGE_DIR = Path(__file__).resolve().parent
_FOLDERS = ("assets", "operators", "experiments")


def data_dir(name: str) -> Path:
    """Return the folder ``name`` (one of ``assets``, ``operators``, ``experiments``)."""
    if name not in _FOLDERS:
        raise ConfigError(f"unknown data folder {name!r}; expected one of {_FOLDERS}")
    candidates = []
    override = os.environ.get("PHRI_SIM_DATA")
    if override:
        if not Path(override).is_dir():  # a typo must not run on the checkout's subjects without a word
            raise ConfigError(f"PHRI_SIM_DATA={override!r} is not a folder")
        candidates.append(Path(override) / name)
    candidates += [_PACKAGE_DIR.parent / name, _PACKAGE_DIR / "_data" / name]
    for path in candidates:
        if path.is_dir():
            return path
    raise ModelFileError(
        f"data folder {name!r} not found (looked in {', '.join(str(p) for p in candidates)}); "
        "reinstall phri_sim or set PHRI_SIM_DATA to the folder that holds it"
    )


def assets_dir() -> Path:
    """The folder holding ``iiwa7/`` (robot and scenes)."""
    return data_dir("assets")


def operators_dir() -> Path:
    """The folder holding the virtual-subject definitions."""
    return data_dir("operators")


def experiments_dir() -> Path:
    """The folder holding the definitions of Experiments A, B and C."""
    return data_dir("experiments")


def file_in_the_way(path: Path) -> Path | None:
    """The file, if any, that stops ``path`` from being (or becoming) a folder: ``path`` itself or the nearest
    existing folder above it, when that is not a folder."""
    for candidate in (path, *path.parents):
        try:
            exists = candidate.exists()
        except OSError as exc:  # a name too long for the file system, say
            raise ConfigError(f"{path}: not a usable path ({exc.strerror or exc})") from None
        if exists:
            return None if candidate.is_dir() else candidate
    return None


def cannot_write_in(folder: Path) -> str | None:
    """Why no file can be written in the existing ``folder`` (a read-only file system or folder), or None when one
    can, or when ``folder`` does not exist yet. Found out by writing one: permission bits do not tell a read-only
    mount, and root passes them anyway."""
    if not folder.is_dir():
        return None
    try:
        tempfile.TemporaryFile(dir=folder).close()
    except OSError as exc:
        return str(exc.strerror or exc)
    return None
