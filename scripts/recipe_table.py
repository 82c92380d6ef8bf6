"""The table of docs/paper-text-vs-code.md: the trials of ``edd-sim sweep recipes`` pooled over datasets.

    python scripts/recipe_table.py out/sweeps/recipes-s0 out/sweeps/recipes-s3 out/sweeps/recipes-s4 \
        [--base text] [--csv out/recipes.csv]

Every argument is the OUT of one sweep of ``scenes/sweeps/recipes.yaml`` (its own dataset). Per trial:
overall RMSE and BWT and the fraction of the floor-to-ceiling RMSE gap closed (per fold, against that
fold's no-image floor and noise-free ceiling), mean (SD) over all folds of all datasets; the gap closed
on each dataset; the epochs trained per domain after the first (mean over domains and folds); and
the paired difference from ``--base`` (the same folds and test images), mean (SD)
over the folds. A difference is *within noise* when its mean is at most its SD over folds, *outside
noise* beyond twice it, and *> 1 SD* between. Then the floor and the ceiling rows.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from learners.metrics import mean_sd  # noqa: E402
from learners.references import LABELS, fraction_of_gap, reference_summaries  # noqa: E402


def _folds(summary: dict, metric: str) -> np.ndarray:
    return np.array([np.nan if v is None else v for v in summary["summary"]["overall"][metric]["folds"]], float)


def _cell(values) -> str:
    mean, sd = mean_sd(values)
    return f"{mean:.3f} ({sd:.3f})"


def collect(sweeps: list[Path]) -> tuple[dict, dict, list[str]]:
    """trial -> {rmse, bwt, gap: per-fold arrays over all sweeps, per_dataset: {sweep: gap folds}};
    reference label -> {rmse, bwt}; the trials in the first sweep's order."""
    trials: dict = {}
    refs: dict = {}
    order: list[str] = []
    for sweep in sweeps:
        listed = pd.read_csv(sweep / "trials.csv")
        names = [n for n in listed["trial"] if (sweep / "runs" / n / "metrics.json").exists()]
        if not names:
            raise SystemExit(f"{sweep}: no finished trial")
        ref = reference_summaries(sweep / "runs" / names[0], names=("floor", "ceiling"))
        floor, ceiling = ref[LABELS["floor"]], ref[LABELS["ceiling"]]
        for label, summary in ((LABELS["floor"], floor), (LABELS["ceiling"], ceiling)):
            row = refs.setdefault(label, {"rmse": [], "bwt": []})
            row["rmse"] += list(_folds(summary, "rmse"))
            row["bwt"] += list(_folds(summary, "bwt"))
        for name in names:
            summary = json.loads((sweep / "runs" / name / "metrics.json").read_text())
            rmse, bwt = _folds(summary, "rmse"), _folds(summary, "bwt")
            gap = np.array([fraction_of_gap(v, f, c) for v, f, c in
                            zip(rmse, _folds(floor, "rmse"), _folds(ceiling, "rmse"))])
            row = trials.setdefault(name, {"rmse": [], "bwt": [], "gap": [], "per_dataset": {}, "sweeps": [],
                                           "epochs": []})
            history = pd.read_csv(sweep / "runs" / name / "history.csv")
            later = history[history["step"] > 0].groupby(["fold", "step"])["epoch"].max()
            row["epochs"] += list(later.groupby("fold").mean())
            row["rmse"] += list(rmse)
            row["bwt"] += list(bwt)
            row["gap"] += list(gap)
            row["per_dataset"][sweep.name] = gap
            row["sweeps"].append(sweep.name)
            if name not in order:
                order.append(name)
    return trials, refs, order


def verdict(diff) -> str:
    mean, sd = mean_sd(diff)
    if not np.isfinite(sd):
        return "n/a"
    return "outside noise" if abs(mean) > 2 * sd else "> 1 SD" if abs(mean) > sd else "within noise"


def table(sweeps: list[Path], base: str) -> pd.DataFrame:
    trials, refs, order = collect(sweeps)
    if base not in trials:
        raise SystemExit(f"--base {base!r}: not a finished trial ({', '.join(order)})")
    b = trials[base]
    rows = []
    for name in order:
        t = trials[name]
        row = {"recipe": name, "RMSE": _cell(t["rmse"]), "BWT": _cell(t["bwt"]), "RMSE gap closed": _cell(t["gap"]),
               "epochs, later domains": f"{np.mean(t['epochs']):.1f}"}
        row.update({f"gap {s}": _cell(t["per_dataset"][s]) if s in t["per_dataset"] else "--"
                    for s in (p.name for p in sweeps)})
        if name != base and t["sweeps"] == b["sweeps"]:
            dgap, dbwt = np.subtract(t["gap"], b["gap"]), np.subtract(t["bwt"], b["bwt"])
            row.update({f"gap - {base}": _cell(dgap), "gap verdict": verdict(dgap),
                        f"BWT - {base}": _cell(dbwt), "BWT verdict": verdict(dbwt)})
        rows.append(row)
    for label, r in refs.items():
        rows.append({"recipe": label, "RMSE": _cell(r["rmse"]), "BWT": _cell(r["bwt"]),
                     "RMSE gap closed": "0 (floor)" if label == LABELS["floor"] else "1 (ceiling)"})
    return pd.DataFrame(rows).fillna("")


def markdown(frame: pd.DataFrame) -> str:
    lines = ["| " + " | ".join(frame.columns) + " |", "|" + "---|" * len(frame.columns)]
    lines += ["| " + " | ".join(str(v) for v in row) + " |" for row in frame.to_numpy()]
    return "\n".join(lines)


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweeps", nargs="+", type=Path, help="OUT folders of `edd-sim sweep recipes`")
    parser.add_argument("--base", default="text", help="the trial the differences are taken from")
    parser.add_argument("--csv", type=Path, help="also write the table as CSV")
    args = parser.parse_args(argv)
    frame = table(args.sweeps, args.base)
    if args.csv:
        frame.to_csv(args.csv, index=False)
    print(markdown(frame))


if __name__ == "__main__":
    main()
