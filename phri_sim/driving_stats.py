"""Statistics of the Driving phase, and the calibration targets they are compared with.

The targets are those of ``shared/reference/calibration.md``: what the paper's five subjects did in Experiment A's
Driving phase, read off the figures its authors published (``Velocity_Profiles.png``, ``Many_Plots.png``).
Speeds are reported in cm/s and times in s, as in the figures.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd

__all__ = [
    "MANY_PLOTS_PEAK_SHIFT",
    "PROFILE_POINTS",
    "TARGETS",
    "Target",
    "calibration_table",
    "driving_trial_stats",
    "format_calibration",
    "mean_profiles",
    "qualitative_findings",
]

PROFILE_POINTS = 101
"""Samples of the time-normalized speed profile (0 %, 1 %, ..., 100 % of Driving)."""


@dataclass(frozen=True)
class Target:
    """A calibration target: a statistic, the range the paper's subjects' data put it in, and its source."""

    key: str
    description: str
    lo: float
    hi: float
    source: str

    def check(self, value: float) -> bool:
        return bool(np.isfinite(value) and self.lo <= value <= self.hi)


TARGETS: tuple[Target, ...] = (
    Target("onset_speed", "speed at Driving onset [cm/s] (mean)", 0.5, 1.5, "Velocity_Profiles: ~1 cm/s"),
    Target("profile_peak_12", "peak of the mean profile, L_p 12 cm [cm/s]", 5.0, 7.0, "Velocity_Profiles: ~6"),
    Target("profile_peak_24", "peak of the mean profile, L_p 24 cm [cm/s]", 7.0, 9.0, "Velocity_Profiles: ~8"),
    Target(
        "profile_peak_time_small",
        "time of that peak, small targets [% Driving]",
        15.0,
        25.0,
        "Velocity_Profiles: ~15-25 %",
    ),
    Target(
        "profile_peak_time_large",
        "time of that peak, large targets [% Driving]",
        25.0,
        30.0,
        "Velocity_Profiles: ~25-30 %",
    ),
    Target("contact_speed_small", "speed at Contact, small targets [cm/s]", 1.0, 1.5, "Velocity_Profiles: ~1-1.5"),
    Target("contact_speed_large", "speed at Contact, large targets [cm/s]", 2.0, 2.5, "Velocity_Profiles: ~2-2.5"),
    Target("duration_small", "Driving duration per subject and L_p, small [s]", 3.5, 9.0, "Many_Plots: 3.5-9 s"),
    Target("duration_large", "Driving duration per subject and L_p, large [s]", 3.0, 5.5, "Many_Plots: 3-5.5 s"),
    Target("avg_speed_small", "average speed per subject and L_p, small [cm/s]", 2.0, 6.0, "Many_Plots: 2-6"),
    Target("avg_speed_large", "average speed per subject and L_p, large [cm/s]", 3.4, 6.9, "Many_Plots: 3.4-6.9"),
    Target("peak_time", "time of peak speed per subject and L_p [% Driving]", 10.0, 40.0, "Many_Plots: 10-40 %"),
    Target("path_ratio", "median path length / straight distance", 1.02, 2.0, "the paper: seldom straight"),
)


MANY_PLOTS_PEAK_SHIFT = "later in 8 of 10 cells, by about -6 to +10 points, means about +2 (large) and +5 (small)"
"""The paper's subjects' per-subject time of peak speed at L_p 24 against 12 cm, read off ``Many_Plots.png``
(``shared/reference``; bottom row, by eye to about a point): small targets +5, 0, +4, +8, +8; large +2, -6.5, +2, +4,
+10 (red, cyan, magenta, blue, green)."""


def driving_trial_stats(signals: pd.DataFrame, t_d: float, t_c: float) -> tuple[dict, np.ndarray]:
    """Per-trial Driving statistics and the time-normalized speed profile [m/s].

    Returns:
        ``(stats, profile)``: Driving duration ``driving_s`` [s], average and peak speed [m/s], time of the peak
        [fraction of Driving], speeds at onset and at Contact [m/s], path length over straight distance; and the
        speed at
        :data:`PROFILE_POINTS` equally spaced normalized times.
    """
    t = signals["t"].to_numpy()
    sel = (t >= t_d) & (t <= t_c)
    tt = t[sel]
    xyz = signals.loc[sel, ["x", "y", "z"]].to_numpy(dtype=float)
    speed = np.linalg.norm(signals.loc[sel, ["vx", "vy", "vz"]].to_numpy(dtype=float), axis=1)
    duration = t_c - t_d
    tau = (tt - t_d) / duration
    profile = np.interp(np.linspace(0.0, 1.0, PROFILE_POINTS), tau, speed)
    path = float(np.sum(np.linalg.norm(np.diff(xyz, axis=0), axis=1)))
    straight = float(np.linalg.norm(xyz[-1] - xyz[0]))
    peak = int(np.argmax(speed))
    stats = {
        "driving_s": duration,
        "avg_speed_mps": float(np.trapezoid(speed, tt) / duration),
        "peak_speed_mps": float(speed[peak]),
        "peak_time": float(tau[peak]),
        "onset_speed_mps": float(speed[0]),
        "contact_speed_mps": float(speed[-1]),
        "path_ratio": path / straight if straight > 0 else np.nan,
    }
    return stats, profile


def mean_profiles(stats: pd.DataFrame, profiles: np.ndarray) -> pd.DataFrame:
    """Mean and SD of the normalized speed profile per (IoD, L_p) [cm/s], one row per group and normalized time."""
    rows = []
    for (iod, lp), group in stats.groupby(["iod", "lp_cm"]):
        block = profiles[group.index.to_numpy()] * 100.0
        for k, tau in enumerate(np.linspace(0.0, 1.0, PROFILE_POINTS)):
            rows.append(
                {"iod": iod, "lp_cm": lp, "tau": tau, "mean_cms": block[:, k].mean(), "sd_cms": block[:, k].std()}
            )
    return pd.DataFrame(rows)


def calibration_table(stats: pd.DataFrame, profiles: np.ndarray) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Measured value of every :data:`TARGETS` entry, and the per-subject table behind them.

    Args:
        stats: One row per trial with ``subject``, ``iod``, ``lp_cm`` and the columns of :func:`driving_trial_stats`
            (``driving_s`` is the Driving duration),
            indexed 0..n-1 in the order of ``profiles``.
        profiles: The trials' normalized speed profiles [m/s], shape (n, PROFILE_POINTS).

    Returns:
        ``(targets, per_subject)``: targets has columns key, description, target, measured, ok; per_subject has the
        mean duration, average speed and peak time per subject, IoD and L_p.
    """
    stats = stats.reset_index(drop=True)
    small, large = stats.iod.max(), stats.iod.min()
    per = (
        stats.groupby(["subject", "iod", "lp_cm"])
        .agg(
            duration_s=("driving_s", "mean"),
            avg_speed_cms=("avg_speed_mps", lambda v: 100 * v.mean()),
            peak_time_pct=("peak_time", lambda v: 100 * v.mean()),
            trials=("driving_s", "size"),
        )
        .reset_index()
    )
    prof = mean_profiles(stats, profiles)

    def profile_peak(iod=None, lp=None) -> tuple[float, float]:
        sel = prof
        if iod is not None:
            sel = sel[sel.iod == iod]
        if lp is not None:
            sel = sel[sel.lp_cm == lp]
        if sel.empty:
            return np.nan, np.nan
        curve = sel.groupby("tau").mean_cms.mean()
        return float(curve.max()), float(100 * curve.idxmax())

    measured = {
        "onset_speed": 100 * stats.onset_speed_mps.mean(),
        "profile_peak_12": profile_peak(lp=stats.lp_cm.min())[0],
        "profile_peak_24": profile_peak(lp=stats.lp_cm.max())[0],
        "profile_peak_time_small": np.mean([profile_peak(small, lp)[1] for lp in sorted(stats.lp_cm.unique())]),
        "profile_peak_time_large": np.mean([profile_peak(large, lp)[1] for lp in sorted(stats.lp_cm.unique())]),
        "contact_speed_small": 100 * stats[stats.iod == small].contact_speed_mps.mean(),
        "contact_speed_large": 100 * stats[stats.iod == large].contact_speed_mps.mean(),
        "path_ratio": stats.path_ratio.median(),
    }
    rows = []
    for target in TARGETS:
        if target.key in measured:
            value = measured[target.key]
            rows.append(
                {
                    "key": target.key,
                    "description": target.description,
                    "target": f"{target.lo:g}-{target.hi:g}",
                    "measured": f"{value:.2f}",
                    "ok": target.check(value),
                    "source": target.source,
                }
            )
            continue
        column, iod = {
            "duration_small": ("duration_s", small),
            "duration_large": ("duration_s", large),
            "avg_speed_small": ("avg_speed_cms", small),
            "avg_speed_large": ("avg_speed_cms", large),
            "peak_time": ("peak_time_pct", None),
        }[target.key]
        values = per[column] if iod is None else per.loc[per.iod == iod, column]
        lo, hi = float(values.min()), float(values.max())
        rows.append(
            {
                "key": target.key,
                "description": target.description,
                "target": f"{target.lo:g}-{target.hi:g}",
                "measured": f"{lo:.2f}-{hi:.2f}",
                "ok": target.check(lo) and target.check(hi),
                "source": target.source,
            }
        )
    return pd.DataFrame(rows), per


