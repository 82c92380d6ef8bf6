"""Rerun logging of training runs: reading a run folder, its curves, R matrices, metrics and test images.

:func:`read_run` reads a run folder written by :mod:`learners.protocol` into :class:`RunFiles`;
:func:`log_run` logs it (training curves and R on the ``step`` timeline, the metrics table, the stress
curves of :func:`log_robustness`, and the test images through :func:`viz.rerun_log.log_dataset`).
Entity paths: :data:`viz.rerun_log.ENTITY_PATHS`.
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .charts import r_heatmap
from .rerun_log import DOMAIN_COLORS, ViewSettings, rerun_sdk, entity_part, kind_context, log_dataset
from edd_sim.errors import EddSimError


# ---------------------------------------------------------------- runs
@dataclass
class RunFiles:
    """What :func:`read_run` found in a run folder."""

    path: Path
    config: dict
    order: list[str]
    history: pd.DataFrame | None = None
    predictions: pd.DataFrame | None = None
    metrics: dict | None = None
    R: dict[int, pd.DataFrame] = field(default_factory=dict)
    stress: pd.DataFrame | None = None

    @property
    def folds(self) -> list[int]:
        ks = set(self.R)
        for t in (self.history, self.predictions):
            if t is not None and "fold" in t.columns:
                ks |= set(int(k) for k in t["fold"].unique())
        return sorted(ks)


def is_run(path: str | Path) -> bool:
    path = Path(path)
    return (path / "config.yaml").is_file() and any(
        (path / n).exists() for n in ("predictions.csv", "history.csv", "metrics.json", "folds"))


def read_run(run_dir: str | Path) -> RunFiles:
    """Read a run folder written by :mod:`learners.protocol` (finished or not)."""
    import yaml

    run = Path(run_dir)
    if not (run / "config.yaml").is_file():
        raise FileNotFoundError(f"{run}: not a run folder (no config.yaml)")
    doc = yaml.safe_load((run / "config.yaml").read_text()) or {}
    config = doc.get("config", {})
    order = list((doc.get("resolved") or {}).get("order") or config.get("domains") or [])
    fold_dirs = sorted((run / "folds").glob("fold*"), key=lambda p: int(p.name[4:]) if p.name[4:].isdigit() else 0)

    def gather(name: str, pattern: str) -> pd.DataFrame | None:
        if (run / name).is_file():
            return pd.read_csv(run / name)
        parts = [pd.read_csv(p) for d in fold_dirs for p in sorted(d.glob(pattern))]
        return pd.concat(parts, ignore_index=True) if parts else None

    history = gather("history.csv", "history.csv")
    predictions = gather("predictions.csv", "predictions-step*.csv")
    metrics = json.loads((run / "metrics.json").read_text()) if (run / "metrics.json").is_file() else None
    R = {}
    for d in fold_dirs:
        if (d / "R.csv").is_file() and d.name[4:].isdigit():
            R[int(d.name[4:])] = pd.read_csv(d / "R.csv").set_index("trained_through")
    if not R and predictions is not None and order:
        from learners.metrics import r_matrix

        for k, part in predictions.groupby("fold"):
            R[int(k)] = r_matrix(part, order)
    if not order and predictions is not None:
        order = list(dict.fromkeys(predictions["domain"]))
    stress_files = sorted((run / "stress").glob("*.csv")) if (run / "stress").is_dir() else []
    stress = pd.concat([pd.read_csv(p) for p in stress_files], ignore_index=True) if stress_files else None
    return RunFiles(run, config, order, history, predictions, metrics, R, stress)


def _log_r(rec, base: str, R: pd.DataFrame, order: list[str], upto: int | None = None, static: bool = False) -> None:
    """Log :func:`r_heatmap` under ``base`` (cells, values, rows, columns)."""
    rr = rerun_sdk()
    parts = r_heatmap(R, order, upto)
    centres, texts, colors = parts["values"]
    rec.log(f"{base}/cells", rr.Image(parts["cells"]), static=static)
    rec.log(f"{base}/values", rr.Points2D(centres, radii=0.5, colors=colors, labels=texts, show_labels=True),
            static=static)
    for name in ("rows", "columns"):
        positions, labels = parts[name]
        rec.log(f"{base}/{name}", rr.Points2D(positions, radii=0.5, colors=(230, 230, 230), labels=labels,
                                              show_labels=True), static=static)


def fold_shade(color, k: int, n: int):
    """Fold 0 in the domain's colour, later folds blended towards white (up to 55 %)."""
    t = 0.55 * k / (n - 1) if n > 1 else 0.0
    return tuple(int(round(c + (255 - c) * t)) for c in color)


