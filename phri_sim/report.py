"""The run's statistics: ``summary.json``, rendered into ``report.md``.

Each stage of a run adds its section to ``summary.json`` (collection, cross-validation, online results) and the
whole report is rendered from it again, so the Markdown always matches the numbers.
"""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import numpy as np
import pandas as pd

from phri_sim.data import atomic_write_bytes, atomic_write_json, read_json
from phri_sim.driving_stats import PROFILE_POINTS, calibration_table, qualitative_findings, subject_comparison
from phri_sim.errors import DatasetError
from phri_sim.metrics import SUBTASK_NAMES

__all__ = ["collection_summary", "render_report", "rewrite_report", "update_summary"]


def _stats(values: pd.Series) -> dict:
    v = values.dropna().to_numpy(dtype=float)
    if v.size == 0:
        return {"mean": math.nan, "sd": math.nan, "median": math.nan, "n": 0}
    sd = float(v.std(ddof=1)) if v.size > 1 else math.nan  # the sample SD
    return {"mean": float(v.mean()), "sd": sd, "median": float(np.median(v)), "n": int(v.size)}


def collection_summary(
    trials: pd.DataFrame, wall_s: float, simulated_s: float, trial_wall_s: float, workers: int, skipped: int
) -> dict:
    """Statistics of a collected dataset: subtasks, Driving vs calibration, failures, throughput."""
    ok = trials[trials.status == "ok"]
    durations = {
        "Idle": ok.t_grip,
        "Tool-Attachment": ok.t_d - ok.t_grip,
        "Driving": ok.t_c - ok.t_d,
        "Contact": ok.t_f - ok.t_c,
    }
    total = sum(float(d.sum()) for d in durations.values())
    trials_run = len(trials) - skipped
    # A resume that finds every trial done simulates nothing: no throughput to report (it read 0.0).
    measured = trials_run > 0 and wall_s > 0
    summary = {
        "trials": {
            "total": len(trials),
            "ok": len(ok),
            "failed": int((trials.status != "ok").sum()),
            "failure_reasons": dict(Counter(trials.loc[trials.status != "ok", "error"])),
            "first_touch_inside_target": float(ok.hit.mean()) if len(ok) else math.nan,
            "reaims": int(ok.n_reaims.sum()) if len(ok) else 0,
        },
        "subtasks": {
            "share": {k: float(v.sum()) / total if total else math.nan for k, v in durations.items()},
            "duration_s": {k: _stats(v) for k, v in durations.items()},
        },
        "timing": {
            "wall_s": wall_s,
            "simulated_s": simulated_s,
            "real_time_factor": simulated_s / wall_s if measured else math.nan,
            "real_time_factor_per_worker": simulated_s / trial_wall_s if measured and trial_wall_s > 0 else math.nan,
            "workers": workers,
            "trials_run": trials_run,
            "trials_resumed": skipped,
        },
    }
    driving = ok[np.isfinite(ok.driving_s)] if len(ok) else ok
    if len(driving) >= 2 and driving.subject.nunique() >= 1 and driving.iod.nunique() >= 2:
        stats = driving.reset_index(drop=True)
        profiles = np.vstack(stats.speed_profile.to_numpy()).astype(float)
        targets, per = calibration_table(stats, profiles)
        summary["driving_calibration"] = targets.to_dict(orient="records")
        summary["driving_per_subject"] = per.to_dict(orient="records")
        prof = []
        for (iod, lp), g in stats.groupby(["iod", "lp_cm"]):
            block = 100 * profiles[g.index.to_numpy()]
            prof.append(
                {
                    "iod": float(iod),
                    "lp_cm": float(lp),
                    "mean_cms": block.mean(axis=0).tolist(),
                    "sd_cms": block.std(axis=0).tolist(),
                }
            )
        summary["speed_profiles"] = {"points": PROFILE_POINTS, "groups": prof}
    metrics = [c for c in ("fh_avg_n", "v_avg_mps", "effort_j", "osc_peak") if c in ok.columns]
    summary["task_metrics"] = {
        str(controller): {m: _stats(g[m]) for m in metrics} for controller, g in ok.groupby("controller")
    }
    return summary


def update_summary(run_dir: str | Path, section: str, content: dict, header: dict | None = None) -> dict:
    """Set ``section`` of ``summary.json`` (and top-level ``header`` fields), then re-render ``report.md``."""
    run_dir = Path(run_dir)
    path = run_dir / "summary.json"
    summary = read_json(path)  # {} when there is none; a corrupt one is a DatasetError
    summary.update(header or {})
    summary[section] = content
    atomic_write_json(path, summary)
    atomic_write_bytes(run_dir / "report.md", render_report(summary).encode())
    return summary


def rewrite_report(run_dir: str | Path) -> bool:
    """Render ``report.md`` again from ``summary.json`` as it stands (a newer version may render more of it).

    Returns:
        Whether a report was written: not when the run's summary has no collection section (a run killed before its
        summary was written; an older report may hold more than this one would).

    Raises:
        DatasetError: ``summary.json`` is corrupt, or lacks what this version renders (an older version's); the old
            ``report.md`` is kept.
    """
    run_dir = Path(run_dir)
    path = run_dir / "summary.json"
    summary = read_json(path)
    if "collection" not in summary:
        return False
    try:
        text = render_report(summary)
    except (KeyError, TypeError, AttributeError, ValueError) as exc:
        raise DatasetError(
            f"{path}: this version cannot render it (an older version's summary, or a bug: {type(exc).__name__}: "
            f"{exc}); report.md is kept as it was"
        ) from exc
    atomic_write_bytes(run_dir / "report.md", text.encode())
    return True


