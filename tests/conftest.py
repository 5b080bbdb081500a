"""Shared fixtures."""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20260101)


@pytest.fixture(scope="session")
def quick_runs(tmp_path_factory):
    """The quick A -> B -> C chain, run once per test session in a scratch folder (the README's main job)."""
    import subprocess
    import sys

    root = tmp_path_factory.mktemp("quick")
    # One recorded trial per experiment: the chain writes rec-A-quick.rrd, rec-B-quick.rrd and rec-C-quick.rrd.
    command = [sys.executable, "-m", "phri_sim.run_experiment", "quick", "--no-progress", "--rerun", "rec.rrd"]
    result = subprocess.run(
        [*command, "--rerun-trials", "1"],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=1200,
    )
    assert result.returncode == 0, result.stdout[-2000:] + result.stderr[-4000:]
    return {name: root / "runs" / f"{name}-quick" for name in "ABC"}
