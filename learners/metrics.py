"""The paper's metrics, all recomputable from a run's ``predictions.csv``.

``predictions.csv`` has one row per test image per evaluation point: fold, step,
trained_through, image_id, domain, ``pred:<action>`` x 9 and ``true:<action>`` x 9
on the 1-5 scale.

- RMSE per domain (over its images and the nine actions), macro-averaged over domains.
- PCC and CCC per image between its 9 predicted and 9 true scores (torchmetrics
  kernels: CCC uses torchmetrics' convention of unbiased variances), averaged over
  the images of a domain, then over domains. Images where a coefficient is undefined
  (constant scores) are skipped. ``mode="action"``: per action across a domain's
  images, averaged over actions, then over domains.
- R[i, j]: RMSE on domain j after training through the i-th domain of the order.
  BWT = mean over i > j of R[i, j] - R[j, j] (positive = forgetting).
- Groups: ``overall`` (all domains), ``home`` (Home) and ``office`` (the pooled
  office domains: every non-Home domain, each weighted equally), each metric the mean
  over the group's domains of the per-domain values; the group's BWT restricts j to
  the group. Metrics are taken at each fold's last evaluation point and reported as
  mean and SD (ddof=1) over folds.
"""

from __future__ import annotations

import warnings

import numpy as np
import pandas as pd

from edd_sim.constants import ACTIONS
from edd_sim.errors import EddSimError

PRED = [f"pred:{a}" for a in ACTIONS]
TRUE = [f"true:{a}" for a in ACTIONS]
METRICS = ("rmse", "pcc", "ccc", "bwt")
GROUPS = ("overall", "home", "office")
HOME = "Home"


