"""The collection report: the paper's qualitative findings on Experiment A's Driving, checked on hand-made
per-subject tables, and the writers of summary.json and report.md."""

from __future__ import annotations

import json

import pandas as pd
import pytest

from phri_sim.driving_stats import MANY_PLOTS_PEAK_SHIFT, qualitative_findings
from phri_sim.errors import DatasetError
from phri_sim.report import render_report, rewrite_report, update_summary


def _per(peak_times: dict[tuple[str, int, int], float]) -> pd.DataFrame:
    """A per-subject table (subject, IoD, L_p) in which small targets (IoD 5) are slower and longer L_p faster."""
    rows = []
    for (subject, iod, lp), peak in peak_times.items():
        rows.append(
            {
                "subject": subject,
                "iod": float(iod),
                "lp_cm": float(lp),
                "duration_s": 4.0 + (1.0 if iod == 5 else 0.0) + lp / 100,
                "avg_speed_cms": lp / 4 - (1.0 if iod == 5 else 0.0),
                "peak_time_pct": peak,
                "trials": 5,
            }
        )
    return pd.DataFrame(rows)


PEAKS = {
    ("S1", 3, 12): 20.0,
    ("S1", 3, 24): 30.0,  # +10
    ("S1", 5, 12): 25.0,
    ("S1", 5, 24): 22.0,  # -3
    ("S2", 3, 12): 30.0,
    ("S2", 3, 24): 31.5,  # +1.5
    ("S2", 5, 12): 15.0,
    ("S2", 5, 24): 15.0,  # 0: not later
}


def test_findings_count_subjects_whose_peak_moves_later_with_distance():
    lines = qualitative_findings(_per(PEAKS))
    assert lines[0] == (
        "Driving longer on small targets, in every subject at every L_p: yes (4 subject x L_p cells; the paper: yes)"
    )
    assert lines[1].startswith("average speed higher at the largest L_p than at the smallest: 100 % of 4 subject x IoD")
    assert lines[2].startswith("average speed lower for small targets: 100 % of 4 subject x L_p cells")
    # 2 of the 4 subject x IoD rows peak later at 24 cm than at 12 cm, by -3 to +10 points.
    assert lines[3] == (
        "time of peak speed later at the largest L_p than at the smallest: 50 % of 4 subject x IoD cells, "
        f'by -3.0 to +10.0 points (the paper: "no visible pattern"; its Many_Plots.png: {MANY_PLOTS_PEAK_SHIFT})'
    )


def test_findings_say_no_when_a_subject_is_faster_on_small_targets():
    per = _per(PEAKS)
    per.loc[(per.subject == "S2") & (per.iod == 5) & (per.lp_cm == 24), "duration_s"] = 1.0
    assert qualitative_findings(per)[0].startswith("Driving longer on small targets, in every subject at every L_p: NO")


def test_one_distance_or_one_size_gives_only_the_findings_it_can_check():
    one_distance = qualitative_findings(_per({k: v for k, v in PEAKS.items() if k[2] == 12}))
    assert [line.split(":")[0] for line in one_distance] == [
        "Driving longer on small targets, in every subject at every L_p",
        "average speed lower for small targets",
    ]
    one_size = qualitative_findings(_per({k: v for k, v in PEAKS.items() if k[1] == 3}))
    assert [line.split(":")[0] for line in one_size] == [
        "average speed higher at the largest L_p than at the smallest",
        "time of peak speed later at the largest L_p than at the smallest",
    ]
    # Both large-target rows peak later at 24 cm (+10, +1.5).
    assert "100 % of 2 subject x IoD cells, by +1.5 to +10.0 points" in one_size[1]


def test_a_missing_cell_leaves_its_comparisons_out():
    """S2's small target at 24 cm is missing (or NaN): the three comparisons it is in count the other cells only."""
    for per in (
        _per({k: v for k, v in PEAKS.items() if k != ("S2", 5, 24)}),
        _per(PEAKS).assign(
            peak_time_pct=lambda d: d.peak_time_pct.mask((d.subject == "S2") & (d.iod == 5) & (d.lp_cm == 24))
        ),
    ):
        lines = qualitative_findings(per)
        assert lines[0].startswith("Driving longer on small targets, in every subject at every L_p: yes")
        assert "100 % of" in lines[1] and "100 % of" in lines[2]
        # S1 +10, S1 -3, S2 +1.5 (S2's small target has no pair): 2 of 3 later.
        assert "67 % of 3 subject x IoD cells, by -3.0 to +10.0 points" in lines[3]


def test_distances_without_a_cell_on_both_sides_give_no_distance_finding():
    """S1 only at 12 cm, S2 only at 24 cm: two L_p, but no subject x IoD cell to compare across them."""
    per = _per({k: v for k, v in PEAKS.items() if (k[0], k[2]) in (("S1", 12), ("S2", 24))})
    assert [line.split(":")[0] for line in qualitative_findings(per)] == [
        "Driving longer on small targets, in every subject at every L_p",
        "average speed lower for small targets",
    ]


