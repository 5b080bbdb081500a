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


def test_numba_cache_is_keyed_by_every_kernel_source(tmp_path):
    import re

    import numpy as np
    from numba.core import caching

    from phri_sim import _numba_cache
    from phri_sim.sensing import compensate_payload

    # Every module that defines a compiled kernel is in the key (a kernel calls into the others' compiled functions).
    root = Path(phri_sim.__file__).parent
    defining = {
        p.relative_to(root).as_posix() for p in root.rglob("*.py") if re.search(r"numba\.njit|@njit", p.read_text())
    }
    assert defining <= set(_numba_cache.KERNEL_SOURCES), defining - set(_numba_cache.KERNEL_SOURCES)
    # The package's kernels are stamped with the digest of all those sources; others' functions are not ours.
    assert _numba_cache.configure()  # idempotent: already done at import
    ours = [c for c in caching.CacheImpl._locator_classes if getattr(c, "phri_sim_digest", None)]
    assert len(ours) == 2 and caching.CacheImpl._locator_classes[:2] == ours
    out = np.empty(3)
    compensate_payload(np.zeros(3), np.zeros(3), np.eye(3).ravel().copy(), 1.0, np.zeros(3), out)
    locator = compensate_payload._cache._impl._locator
    assert locator.get_source_stamp()[1] == _numba_cache.kernel_sources_digest()
    outside = tmp_path / "mine.py"
    outside.write_text("def f():\n    return 1\n")
    assert all(c.from_function(compensate_payload.py_func, str(outside)) is None for c in ours)
    # An edit of a module that another one's kernel calls into (not the kernel's own file) changes the stamp.
    copy = tmp_path / "phri_sim"
    for name in _numba_cache.KERNEL_SOURCES:
        (copy / name).parent.mkdir(parents=True, exist_ok=True)
        (copy / name).write_bytes((root / name).read_bytes())
    assert _numba_cache.kernel_sources_digest(copy) == _numba_cache.kernel_sources_digest()
    (copy / "sensing.py").write_text((copy / "sensing.py").read_text() + "\n# edited\n")
    assert _numba_cache.kernel_sources_digest(copy) != _numba_cache.kernel_sources_digest()
