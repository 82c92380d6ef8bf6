"""Verdicts on paired comparisons over several rendered datasets: a t-interval with seeds as the unit.

A comparison is ``run - base`` on one metric (say overall RMSE), where both were trained on the same
datasets (data seeds) and, within a dataset, on the same folds. Each fold gives one paired
difference (the same test images for both runs). The statistic:

1. per data seed, the mean over its folds of the paired per-fold differences;
2. over the seeds' means: their mean, SD (ddof 1) and the 95 % t-interval
   ``mean ± t_{0.975, n-1} · SD / sqrt(n)`` (``scipy.stats.t``), n = number of seeds;
3. the verdict from the interval and the direction the claim expects (``expected``: +1 when the claim says
   ``run - base`` is positive, -1 when negative): **holds** (the interval is on the expected side of 0),
   **reversed** (on the other side), or **no difference detected at this power** (it covers 0);
4. the minimum detectable difference of the design: the true difference a two-sided 5 % test on these n
   units finds with 80 % power, ``(t_{0.975, n-1} + t_{0.8, n-1}) · SD / sqrt(n)``.

**Why the seed is the unit.** The folds of one dataset are not independent samples: they split the same
images (each image is a training image in four folds and a test image in one), the same rendered rooms
and the same simulated raters, so their differences move together and the fold-to-fold SD understates how
much a difference would change on another dataset. Independently rendered datasets (other scene seeds,
other rooms, people and raters) are independent replications, so the seed means are independent draws and
the t-interval over them is valid; averaging the folds first removes the split-to-split noise within a
dataset. The price is few units (3 seeds: 2 degrees of freedom, t = 4.30), which the minimum detectable
difference makes visible.

With one seed there is no between-dataset replication: the interval falls back to the folds as the unit,
flagged ``folds only: not independent`` (too narrow, and only about that one dataset).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from edd_sim.errors import EddSimError

LEVEL, POWER = 0.95, 0.80
NO_DIFFERENCE = "no difference detected at this power"
FOLDS_ONLY = "folds only: not independent"
LOWER_IS_BETTER = {"rmse": True, "bwt": True, "pcc": False, "ccc": False}


@dataclass(frozen=True)
class Claim:
    """``run - base`` on ``metric`` (overall group) is expected to have the sign ``expected`` (+1 / -1);
    ``paper`` is the same difference in the paper's real-data tables (mean over its 5 folds), where it has one."""
    run: str
    text: str
    metric: str
    expected: int
    base: str = "edd-cl"
    paper: float | None = None


# The paper's claims tested by the demo's six runs (edd_sim/demo.py RUNS), each against edd-cl, with the paper's
# own difference on MannersDB+/OfficeDB: its ablation tables (dual/single x CL/FT/joint, decompositions, orders).
CLAIMS = (
    Claim("edd-ft", "CL vs FT: replay reduces forgetting (BWT)", "bwt", +1, paper=0.08 - 0.02),
    Claim("edd-joint", "joint training is the upper bound (RMSE)", "rmse", -1, paper=0.76 - 0.78),
    Claim("single-cl", "dual vs single branch (RMSE)", "rmse", +1, paper=0.79 - 0.78),
    Claim("edd-sil-cl", "bbox vs silhouette decomposition (RMSE)", "rmse", +1, paper=0.82 - 0.78),
    Claim("edd-cl-cup", "order: Default vs Complexity-up (RMSE)", "rmse", +1, paper=0.80 - 0.78),
)
METHODS = {"derpp": "DER++", "ewc": "EWC", "lwf": "LwF", "duca": "DUCA", "darepp": "DARE++", "fedlgr": "FedLGR"}
# The paper's Table III: EDD (ER here) beats every baseline; each method against edd-cl on RMSE and BWT.
METHOD_CLAIMS = tuple(Claim(run, f"ER vs {name} ({metric.upper()})", metric, +1)
                      for run, name in METHODS.items() for metric in ("rmse", "bwt"))
# The demo's recipe against the paper's text and its released code (edd-cl under each).
RECIPE_CLAIMS = (
    Claim("edd-cl-text", "demo recipe vs the paper's text recipe (RMSE)", "rmse", +1),
    Claim("edd-cl-code", "demo recipe vs the paper's released-code recipe (RMSE)", "rmse", +1),
)
ALL_CLAIMS = CLAIMS + METHOD_CLAIMS + RECIPE_CLAIMS


def better_sign(metric: str) -> int:
    """The sign of ``run - base`` when ``base`` is the better run on ``metric``."""
    return +1 if LOWER_IS_BETTER[metric] else -1


def seed_means(by_seed: dict) -> dict:
    """Per seed, the mean of its per-fold differences (seeds with none are left out)."""
    return {seed: float(np.mean(diffs)) for seed, diffs in by_seed.items() if len(diffs)}


