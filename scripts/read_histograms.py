"""Read the per-domain answer histograms plotted in a Jupyter notebook's stored outputs, bar by bar.

    python scripts/read_histograms.py NOTEBOOK CELL DOMAIN=STEP [DOMAIN=STEP ...] [--source TEXT] [--out FILE]

The notebook's cell CELL stores one matplotlib histogram per domain (five bars, scores 1-5) as PNG
outputs, in the order the DOMAIN=STEP arguments name them; STEP is the spacing of the figure's y
tick labels (read off the figure by eye: the only number not measured). Per figure: the plot's
bottom spine is count 0 and the horizontal grid lines are the ticks STEP, 2 STEP, ... above it
(found as the grey rows of a plot column left of the first bar); a line through them maps pixel rows
to counts; a bar (fill runs along the row above the spine, joined across the grey vertical grid
lines that cross the bars, split at black edges) counts where its black top edge lies, a quarter of
its width in (each row of the edge weighted by its share of black against what lies behind it, so to
a fraction of a pixel). The reading is good to about a pixel, a few counts on these figures' scales
(the JSON records counts per pixel).
"""

from __future__ import annotations

import argparse
import base64
import datetime as _dt
import io
import json
import sys
from pathlib import Path

import numpy as np
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from edd_sim.io import write_json  # noqa: E402

BAR_FILL = np.array([31, 119, 180])  # matplotlib's default first colour


def figures(notebook: Path, cell: int) -> list[np.ndarray]:
    cells = json.loads(notebook.read_text())["cells"]
    out = []
    for output in cells[cell].get("outputs", []):
        png = output.get("data", {}).get("image/png")
        if png:
            out.append(np.asarray(Image.open(io.BytesIO(base64.b64decode(png))).convert("RGB")).astype(int))
    return out


def _edge_centre(blue: np.ndarray, rows: np.ndarray) -> float:
    """Centre of a black line drawn between white (above) and the bar's fill (below), from the blue channel:
    each row's share of black is how far it is darker than what lies behind it there."""
    darkest = int(np.argmin(blue))
    behind = np.where(np.arange(len(rows)) <= darkest, 255.0, float(BAR_FILL[2]))
    weight = np.clip(1.0 - blue / behind, 0.0, 1.0)
    return float((rows * weight).sum() / weight.sum())


def read_bars(image: np.ndarray, step: float) -> dict:
    """Counts of the figure's bars, left to right, and the calibration used."""
    is_fill = (np.abs(image - BAR_FILL).sum(axis=2) < 40)
    fill_rows = np.where(is_fill.any(axis=1))[0]
    bottom_fill = int(fill_rows.max())
    # The bottom spine: the first black row under the lowest bar fill.
    column = image[:, :, :].min(axis=2)
    first_bar_x = int(np.where(is_fill[bottom_fill])[0].min())
    spine_x = int(np.where(column[bottom_fill, :first_bar_x - 3] < 60)[0].max())  # left spine, not the bar's edge
    gap_x = (spine_x + first_bar_x) // 2
    gap = column[:, gap_x]
    spine_rows = np.where(gap[bottom_fill - 2: bottom_fill + 6] < 60)[0] + bottom_fill - 2
    zero_row = float(spine_rows.mean())
    grey = np.where((gap > 120) & (gap < 200))[0]
    grid = [float(r) for r in grey if r < zero_row - 3 and gap[r - 1] > 200 and gap[r + 1] > 200]
    grid = sorted(grid, reverse=True)  # bottom to top
    rows = np.array([zero_row] + grid)
    counts = step * np.arange(len(rows))
    slope, intercept = np.polyfit(rows, counts, 1)
    residual = float(np.abs(slope * rows + intercept - counts).max())
    # Bars: runs of fill along the row just above the spine.
    line = is_fill[bottom_fill]
    edges = np.flatnonzero(np.diff(np.r_[0, line.astype(int), 0]))
    runs: list[list[int]] = []
    for start, stop in zip(edges[::2], edges[1::2]):  # the vertical grid lines cross the bars: join across them
        if runs and start - runs[-1][1] <= 4 and column[bottom_fill, runs[-1][1]:start].min() > 100:
            runs[-1][1] = stop
        else:
            runs.append([start, stop])
    bars = []
    for start, stop in runs:
        x = start + (stop - start) // 4  # clear of the grid line at the bar's centre
        col = column[:, x]
        top_fill = int(np.where(is_fill[:, x])[0].min())
        edge = np.arange(top_fill - 4, top_fill + 1)
        bars.append(float(slope * _edge_centre(image[edge, x, 2].astype(float), edge) + intercept))
    return {"counts": [round(b, 1) for b in bars], "grid_lines": len(grid), "counts_per_pixel": round(-slope, 3),
            "calibration_max_residual_counts": round(residual, 2)}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python scripts/read_histograms.py", description=__doc__.split("\n\n")[0])
    parser.add_argument("notebook", type=Path)
    parser.add_argument("cell", type=int)
    parser.add_argument("domains", nargs="+", help="DOMAIN=STEP, in the order of the cell's figures")
    parser.add_argument("--source", default="", help="where the notebook comes from (recorded)")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args(argv)
    images = figures(args.notebook, args.cell)
    pairs = [d.split("=", 1) for d in args.domains]
    if len(pairs) != len(images) or any(len(p) != 2 for p in pairs):
        print(f"error: cell {args.cell} has {len(images)} figures; give one DOMAIN=STEP per figure", file=sys.stderr)
        return 2
    domains = {}
    for (name, step), image in zip(pairs, images):
        read = read_bars(image, float(step))
        if len(read["counts"]) != 5:
            print(f"error: figure for {name} has {len(read['counts'])} bars, expected 5", file=sys.stderr)
            return 2
        counts = np.array(read["counts"])
        shares = counts / counts.sum()
        domains[name] = {"counts": read["counts"], "shares": np.round(shares, 4).tolist(),
                         "mean": round(float(shares @ np.arange(1, 6)), 4), "tick_step": float(step),
                         **{k: v for k, v in read.items() if k != "counts"}}
    data = {"source": args.source or str(args.notebook), "cell": args.cell,
            "how": __doc__.split("\n\n")[2].replace("\n", " "),
            "command": "python scripts/read_histograms.py " + " ".join(argv if argv is not None else sys.argv[1:]),
            "date": _dt.date.today().isoformat(), "domains": domains}
    if args.out:
        write_json(args.out, data)
    print(json.dumps(domains, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
