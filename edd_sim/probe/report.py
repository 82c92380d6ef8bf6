"""The report folder of ``edd-sim probe`` (:func:`edd_sim.probe.run.probe_run`).

Written into OUT (default ``RUN/probe``)::

    summary.md                 headline tables and the pictures below, in reading order
    shift_metrics.csv          set, shift, kind, severity, domain (+ overall), n, folds,
                               rmse, rmse_sd, d_rmse, d_rmse_sd (and pcc, ccc alike)
    predictions.csv            set, shift, kind, severity, fold, step, image_id, domain,
                               pred:<action>, true:<action> (1-5), delta:social, delta:environment
    attribution.csv            set, shift, kind, severity, domain, branch, delta, delta_sd, share, n (dual)
    counterfactual_pairs.csv   kind, index, fold, domain_a/b, image_a/b, action, true_change, pred_change
    counterfactual.csv         kind, action (all | an action), consistency, consistency_sd, pairs, folds
    sim_to_real.csv            comparison, domain, n_test, n_rendered, test_m, rendered_m, gap_m, gap_m_sd
    probe.json                 the settings, the sets' folders, notes, headline numbers
    shift_metrics.png          RMSE / PCC / CCC per shift: ordered shifts as lines over severity from
                               the baseline (severity 0), shifts without a severity (embodiment,
                               domain) as points apart, the baseline's fold SD as a band
    shift_change.png           change vs baseline per shift:severity (bars, SD over folds; band: the
                               baseline's fold SD)
    counterfactual.png         predicted vs true change per pair kind
    attribution.png            branch attribution per set
    sim_to_real.png            test vs rendered metrics per domain
    probe.rrd                  the shifted images with predictions (Rerun)
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd

from edd_sim.constants import ACTIONS
from edd_sim.io import markdown_table

METRICS = ("rmse", "pcc", "ccc")
MIN_SPAN = 0.1  # a metric axis spans at least this much: changes far below the fold SD stay flat
MIN_PAIRS_PER_ACTION = 3
BRANCH_COLORS = {"social": "#d62728", "environment": "#1f77b4"}


# ---------------------------------------------------------------- helpers
def _fmt(v, digits: int = 3) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    if isinstance(v, (float, np.floating)):
        return f"{v:.{digits}f}"
    return str(v)


def _pm(mean, sd, digits: int = 3, signed: bool = False) -> str:
    if mean is None or not np.isfinite(mean):
        return "–"
    mean = 0.0 if abs(mean) < 0.5 * 10 ** -digits else mean  # no "-0.000"
    text = f"{mean:+.{digits}f}" if signed else f"{mean:.{digits}f}"
    return text + (f" ({sd:.{digits}f})" if sd is not None and np.isfinite(sd) else "")


def _write_csv(path: Path, frame: pd.DataFrame) -> Path:
    from learners.protocol import write_csv

    write_csv(path, frame)
    return path


def _plt():
    from viz.plots import pyplot

    return pyplot()


# ---------------------------------------------------------------- plots
def robustness_frame(metrics: pd.DataFrame, source: str = "overall") -> pd.DataFrame:
    """``viz.rerun_run.log_robustness``'s table (source, corruption, severity, metrics, _sd): the
    ``overall`` rows per shift, an ordered shift's with the baseline as severity 0 (a shift without
    a severity, e.g. another robot, is not a step away from the baseline: it has its one row)."""
    from edd_sim.probe.shifts import NO_SEVERITY

    overall = metrics[metrics["domain"] == "overall"]
    base = overall[overall["set"] == "baseline"]
    cols = [c for m in METRICS for c in (m, f"{m}_sd")]
    rows = []
    for shift, part in overall[overall["set"] != "baseline"].groupby("shift", sort=False):
        if not base.empty and not part["kind"].isin(NO_SEVERITY).all():
            rows.append({"source": source, "corruption": shift, "severity": 0, **base.iloc[0][cols].to_dict()})
        for _, r in part.iterrows():
            rows.append({"source": source, "corruption": shift, "severity": int(r["severity"]), **r[cols].to_dict()})
    return pd.DataFrame(rows, columns=["source", "corruption", "severity", *cols])


def _axis_limits(values: np.ndarray, sds: np.ndarray, centre: float) -> tuple[float, float]:
    """Limits covering every value ± SD and at least MIN_SPAN around ``centre``."""
    lo = float(np.nanmin(values - sds)) if len(values) else centre
    hi = float(np.nanmax(values + sds)) if len(values) else centre
    lo, hi = min(lo, centre - MIN_SPAN / 2), max(hi, centre + MIN_SPAN / 2)
    pad = 0.08 * (hi - lo)
    return lo - pad, hi + pad


def plot_shift_metrics(metrics: pd.DataFrame, path: Path) -> Path:
    """Write :func:`shift_metrics_figure` as ``path``."""
    from viz.plots import save_figure

    fig = shift_metrics_figure(metrics)
    save_figure(fig, path)
    _plt().close(fig)
    return path


def shift_metrics_figure(metrics: pd.DataFrame):
    """Overall RMSE / PCC / CCC per shift (SD over folds as error bars).

    Ordered shifts are lines over severity starting at the baseline (severity 0); shifts
    without a severity (``NO_SEVERITY``: another robot, another domain) are points of their
    own, right of a dotted line, not joined to the baseline; the baseline's fold SD is a grey
    band, and no axis spans less than ``MIN_SPAN``, so what is within the noise looks it.
    """
    plt = _plt()
    from viz.plots import DOMAIN_COLORS

    from edd_sim.probe.shifts import NO_SEVERITY

    overall = metrics[metrics["domain"] == "overall"]
    base = overall[overall["set"] == "baseline"]
    shifted = overall[overall["set"] != "baseline"]
    ordered = shifted[~shifted["kind"].isin(NO_SEVERITY)]
    unordered = shifted[shifted["kind"].isin(NO_SEVERITY)].reset_index(drop=True)
    top = int(ordered["severity"].max()) if len(ordered) else 0
    x_unordered = top + 1 + np.arange(len(unordered))
    markers = "osd^v<>ph*"
    fig, axes = plt.subplots(1, len(METRICS), figsize=(4.4 * len(METRICS) + 1.6, 3.5), squeeze=False)
    for ax, m in zip(axes[0], METRICS):
        b = float(base[m].iloc[0]) if len(base) else float("nan")
        bsd = float(np.nan_to_num(base[f"{m}_sd"].iloc[0])) if len(base) else 0.0
        if len(base):
            ax.axhspan(b - bsd, b + bsd, color="#bbbbbb", alpha=0.35, lw=0, label="baseline ± fold SD")
            ax.axhline(b, color="#666666", lw=1.0, label="baseline")
        values, sds = [], []
        for g, (shift, part) in enumerate(ordered.groupby("shift", sort=False)):
            part = part.sort_values("severity")
            xs = ([0] if len(base) else []) + part["severity"].astype(int).tolist()
            ys = ([b] if len(base) else []) + part[m].tolist()
            es = ([bsd] if len(base) else []) + part[f"{m}_sd"].fillna(0).tolist()
            ax.errorbar(xs, ys, yerr=es, marker=markers[g % len(markers)], ms=4, lw=1.4, capsize=2,
                        color=DOMAIN_COLORS[g % len(DOMAIN_COLORS)], label=str(shift))
            values += ys
            sds += es
        for i, r in unordered.iterrows():
            g = ordered["shift"].nunique() + i
            ax.errorbar([x_unordered[i]], [r[m]], yerr=[np.nan_to_num(r[f"{m}_sd"])], fmt="D", ms=5, capsize=3,
                        color=DOMAIN_COLORS[g % len(DOMAIN_COLORS)], label=f"{r['shift']} ({r['kind']}, no severity)")
            values.append(r[m])
            sds.append(np.nan_to_num(r[f"{m}_sd"]))
        if len(unordered):
            ax.axvline(top + 0.5, color="#999999", ls=":", lw=0.8)
        ticks = list(range(top + 1)) + list(x_unordered)
        ax.set_xticks(ticks, [str(s) for s in range(top + 1)] + list(unordered["set"]), fontsize=8)
        ax.set_xlim(-0.5, (ticks[-1] if ticks else 0) + 0.5)
        ax.set_ylim(*_axis_limits(np.asarray(values, float), np.asarray(sds, float), b if len(base) else
                                  float(np.nanmean(values)) if values else 0.0))
        ax.set_xlabel("severity" + (" | shifts without one" if len(unordered) else ""))
        better = "lower is better" if m == "rmse" else "higher is better"
        ax.set_ylabel(f"{m.upper()} ({better})")
        ax.grid(alpha=0.3)
    axes[0, -1].legend(fontsize=7, loc="center left", bbox_to_anchor=(1.02, 0.5))
    fig.suptitle("overall metric per shift (severity 0 = the unshifted baseline; error bars and band: SD over "
                 "folds)", fontsize=10)
    fig.tight_layout()
    return fig


def plot_shift_change(metrics: pd.DataFrame, path: Path):
    """Bars: change of RMSE / PCC / CCC vs the baseline per shift:severity (overall; SD over folds)."""
    plt = _plt()
    from viz.plots import DOMAIN_COLORS, save_figure

    part = metrics[(metrics["domain"] == "overall") & (metrics["set"] != "baseline")]
    base = metrics[(metrics["domain"] == "overall") & (metrics["set"] == "baseline")]
    kinds = list(dict.fromkeys(part["kind"]))
    colors = [DOMAIN_COLORS[kinds.index(k) % len(DOMAIN_COLORS)] for k in part["kind"]]
    fig, axes = plt.subplots(1, 3, figsize=(max(9.5, 2.5 + 0.55 * len(part) * 3), 3.6), squeeze=False)
    x = np.arange(len(part))
    for ax, m in zip(axes[0], METRICS):
        sd = part[f"d_{m}_sd"].fillna(0).to_numpy()
        noise = float(np.nan_to_num(base[f"{m}_sd"].iloc[0])) if len(base) else 0.0
        if noise:
            ax.axhspan(-noise, noise, color="#bbbbbb", alpha=0.35, lw=0)
        ax.bar(x, part[f"d_{m}"].to_numpy(), yerr=sd, color=colors, capsize=2)
        ax.axhline(0, color="#333333", lw=0.8)
        values = np.abs(part[f"d_{m}"].fillna(0).to_numpy()) + sd
        lim = max(MIN_SPAN / 2, 1.15 * noise, float(values.max()) * 1.15 if len(values) else 0.0)
        ax.set_ylim(-lim, lim)  # never zoomed in on changes below the noise
        ax.set_xticks(x, part["set"], rotation=45, ha="right", fontsize=7)
        better = "lower is better" if m == "rmse" else "higher is better"
        ax.set_title(f"Δ {m.upper()} vs baseline\n({better})", fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    handles = [plt.Rectangle((0, 0), 1, 1, color=DOMAIN_COLORS[i % len(DOMAIN_COLORS)]) for i in range(len(kinds))]
    labels = list(kinds)
    if len(base):
        handles.append(plt.Rectangle((0, 0), 1, 1, color="#bbbbbb", alpha=0.35))
        labels.append("± baseline fold SD")
    if kinds:
        axes[0, -1].legend(handles, labels, fontsize=7, title="kind", title_fontsize=7, loc="center left",
                           bbox_to_anchor=(1.02, 0.5))
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path


def plot_counterfactual(changes: pd.DataFrame, consistency: pd.DataFrame, path: Path):
    """Scatter of predicted vs true change (fold-mean prediction), one panel per pair kind."""
    plt = _plt()
    from viz.plots import DOMAIN_COLORS, save_figure

    kinds = list(dict.fromkeys(changes["kind"]))
    fig, axes = plt.subplots(1, max(1, len(kinds)), figsize=(4.4 * max(1, len(kinds)), 4.0), squeeze=False)
    mean = changes.groupby(["kind", "index", "action"], sort=False)[["true_change", "pred_change"]].mean().reset_index()
    for ax, kind in zip(axes[0], kinds):
        part = mean[mean["kind"] == kind]
        for j, a in enumerate(ACTIONS):
            sel = part[part["action"] == a]
            ax.scatter(sel["true_change"], sel["pred_change"], s=18, color=DOMAIN_COLORS[j % len(DOMAIN_COLORS)],
                       label=a, alpha=0.85)
        lim = max(0.1, float(np.nanmax(np.abs(part[["true_change", "pred_change"]].to_numpy()))) * 1.1)
        ax.plot([-lim, lim], [-lim, lim], ls="--", color="#999999", lw=0.8)
        ax.axhline(0, color="#cccccc", lw=0.6), ax.axvline(0, color="#cccccc", lw=0.6)
        ax.set_xlim(-lim, lim), ax.set_ylim(-lim, lim)
        row = consistency[(consistency["kind"] == kind) & (consistency["action"] == "all")]
        r = row["consistency"].iloc[0] if len(row) else float("nan")
        ax.set_title(f"{kind} swaps: consistency r = {_fmt(r, 2)}", fontsize=9)
        ax.set_xlabel("true change (norm model)")
        ax.set_ylabel("predicted change (b − a)")
        ax.grid(alpha=0.3)
    axes[0, -1].legend(fontsize=6, loc="center left", bbox_to_anchor=(1.02, 0.5))
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path


def plot_attribution(attribution: pd.DataFrame, path: Path):
    """Grouped bars: mean |Δ prediction| when a branch's features are replaced by their training mean."""
    plt = _plt()
    from viz.plots import save_figure

    part = attribution[attribution["domain"] == "overall"]
    sets = list(dict.fromkeys(part["set"]))
    branches = list(dict.fromkeys(part["branch"]))
    fig, ax = plt.subplots(figsize=(max(5.0, 1.2 + 0.8 * len(sets)), 3.4))
    x = np.arange(len(sets))
    w = 0.8 / max(1, len(branches))
    for j, b in enumerate(branches):
        sel = part[part["branch"] == b].set_index("set").reindex(sets)
        ax.bar(x - 0.4 + w * (j + 0.5), sel["delta"], w * 0.95, yerr=sel["delta_sd"].fillna(0), capsize=2,
               color=BRANCH_COLORS.get(b, "#777777"), label=f"{b} branch → training mean")
    top = float((part["delta"] + part["delta_sd"].fillna(0)).max()) if len(part) else 0.0
    ax.set_ylim(0, max(0.02, 1.15 * top))  # an untrained head's ~1e-7 moves stay flat
    ax.set_xticks(x, sets, rotation=45, ha="right", fontsize=7)
    ax.set_ylabel("mean |Δ prediction| (1-5 scale)")
    ax.set_title("branch attribution: how much predictions move without each branch", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3, axis="y")
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path