def _fmt(x, digits: int = 3) -> str:
    if isinstance(x, float | np.floating):
        return "n/a" if not math.isfinite(x) else f"{x:.{digits}g}"
    return str(x)


def _table(header: list[str], rows: list[list]) -> list[str]:
    out = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    out += ["| " + " | ".join(_fmt(c) for c in row) + " |" for row in rows]
    return out


def _collection_md(c: dict) -> list[str]:
    t = c["trials"]
    out = ["## Data collection", "", f"{t['total']} trials: {t['ok']} completed, {t['failed']} failed."]
    if t["failure_reasons"]:
        out += ["", "Failures:", ""] + [f"- {n} x {reason}" for reason, n in t["failure_reasons"].items()]
    out += [
        "",
        f"First touch inside the target: {100 * t['first_touch_inside_target']:.1f} % of completed trials; "
        f"{t['reaims']} re-aims in all.",
        "",
        "### Subtasks",
        "",
    ]
    rows = []
    for name in SUBTASK_NAMES:
        d = c["subtasks"]["duration_s"][name]
        rows.append([name, f"{100 * c['subtasks']['share'][name]:.1f} %", d["mean"], d["sd"], d["median"]])
    out += _table(["subtask", "share of data", "mean duration [s]", "SD [s]", "median [s]"], rows)
    if "driving_calibration" in c:
        out += ["", "### Driving beside the calibration targets (shared/reference/calibration.md)", ""]
        rows = [
            [
                r["description"],
                r["target"],
                r["measured"],
                "n/a" if r["ok"] is None else "ok" if r["ok"] else "**outside**",
            ]
            for r in c["driving_calibration"]
        ]
        out += _table(["statistic", "target", "measured", ""], rows)
        per = pd.DataFrame(c["driving_per_subject"])
        if len(per):
            out += ["", "Per subject (mean over trials):", ""]
            rows = [
                [r.subject, f"{r.lp_cm:g}", f"{r.iod:g}", r.duration_s, r.avg_speed_cms, r.peak_time_pct, r.trials]
                for r in per.itertuples()
            ]
            out += _table(["subject", "L_p [cm]", "IoD", "Driving [s]", "avg speed [cm/s]", "peak at [%]", "n"], rows)
            findings = qualitative_findings(per)
            if findings:
                out += ["", "The paper's findings on its subjects' Driving (section V.D), checked on this table:", ""]
                out += [f"- {line}" for line in findings]
            comparison = subject_comparison(per)
            if len(comparison):
                out += [
                    "",
                    "Per subject beside the paper's subject it plays (`Many_Plots.png`, "
                    "`phri_sim.driving_stats.MANY_PLOTS`): means over L_p, paper's in brackets; RMS of the differences "
                    "over the L_p cells:",
                    "",
                ]
                rows = [
                    [
                        f"{r.subject} ({r.colour})",
                        f"{r.iod:g}",
                        f"{r.duration_s:.2f} ({r.paper_duration_s:.2f})",
                        f"{r.rms_duration_s:.2f}",
                        f"{r.avg_speed_cms:.2f} ({r.paper_avg_speed_cms:.2f})",
                        f"{r.rms_avg_speed_cms:.2f}",
                        f"{r.peak_time_pct:.1f} ({r.paper_peak_time_pct:.1f})",
                        f"{r.rms_peak_time_pct:.1f}",
                    ]
                    for r in comparison.itertuples()
                ]
                header = ["subject", "IoD", "Driving [s]", "RMS", "avg speed [cm/s]", "RMS", "peak at [%]", "RMS"]
                out += _table(header, rows)
    tm = c.get("task_metrics", {})
    if tm:
        out += ["", "### Task metrics (median over completed trials)", ""]
        rows = [
            [ctrl, m["fh_avg_n"]["median"], m["v_avg_mps"]["median"], m["effort_j"]["median"], m["osc_peak"]["median"]]
            for ctrl, m in tm.items()
        ]
        out += _table(["controller", "F_h avg [N]", "V avg [m/s]", "effort [J]", "oscillation peak [m/s]"], rows)
    tim = c["timing"]
    out += ["", "### Throughput", ""]
    if not tim["trials_run"]:
        return [
            *out,
            f"No trial simulated: all {tim['trials_resumed']} were kept from the run already there (--resume).",
        ]
    out += [
        f"{tim['trials_run']} trials simulated ({tim['trials_resumed']} kept from an earlier, interrupted run) "
        f"in {tim['wall_s']:.1f} s of wall time on {tim['workers']} workers: {tim['simulated_s']:.0f} s simulated, "
        f"real-time factor {tim['real_time_factor']:.1f} overall, {tim['real_time_factor_per_worker']:.1f} per "
        "worker.",
    ]
    return out


def render_report(summary: dict) -> str:
    """The Markdown report of a run's ``summary.json``."""
    name = summary.get("experiment", "?")
    quick = " (quick)" if summary.get("quick") else ""
    out = [f"# phri_sim: Experiment {name}{quick}", "", f"Seed {summary.get('seed', '?')}.", ""]
    if quick:
        out += [
            "**A quick run: its figures are not results.** It checks that every stage runs, on a few trials and with",
            "models trained for a few epochs on few windows; they miss the targets, and with a handful of pairs per",
            "controller no paired test can reach significance. The full runs' results are in the README.",
            "",
        ]
    if "collection" in summary:
        out += _collection_md(summary["collection"])
    for key in ("cross_validation", "online"):
        section = summary.get(key)
        if section and "markdown" in section:
            out += ["", section["markdown"]]
    return "\n".join(out) + "\n"
