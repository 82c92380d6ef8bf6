"""The tables, figure and output folder of :mod:`.stress` (``edd-sim stress``).

:func:`mce_table` (the mCE-style summary), :func:`quality_table`, :func:`plot_table` (``robustness.csv``),
:func:`robustness_figure`, :func:`summary_markdown` and :func:`write_outputs`, which writes the folder
described in :mod:`.stress`'s docstring.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from learners.metrics import mean_sd

from edd_sim.segmentation.stress_settings import MIN_DAMAGE, MODEL_METRICS, NONE, Setting


# ---------------------------------------------------------------- tables
def mce_table(table: pd.DataFrame, base: str, *, levels: list[int], kinds: list[str], runs: list[str]) -> pd.DataFrame:
    """The mCE-style summary (see :mod:`.stress`'s docstring), one row per run and kind plus a 'mean' row."""
    rows = []
    folds = sorted(int(c[len("rmse_fold"):]) for c in table.columns if c.startswith("rmse_fold"))

    def value(run, source, corruption, severity, metric, k):
        hit = table[(table["run"] == run) & (table["source"] == source) & (table["corruption"] == corruption)
                    & (table["severity"] == severity)]
        return float(hit[f"{metric}_fold{k}"].iloc[0]) if len(hit) else float("nan")

    increase = {}  # (run, kind) -> per-fold increase
    for run in runs:
        for kind in kinds:
            per_fold = {"rmse_mean": [], "rmse_increase": [], "ce_nomask": [], "d_ccc_mean": []}
            for k in folds:
                clean = value(run, base, NONE, 0, "rmse", k)
                nomask = value(run, NONE, NONE, 0, "rmse", k)
                e = [value(run, base, kind, s, "rmse", k) for s in levels]
                c = [value(run, base, NONE, 0, "ccc", k) - value(run, base, kind, s, "ccc", k) for s in levels]
                inc = float(np.mean(e)) - clean
                per_fold["rmse_mean"].append(float(np.mean(e)))
                per_fold["rmse_increase"].append(inc)
                per_fold["ce_nomask"].append(inc / (nomask - clean) if nomask - clean > MIN_DAMAGE else float("nan"))
                per_fold["d_ccc_mean"].append(float(np.mean(c)))
            increase[run, kind] = per_fold["rmse_increase"]
            row = {"run": run, "source": base, "corruption": kind}
            for key, vals in per_fold.items():
                row[key], row[f"{key}_sd"] = mean_sd(vals)
            rows.append(row)
    ref = runs[0]
    for row in rows:
        if len(runs) > 1:
            num, den = np.mean(increase[row["run"], row["corruption"]]), np.mean(increase[ref, row["corruption"]])
            row["ce_vs_ref"] = float(num / den) if abs(den) > MIN_DAMAGE else float("nan")
            row["ref_run"] = ref
    out = pd.DataFrame(rows)
    if out.empty:
        return out
    means = []
    for run in runs:
        part = out[out["run"] == run]
        mean = {"run": run, "source": base, "corruption": "mean"}
        for col in part.columns:
            if col not in ("run", "source", "corruption", "ref_run") and not col.endswith("_sd"):
                mean[col] = float(np.nanmean(part[col])) if part[col].notna().any() else float("nan")
        if "ref_run" in part.columns:
            mean["ref_run"] = ref
        means.append(mean)
    return pd.concat([out, pd.DataFrame(means)], ignore_index=True)


def quality_table(quality: dict, settings: list[Setting]) -> pd.DataFrame:
    rows = []
    for s in settings:
        for r in quality[s].report().rows:
            rows.append({"source": s.source, "corruption": s.corruption, "severity": s.severity, **r})
    return pd.DataFrame(rows)


def plot_table(table: pd.DataFrame, base: str, several: bool) -> pd.DataFrame:
    """robustness.csv: plot-ready rows; every corruption's curve starts at the clean base (severity 0)."""
    cols = ["source", "corruption", "severity", "rmse", "rmse_sd", "pcc", "pcc_sd", "ccc", "ccc_sd", "pq"]
    parts = []
    for run, part in table.groupby("run", sort=False):
        clean = part[(part["source"] == base) & (part["corruption"] == NONE)]
        rows = [part]
        for kind in part.loc[part["corruption"] != NONE, "corruption"].unique():
            rows.append(clean.assign(corruption=kind))
        p = pd.concat(rows, ignore_index=True)
        if several:
            p = p.assign(source=[f"{run}/{s}" for s in p["source"]])
        parts.append(p[cols])
    out = pd.concat(parts, ignore_index=True)
    return out.sort_values(["source", "corruption", "severity"], kind="stable").reset_index(drop=True)


# ---------------------------------------------------------------- figure
CORRUPTION_COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#17becf",
                     "#bcbd22", "#7f7f7f"]