def plot_sim_to_real(gap: pd.DataFrame, path: Path):
    plt = _plt()
    from viz.plots import save_figure

    label = gap["comparison"].iloc[0]
    first = "real test split" if label == "sim-to-real" else "training data's test split"
    fig, axes = plt.subplots(1, 3, figsize=(max(8.0, 1.5 * len(gap) * 1.6), 3.2), squeeze=False)
    x = np.arange(len(gap))
    for ax, m in zip(axes[0], METRICS):
        ax.bar(x - 0.2, gap[f"test_{m}"], 0.38, color="#7f7f7f", label=first)
        ax.bar(x + 0.2, gap[f"rendered_{m}"], 0.38, color="#ff7f0e", label="rendered baseline")
        ax.set_xticks(x, gap["domain"], rotation=45, ha="right", fontsize=7)
        ax.set_title(m.upper(), fontsize=9)
        ax.grid(alpha=0.3, axis="y")
    fig.legend(*axes[0, 0].get_legend_handles_labels(), fontsize=7, loc="lower center", ncol=2,
               bbox_to_anchor=(0.5, -0.06))
    fig.suptitle(f"{label}: test metrics vs rendered metrics per domain", fontsize=10)
    fig.tight_layout()
    save_figure(fig, path)
    plt.close(fig)
    return path


