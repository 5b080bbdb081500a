"""How much the oscillation metric at Contact depends on where its spectrogram windows lie at Contact's ends.

The figures of ``docs/results.md`` on the windows' edges come from this script::

    python docs/analysis/oscillation_edges.py runs/B runs/C

The run's metric (``edges="inside"``, :data:`phri_sim.metrics.OSCILLATION_EDGES`) places every 1 s Hann window
within Contact, so the first tenth of a second of Contact, where the tool meets the workpiece, counts little. For
every completed trial the script recomputes the peak from the stored signals with each choice of edges (checking that
``"inside"`` gives the stored ``osc_peak``), then prints per run: the medians per controller [mm/s], where the
peak's window is centred (its median), and, between every pair of controllers of the run, the reduction of the
medians and the Bonferroni-corrected p-value of the paired Wilcoxon test (m = the run's number of pairs, as in its
report). A few seconds per run.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from phri_sim.data import load_run
from phri_sim.errors import PhriSimError
from phri_sim.metrics import OSCILLATION_EDGES, oscillation_spectrogram
from phri_sim.stats import long_to_wide, pairwise_wilcoxon

_UNIT = ["subject", "lp_cm", "corner", "iod", "rep"]  # one condition: the trials paired between controllers


def edge_table(run_dir: str | Path) -> pd.DataFrame:
    """One row per completed trial × edges: the condition, the controller, ``osc_peak`` [m/s] and ``t_peak_s`` (the
    peak's window centre from t_c, [s]). The velocity is read along x, the drilling direction of B and C; a trial whose
    ``"inside"`` peak is not its stored ``osc_peak`` raises."""
    run = load_run(run_dir)
    trials = run.trials[run.trials.status == "ok"]
    rows = []
    for tr in trials.itertuples():
        s = run.signals(tr.trial_id, ["t", "vx"])
        t, vx = s.t.to_numpy(dtype=float), s.vx.to_numpy(dtype=float)
        for edges in OSCILLATION_EDGES:
            _, t_seg, sxx = oscillation_spectrogram(t, vx, float(tr.t_c), float(tr.t_f), edges=edges)
            peak = float(sxx.max())
            if edges == "inside" and not np.isclose(peak, tr.osc_peak, rtol=1e-9, atol=0.0):
                raise PhriSimError(f"{tr.trial_id}: recomputed osc_peak {peak} is not the stored {tr.osc_peak}")
            t_peak = float(t_seg[np.unravel_index(np.argmax(sxx), sxx.shape)[1]])
            rows.append({**{k: getattr(tr, k) for k in _UNIT}, "controller": tr.controller, "edges": edges,
                         "osc_peak": peak, "t_peak_s": t_peak})  # fmt: skip
    return pd.DataFrame(rows)


def print_report(name: str, table: pd.DataFrame) -> None:
    print(f"## {name}: {table.groupby('edges').size().iloc[0]} trials")
    medians = 1000 * table.pivot_table(index="edges", columns="controller", values="osc_peak", aggfunc="median")
    print("median osc_peak [mm/s]:")
    print(medians.loc[list(OSCILLATION_EDGES)].round(2).to_string())
    when = table.pivot_table(index="edges", columns="controller", values="t_peak_s", aggfunc="median")
    print("median centre of the peak's window after t_c [s] (inside Contact the first centre is at 0.5 s):")
    print(when.loc[list(OSCILLATION_EDGES)].round(2).to_string())
    if table.controller.nunique() < 2:
        return
    for edges in OSCILLATION_EDGES:
        sub = table[table.edges == edges]
        wide = long_to_wide(sub, _UNIT, "controller", "osc_peak")
        tests = pairwise_wilcoxon(wide)
        parts = [
            f"{r.b} vs {r.a} {100 * (r.median_b / r.median_a - 1):+.0f} % (p_Bonf {r.p_bonferroni:.2g})"
            for r in tests.itertuples()
        ]
        print(f"{edges}: " + "; ".join(parts))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path, help="online runs (B, C or a variant)")
    args = p.parse_args(argv)
    try:
        for run_dir in args.runs:
            print_report(str(run_dir), edge_table(run_dir))
            print()
    except PhriSimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
