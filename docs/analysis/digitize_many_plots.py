"""Read the paper's per-subject means off ``shared/reference/Many_Plots.png``: the numbers of
``phri_sim.driving_stats.MANY_PLOTS``.

    python docs/analysis/digitize_many_plots.py [PATH_TO_Many_Plots.png]

The figure is matplotlib's: grid lines in its grid grey (176, 176, 176), one line and marker per subject in the pure
colours of matplotlib's single-letter names (r, c, m, g, b), and translucent SD bands that never have those exact
colours. For every panel, colour and L_p (the vertical grid lines at 12, 16, 20 and 24 cm), the value is the centre of
the largest run of that colour's pixels within 6 px of the grid line (the marker, with the line through it), mapped
to data units through the panel's horizontal grid lines. A marker hidden under another subject's has too few pixels
and is printed as ``-`` (cyan's large-target speed at 24 cm, which ``MANY_PLOTS`` gives as read by eye).

Prints one line per quantity, target size and colour, the values at L_p 12, 16, 20 and 24 cm, and each one's
difference from ``MANY_PLOTS``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

from phri_sim.driving_stats import MANY_PLOTS
from phri_sim.errors import PhriSimError

ROOT = Path(__file__).resolve().parents[2]
DEFAULT_FIGURE = ROOT.parent / "shared" / "reference" / "Many_Plots.png"

COLOURS = {
    "red": (255, 0, 0),
    "cyan": (0, 191, 191),
    "magenta": (191, 0, 191),
    "green": (0, 128, 0),
    "blue": (0, 0, 255),
}
GRID_GREY = (176, 176, 176)
# Rows of panels (top to bottom): the quantity, the pixel rows the panel spans, and the values of its grid lines from
# the top one down (the tick labels of the figure).
ROWS = (
    ("duration_s", (100, 650), (10.0, 8.0, 6.0, 4.0)),
    ("avg_speed_cms", (700, 1290), (6.0, 4.0, 2.0)),
    ("peak_time_pct", (1340, 1900), (40.0, 30.0, 20.0, 10.0)),
)
QUANTITY_INDEX = {quantity: k for k, (quantity, _, _) in enumerate(ROWS)}  # its place in MANY_PLOTS' values
SIZES = (("small", 5.0), ("large", 3.0))  # left column, right column


def _runs(sorted_indices: np.ndarray, max_gap: int) -> list[np.ndarray]:
    """``sorted_indices`` split where two neighbours lie more than ``max_gap`` apart."""
    if sorted_indices.size == 0:
        return []
    return np.split(sorted_indices, np.flatnonzero(np.diff(sorted_indices) > max_gap) + 1)


def _line_centres(mask_counts: np.ndarray, min_count: int) -> list[float]:
    """Centres of the runs of indices whose count passes ``min_count`` (a grid line is 2-3 px wide)."""
    return [float(run.mean()) for run in _runs(np.flatnonzero(mask_counts > min_count), 2)]


def digitize(path: Path) -> dict[tuple[str, str, float], list[float | None]]:
    """``{(quantity, colour, IoD): [value at L_p 12, 16, 20, 24 cm or None]}`` read off the figure at ``path``."""
    from PIL import Image

    try:
        image = np.asarray(Image.open(path).convert("RGB")).astype(int)
    except (OSError, ValueError) as exc:
        raise PhriSimError(f"cannot read {path}: {exc}") from exc
    grid = np.all(image == GRID_GREY, axis=2)
    columns = _line_centres(grid.sum(axis=0), 150)
    if len(columns) != 8:
        raise PhriSimError(f"{path}: expected 8 vertical grid lines (4 L_p x 2 target sizes), found {len(columns)}")
    out: dict[tuple[str, str, float], list[float | None]] = {}
    for quantity, (top, bottom), ticks in ROWS:
        rows = [top + y for y in _line_centres(grid[top:bottom].sum(axis=1), 150)]
        if len(rows) != len(ticks):
            raise PhriSimError(f"{path}: expected {len(ticks)} horizontal grid lines in the {quantity} panels")
        slope, intercept = np.polyfit(rows, ticks, 1)  # value per pixel row
        for k, (_, iod) in enumerate(SIZES):
            xs = columns[4 * k : 4 * k + 4]
            for colour, rgb in COLOURS.items():
                mask = np.all(image[top:bottom] == rgb, axis=2)
                values: list[float | None] = []
                for x in xs:
                    # one row index per pixel of the colour, so a run's mean weights its rows by their pixels
                    ys = np.sort(np.nonzero(mask[:, round(x) - 6 : round(x) + 7])[0])
                    if ys.size < 15:
                        values.append(None)
                        continue
                    y = top + float(max(_runs(ys, 3), key=len).mean())
                    values.append(float(slope * y + intercept))
                out[(quantity, colour, iod)] = values
    return out


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    path = Path(argv[0]) if argv else DEFAULT_FIGURE
    try:
        values = digitize(path)
    except PhriSimError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for (quantity, colour, iod), read in values.items():
        table = MANY_PLOTS[(colour, iod)][QUANTITY_INDEX[quantity]]
        cells = "  ".join(
            "     -      " if v is None else f"{v:6.2f} ({v - t:+.2f})" for v, t in zip(read, table, strict=True)
        )
        print(f"{quantity:<14} IoD {iod:g} {colour:<8} {cells}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