# ---------------------------------------------------------------- markdown
def _metrics_md(metrics: pd.DataFrame) -> str:
    overall = metrics[metrics["domain"] == "overall"]
    rows = []
    for _, r in overall.iterrows():
        base = r["set"] == "baseline"
        rows.append([r["set"], r["kind"], r["severity"], r["n"], _pm(r["rmse"], r["rmse_sd"]),
                     "" if base else _pm(r["d_rmse"], r["d_rmse_sd"], signed=True), _pm(r["pcc"], r["pcc_sd"]),
                     "" if base else _pm(r["d_pcc"], r["d_pcc_sd"], signed=True), _pm(r["ccc"], r["ccc_sd"]),
                     "" if base else _pm(r["d_ccc"], r["d_ccc_sd"], signed=True)])
    return markdown_table(["set", "kind", "severity", "images", "RMSE", "Δ RMSE", "PCC", "Δ PCC", "CCC", "Δ CCC"], rows)


def _per_domain_md(metrics: pd.DataFrame) -> str:
    part = metrics[metrics["domain"] != "overall"]
    domains = list(dict.fromkeys(part["domain"]))
    rows = []
    for name, sel in part.groupby("set", sort=False):
        sel = sel.set_index("domain")
        cells = []
        for d in domains:
            if d not in sel.index:
                cells.append("")
            elif name == "baseline":
                cells.append(_fmt(sel.loc[d, "rmse"]))
            else:
                cells.append(f"{_fmt(sel.loc[d, 'rmse'])} ({_pm(sel.loc[d, 'd_rmse'], None, signed=True)})")
        rows.append([name, *cells])
    return markdown_table(["set", *domains], rows)