def interval(by_seed: dict, expected: int, *, level: float = LEVEL, power: float = POWER) -> dict:
    """The t-interval, verdict and minimum detectable difference of the paired per-fold differences
    ``by_seed`` (seed -> the finite fold differences of that seed's dataset, as :func:`fold_differences`
    gives them); see the module docstring.

    Returns mean, low, high, sd (of the units), n, unit ("seed" or "fold"), df, mde, verdict and note."""
    from scipy import stats

    means = seed_means(by_seed)
    if len(means) >= 2:
        units, unit, note = np.array(list(means.values())), "seed", ""
    else:
        units, unit, note = np.asarray([x for diffs in by_seed.values() for x in diffs], float), "fold", FOLDS_ONLY
    n = len(units)
    mean = float(units.mean()) if n else math.nan
    if n < 2:
        return {"mean": mean, "low": math.nan, "high": math.nan, "sd": math.nan, "n": n, "unit": unit, "df": 0,
                "mde": math.nan, "verdict": NO_DIFFERENCE, "note": (note + "; " if note else "") + "one unit: no interval"}
    df, sd = n - 1, float(units.std(ddof=1))
    se = sd / math.sqrt(n)
    half = float(stats.t.ppf(0.5 + level / 2, df)) * se
    mde = (float(stats.t.ppf(0.5 + level / 2, df)) + float(stats.t.ppf(power, df))) * se
    low, high = mean - half, mean + half
    return {"mean": mean, "low": low, "high": high, "sd": sd, "n": n, "unit": unit, "df": df, "mde": mde,
            "verdict": verdict(low, high, expected), "note": note}


def verdict(low: float, high: float, expected: int) -> str:
    """holds / reversed / no difference detected at this power, from the interval [low, high]."""
    if not (math.isfinite(low) and math.isfinite(high)):
        return NO_DIFFERENCE
    sign = +1 if low > 0 else -1 if high < 0 else 0
    return NO_DIFFERENCE if sign == 0 else "holds" if sign == expected else "reversed"


def against_paper(row: dict, paper: float | None) -> str:
    """How an interval (:func:`interval`) compares with the paper's difference: *agrees* (the same sign and the
    paper's value inside the interval), *no difference detected* (the interval covers 0 otherwise), *same sign*
    or *opposite* (the interval is on one side of 0); ``--`` where the paper has no such figure."""
    if paper is None or not (math.isfinite(row["low"]) and math.isfinite(row["high"])):
        return "--"
    inside = row["low"] <= paper <= row["high"]
    if inside and np.sign(row["mean"]) == np.sign(paper):
        return "agrees"
    if row["low"] <= 0 <= row["high"]:
        return "no difference detected"
    return "same sign" if np.sign(row["mean"]) == np.sign(paper) else "opposite"


def fold_differences(runs: dict, bases: dict, *, metric: str, group: str = "overall") -> dict:
    """seed -> the finite per-fold ``run - base`` of ``metric`` (a fold where either run has no value, a
    constant prediction's PCC say, is left out); ``runs`` / ``bases``: seed -> a metrics.json's ``summary``
    part, both on the same folds of that seed's dataset (seeds in only one are skipped)."""
    out = {}
    for seed in runs:
        if seed not in bases:
            continue
        a, b = (np.array([np.nan if x is None else x for x in s[group][metric]["folds"]], float)
                for s in (runs[seed], bases[seed]))
        if len(a) != len(b):
            raise EddSimError(f"data seed {seed}: paired differences need the same folds ({len(a)} vs {len(b)})")
        d = a - b
        out[seed] = [float(x) for x in d[np.isfinite(d)]]
    return out


def interval_text(row: dict, digits: int = 3) -> str:
    """``+0.012 [+0.004, +0.020]`` (mean and interval), or the mean alone where there is no interval."""
    if not math.isfinite(row["low"]):
        return f"{row['mean']:+.{digits}f}" if math.isfinite(row["mean"]) else "--"
    return f"{row['mean']:+.{digits}f} [{row['low']:+.{digits}f}, {row['high']:+.{digits}f}]"


def unit_text(row: dict) -> str:
    """``3 seeds`` or ``2 folds (folds only: not independent)``."""
    return f"{row['n']} {row['unit']}{'s' if row['n'] != 1 else ''}" + (f" ({row['note']})" if row["note"] else "")


# ---------------------------------------------------------------- run folders
def data_seed(run):
    """The data seed of a run: ``seed`` of the rendered dataset's manifest.json, the dataset that
    config.yaml's ``config.data`` names; the dataset path itself where there is no manifest (real data)."""
    import json
    from pathlib import Path

    from .protocol import read_run_yaml

    data = Path(read_run_yaml(run)["config"]["data"])
    for manifest in sorted(data.glob("*/manifest.json")):
        try:
            return int(json.loads(manifest.read_text())["seed"])
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return str(data)


def condition_key(run) -> str:
    """What a run trained, apart from its data: config.yaml's settings without data, cache, workers and
    threads (runs of one condition on several seeds share it)."""
    import json

    from .protocol import read_run_yaml

    config = {k: v for k, v in read_run_yaml(run)["config"].items() if k not in ("data", "cache", "workers", "threads")}
    return json.dumps(config, sort_keys=True)
