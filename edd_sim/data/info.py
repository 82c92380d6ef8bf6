"""``edd-sim info``: what is in a dataset, and how far each domain's norms are from Home's."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from edd_sim.constants import ACTIONS, SHORT_ACTIONS



def summarise(table: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """Counts, per-domain score means and SDs, and mean differences from Home."""
    grouped = table.groupby("domain", sort=False)
    counts = grouped.agg(images=("image_id", "size"), raters_mean=("n_raters", "mean"),
                         raters_min=("n_raters", "min"), raters_max=("n_raters", "max"))
    means = grouped[list(ACTIONS)].mean()
    sds = grouped[list(ACTIONS)].std(ddof=1).fillna(0.0)
    out = {"counts": counts, "means": means, "sds": sds}
    if "Home" in means.index:
        out["vs_home"] = _with_rms(means - means.loc["Home"])
    if "scene_path" in table and table["scene_path"].notna().all() and len(table):
        shift = norm_shift(table)
        if shift is not None:
            out["norms_vs_home"] = _with_rms(shift)
    answers = rater_answers(table)
    if answers is not None:
        out["answers"], out["answers_tv"] = answers
    return out


def rater_answers(table: pd.DataFrame) -> tuple[pd.DataFrame, pd.DataFrame] | None:
    """Per domain, how its raters answered (from the sidecars' per-rater ``ratings``), beside MannersDB's
    people (:mod:`edd_sim.labels.rater_stats`): the share of answers 1-5 pooled over the nine actions, its
    total-variation distance (TV) to MannersDB's, the worst action's TV, the mean and the median
    within-image SD (ddof=1), and the raters per image. Rows ``MannersDB, ...`` hold people's figures
    with 3 raters drawn per scene (compare a 3-rater dataset with this one) and with all of a scene's
    raters (7-34, mean 14.7). ``mean`` is the mean answer and ``TV real`` the TV to the real datasets' own
    answer shares of that domain (:func:`edd_sim.labels.rater_stats.real_domain_shares`; paper domains only).
    None when no image has a sidecar with ratings (real data)."""
    import json

    import numpy as np

    from edd_sim.labels.rater_stats import answer_shares, human, real_domain_shares, tv

    if "scene_path" not in table or not table["scene_path"].notna().any():
        return None
    people, real = human(), real_domain_shares()
    rows, tvs = {}, {}
    for domain, group in table.groupby("domain", sort=False):
        by_count: dict[int, list] = {}
        for path in group["scene_path"].dropna():
            scene = json.loads(Path(path).read_text())
            ratings = scene.get("ratings") if isinstance(scene, dict) else None
            if ratings:
                by_count.setdefault(len(ratings), []).append([[r[a] for a in ACTIONS] for r in ratings])
        if not by_count:
            continue
        answers = np.concatenate([np.asarray(v, float).reshape(-1, len(ACTIONS)) for v in by_count.values()])
        sds = np.concatenate([np.asarray(v, float).std(axis=1, ddof=1).ravel() for n, v in by_count.items() if n > 1]
                             or [np.array([np.nan])])
        shares = answer_shares(answers)
        per_action = tv(shares, people.shares)
        counts = sorted(by_count)
        rows[domain] = {**{str(k + 1): shares.mean(0)[k] for k in range(5)},
                        "mean": float(answers.mean()),
                        "TV": float(tv(shares.mean(0), people.pooled)), "worst TV": float(per_action.max()),
                        "TV real": float(tv(shares.mean(0), real[domain])) if domain in real else float("nan"),
                        "SD mean": float(np.nanmean(sds)), "SD median": float(np.nanmedian(sds)),
                        "raters": str(counts[0]) if len(counts) == 1 else f"{counts[0]}-{counts[-1]}"}
        tvs[domain] = pd.Series(per_action, index=list(ACTIONS))
    if not rows:
        return None
    shares = {str(k + 1): people.pooled[k] for k in range(5)}
    shares["mean"] = float(people.pooled @ np.arange(1, 6))
    rows["MannersDB, 3 raters"] = {**shares, "TV": 0.0, "worst TV": 0.0, "SD mean": people.sd_mean_3,
                                   "SD median": people.sd_median_3, "raters": "3"}
    rows["MannersDB, all raters"] = {**shares, "TV": 0.0, "worst TV": 0.0, "SD mean": people.sd_mean_all,
                                     "SD median": people.sd_median_all, "raters": "7-34"}
    return pd.DataFrame(rows).T, pd.DataFrame(tvs).T


def _with_rms(diff: pd.DataFrame) -> pd.DataFrame:
    diff = diff.copy()
    diff["RMS"] = (diff[list(ACTIONS)] ** 2).mean(axis=1) ** 0.5
    return diff


def norm_shift(table: pd.DataFrame) -> pd.DataFrame | None:
    """Per domain, the mean change of the norm model's scores when the same rendered
    scenes are judged with the domain's own norms instead of Home's: the part of
    the label difference that is the environment's, with the arrangement held fixed.
    None when a scene sidecar holds no SceneConfig (sidecars of other tools)."""
    import json

    from edd_sim.data.dataset import DatasetError
    from edd_sim.labels.features import scene_features, scene_terms
    from edd_sim.labels.norm_model import apply_modifiers, predict_raw
    from edd_sim.scene.scene_config import SceneConfig
    from edd_sim.scene.spec import get_spec

    home = get_spec("Home")
    rows = {}
    for domain, group in table.groupby("domain", sort=False):
        spec = get_spec(domain)
        raws, terms = [], []
        for path in group["scene_path"]:
            try:
                scene = json.loads(Path(path).read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise DatasetError(f"{path}: cannot read scene file: {exc}") from None
            if not isinstance(scene, dict) or "config" not in scene:
                return None
            config = SceneConfig.from_dict(scene["config"])
            raws.append(scene_features(config))
            terms.append(scene_terms(config))
        base = predict_raw(pd.DataFrame(raws))  # the home model on every scene at once; the norms per scene
        shifts = [apply_modifiers(b, r, terms_values=t,
                                  norms=spec.norms) - apply_modifiers(b, r, terms_values=t, norms=home.norms)
                  for b, r, t in zip(base, raws, terms)]
        rows[domain] = pd.Series(sum(shifts) / len(shifts), index=list(ACTIONS))
    return pd.DataFrame(rows).T


def render_text(summary: dict[str, pd.DataFrame]) -> str:
    def fmt(frame: pd.DataFrame, digits: int = 2) -> str:
        return frame.rename(columns=SHORT_ACTIONS).round(digits).to_string()

    parts = ["Images and raters per domain", summary["counts"].round(2).to_string(), "",
             "Mean score per action (1-5)", fmt(summary["means"]), "",
             "SD of the image means per action", fmt(summary["sds"])]
    if "vs_home" in summary:
        parts += ["", "Label difference from Home (domain mean - Home mean; RMS over actions)", fmt(summary["vs_home"])]
    if "norms_vs_home" in summary:
        parts += ["", "Norm shift from Home on the same scenes (own norms - Home norms, norm model)",
                  fmt(summary["norms_vs_home"])]
    if "answers" in summary:
        answers = summary["answers"].copy()
        for column in answers.columns.drop("raters"):
            answers[column] = answers[column].astype(float).round(3 if "TV" in column else 2)
        parts += ["", "Rater answers: share of answers 1-5 (nine actions pooled), mean answer, total-variation "
                  "distance to MannersDB's people (pooled; worst action) and to the real datasets' answers of the "
                  "domain (TV real), within-image SD (mean; median), raters per image. Office domains' norms differ "
                  "from Home's by design",
                  answers.to_string(), "",
                  "Answer shares' total-variation distance to MannersDB's, per action", fmt(summary["answers_tv"], 3)]
    return "\n".join(parts)
