"""The wheel carries the data folders, so a non-editable install finds them; the public API is importable."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import phri_sim

ROOT = Path(__file__).resolve().parents[1]


def test_wheel_contains_the_data_folders(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp_path),
         str(ROOT)], capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    if result.returncode != 0 and "hatchling" in (result.stderr + result.stdout):
        # No hatchling in this environment: build in an isolated one (downloads hatchling).
        result = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w", str(tmp_path),
                                 str(ROOT)], capture_output=True, text=True, timeout=600)  # fmt: skip
    assert result.returncode == 0, result.stderr
    wheel = next(tmp_path.glob("phri_sim-*.whl"))
    names = set(zipfile.ZipFile(wheel).namelist())
    for path in ("phri_sim/_data/assets/iiwa7/iiwa7.xml", "phri_sim/_data/assets/iiwa7/scene_spring.xml",
                 "phri_sim/_data/assets/iiwa7/scene_drill.xml", "phri_sim/_data/operators/subjects.toml",
                 "phri_sim/_data/operators/population.toml", "phri_sim/_data/experiments/A.toml",
                 "phri_sim/_data/experiments/studies/C-on-spring.toml", "phri_sim/subjects/__main__.py",
                 "phri_sim/py.typed"):  # fmt: skip
        assert path in names, path


def test_data_found_from_the_package_copy(tmp_path, monkeypatch):
    """paths.data_dir falls back to phri_sim/_data when the checkout's folders are absent."""
    from phri_sim import paths

    fake_pkg = tmp_path / "site" / "phri_sim"
    (fake_pkg / "_data" / "assets").mkdir(parents=True)
    monkeypatch.setattr(paths, "_PACKAGE_DIR", fake_pkg)
    monkeypatch.delenv("PHRI_SIM_DATA", raising=False)
    assert paths.data_dir("assets") == fake_pkg / "_data" / "assets"


def test_public_api():
    for name in phri_sim.__all__:
        assert hasattr(phri_sim, name), name
    assert phri_sim.__version__