def _consistency_md(consistency: pd.DataFrame) -> str:
    kinds = list(dict.fromkeys(consistency["kind"]))
    table = consistency.set_index(["kind", "action"])
    few = [k for k in kinds if int(table.loc[(k, "all"), "pairs"]) < MIN_PAIRS_PER_ACTION]
    rows = []
    for action in ("all", *ACTIONS):
        cells = []
        for k in kinds:
            if action != "all" and k in few:
                cells.append("(few pairs)")
            else:
                cells.append(_pm(table.loc[(k, action), "consistency"], table.loc[(k, action), "consistency_sd"], 2))
        rows.append([f"**{action}**" if action == "all" else action, *cells])
    pairs = ", ".join(f"{k}: {int(table.loc[(k, 'all'), 'pairs'])} pairs" for k in kinds)
    note = (f"; per action shown from {MIN_PAIRS_PER_ACTION} pairs on (a correlation over 2 pairs is ±1), "
            "all values in `counterfactual.csv`" if few else "")
    return (markdown_table(["action", *[f"{k} swaps" for k in kinds]], rows)
            + f"\n\n({pairs}; mean (SD) over folds; – = undefined: no variance in the true change{note})")


def _attribution_md(attribution: pd.DataFrame) -> str:
    part = attribution[attribution["domain"] == "overall"]
    rows = []
    for name, sel in part.groupby("set", sort=False):
        sel = sel.set_index("branch")
        rows.append([name, *[_pm(sel.loc[b, "delta"], sel.loc[b, "delta_sd"]) for b in ("social", "environment")],
                     _fmt(sel.loc["social", "share"], 2)])
    return markdown_table(["set", "social → mean", "environment → mean", "social share"], rows)


