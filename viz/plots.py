"""Static pictures for reports and the README (matplotlib, Agg backend).

Each function returns the matplotlib Figure and, given ``path``, also writes it as
a PNG (atomically). Inputs are plain tables, the same ones the Rerun logging reads:

- :func:`training_curves`: ``history.csv`` of a run (fold, step, trained_through,
  epoch, train_loss, val_loss, ...);
- :func:`r_matrix_heatmap`: an R matrix (DataFrame: rows trained_through, columns
  domains), e.g. ``folds/fold<k>/R.csv`` or :func:`viz.rerun_run.mean_r`;
- :func:`robustness_curves`: a table with columns source, corruption, severity and
  one column per metric (optionally ``<metric>_sd`` for error bars);
- :func:`scene_sheet`: a contact sheet of dataset rows with their masks
  (:func:`viz.contact_sheet.contact_sheet`);
- :func:`claims_plot`: each claim's interval around 0 (``OUT/claims.png`` of a sweep over data seeds);
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd

DOMAIN_COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f",
                 "#bcbd22", "#17becf"]


def pyplot():
    """``matplotlib.pyplot`` on the Agg backend (no display needed), imported on first use."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | Path, dpi: int = 110) -> Path:
    """Write ``fig`` as PNG atomically (temp file + rename)."""
    from edd_sim.io import atomic_path

    path = Path(path)
    with atomic_path(path, ".png") as tmp:
        fig.savefig(tmp, dpi=dpi, bbox_inches="tight", format="png")
    return path


def _finish(fig, path):
    if path is not None:
        save_figure(fig, path)
    return fig


