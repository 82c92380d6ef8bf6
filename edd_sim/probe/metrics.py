"""The probe's measures on plain predictions: consistency of predicted with true changes, per fold
and domain metric tables, attribution summaries, counterfactual-pair tables and the sim-to-real gap.
Numpy and pandas only (no torch); :mod:`edd_sim.probe.run` runs the probe and re-exports these."""

from __future__ import annotations

from typing import TYPE_CHECKING, Sequence

import numpy as np

from learners.metrics import mean_sd

from edd_sim.constants import ACTIONS

if TYPE_CHECKING:
    import pandas as pd

BRANCHES = ("social", "environment")  # the order of DualBranch's features in the head's input
METRIC_NAMES = ("rmse", "pcc", "ccc")
PAIR_KINDS = ("environment", "social")
BASELINE = "baseline"
PRED = [f"pred:{a}" for a in ACTIONS]
TRUE = [f"true:{a}" for a in ACTIONS]


# ---------------------------------------------------------------- plain-array measures
def consistency(pred_change, true_change, atol: float = 1e-6) -> float:
    """Pearson correlation between predicted and true changes over all their entries.

    ``pred_change`` and ``true_change`` are arrays of one shape (pairs x actions, or one
    action's pairs). 1 for a predictor that is the norm model; 0 where the predicted change
    has no variance (SD at most ``atol`` score units, about float32 resolution on the 1-5
    scale: a constant model predicts no change, which carries no information about the true
    one); NaN where the true change has no variance or fewer than two finite entries exist.
    """
    p = np.asarray(pred_change, float).ravel()
    t = np.asarray(true_change, float).ravel()
    if p.shape != t.shape:
        raise ValueError(f"consistency: shapes differ: {np.shape(pred_change)} vs {np.shape(true_change)}")
    ok = np.isfinite(p) & np.isfinite(t)
    p, t = p[ok], t[ok]
    if len(p) < 2:
        return float("nan")
    dp, dt = p - p.mean(), t - t.mean()
    if dt.std() <= 1e-12:
        return float("nan")
    if dp.std() <= atol:
        return 0.0
    return float(np.clip((dp * dt).sum() / np.sqrt((dp * dp).sum() * (dt * dt).sum()), -1.0, 1.0))


def consistency_by_action(pred_change, true_change, actions: Sequence[str] = ACTIONS) -> dict[str, float]:
    """``{"all": r over pairs x actions, action: r over pairs}`` for (pairs x actions) arrays."""
    p, t = np.atleast_2d(np.asarray(pred_change, float)), np.atleast_2d(np.asarray(true_change, float))
    out = {"all": consistency(p, t)}
    for j, a in enumerate(actions):
        out[a] = consistency(p[:, j], t[:, j])
    return out


# ---------------------------------------------------------------- metric tables
def fold_domain_scores(predictions: pd.DataFrame, mode: str = "image", keys=("set",)) -> pd.DataFrame:
    """Per (keys..., fold, domain) rmse/pcc/ccc/n, plus a domain ``overall`` row (mean over domains)."""
    import pandas as pd

    from learners.metrics import domain_scores

    rows = []
    for key, part in predictions.groupby([*keys, "fold"], sort=False):
        key = key if isinstance(key, tuple) else (key,)
        scores = domain_scores(part, mode)
        base = dict(zip([*keys, "fold"], key))
        for domain, s in scores.iterrows():
            rows.append({**base, "domain": domain, **{m: float(s[m]) for m in METRIC_NAMES}, "n": int(s["n"])})
        rows.append({**base, "domain": "overall", **{m: float(scores[m].mean()) for m in METRIC_NAMES},
                     "n": int(scores["n"].sum())})
    return pd.DataFrame(rows)