def _corr(kind: str, pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """Column-wise PCC or CCC of two n x d arrays (torchmetrics kernels), d values."""
    import torch
    from torchmetrics.functional import concordance_corrcoef, pearson_corrcoef

    fn = pearson_corrcoef if kind == "pcc" else concordance_corrcoef
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        out = fn(torch.as_tensor(pred, dtype=torch.float64), torch.as_tensor(true, dtype=torch.float64))
    return np.atleast_1d(out.numpy())


def per_image(kind: str, pred: np.ndarray, true: np.ndarray) -> np.ndarray:
    """PCC or CCC of each image's 9 predicted vs 9 true scores (N values)."""
    return _corr(kind, pred.T, true.T) if len(pred) else np.zeros(0)


def rmse(pred: np.ndarray, true: np.ndarray) -> float:
    return float(np.sqrt(np.mean((pred - true) ** 2)))


def domain_scores(df: pd.DataFrame, mode: str = "image") -> pd.DataFrame:
    """Per domain (index, first-appearance order): rmse, pcc, ccc, n for one evaluation point."""
    if mode not in ("image", "action"):
        raise EddSimError(f"mode must be 'image' or 'action', got {mode!r}")
    rows = {}
    for domain, part in df.groupby("domain", sort=False):
        p, t = part[PRED].to_numpy(float), part[TRUE].to_numpy(float)
        if mode == "image":
            pcc, ccc = per_image("pcc", p, t), per_image("ccc", p, t)
        else:
            pcc, ccc = _corr("pcc", p, t), _corr("ccc", p, t)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            rows[domain] = {"rmse": rmse(p, t), "pcc": float(np.nanmean(pcc)), "ccc": float(np.nanmean(ccc)),
                            "n": len(part)}
    return pd.DataFrame.from_dict(rows, orient="index")


def r_matrix(fold_df: pd.DataFrame, order: list[str]) -> pd.DataFrame:
    """RMSE of the model after each evaluation point (rows: trained_through) on each domain (columns)."""
    rows = {}
    for _, part in fold_df.sort_values("step").groupby("step", sort=True):
        scores = domain_scores(part)["rmse"]
        rows[part["trained_through"].iloc[0]] = [scores.get(d, np.nan) for d in order]
    return pd.DataFrame.from_dict(rows, orient="index", columns=order)


def bwt(R: np.ndarray, columns=None) -> float:
    """Mean over i > j of R[i, j] - R[j, j] for a square R (j restricted to ``columns``); NaN if none."""
    R = np.asarray(R, float)
    if R.ndim != 2 or R.shape[0] != R.shape[1] or len(R) < 2:
        return float("nan")
    cols = range(len(R)) if columns is None else columns
    diffs = [R[i, j] - R[j, j] for j in cols for i in range(j + 1, len(R))]
    return float(np.mean(diffs)) if diffs else float("nan")


def _groups(domains: list[str]) -> dict[str, list[str]]:
    return {"overall": list(domains), "home": [d for d in domains if d == HOME],
            "office": [d for d in domains if d != HOME]}


def fold_metrics(fold_df: pd.DataFrame, order: list[str], mode: str = "image") -> dict:
    """Metrics of one fold: per group (at the last evaluation point), per domain, and R."""
    last = fold_df[fold_df["step"] == fold_df["step"].max()]
    scores = domain_scores(last, mode)
    domains = [d for d in order if d in scores.index]
    R = r_matrix(fold_df, order)
    square = R.to_numpy() if len(R) == len(order) and list(R.index) == list(order) else None
    out = {"groups": {}, "per_domain": scores.loc[domains].to_dict(orient="index"), "R": R}
    for group, members in _groups(domains).items():
        vals = scores.loc[members] if members else None
        cols = [order.index(d) for d in members]
        out["groups"][group] = {
            "rmse": float(vals["rmse"].mean()) if members else float("nan"),
            "pcc": float(vals["pcc"].mean()) if members else float("nan"),
            "ccc": float(vals["ccc"].mean()) if members else float("nan"),
            "bwt": bwt(square, cols) if square is not None and members else float("nan"),
        }
    return out


def mean_sd(values) -> tuple[float, float]:
    """Mean and SD (ddof 1) of the finite values (None counts as missing); NaN where too few are left."""
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    return float(v.mean()) if len(v) else float("nan"), float(v.std(ddof=1)) if len(v) > 1 else float("nan")


def _mean_sd(values: list[float]) -> dict:
    """:func:`mean_sd` as JSON: None where NaN, with the per-fold values."""
    v = np.asarray(values, float)
    mean, sd = mean_sd(v)
    return {"mean": None if np.isnan(mean) else mean, "sd": None if np.isnan(sd) else sd,
            "folds": [None if not np.isfinite(x) else float(x) for x in v]}


def summarise(predictions: pd.DataFrame, order: list[str], mode: str = "image") -> dict:
    """Per-fold metrics and their mean/SD over folds (JSON-ready; R matrices as nested lists)."""
    folds = {int(k): fold_metrics(part, order, mode) for k, part in predictions.groupby("fold", sort=True)}
    summary = {g: {m: _mean_sd([folds[k]["groups"][g][m] for k in folds]) for m in METRICS} for g in GROUPS}
    return {
        "mode": mode, "order": list(order), "folds": sorted(folds),
        "summary": summary,
        "per_fold": {str(k): {"groups": f["groups"], "per_domain": f["per_domain"],
                              "R": {"rows": list(f["R"].index), "columns": list(f["R"].columns),
                                    "values": f["R"].to_numpy().tolist()}}
                     for k, f in folds.items()},
    }


def summary_table(summary: dict) -> pd.DataFrame:
    """metrics.csv: one row per group and metric with mean, sd and each fold's value."""
    rows = []
    for group, metrics in summary["summary"].items():
        for metric, v in metrics.items():
            rows.append({"group": group, "metric": metric, "mean": v["mean"], "sd": v["sd"],
                         **{f"fold{k}": x for k, x in zip(summary["folds"], v["folds"])}})
    return pd.DataFrame(rows)


def _cell(v: dict, digits: int = 2) -> str:
    if v["mean"] is None:
        return "--"
    return f"{v['mean']:.{digits}f} ({v['sd']:.{digits}f})" if v["sd"] is not None else f"{v['mean']:.{digits}f}"


def paper_table(summaries: dict[str, dict]) -> pd.DataFrame:
    """The paper's Tables IV-VII: one row per label, a "mean (SD)" cell per group and metric.

    ``summaries`` maps a row label to a :func:`summarise` result's ``summary`` part.
    """
    return pd.DataFrame([{"run": label, **{f"{g} {m}": _cell(summary[g][m]) for g in GROUPS for m in METRICS}}
                         for label, summary in summaries.items()])


def comparison_table(summaries: dict[str, dict], group: str = "overall") -> pd.DataFrame:
    """The paper's comparison of EDD with the baselines (its Table III): one row per label with the
    group's RMSE, PCC and CCC as "mean (SD)" over folds (three decimals, as the paper), plus BWT."""
    return pd.DataFrame([{"run": label, **{f"{group} {m}": _cell(summary[group][m], 3) for m in METRICS}}
                         for label, summary in summaries.items()])


def paired_difference(summary: dict, base: dict) -> dict:
    """``summary - base`` fold by fold (both :func:`summarise` ``summary`` parts on the same splits), as a
    summary of the same shape: the mean and SD over folds of the paired differences. Differences on
    the same test images cancel the fold-to-fold variation both runs share."""
    out = {}
    for group, metrics in summary.items():
        out[group] = {}
        for metric, v in metrics.items():
            a = np.array([np.nan if x is None else x for x in v["folds"]], float)
            b = np.array([np.nan if x is None else x for x in base[group][metric]["folds"]], float)
            if len(a) != len(b):
                raise EddSimError(f"paired difference needs the same folds: {len(a)} vs {len(b)}")
            out[group][metric] = _mean_sd(list(a - b))
    return out