def _gap_md(gap: pd.DataFrame) -> str:
    rows = []
    for _, r in gap.iterrows():
        rows.append([r["domain"], r["n_test"], r["n_rendered"],
                     *[f"{_fmt(r[f'test_{m}'])} → {_fmt(r[f'rendered_{m}'])} ({_pm(r[f'gap_{m}'], None, signed=True)})"
                       for m in METRICS]])
    return markdown_table(["domain", "test images", "rendered images", "RMSE test → rendered (gap)",
                           "PCC", "CCC"], rows)


def summary_markdown(info: dict, metrics, *, attribution, consistency, gap, pictures: dict) -> str:
    lines = [f"# Probe of `{info['run']}`", "",
             f"{info['arch']}-branch · {info['regime']} · {info['strategy']} · order {', '.join(info['order'])} · "
             f"fold models {info['folds']} · rendered {info['per_shift']} scenes per domain per set "
             f"({', '.join(info['domains'])}; seed {info['seed']}, {info['size'][0]}x{info['size'][1]}) · "
             f"PCC/CCC mode {info['mode']}", ""]
    if info.get("notes"):
        lines += ["**Notes**", "", *[f"- {n}" for n in info["notes"]], ""]
    lines += ["## Metrics per shift and severity", "",
              "Overall = mean over domains; mean (SD) over the fold models; Δ = set minus baseline per fold, then "
              "averaged (RMSE: positive is worse; PCC/CCC: negative is worse).", "", _metrics_md(metrics), ""]
    for key, alt in (("shift_change", "change vs baseline"), ("shift_metrics", "metric vs severity")):
        if key in pictures:
            lines += [f"![{alt}]({pictures[key].name})", ""]
    lines += ["RMSE per domain (Δ vs baseline):", "", _per_domain_md(metrics), ""]
    lines += ["## Counterfactual consistency", ""]
    if consistency is not None and not consistency.empty:
        lines += ["Pearson correlation between the model's predicted change (prediction on b minus on a) and the "
                  "norm model's true change, over pairs × actions (`all`) and per action. Environment swaps keep "
                  "the social arrangement and change the room; social swaps keep the room and change the "
                  "arrangement. 1 = the change the norm model makes; 0 = none (a constant model).", "",
                  _consistency_md(consistency), ""]
        if "counterfactual" in pictures:
            lines += [f"![counterfactual]({pictures['counterfactual'].name})", ""]
    else:
        lines += ["No pairs probed (`--pairs 0`).", ""]
    lines += ["## Branch attribution", ""]
    if attribution is not None and not attribution.empty:
        lines += [f"Mean over images and actions of |Δ prediction| (1-5 scale) when one branch's post-LayerNorm "
                  f"features are replaced by that branch's mean over {info.get('mean_source') or 'the training data'}"
                  "; mean (SD) over folds. Per domain: `attribution.csv`.", "", _attribution_md(attribution), ""]
        if "attribution" in pictures:
            lines += [f"![attribution]({pictures['attribution'].name})", ""]
    else:
        lines += ["Not computed: single-branch run.", ""]
    if gap is not None and not gap.empty:
        label = gap["comparison"].iloc[0]
        titles = {"sim-to-real": "Sim-to-real gap",
                  "rendered-vs-rendered": "Rendered-vs-rendered check (the run trained on rendered data)"}
        title = titles.get(label, "Gap")
        what = ("the run's test metrics on the real data" if label == "sim-to-real" else
                "the run's test metrics on its own rendered training data (test split)")
        lines += [f"## {title}", "", f"Per domain: {what} → the same fold models on the freshly rendered "
                  "unshifted baseline; gap = rendered − test (per fold, then averaged).", "", _gap_md(gap), ""]
        if "sim_to_real" in pictures:
            lines += [f"![{label}]({pictures['sim_to_real'].name})", ""]
    lines += ["## Files", "", "CSV tables: " + ", ".join(f"`{n}`" for n in info.get("csv", [])) + "; settings: "
              "`probe.json`" + ("; Rerun recording: `probe.rrd` (open with `rerun probe.rrd`)" if info.get("rrd")
                                else ""), ""]
    return "\n".join(lines)


