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
