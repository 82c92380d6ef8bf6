"""``edd-sim curve``: learning curves that say where the learner's bottleneck is.

Each point is one ``train`` run (a run folder under ``OUT/runs/``, resumable like any
other) on the first N images per domain of a dataset, at one training size, from one
encoder initialisation. Beside every point the reference predictors of
:mod:`learners.references` run on the very same splits: the no-image floor, the
noise-free ceiling (rendered data), the perception oracle and the mask-geometry head.
Each metric is also reported as the **fraction of the floor-to-ceiling gap** it closes,
computed per fold with that fold's floor and ceiling, then averaged (SD over folds).

Writes ``OUT/curve.csv`` (one row per point and reference, mean and SD of every
figure) and ``OUT/curve.png``.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
from pathlib import Path

import numpy as np
import pandas as pd

from .references import LABELS, gap_row, reference_summaries

LEARNED = ("oracle", "geometry")


def point_name(per_domain: int, size: tuple[int, int], weights: str) -> str:
    return f"n{per_domain}-{size[1]}x{size[0]}-{Path(weights).stem if weights not in ('none', 'imagenet', 'sim') else weights}"


def epochs_to_best(run: Path) -> float:
    """Mean over folds and steps of the epoch with the best validation loss."""
    history = pd.read_csv(run / "history.csv")
    best = history.loc[history.groupby(["fold", "step"])["val_loss"].idxmin(), "epoch"]
    return float(best.mean())


def run_curve(base, per_domain: list[int], *, sizes: list[tuple[int, int]], weights: list[str], out: str | Path,
              references=("floor", "ceiling", *LEARNED), progress: bool = True, log=print) -> pd.DataFrame:
    """Train every (N, size, weights) point of ``base`` (a RunConfig), then tabulate every finished point
    under ``out`` (this invocation's and earlier ones') with the references.

    ``base.freeze_blocks`` applies to pretrained encoders only: random ones (``none``) are always
    trained whole (frozen random blocks would only measure random features)."""
    from .runner import run_experiment

    out = Path(out)
    for n, size, w in itertools.product(per_domain, sizes, weights):
        cfg = dataclasses.replace(base, per_domain=n, size=tuple(size), weights=w,
                                  freeze_blocks=0 if w == "none" else base.freeze_blocks)
        log(f"curve point: {n} images per domain, {size[1]}x{size[0]}, weights {w}")
        run_experiment(cfg, out / "runs" / point_name(n, size, w), progress=progress, log=log)
        table = curve_table(out, references)
    return table


def curve_table(out: str | Path, references=("floor", "ceiling", *LEARNED), log=print) -> pd.DataFrame:
    """Every finished run under ``out/runs`` as a curve point, with the references once per N (they
    depend on the splits, hence on N only); writes curve.csv, curve.md and curve.png."""
    from viz.plots import learning_curve_plot

    from edd_sim.io import atomic_write

    from .protocol import load_config, write_csv

    out = Path(out)
    runs = [r for r in sorted((out / "runs").glob("*")) if (r / "metrics.json").exists()]
    configs = {r: load_config(r) for r in runs}
    runs.sort(key=lambda r: (configs[r].per_domain, configs[r].size[0], str(configs[r].weights)))
    rows, seen_n = [], set()
    for run in runs:
        cfg, n = configs[run], configs[run].per_domain
        first = n not in seen_n
        refs = reference_summaries(run, names=references if first else ("floor", "ceiling"))
        floor, ceiling = refs[LABELS["floor"]], refs.get(LABELS["ceiling"])
        resolved = _resolved(run)
        common = {"per_domain": n, "size": f"{cfg.size[1]}x{cfg.size[0]}", "regime": cfg.regime}
        history = pd.read_csv(run / "history.csv")
        rows.append({**common, "row": f"EDD ({cfg.arch})", "init": resolved["weights"].get("init", cfg.weights),
                     "frozen_blocks": cfg.freeze_blocks, "precise_bn": resolved.get("precise_bn"),
                     **gap_row(json.loads((run / "metrics.json").read_text()), floor, ceiling=ceiling),
                     "epochs_to_best": epochs_to_best(run), "train_s": round(float(history["epoch_s"].sum()), 1)})
        if first:
            rows += [{**common, "size": "", "row": label, **gap_row(summary, floor, ceiling=ceiling)}  # any size
                     for label, summary in refs.items()]
        seen_n.add(n)
    table = pd.DataFrame(rows)
    if len(table):  # per N: the runs (by size, init), then the references
        table = table.assign(_ref=~table["row"].str.startswith("EDD")).sort_values(
            ["per_domain", "_ref", "size", "init"], kind="stable").drop(columns="_ref").reset_index(drop=True)
    write_csv(out / "curve.csv", table)
    learning_curve_plot(table, out / "curve.png")
    atomic_write(out / "curve.md", curve_markdown(table).encode())
    log(f"wrote {out / 'curve.csv'}, {out / 'curve.md'} and {out / 'curve.png'}")
    return table


def _resolved(run: Path) -> dict:
    import yaml

    return yaml.safe_load((run / "config.yaml").read_text())["resolved"]


def curve_markdown(table: pd.DataFrame) -> str:
    """The curve as a markdown table: each figure as mean (SD) over folds, and its fraction of the gap."""
    from edd_sim.io import markdown_table

    def cell(row, key):
        mean, sd = row.get(key), row.get(f"{key}_sd")
        if mean is None or pd.isna(mean):
            return "--"
        return f"{mean:.3f} ({sd:.3f})" if sd is not None and not pd.isna(sd) else f"{mean:.3f}"

    cols = ["images/domain", "size", "row", "init", "RMSE", "RMSE gap closed", "PCC", "PCC gap closed", "CCC",
            "CCC gap closed", "epochs to best"]
    rows = [[int(r["per_domain"]), r["size"], r["row"], r.get("init") if isinstance(r.get("init"), str) else "",
             cell(r, "rmse"), cell(r, "gap_rmse"), cell(r, "pcc"), cell(r, "gap_pcc"), cell(r, "ccc"),
             cell(r, "gap_ccc"), f"{r['epochs_to_best']:.1f}" if not pd.isna(r.get("epochs_to_best")) else ""]
            for r in table.to_dict("records")]
    return markdown_table(cols, rows) + "\n"