# ---------------------------------------------------------------- Rerun
def write_recording(path: Path, info: dict, *, sets, predictions: pd.DataFrame, robustness: pd.DataFrame,
                    per_domain: int, pools: dict | None, summary: str) -> dict:
    """``probe.rrd``: the first ``per_domain`` images per domain of every set with the fold-mean
    prediction (``viz.rerun_log.log_dataset``), ``probe/set`` naming each image's set, the metric
    curves (``log_robustness``) and the summary markdown."""
    import rerun as rr
    import rerun.blueprint as rrb

    from learners.protocol import seed_of
    from viz.rerun_blueprint import dataset_layout, new_recording, panels
    from viz.rerun_log import ViewSettings, log_dataset
    from viz.rerun_run import log_robustness

    layout = rrb.Vertical(rrb.TextDocumentView(origin="/probe/set", name="set"),
                          dataset_layout(info["strategy"], predicted=True, name="probe images"), row_shares=[1, 10],
                          name="probe images")
    tabs = [layout]
    if robustness is not None and not robustness.empty:
        tabs.append(rrb.TimeSeriesView(origin="/stress", name="metrics vs severity (timeline 'severity')"))
    tabs.append(rrb.TextDocumentView(origin="/probe/summary", name="summary"))
    blueprint = rrb.Blueprint(rrb.Tabs(*tabs, active_tab=0), *panels("image"), collapse_panels=False)
    rec = new_recording()
    path.parent.mkdir(parents=True, exist_ok=True)
    rec.save(path, default_blueprint=blueprint)
    start, counts = 0, {"images": 0, "predicted": 0}
    pred_cols = [f"pred:{a}" for a in ACTIONS]
    for ps in sets:
        table = ps.table.groupby("domain", sort=False).head(per_domain).reset_index(drop=True)
        if table.empty:
            continue
        pred = predictions[predictions["set"] == ps.name].groupby("image_id")[pred_cols].mean()
        settings = ViewSettings(info["strategy"], tuple(info["train_size"]), int(info["decoys"]),
                                seed_of(info["run_seed"], "decoys"), (pools or {}).get(ps.name))
        c = log_dataset(table, rec, strategy=info["strategy"], predictions=pred.reset_index(), views=settings,
                        start=start)
        text = (f"**{ps.name}** · kind {ps.kind} · severity {ps.severity} · prediction = mean over fold models "
                f"{info['folds']}")
        for i in range(len(table)):
            rec.set_time("image", sequence=start + i)
            rec.log("probe/set", rr.TextDocument(text, media_type=rr.MediaType.MARKDOWN))
        rec.reset_time()
        start += len(table)
        counts["images"] += c["images"]
        counts["predicted"] += c["predicted"]
    if robustness is not None and not robustness.empty:
        counts["curve_points"] = log_robustness(rec, robustness)
    rec.log("probe/summary", rr.TextDocument(summary, media_type=rr.MediaType.MARKDOWN), static=True)
    rec.flush()
    rec.disconnect()
    return counts