def log_training(rec, history: pd.DataFrame, *, R: Mapping[int, pd.DataFrame], order: list[str]) -> dict:
    """Loss/validation curves per fold and domain on ``step``; R rows as each domain ends."""
    rr = rerun_sdk()
    counts = {"epochs": 0}
    rec.reset_time()
    base_colors = {d: DOMAIN_COLORS[i % len(DOMAIN_COLORS)] for i, d in enumerate(order + ["joint"])}
    n_folds = history["fold"].nunique()
    for k, part in history.groupby("fold", sort=True):
        k = int(k)
        colors = {d: fold_shade(c, k, n_folds) for d, c in base_colors.items()}
        part = part.sort_values(["step", "epoch"], kind="stable").reset_index(drop=True)
        for name in dict.fromkeys(part["trained_through"]):
            base = f"train/fold{k}/{entity_part(name)}"
            rec.log(f"{base}/loss", rr.SeriesLines(colors=colors.get(name, (200, 200, 200)), names=f"fold{k} {name} train",
                                                   widths=2), static=True)
            rec.log(f"{base}/val", rr.SeriesLines(colors=colors.get(name, (200, 200, 200)), names=f"fold{k} {name} val",
                                                  widths=2), static=True)
        for d in order:
            rec.log(f"eval/fold{k}/rmse/{entity_part(d)}", rr.SeriesLines(colors=colors[d], names=f"fold{k} {d}", widths=2),
                    static=True)
        Rk = R.get(k)
        last_of_step = part.groupby("step").tail(1).index
        for t, h in part.iterrows():
            rec.set_time("step", sequence=int(t) + 1)
            base = f"train/fold{k}/{entity_part(h['trained_through'])}"
            rec.log(f"{base}/loss", rr.Scalars(float(h["train_loss"])))
            rec.log(f"{base}/val", rr.Scalars(float(h["val_loss"])))
            if "lr" in h and pd.notna(h["lr"]):
                rec.log(f"train/fold{k}/lr", rr.Scalars(float(h["lr"])))
            counts["epochs"] += 1
            if t in last_of_step and Rk is not None:
                s = int(h["step"])
                if s < len(Rk):
                    row = Rk.iloc[s]
                    for d in order:
                        if d in row.index and pd.notna(row[d]):
                            rec.log(f"eval/fold{k}/rmse/{entity_part(d)}", rr.Scalars(float(row[d])))
                    _log_r(rec, f"eval/R/fold{k}", Rk, order, s)
    rec.reset_time()
    return counts


def metrics_markdown(metrics: dict | None, R: Mapping[int, pd.DataFrame], *, order: list[str], config: dict) -> str:
    """The run's metrics table, per-domain scores and mean R as markdown."""
    lines = [f"## run: {config.get('arch', '?')}-branch, {config.get('regime', '?')}, strategy "
             f"{config.get('strategy', '?')}", "", f"order: {' → '.join(order)}", ""]
    if metrics:
        groups = list(metrics["summary"])
        names = list(next(iter(metrics["summary"].values())))
        lines += ["| group | " + " | ".join(m.upper() for m in names) + " |", "|---|" + "---|" * len(names)]
        for g in groups:
            cells = []
            for m in names:
                v = metrics["summary"][g][m]
                cells.append("--" if v["mean"] is None else f"{v['mean']:.3f}" + (
                    f" ({v['sd']:.3f})" if v["sd"] is not None else ""))
            lines.append(f"| {g} | " + " | ".join(cells) + " |")
        lines += ["", "mean (SD) over folds; RMSE, BWT lower is better (BWT > 0 = forgetting)", ""]
    if R:
        mean = mean_r(R, order)
        lines += ["### R (RMSE after row on column), mean over folds", "",
                  "| trained through | " + " | ".join(order) + " |", "|---|" + "---|" * len(order)]
        for name, row in mean.iterrows():
            lines.append(f"| {name} | " + " | ".join("" if pd.isna(v) else f"{v:.3f}" for v in row) + " |")
        lines.append("")
    per = (metrics or {}).get("per_fold", {})
    if per:
        lines += ["### per domain (fold mean)", "", "| domain | RMSE | PCC | CCC |", "|---|---|---|---|"]
        for d in order:
            vals = [f["per_domain"].get(d) for f in per.values() if d in f.get("per_domain", {})]
            if vals:
                lines.append(f"| {d} | " + " | ".join(f"{np.nanmean([v[m] for v in vals]):.3f}"
                                                     for m in ("rmse", "pcc", "ccc")) + " |")
        lines.append("")
    return "\n".join(lines)


def mean_r(R: Mapping[int, pd.DataFrame], order: list[str]) -> pd.DataFrame:
    """Element-wise mean of the folds' R matrices (rows in the first fold's order)."""
    frames = [r.reindex(columns=order) for r in R.values()]
    index = list(frames[0].index)
    stack = np.stack([f.reindex(index).to_numpy(float) for f in frames])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return pd.DataFrame(np.nanmean(stack, 0), index=index, columns=order)