# ---------------------------------------------------------------- training curves
def training_curves(history: pd.DataFrame, *, path: str | Path | None = None, folds=None, order=None):
    """Train and validation loss per epoch, one panel per fold, coloured by domain.

    The x axis counts epochs across the fold's domain sequence (as the ``step``
    timeline of the Rerun recording); dotted lines mark where a domain starts.
    """
    plt = pyplot()
    folds = sorted(history["fold"].unique()) if folds is None else list(folds)
    if not folds:
        raise ValueError("training_curves: empty history")
    names = list(dict.fromkeys(history["trained_through"])) if order is None else list(order)
    colors = {n: DOMAIN_COLORS[i % len(DOMAIN_COLORS)] for i, n in enumerate(names)}
    fig, axes = plt.subplots(len(folds), 1, figsize=(8, 2.6 * len(folds)), squeeze=False, sharex=True)
    for ax, k in zip(axes[:, 0], folds):
        part = history[history["fold"] == k].sort_values(["step", "epoch"], kind="stable").reset_index(drop=True)
        x = np.arange(1, len(part) + 1)
        for name, seg in part.groupby("trained_through", sort=False):
            xs = x[seg.index]
            c = colors.get(name, "#333333")
            ax.plot(xs, seg["train_loss"], "-", color=c, lw=1.6, marker="." if len(xs) < 3 else None, label=f"{name} train")
            ax.plot(xs, seg["val_loss"], "--", color=c, lw=1.6, marker="." if len(xs) < 3 else None, label=f"{name} val")
            ax.axvline(xs[0] - 0.5, color="#999999", ls=":", lw=0.8)
        ax.set_ylabel("MSE ([0,1] scale)")
        ax.set_title(f"fold {k}", fontsize=9, loc="left")
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, ncol=max(1, min(4, 2 * len(names) // 2)), loc="upper right")
    axes[-1, 0].set_xlabel("epoch across the domain sequence")
    fig.suptitle("training (solid) and validation (dashed) loss", fontsize=10)
    fig.tight_layout()
    return _finish(fig, path)


# ---------------------------------------------------------------- R matrix
def r_matrix_heatmap(R, *, path: str | Path | None = None, title: str = "R: RMSE after training row on column",
                     rows=None, columns=None, cmap: str = "viridis_r"):
    """Heat map of an R matrix (DataFrame, or array with ``rows``/``columns``), values annotated.

    The diagonal (each domain just after training it) is outlined; BWT is the mean
    of the cells below it minus the diagonal cell of their column.
    """
    plt = pyplot()
    if isinstance(R, pd.DataFrame):
        rows, columns, values = [str(r) for r in R.index], [str(c) for c in R.columns], R.to_numpy(float)
    else:
        values = np.asarray(R, float)
        rows = rows or [str(i) for i in range(values.shape[0])]
        columns = columns or [str(j) for j in range(values.shape[1])]
    fig, ax = plt.subplots(figsize=(1.1 * len(columns) + 2.2, 0.8 * len(rows) + 1.6))
    im = ax.imshow(np.ma.masked_invalid(values), cmap=cmap, aspect="auto")
    finite = values[np.isfinite(values)]
    mid = (finite.min() + finite.max()) / 2 if len(finite) else 0
    for i in range(values.shape[0]):
        for j in range(values.shape[1]):
            if np.isfinite(values[i, j]):
                ax.text(j, i, f"{values[i, j]:.2f}", ha="center", va="center", fontsize=8,
                        color="white" if values[i, j] > mid else "black")
            if i < len(columns) and rows[i] == columns[j]:
                ax.add_patch(plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, ec="red", lw=1.5))
    ax.set_xticks(range(len(columns)), columns, rotation=30, ha="right", fontsize=8)
    ax.set_yticks(range(len(rows)), rows, fontsize=8)
    ax.set_xlabel("evaluated on")
    ax.set_ylabel("trained through")
    ax.set_title(title, fontsize=9)
    fig.colorbar(im, ax=ax, label="RMSE (1-5 scale)")
    fig.tight_layout()
    return _finish(fig, path)


# ---------------------------------------------------------------- robustness
def robustness_curves(table: pd.DataFrame, *, metrics=None, path: str | Path | None = None,
                      title: str = "metric vs corruption severity"):
    """One panel per metric; a line per (source, corruption) over severity.

    ``table``: columns source, corruption, severity and metric columns (all other
    numeric columns unless ``metrics`` names them; ``<metric>_sd`` columns give
    error bars and are not plotted as metrics).
    """
    plt = pyplot()
    keys = {"source", "corruption", "severity"}
    missing = keys - set(table.columns)
    if missing:
        raise ValueError(f"robustness_curves: table lacks columns {sorted(missing)}; has {list(table.columns)}")
    if metrics is None:
        metrics = [c for c in table.columns if c not in keys and not c.endswith("_sd")
                   and pd.api.types.is_numeric_dtype(table[c])]
    if not metrics:
        raise ValueError("robustness_curves: no metric columns")
    fig, axes = plt.subplots(1, len(metrics), figsize=(4.2 * len(metrics), 3.4), squeeze=False)
    groups = list(table.groupby(["source", "corruption"], sort=True))
    markers = "osd^v<>ph*"
    for ax, m in zip(axes[0], metrics):
        for g, ((source, corruption), part) in enumerate(groups):
            part = part.sort_values("severity")
            sd = part[f"{m}_sd"] if f"{m}_sd" in part.columns else None
            ax.errorbar(part["severity"], part[m], yerr=sd, marker=markers[g % len(markers)], ms=4, lw=1.4,
                        capsize=2, color=DOMAIN_COLORS[g % len(DOMAIN_COLORS)], label=f"{source}: {corruption}")
        ax.set_xlabel("severity")
        ax.set_ylabel(m.upper() if len(m) <= 4 else m)
        ax.grid(alpha=0.3)
        sev = sorted(table["severity"].unique())
        if len(sev) <= 12:
            ax.set_xticks(sev)
    axes[0, -1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))  # beside the data, not on it
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _finish(fig, path)


# ---------------------------------------------------------------- scenes
def dataset_frames(table: pd.DataFrame):
    """Frames (rgb, instance map, instance table) of rendered dataset rows (rows without sidecars skipped)."""
    import json

    from edd_sim.data.dataset import instance_kinds, read_instance_map
    from edd_sim.scene.frame import Frame, InstanceInfo
    from edd_sim.io import read_rgb

    frames, labels = [], []
    for row in table.to_dict("records"):
        rgb = read_rgb(row["image_path"])
        if row.get("mask_path") and row.get("scene_path"):
            instances = read_instance_map(row["mask_path"])
            kinds = instance_kinds(row["scene_path"])
            info = json.loads(Path(row["scene_path"]).read_text()).get("instances", {})
            table_ = {k: InstanceInfo(kind, int((info.get(str(k)) or {}).get("agent", k - 1)),
                                      int((instances == k).sum())) for k, kind in kinds.items()}
        else:
            instances, table_ = np.zeros(rgb.shape[:2], np.int32), {}
        frames.append(Frame(rgb, instances, table_))
        labels.append(row["image_id"])
    return frames, labels