def _pairs(per: pd.DataFrame, across: str, value: str) -> pd.DataFrame | None:
    """``value`` at the largest and smallest ``across`` (columns ``hi``, ``lo``) for every cell of the other two
    keys that has both, or None when ``across`` has a single value (nothing to compare)."""
    others = [key for key in ("subject", "iod", "lp_cm") if key != across]
    wide = per.pivot_table(index=others, columns=across, values=value)
    if wide.shape[1] < 2:
        return None
    pairs = pd.DataFrame({"hi": wide[wide.columns.max()], "lo": wide[wide.columns.min()]}).dropna()
    return pairs if len(pairs) else None


def qualitative_findings(per: pd.DataFrame) -> list[str]:
    """The paper's qualitative findings on Experiment A's Driving (section V.D), checked on the per-subject table.

    Args:
        per: One row per subject, IoD and L_p with ``duration_s``, ``avg_speed_cms`` and ``peak_time_pct``, the
            second table of :func:`calibration_table`. The largest IoD is the small target.

    Returns:
        One line per finding the table can check (those between target sizes need two IoDs, those between distances
        two L_p; a cell missing on one side is left out): what the virtual subjects do, beside what the paper says
        its subjects did. The time of the peak speed is last; there the paper saw "no visible pattern", though its
        figure has the peak later at 24 cm in most cells (:data:`MANY_PLOTS_PEAK_SHIFT`).
    """
    lines = []
    durations = _pairs(per, "iod", "duration_s")  # hi: the small target (the larger IoD)
    if durations is not None:
        slower = bool((durations.hi > durations.lo).all())
        lines.append(
            f"Driving longer on small targets, in every subject at every L_p: {'yes' if slower else 'NO'} "
            f"({len(durations)} subject x L_p cells; the paper: yes)"
        )
    speeds = _pairs(per, "lp_cm", "avg_speed_cms")
    if speeds is not None:
        rising = 100 * float((speeds.hi > speeds.lo).mean())
        lines.append(
            f"average speed higher at the largest L_p than at the smallest: {rising:.0f} % of {len(speeds)} "
            "subject x IoD cells (the paper: longer L_p, higher speed)"
        )
    by_size = _pairs(per, "iod", "avg_speed_cms")
    if by_size is not None:
        lower = 100 * float((by_size.hi < by_size.lo).mean())
        lines.append(
            f"average speed lower for small targets: {lower:.0f} % of {len(by_size)} subject x L_p cells "
            "(the paper: always)"
        )
    peaks = _pairs(per, "lp_cm", "peak_time_pct")
    if peaks is not None:
        # A shift common to every subject would let the start of a movement tell its length; the paper saw none.
        shift = peaks.hi - peaks.lo
        later = 100 * float((shift > 0).mean())
        lines.append(
            f"time of peak speed later at the largest L_p than at the smallest: {later:.0f} % of {len(shift)} "
            f'subject x IoD cells, by {shift.min():+.1f} to {shift.max():+.1f} points (the paper: "no visible '
            f'pattern"; its Many_Plots.png: {MANY_PLOTS_PEAK_SHIFT})'
        )
    return lines


def format_calibration(targets: pd.DataFrame, per: pd.DataFrame) -> str:
    """A plain-text report of the calibration: targets beside measured values, then the per-subject table."""
    out = ["Driving statistics beside the calibration targets (shared/reference/calibration.md)", ""]
    width = max(len(d) for d in targets.description)
    for row in targets.itertuples():
        flag = "ok " if row.ok else "OUT"
        out.append(f"  [{flag}] {row.description:<{width}}  target {row.target:>9}  measured {row.measured:>11}")
    findings = qualitative_findings(per)
    out += ["", *("  " + line for line in findings)] if findings else []
    out += ["", "Per subject (means over trials):"]
    table = per.pivot_table(
        index=["subject", "lp_cm"], columns="iod", values=["duration_s", "avg_speed_cms", "peak_time_pct"]
    )
    table.columns = [f"{name} IoD{iod:g}" for name, iod in table.columns]
    out.append(table.round(2).to_string())
    return "\n".join(out)