def shift_metrics(predictions: pd.DataFrame, mode: str = "image") -> pd.DataFrame:
    """Metrics per set (shift, severity) and domain beside the baseline, with the change vs baseline.

    Columns: set, shift, kind, severity, domain, n, folds, then for each metric ``m``: ``m``,
    ``m_sd`` (over folds), ``d_m`` (mean over folds of the set's minus the baseline's value for
    the same fold and domain; NaN where the baseline lacks the domain) and ``d_m_sd``.
    """
    import pandas as pd

    per_fold = fold_domain_scores(predictions, mode)
    info = predictions.drop_duplicates("set").set_index("set")[["shift", "kind", "severity"]]
    base = per_fold[per_fold["set"] == BASELINE].set_index(["fold", "domain"])
    rows = []
    for (name, domain), part in per_fold.groupby(["set", "domain"], sort=False):
        row = {"set": name, **info.loc[name].to_dict(), "domain": domain, "n": int(part["n"].iloc[0]),
               "folds": len(part)}
        for m in METRIC_NAMES:
            row[m], row[f"{m}_sd"] = mean_sd(part[m])
            diffs = [r[m] - base.loc[(r["fold"], domain), m] if (r["fold"], domain) in base.index else np.nan
                     for _, r in part.iterrows()]
            row[f"d_{m}"], row[f"d_{m}_sd"] = mean_sd(diffs) if name != BASELINE else (0.0, 0.0)
        rows.append(row)
    table = pd.DataFrame(rows)
    table["_b"] = table["set"] != BASELINE
    table["_o"] = table["domain"] != "overall"
    table = table.sort_values(["_b", "_o"], kind="stable").drop(columns=["_b", "_o"]).reset_index(drop=True)
    table["severity"] = table["severity"].astype(int)
    return table


def attribution_table(predictions: pd.DataFrame) -> pd.DataFrame:
    """Per set, domain (and ``overall``: all the set's images) and branch: the mean attribution
    (1-5 scale) over images, its SD over folds, and the branch's share of the two."""
    import pandas as pd

    cols = [f"delta:{b}" for b in BRANCHES]
    if not set(cols) <= set(predictions.columns):
        return pd.DataFrame(columns=["set", "shift", "kind", "severity", "domain", "branch", "delta", "delta_sd",
                                     "share", "n"])
    rows = []
    scoped = pd.concat([predictions, predictions.assign(domain="overall")], ignore_index=True)
    for (name, domain), part in scoped.groupby(["set", "domain"], sort=False):
        per_fold = part.groupby("fold")[cols].mean()
        total = per_fold.sum(axis=1).replace(0, np.nan)
        for b, c in zip(BRANCHES, cols):
            mean, sd = mean_sd(per_fold[c])
            share = mean_sd(per_fold[c] / total)[0]
            rows.append({"set": name, "shift": part["shift"].iloc[0], "kind": part["kind"].iloc[0],
                         "severity": int(part["severity"].iloc[0]), "domain": domain, "branch": b, "delta": mean,
                         "delta_sd": sd, "share": share, "n": int(part["image_id"].nunique())})
    table = pd.DataFrame(rows)
    table["_b"] = table["set"] != BASELINE
    table["_o"] = table["domain"] != "overall"
    return table.sort_values(["_b", "_o"], kind="stable").drop(columns=["_b", "_o"]).reset_index(drop=True)


# ---------------------------------------------------------------- counterfactual pairs
def pair_changes(records: list[dict], predictions: pd.DataFrame) -> pd.DataFrame:
    """Long table, one row per (pair, fold, action): kind, index, fold, domain_a/b, image_a/b, action,
    true_change (norm model), pred_change (``pred(b) - pred(a)``, 1-5 scale).

    ``predictions`` holds the pair sides' predictions with ``set`` = the side's root (``<kind>/<side>``)."""
    import pandas as pd

    pred = predictions.set_index(["set", "fold", "image_id"])[PRED]
    rows = []
    for k in sorted(predictions["fold"].unique()):
        for r in records:
            ka, kb = (r["root_a"], k, r["image_a"]), (r["root_b"], k, r["image_b"])
            if ka not in pred.index or kb not in pred.index:
                continue
            change = pred.loc[kb].to_numpy(float) - pred.loc[ka].to_numpy(float)
            for j, a in enumerate(ACTIONS):
                rows.append({"kind": r["kind"], "index": int(r["index"]), "fold": int(k), "domain_a": r["domain_a"],
                             "domain_b": r["domain_b"], "image_a": r["image_a"], "image_b": r["image_b"],
                             "action": a, "true_change": float(r["true_change"][a]),
                             "pred_change": float(change[j])})
    return pd.DataFrame(rows, columns=["kind", "index", "fold", "domain_a", "domain_b", "image_a", "image_b",
                                       "action", "true_change", "pred_change"])