def scene_sheet(table: pd.DataFrame, *, path: str | Path | None = None, n: int = 8, columns: int = 2,
                tile_width: int = 320) -> np.ndarray:
    """Contact sheet (RGB | overlay) of the first ``n`` images of each domain in turn; returns the array."""
    from edd_sim.io import write_png

    from .contact_sheet import contact_sheet

    per = max(1, -(-n // max(1, table["domain"].nunique())))
    picked = table.groupby("domain", sort=False).head(per).head(n)
    frames, labels = dataset_frames(picked)
    sheet = contact_sheet(frames, labels, columns=columns, tile_width=tile_width)
    if path is not None:
        write_png(path, sheet)
    return sheet


# ---------------------------------------------------------------- learning curves
def learning_curve_plot(table: pd.DataFrame, path: str | Path | None = None):
    """Fraction of the floor-to-ceiling gap closed against images per domain (``edd-sim curve``'s
    table): one line per training size and encoder init, the learned references dashed."""
    plt = pyplot()
    metrics = [m for m in ("rmse", "pcc", "ccc") if f"gap_{m}" in table]
    fig, axes = plt.subplots(1, max(1, len(metrics)), figsize=(4.2 * max(1, len(metrics)), 3.6), squeeze=False)
    runs = table[table["row"].str.startswith("EDD")]
    refs = table[~table["row"].str.startswith("EDD") & ~table["row"].isin(["train mean (no image)",
                                                                          "norm model (noise-free truth)"])]
    for ax, m in zip(axes[0], metrics):
        keys = ["size", "init"] + (["frozen_blocks"] if "frozen_blocks" in runs else [])
        for i, (key, part) in enumerate(runs.groupby(keys, sort=True)):
            part = part.sort_values("per_domain")
            frozen = f", {int(key[2])} blocks frozen" if len(key) > 2 and key[2] else ""
            ax.errorbar(part["per_domain"], part[f"gap_{m}"], yerr=part[f"gap_{m}_sd"], marker="o", capsize=3,
                        color=DOMAIN_COLORS[i % len(DOMAIN_COLORS)], label=f"EDD {key[0]}, {key[1]}{frozen}")
        for j, (label, part) in enumerate(refs.groupby("row", sort=True)):
            part = part.sort_values("per_domain")
            ax.plot(part["per_domain"], part[f"gap_{m}"], ls="--", marker="s", ms=4, color="0.35" if j else "0.6",
                    label=label)
        ax.axhline(0, color="k", lw=0.8)
        ax.axhline(1, color="k", lw=0.8, ls=":")
        ax.set_xscale("log")
        ax.minorticks_off()
        ax.set_xticks(sorted(table["per_domain"].unique()), [str(v) for v in sorted(table["per_domain"].unique())])
        ax.set_xlabel("images per domain")
        ax.set_ylabel(f"fraction of the {m.upper()} gap closed")
        ax.set_title(f"{m.upper()}: 0 = no-image floor, 1 = noise-free ceiling", fontsize=9)
    axes[0][-1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
    fig.tight_layout()
    return _finish(fig, path)


# ---------------------------------------------------------------- claims
VERDICT_COLORS = {"holds": "#2ca02c", "reversed": "#d62728"}


def claims_plot(table: pd.DataFrame, path: str | Path | None = None):
    """Each claim's 95 % interval around 0 (``learners.claims_report``'s claims table: claim, metric, mean,
    low, high, mde, expected, verdict), turned to the claim's direction: right of 0 the claim holds, left
    of it it is reversed. The grey band is +-MDE, the smallest difference the design detects (80 % power)."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 0.42 * len(table) + 1.2))
    y = np.arange(len(table))[::-1]
    for yi, row in zip(y, table.to_dict("records")):
        sign = row["expected"]
        mean, low, high = sign * row["mean"], *sorted((sign * row["low"], sign * row["high"]))
        color = VERDICT_COLORS.get(row["verdict"], "0.45")
        if np.isfinite(row["mde"]):
            ax.plot([-row["mde"], row["mde"]], [yi, yi], color="0.85", lw=7, solid_capstyle="butt", zorder=1)
        if np.isfinite(low):
            ax.plot([low, high], [yi, yi], color=color, lw=2, zorder=2)
        ax.plot([mean], [yi], "o", color=color, zorder=3)
    ax.axvline(0, color="k", lw=0.8)
    ax.set_yticks(y, [f"{r['claim']}" for r in table.to_dict("records")], fontsize=8)
    ax.set_xlabel("difference in the claim's direction (run - edd-cl, signed; > 0: the claim holds)")
    ax.set_title("95 % t-intervals over data seeds; grey: +-minimum detectable difference", fontsize=9)
    fig.tight_layout()
    return _finish(fig, path)