def log_robustness(rec, table: pd.DataFrame, metrics: list[str] | None = None) -> int:
    """Metric vs severity per (source, corruption) on the ``severity`` timeline; returns points logged.

    ``table`` has columns source, corruption, severity and one column per metric
    (every other numeric column, unless ``metrics`` names them).
    """
    rr = rerun_sdk()
    keys = {"source", "corruption", "severity"}
    missing = keys - set(table.columns)
    if missing:
        raise EddSimError(f"robustness table lacks columns {sorted(missing)}; has {list(table.columns)}")
    metrics = metrics or [c for c in table.columns if c not in keys and not c.endswith("_sd")
                          and pd.api.types.is_numeric_dtype(table[c])]
    n = 0
    rec.reset_time()
    for (source, corruption), part in table.groupby(["source", "corruption"], sort=True):
        single = part["severity"].nunique() == 1  # e.g. a probe shift without severities: a point, not a line
        for m in metrics:
            style = (rr.SeriesPoints(names=f"{source} {corruption} {m}", marker_sizes=6) if single
                     else rr.SeriesLines(names=f"{source} {corruption} {m}"))
            rec.log(f"stress/{entity_part(source)}/{entity_part(corruption)}/{entity_part(m)}", style, static=True)
        for _, r in part.sort_values("severity").iterrows():
            rec.set_time("severity", sequence=int(r["severity"]))
            for m in metrics:
                if pd.notna(r[m]):
                    rec.log(f"stress/{entity_part(source)}/{entity_part(corruption)}/{entity_part(m)}",
                            rr.Scalars(float(r[m])))
                    n += 1
    rec.reset_time()
    return n


def run_predictions(run: RunFiles) -> pd.DataFrame | None:
    """Each test image's prediction after its test fold's last step (image_id-indexed)."""
    p = run.predictions
    if p is None or p.empty:
        return None
    last = p.groupby("fold")["step"].transform("max")
    return p[p["step"] == last].drop_duplicates("image_id", keep="last").set_index("image_id")


def _run_pools(run: RunFiles, predictions: pd.DataFrame | None):
    """Decoy pools of each image's test fold (``folds/fold<k>/pools.npz``), or None where absent."""
    if predictions is None:
        return None
    cache: dict[int, dict] = {}
    fold_of = predictions["fold"].astype(int).to_dict()
    for k in set(fold_of.values()):
        path = run.path / "folds" / f"fold{k}" / "pools.npz"
        if not path.is_file():
            return None
        data = np.load(path, allow_pickle=False)
        cache[k] = {d: data[d] for d in data.files}

    def pool(image_id: str, domain: str):
        k = fold_of.get(image_id)
        return cache.get(k, {}).get(domain) if k is not None else None

    return pool


def log_run(run_dir: str | Path | RunFiles, rec, *, images: bool = True, limit: int | None = None,
            progress: Callable[[int], None] | None = None, log=print) -> dict:
    """Log a run folder: training curves, R matrices, metrics and (where the run's dataset
    is readable) its test images with true and predicted scores. Returns counts and the
    :class:`RunFiles`.
    """
    rr = rerun_sdk()
    run = run_dir if isinstance(run_dir, RunFiles) else read_run(run_dir)
    counts: dict = {"run": run}
    rec.log("/", kind_context(), static=True)
    if run.history is not None and not run.history.empty:
        counts.update(log_training(rec, run.history, R=run.R, order=run.order))
    if run.R:
        _log_r(rec, "eval/R/mean", mean_r(run.R, run.order), run.order, static=True)
    rec.log("eval/metrics", rr.TextDocument(metrics_markdown(run.metrics, run.R, order=run.order, config=run.config),
                                            media_type=rr.MediaType.MARKDOWN), static=True)
    if run.stress is not None:
        counts["stress_points"] = log_robustness(rec, run.stress)
    counts["images"] = 0
    data = run.config.get("data")
    preds = run_predictions(run)
    if images and data and preds is not None:
        from edd_sim.data.dataset import DatasetError, load_dataset

        try:
            table = load_dataset(data, robot=run.config.get("robot"))
        except DatasetError as exc:
            log(f"view: the run's images are not shown: {exc}")
            return counts
        table = table[table["image_id"].isin(preds.index)].reset_index(drop=True)
        if limit is not None:
            table = table.head(limit)
        detections = {}
        if run.config.get("detections"):
            from edd_sim.data.detections_io import load_detections

            try:
                detections["run"] = load_detections(run.config["detections"])
            except (OSError, ValueError) as exc:
                log(f"view: the run's detections are not shown: {exc}")
        size = tuple(run.config.get("size") or (144, 256))
        settings = ViewSettings(run.config.get("strategy", "bbox"), size, int(run.config.get("decoys", 10)),
                                _decoy_seed(run.config), _run_pools(run, preds))
        counts.update(log_dataset(table, rec, predictions=preds, detections=detections, views=settings,
                                  progress=progress))
    elif images and data:
        log(f"view: no predictions in {run.path}: showing training only")
    return counts


def _decoy_seed(config: dict) -> int:
    """The decoy seed the run used (``seed_of(seed, 'decoys')`` in learners.protocol)."""
    try:
        from learners.protocol import seed_of
    except Exception:  # the learner is not importable: decoys differ from the run's, views stay right
        return int(config.get("seed", 42))
    return seed_of(int(config.get("seed", 42)), "decoys")