def consistency_table(changes: pd.DataFrame) -> pd.DataFrame:
    """Per pair kind and action (``all`` = over pairs x actions): consistency mean and SD over folds."""
    import pandas as pd

    rows = []
    for kind in [k for k in PAIR_KINDS if k in set(changes["kind"])] + sorted(set(changes["kind"]) - set(PAIR_KINDS)):
        part = changes[changes["kind"] == kind]
        per_fold = {}
        for k, fold in part.groupby("fold"):
            wide_p = fold.pivot(index="index", columns="action", values="pred_change").reindex(columns=list(ACTIONS))
            wide_t = fold.pivot(index="index", columns="action", values="true_change").reindex(columns=list(ACTIONS))
            per_fold[k] = consistency_by_action(wide_p.to_numpy(), wide_t.to_numpy())
        for action in ("all", *ACTIONS):
            mean, sd = mean_sd([v[action] for v in per_fold.values()])
            rows.append({"kind": kind, "action": action, "consistency": mean, "consistency_sd": sd,
                         "pairs": int(part["index"].nunique()), "folds": len(per_fold)})
    return pd.DataFrame(rows, columns=["kind", "action", "consistency", "consistency_sd", "pairs", "folds"])


# ---------------------------------------------------------------- sim-to-real
def sim_to_real(run_predictions: pd.DataFrame, baseline_predictions: pd.DataFrame, *, order: Sequence[str],
                rendered_train: bool | None, mode: str = "image") -> pd.DataFrame:
    """Per domain (and ``overall``: mean over the shared domains): the run's test metrics (each fold's
    last step in ``predictions.csv``) beside the rendered baseline's, ``gap_m = rendered - test``
    (per fold, then mean). ``comparison``: sim-to-real (real training data), rendered-vs-rendered."""
    import pandas as pd

    last = run_predictions[run_predictions["step"] == run_predictions.groupby("fold")["step"].transform("max")]
    folds = sorted(set(baseline_predictions["fold"]))
    last = last[last["fold"].isin(folds)].assign(set="test")
    test = fold_domain_scores(last, mode).set_index(["fold", "domain"])
    rend = fold_domain_scores(baseline_predictions.assign(set="rendered"), mode).set_index(["fold", "domain"])
    label = ("unknown" if rendered_train is None else "rendered-vs-rendered" if rendered_train else "sim-to-real")
    shared = [d for d in order if d in test.index.get_level_values(1) and d in rend.index.get_level_values(1)]
    rows = []
    for domain in [*shared, "overall"]:
        row = {"comparison": label, "domain": domain}
        for m in METRIC_NAMES:
            tv, rv, gaps = [], [], []
            for k in folds:
                if domain == "overall":
                    t = np.mean([test.loc[(k, d), m] for d in shared if (k, d) in test.index]) if shared else np.nan
                    r = np.mean([rend.loc[(k, d), m] for d in shared if (k, d) in rend.index]) if shared else np.nan
                else:
                    t = test.loc[(k, domain), m] if (k, domain) in test.index else np.nan
                    r = rend.loc[(k, domain), m] if (k, domain) in rend.index else np.nan
                tv.append(t), rv.append(r), gaps.append(r - t)
            row[f"test_{m}"], row[f"rendered_{m}"] = mean_sd(tv)[0], mean_sd(rv)[0]
            row[f"gap_{m}"], row[f"gap_{m}_sd"] = mean_sd(gaps)
        if domain == "overall":
            row["n_test"] = int(sum(test.loc[(folds[0], d), "n"] for d in shared if (folds[0], d) in test.index))
            row["n_rendered"] = int(sum(rend.loc[(folds[0], d), "n"] for d in shared if (folds[0], d) in rend.index))
        else:
            row["n_test"] = int(test.loc[(folds[0], domain), "n"]) if (folds[0], domain) in test.index else 0
            row["n_rendered"] = int(rend.loc[(folds[0], domain), "n"]) if (folds[0], domain) in rend.index else 0
        rows.append(row)
    cols = ["comparison", "domain", "n_test", "n_rendered"] + [f"{p}_{m}" for m in METRIC_NAMES
                                                             for p in ("test", "rendered", "gap")] + \
        [f"gap_{m}_sd" for m in METRIC_NAMES]
    return pd.DataFrame(rows).reindex(columns=cols)
