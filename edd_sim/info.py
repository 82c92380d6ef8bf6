"""``edd-sim info``: what is in a dataset, and how far each domain's norms are from Home's."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from .constants import ACTIONS

SHORT = {a: a.replace("Carry ", "").replace("Starting a conversation", "Conversation").replace("Vaccum Cleaning", "Vacuum")
         .replace("Mopping the Floor", "Mopping") for a in ACTIONS}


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
    return out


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

    from .dataset import DatasetError
    from .norm_model import expected_scores
    from .scene_config import SceneConfig
    from .spec import get_spec

    home = get_spec("Home")
    rows = {}
    for domain, group in table.groupby("domain", sort=False):
        spec = get_spec(domain)
        shifts = []
        for path in group["scene_path"]:
            try:
                scene = json.loads(Path(path).read_text())
            except (OSError, json.JSONDecodeError) as exc:
                raise DatasetError(f"{path}: cannot read scene file: {exc}") from None
            if not isinstance(scene, dict) or "config" not in scene:
                return None
            config = SceneConfig.from_dict(scene["config"])
            shifts.append(expected_scores(config, spec) - expected_scores(config, home))
        rows[domain] = pd.Series(sum(shifts) / len(shifts), index=list(ACTIONS))
    return pd.DataFrame(rows).T


def render_text(summary: dict[str, pd.DataFrame]) -> str:
    def fmt(frame: pd.DataFrame, digits: int = 2) -> str:
        return frame.rename(columns=SHORT).round(digits).to_string()

    parts = ["Images and raters per domain", summary["counts"].round(2).to_string(), "",
             "Mean score per action (1-5)", fmt(summary["means"]), "",
             "SD of the image means per action", fmt(summary["sds"])]
    if "vs_home" in summary:
        parts += ["", "Label difference from Home (domain mean - Home mean; RMS over actions)", fmt(summary["vs_home"])]
    if "norms_vs_home" in summary:
        parts += ["", "Norm shift from Home on the same scenes (own norms - Home norms, norm model)",
                  fmt(summary["norms_vs_home"])]
    return "\n".join(parts)