SOURCE_GREYS = {"gt": "#000000", "none": "#888888", "hog": "#a0522d", "mediapipe": "#6a5acd",
                "grounded-sam": "#2e8b57"}
RUN_STYLES = [("-", "o"), ("--", "s"), (":", "^"), ("-.", "d")]
PANEL_TITLES = {"rmse": "RMSE (1-5 scale, lower is better)", "pcc": "PCC (higher is better)",
                "ccc": "CCC (higher is better)", "d_rmse": "RMSE increase vs GT masks (paired)",
                "d_pcc": "PCC drop vs GT masks", "d_ccc": "CCC drop vs GT masks (paired)",
                "pq": "mask PQ vs ground truth", "miou": "mIoU of matched agents"}


def robustness_figure(table: pd.DataFrame, *, base: str = "gt", metrics=("rmse", "d_rmse", "d_ccc", "pq"),
                      path: str | Path | None = None, title: str | None = None):
    """Metric against severity: a colour per corruption, a line style per run; the base source's clean
    value at severity 0; other sources (hog, mediapipe, no masks) as horizontal lines. Model metrics
    (rmse, pcc, ccc and the drops d_*) show ± SD over folds; mask-quality panels (pq, sq, rq, miou)
    draw each curve once (the masks do not depend on the run)."""
    from matplotlib.lines import Line2D

    from viz.plots import pyplot, save_figure

    plt = pyplot()
    runs = list(dict.fromkeys(table["run"]))
    kinds = [k for k in dict.fromkeys(table["corruption"]) if k != NONE]
    others = [s for s in dict.fromkeys(table["source"]) if s != base or not kinds]
    fig, axes = plt.subplots(1, len(metrics), figsize=(3.6 * len(metrics), 3.3), squeeze=False)
    for ax, m in zip(axes[0], metrics):
        model_metric = m.removeprefix("d_") in MODEL_METRICS
        for r, run in enumerate(runs if model_metric else runs[:1]):
            ls, marker = RUN_STYLES[r % len(RUN_STYLES)]
            part = table[table["run"] == run]
            clean = part[(part["source"] == base) & (part["corruption"] == NONE)]
            for c, kind in enumerate(kinds):
                curve = pd.concat([clean, part[(part["source"] == base) & (part["corruption"] == kind)]])
                curve = curve.sort_values("severity")
                sd = curve[f"{m}_sd"].fillna(0) if model_metric and f"{m}_sd" in curve else None
                ax.errorbar(curve["severity"] + 0.06 * (r - (len(runs) - 1) / 2), curve[m], yerr=sd, ls=ls,
                            marker=marker, ms=3.5, lw=1.4, capsize=2, elinewidth=0.8,
                            color=CORRUPTION_COLORS[c % len(CORRUPTION_COLORS)])
            for src in others:
                row = part[(part["source"] == src) & (part["corruption"] == NONE)]
                if len(row) and np.isfinite(row[m].iloc[0]):
                    ax.axhline(float(row[m].iloc[0]), color=SOURCE_GREYS.get(src, "#555555"), ls=ls, lw=1.1,
                               alpha=0.85)
        ax.set_title(PANEL_TITLES.get(m, m), fontsize=9)
        ax.set_xlabel("severity (0 = clean)", fontsize=8)
        ax.tick_params(labelsize=8)
        ax.grid(alpha=0.3)
        ax.set_xticks(sorted(set(table["severity"]) | {0}))
    handles = [Line2D([], [], color=CORRUPTION_COLORS[c % len(CORRUPTION_COLORS)], marker="o", ms=3.5, lw=1.4,
                      label=f"{base}+{kind}") for c, kind in enumerate(kinds)]
    handles += [Line2D([], [], color=SOURCE_GREYS.get(s, "#555555"), lw=1.1, label="no masks" if s == NONE else s)
                for s in others]
    if len(runs) > 1:
        handles += [Line2D([], [], color="black", ls=RUN_STYLES[r % len(RUN_STYLES)][0],
                           marker=RUN_STYLES[r % len(RUN_STYLES)][1], ms=3.5, lw=1.2, label=f"run: {run}")
                    for r, run in enumerate(runs)]
    ncol = min(len(handles), 12)
    fig.legend(handles=handles, loc="lower center", ncol=ncol, fontsize=7.5, frameon=False)
    fig.suptitle(title or f"EDD under mask error: {' vs '.join(runs)} (mean ± SD over folds)", fontsize=10)
    fig.tight_layout(rect=(0, 0.04 + 0.05 * math.ceil(len(handles) / ncol), 1, 1))
    if path is not None:
        save_figure(fig, path, dpi=100)
    return fig


# ---------------------------------------------------------------- writing
def _fmt(v, sd=None, digits=3) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "--"
    s = f"{v:.{digits}f}"
    if sd is not None and np.isfinite(sd):
        s += f" ± {sd:.{digits}f}"
    return s