def _collection_summary(per: pd.DataFrame, calibration: list[dict] | None = None) -> dict:
    return {
        "experiment": "A",
        "collection": {
            "trials": {
                "total": 8,
                "ok": 8,
                "failed": 0,
                "failure_reasons": {},
                "first_touch_inside_target": 1.0,
                "reaims": 0,
            },
            "subtasks": {
                "share": dict.fromkeys(("Idle", "Tool-Attachment", "Driving", "Contact"), 0.25),
                "duration_s": {
                    name: {"mean": 1.0, "sd": 0.1, "median": 1.0}
                    for name in ("Idle", "Tool-Attachment", "Driving", "Contact")
                },
            },
            "driving_calibration": calibration or [],
            "driving_per_subject": per.to_dict(orient="records"),
            "timing": {
                "wall_s": 1.0,
                "simulated_s": 1.0,
                "real_time_factor": 1.0,
                "real_time_factor_per_worker": 1.0,
                "workers": 1,
                "trials_run": 8,
                "trials_resumed": 0,
            },
        },
    }


def test_the_report_lists_the_findings_under_the_per_subject_table():
    report = render_report(_collection_summary(_per(PEAKS)))
    table_end = report.index("| S2 | 24 | 5 |")
    finding = report.index("- time of peak speed later at the largest L_p than at the smallest: 50 %")
    assert table_end < finding


def test_the_report_sets_each_subject_beside_the_paper_and_marks_what_it_cannot_measure():
    calibration = [
        {"description": "a statistic", "target": "1-2", "measured": "1.50", "ok": True},
        {"description": "a spread", "target": "3.5-4.5", "measured": "n/a", "ok": None},
        {"description": "another", "target": "1-2", "measured": "2.50", "ok": False},
    ]
    report = render_report(_collection_summary(_per(PEAKS), calibration))
    assert "| a statistic | 1-2 | 1.50 | ok |" in report
    assert "| a spread | 3.5-4.5 | n/a | n/a |" in report
    assert "| another | 1-2 | 2.50 | **outside** |" in report
    # S1 plays red: at IoD 3 it takes 4.12 and 4.24 s (L_p 12 and 24) against red's 2.91 and 3.87 s
    rms = ((4.12 - 2.91) ** 2 / 2 + (4.24 - 3.87) ** 2 / 2) ** 0.5
    assert f"| S1 (red) | 3 | 4.18 (3.39) | {rms:.2f} |" in report


def test_the_paper_peak_shift_is_the_figures():
    # Many_Plots.png's peak times at 24 against 12 cm (driving_stats.MANY_PLOTS), as the reports quote them
    assert (
        MANY_PLOTS_PEAK_SHIFT == "later in 8 of 10 cells, by -5.7 to +10.1 points, means +2.4 (large) and +5.0 (small)"
    )


@pytest.mark.parametrize("content", [b"{not json", b"[1, 2]", b"\xff\xfe"])
def test_a_corrupt_summary_is_refused_and_kept_by_the_report_writers(content, tmp_path):
    """Neither adding a section nor re-rendering may replace a summary it cannot read (it would lose the rest)."""
    (tmp_path / "summary.json").write_bytes(content)
    (tmp_path / "report.md").write_text("the old report")
    with pytest.raises(DatasetError, match=r"summary\.json"):
        update_summary(tmp_path, "online", {"accuracy": 0.9})
    with pytest.raises(DatasetError, match=r"summary\.json"):
        rewrite_report(tmp_path)
    assert (tmp_path / "summary.json").read_bytes() == content
    assert (tmp_path / "report.md").read_text() == "the old report"


def test_the_report_writers_on_a_run_without_a_summary(tmp_path):
    assert rewrite_report(tmp_path) is False and not (tmp_path / "report.md").exists()
    summary = update_summary(tmp_path, "online", {"accuracy": 0.9}, header={"experiment": "B", "seed": 3})
    assert summary == {"experiment": "B", "seed": 3, "online": {"accuracy": 0.9}}
    assert json.loads((tmp_path / "summary.json").read_text()) == summary
    assert (tmp_path / "report.md").read_text().startswith("# phri_sim: Experiment B\n\nSeed 3.")


def test_rewrite_report_keeps_the_old_report_when_it_cannot_render_a_better_one(tmp_path):
    report = tmp_path / "report.md"
    report.write_text("the old report")
    # No collection section (a run killed before its summary): nothing to render that the old report lacks.
    (tmp_path / "summary.json").write_text(json.dumps({"experiment": "B", "seed": 0}))
    assert rewrite_report(tmp_path) is False
    # An older version's summary, without a field this version renders.
    (tmp_path / "summary.json").write_text(json.dumps({"experiment": "B", "collection": {"trials": {"total": 1}}}))
    with pytest.raises(DatasetError, match=r"this version cannot render it .*report\.md is kept as it was"):
        rewrite_report(tmp_path)
    assert report.read_text() == "the old report"
