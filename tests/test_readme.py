"""The README's code examples run as written."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _example(name: str) -> str:
    text = (ROOT / "README.md").read_text()
    match = re.search(rf"<!-- readme-example: {re.escape(name)} -->\s*```python\n(.*?)```", text, re.S)
    assert match, f"README example {name!r} not found"
    return match.group(1)


def test_own_controller_example_runs_and_its_policy_drives_the_damping():
    namespace: dict = {"__name__": "readme_example"}
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(_example("own-controller"), "README.md", "exec"), namespace)
    lines = out.getvalue().splitlines()
    assert len(lines) == 2 and all(": ok, effort " in line for line in lines), lines
    result, spec = namespace["result"], namespace["spec"]
    # The trial kept the C3 trial's seed (the same subject noise) under the example's own controller name ...
    assert spec.controller == "C3" and result.summary["controller"] == "mine"
    assert result.summary["seed"] == spec.seed
    # ... and the damping followed the example's law: b_high once the tip has been slower than 1 cm/s for longer than
    # the 200 ms blend, b_low once it has been faster for as long (inverting the law fails here).
    s = result.signals
    b = s["b"].to_numpy()
    slow = np.linalg.norm(s[["vx", "vy", "vz"]].to_numpy(), axis=1) < 0.01
    settled = 110  # steps: the 100-step blend and a step of delay
    run_slow = np.convolve(slow, np.ones(settled), "full")[: len(slow)] == settled
    run_fast = np.convolve(~slow, np.ones(settled), "full")[: len(slow)] == settled
    assert run_slow.sum() > 500 and run_fast.sum() > 200, (run_slow.sum(), run_fast.sum())
    np.testing.assert_allclose(b[run_slow], 500.0, atol=1.0)
    np.testing.assert_allclose(b[run_fast], 100.0, atol=1.0)
    assert np.isfinite([result.summary["effort_j"], result.summary["osc_peak"]]).all()


def test_own_controller_run_example_sets_it_beside_b_and_leaves_b_as_it_was(quick_runs, monkeypatch):
    """The README's run of an own controller beside C1, C2 and C3, in the folder the quick chain ran in: B's
    trials come out those of runs/B-quick, and B's tests keep their p-values (a family of their own)."""
    import sys
    import types

    import pandas as pd

    from phri_sim.data import load_run
    from phri_sim.online_report import online_section

    monkeypatch.chdir(quick_runs["A"].parents[1])  # where runs/A-quick and runs/B-quick are
    # A module the worker processes can find the example's class in (a script's __main__, in a user's hands).
    module = types.ModuleType("readme_example_run")
    monkeypatch.setitem(sys.modules, module.__name__, module)
    namespace = module.__dict__
    with contextlib.redirect_stdout(io.StringIO()):
        exec(compile(_example("own-controller"), "README.md", "exec"), namespace)
        exec(compile(_example("own-controller-run"), "README.md", "exec"), namespace)
    mine, quick = load_run("runs/B-mine"), load_run(quick_runs["B"])
    assert sorted(mine.trials.controller.unique()) == ["C1", "C2", "C3", "mine"]
    assert (mine.trials.status == "ok").all() and len(mine.trials) == len(quick.trials) * 4 // 3
    # The built-in controllers' trials are B-quick's, to the bit.
    columns = ["trial_id", "seed", "effort_j", "osc_peak", "t_c", "online_accuracy"]
    built_in = mine.trials[mine.trials.controller != "mine"].sort_values("trial_id")[columns].reset_index(drop=True)
    pd.testing.assert_frame_equal(built_in, quick.trials.sort_values("trial_id")[columns].reset_index(drop=True))
    # The damping followed the example's own law under "mine" (b_low while moving fast, b_high once slow).
    b = pd.concat(mine.signals(i, columns=["b"]) for i in mine.trials.trial_id[mine.trials.controller == "mine"]).b
    assert {100.0, 500.0} <= set(b.round(6))
    section, reference = namespace["section"], online_section(quick, "B")
    tests = pd.DataFrame(section["tests"])
    paper = tests[~((tests.a == "mine") | (tests.b == "mine"))].reset_index(drop=True)
    pd.testing.assert_frame_equal(paper, pd.DataFrame(reference["tests"]))
    own = tests[tests.a == "mine"]
    assert set(own.b) == {"C1", "C2", "C3"} and set(own.metric) == {"fh_avg_n", "v_avg_mps", "effort_j", "osc_peak"}
    assert "| mine | - | - |" in section["markdown"]


def _links(path: Path) -> list[tuple[str, str]]:
    """The relative targets of ``path``'s Markdown links and images, with their anchors ("" where none)."""
    targets = re.findall(r"\]\(([^)\s]+)\)", path.read_text())
    return [(t.partition("#")[0], t.partition("#")[2]) for t in targets if not re.match(r"[a-z]+://", t)]


def _anchors(path: Path) -> set[str]:
    """GitHub's anchors of ``path``'s headings: lower case, punctuation but hyphens dropped, spaces to hyphens."""
    headings = re.findall(r"^#+ (.+)$", path.read_text(), re.M)
    return {re.sub(r"[^\w\- ]", "", h.strip().lower()).replace(" ", "-") for h in headings}


def test_the_docs_links_and_images_resolve_and_every_figure_is_shown():
    pages = [ROOT / "README.md", ROOT / "docs" / "results.md"]
    shown = set()
    for page in pages:
        for target, anchor in _links(page):
            resolved = (page.parent / target).resolve() if target else page
            assert resolved.exists(), f"{page.name}: link to {target} does not resolve"
            if anchor and resolved.suffix == ".md":
                assert anchor in _anchors(resolved), f"{page.name}: no heading #{anchor} in {target or page.name}"
            shown.add(resolved)
    figures = set((ROOT / "docs" / "figures").glob("*.png"))
    assert figures and not figures - shown, sorted(p.name for p in figures - shown)