def summary_markdown(table: pd.DataFrame, mce: pd.DataFrame, meta: dict) -> str:
    lines = [f"# Stress test: {', '.join(meta['labels'])}", "",
             f"Data: `{meta['data']}`, {meta['images']} test images (each fold's test split, predicted by that "
             f"fold's model). Corruptions wrap `{meta['base']}` (seed {meta['seed']}); severities "
             f"{', '.join(map(str, meta['severities']))}. Drops (Δ, positive = worse) are relative to "
             f"`{meta['reference']}`. Mean ± SD over folds.", "",
             "| run | source | corruption | severity | RMSE | PCC | CCC | ΔRMSE | ΔCCC | PQ | mIoU | missed "
             "| spurious | merged | split |", "|" + " --- |" * 15]
    for r in table.to_dict("records"):
        lines.append("| " + " | ".join([
            r["run"], r["source"], r["corruption"], str(r["severity"]), _fmt(r["rmse"], r["rmse_sd"]),
            _fmt(r["pcc"], r["pcc_sd"]), _fmt(r["ccc"], r["ccc_sd"]), _fmt(r["d_rmse"], r["d_rmse_sd"]),
            _fmt(r["d_ccc"]), _fmt(r["pq"]), _fmt(r["miou"]),
            *[str(int(r[c])) if np.isfinite(r[c]) else "--" for c in ("missed", "spurious", "merged", "split")],
        ]) + " |")
    if not mce.empty:
        several = "ce_vs_ref" in mce.columns
        lines += ["", "## mCE-style summary (per corruption, over severities)", "",
                  "`rmse_increase` = mean over severities of RMSE − RMSE(clean base); `ce_nomask` = that / "
                  "(RMSE(no masks) − RMSE(clean)); " + ("`ce_vs_ref` = rmse_increase / the reference run's "
                                                        f"(`{mce['ref_run'].iloc[0]}`)." if several else ""), "",
                  "| run | corruption | mean RMSE | RMSE increase | ce_nomask | mean ΔCCC |"
                  + (" ce_vs_ref |" if several else ""),
                  "|" + " --- |" * (6 + several)]
        for r in mce.to_dict("records"):
            lines.append("| " + " | ".join([r["run"], r["corruption"], _fmt(r["rmse_mean"]),
                                            _fmt(r["rmse_increase"], r.get("rmse_increase_sd")),
                                            _fmt(r["ce_nomask"], digits=2), _fmt(r["d_ccc_mean"])]
                                           + ([_fmt(r["ce_vs_ref"], digits=2)] if several else [])) + " |")
        lines += [""]
        for run, part in mce[mce["corruption"] != "mean"].groupby("run", sort=False):
            ranked = part.sort_values("rmse_increase", ascending=False)
            lines.append(f"- {run}: the errors that hurt most (RMSE increase): " + ", ".join(
                f"{r['corruption']} ({r['rmse_increase']:+.3f})" for r in ranked.to_dict("records")))
    nomask = table[(table["source"] == NONE)]
    for r in nomask.to_dict("records"):
        lines.append(f"- {r['run']}: no masks at all: RMSE {_fmt(r['rmse'])} (Δ {_fmt(r['d_rmse'])})")
    lines += ["", "Severity levels: `python -c \"from edd_sim.segmentation import severity_table_markdown as t; "
              "print(t())\"`.", ""]
    return "\n".join(lines)


def write_outputs(dest: Path, table: pd.DataFrame, *, mce: pd.DataFrame, quality: pd.DataFrame,
                  predictions: pd.DataFrame, meta: dict, log=print) -> None:
    from learners.protocol import write_csv, write_text

    from viz.plots import pyplot

    from edd_sim.guard import output_lock

    dest = Path(dest)
    several = table["run"].nunique() > 1
    with output_lock(dest, "edd-sim stress"):
        write_csv(dest / "robustness.csv", plot_table(table, meta["base"], several))
        write_csv(dest / "details" / "robustness-full.csv", table)
        write_csv(dest / "details" / "mce.csv", mce)
        if not quality.empty:
            write_csv(dest / "details" / "quality.csv", quality)
        write_csv(dest / "details" / "predictions.csv", predictions)
        doc = {"meta": meta, "rows": _jsonable(table), "mce": _jsonable(mce)}
        write_text(dest / "robustness.json", json.dumps(doc, indent=1, allow_nan=False))
        write_text(dest / "summary.md", summary_markdown(table, mce, meta))
        fig = robustness_figure(table, base=meta["base"], path=dest / "robustness.png")
        pyplot().close(fig)
    log(f"wrote {dest}: robustness.csv, robustness.json, robustness.png, summary.md, details/")


def _jsonable(df: pd.DataFrame) -> list[dict]:
    out = []
    for r in df.to_dict("records"):
        r = {k: v.item() if isinstance(v, np.generic) else v for k, v in r.items()}
        out.append({k: None if isinstance(v, float) and not np.isfinite(v) else v for k, v in r.items()})
    return out