# ---------------------------------------------------------------- the folder
def write_report(out: str | Path, info: dict, *, sets, predictions: pd.DataFrame, metrics: pd.DataFrame,
                 attribution: pd.DataFrame | None, changes: pd.DataFrame | None, consistency: pd.DataFrame | None,
                 gap: pd.DataFrame | None, rrd_images: int = 2, pools: dict | None = None, log=print
                 ) -> dict[str, Path]:
    """Write the report folder; returns ``{name: path}``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    written: dict[str, Path] = {}
    written["predictions"] = _write_csv(out / "predictions.csv", predictions)
    written["shift_metrics"] = _write_csv(out / "shift_metrics.csv", metrics)
    if attribution is not None and not attribution.empty:
        written["attribution"] = _write_csv(out / "attribution.csv", attribution)
    if changes is not None:
        written["counterfactual_pairs"] = _write_csv(out / "counterfactual_pairs.csv", changes)
        written["counterfactual"] = _write_csv(out / "counterfactual.csv", consistency)
    if gap is not None and not gap.empty:
        written["sim_to_real"] = _write_csv(out / "sim_to_real.csv", gap)
    info = dict(info, csv=[p.name for p in written.values()], rrd=bool(rrd_images))

    pictures: dict[str, Path] = {}
    robustness = robustness_frame(metrics, "overall")
    if not robustness.empty:
        pictures["shift_metrics"] = plot_shift_metrics(metrics, out / "shift_metrics.png")
        pictures["shift_change"] = plot_shift_change(metrics, out / "shift_change.png")
    if changes is not None and not changes.empty:
        pictures["counterfactual"] = plot_counterfactual(changes, consistency, out / "counterfactual.png")
    if attribution is not None and not attribution.empty:
        pictures["attribution"] = plot_attribution(attribution, out / "attribution.png")
    if gap is not None and len(gap):
        pictures["sim_to_real"] = plot_sim_to_real(gap, out / "sim_to_real.png")
    written.update({f"{k}_png": v for k, v in pictures.items()})

    summary = summary_markdown(info, metrics, attribution=attribution, consistency=consistency, gap=gap,
                               pictures=pictures)
    written["summary"] = out / "summary.md"
    written["summary"].write_text(summary)
    if rrd_images:
        log(f"  writing {out / 'probe.rrd'} ({rrd_images} image(s) per domain per set)")
        info["rrd_counts"] = write_recording(out / "probe.rrd", info, sets=sets, predictions=predictions,
                                             robustness=robustness, per_domain=rrd_images,
                                             pools=pools, summary=summary)
        written["rrd"] = out / "probe.rrd"
    headline = metrics[metrics["domain"] == "overall"][["set", "rmse", "pcc", "ccc", "d_rmse", "d_pcc", "d_ccc"]]
    info["headline"] = {"metrics": json.loads(headline.to_json(orient="records"))}
    if consistency is not None:
        allc = consistency[consistency["action"] == "all"]
        info["headline"]["consistency"] = dict(zip(allc["kind"], allc["consistency"].astype(float).round(4)))
    if attribution is not None and not attribution.empty:
        base = attribution[(attribution["domain"] == "overall") & (attribution["set"] == "baseline")]
        info["headline"]["attribution_baseline"] = dict(zip(base["branch"], base["delta"].astype(float).round(4)))
    written["probe_json"] = out / "probe.json"
    written["probe_json"].write_text(json.dumps(info, indent=1, default=str))
    return written
