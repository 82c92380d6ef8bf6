"""``OUT/results.md`` of a sweep over several rendered datasets (data seeds): the paper's tables, pooled.

:func:`learners.sweep_report.write_results` calls :func:`write_report` when the trials carry data seeds
(``edd-sim sweep claims --data-seeds 11,12,13``). A *condition* is a trial without its seed (``edd-cl``
on seeds 11, 12 and 13); its cells are mean (SD) over all its seed-folds. The file holds, where the
sweep has the runs for them:

- every condition in the paper's layout (Overall / Home / Office x RMSE, PCC, CCC, BWT) with the no-image
  floor and the noise-free ceiling (``results.csv``);
- the method comparison (the paper's Table III layout: overall RMSE, PCC, CCC, BWT; ``comparison.csv``);
- the ablations in the paper's layout, each with the floor and the ceiling: dual vs single branch, bbox
  vs silhouette, CL vs FT vs joint, domain orders, training recipes;
- the claims (:data:`learners.claims.ALL_CLAIMS`): the paired difference, its 95 % t-interval over the
  seeds, the verdict and the minimum detectable difference (:func:`learners.claims.interval`;
  ``claims.csv``), and ``claims.png``: each interval around 0.

The floor and ceiling are computed per seed on the splits of the first condition (``edd-cl``: the
Default order; the floor depends on the order) and pooled the same way.
"""

from __future__ import annotations

from pathlib import Path

import pandas as pd

from . import claims as C
from . import metrics as M

COMPARISON = {"edd-cl": "ER (edd-cl)", "edd-ft": "FT (edd-ft)", "edd-joint": "joint (edd-joint)",
              **{run: f"{name} ({run})" for run, name in C.METHODS.items()}}
ABLATIONS = {
    "Dual vs single branch": ("edd-cl", "single-cl"),
    "Bbox vs silhouette decomposition": ("edd-cl", "edd-sil-cl"),
    "CL vs FT vs joint": ("edd-cl", "edd-ft", "edd-joint"),
    "Domain orders (Default vs Complexity-up)": ("edd-cl", "edd-cl-cup"),
    "Training recipe (demo vs the paper's text vs its released code)": ("edd-cl", "edd-cl-text", "edd-cl-code"),
}


def pooled(by_seed: dict) -> dict:
    """One ``summary`` from several seeds' (seed -> metrics.json ``summary``): every group and metric's
    folds of all seeds, their mean and SD (ddof 1) as :func:`learners.metrics.summarise` writes them."""
    first = next(iter(by_seed.values()))
    out = {}
    for group, metrics in first.items():
        out[group] = {}
        for metric in metrics:
            folds = [x for s in by_seed.values() for x in s[group][metric]["folds"]]
            mean, sd = M.mean_sd([float("nan") if x is None else x for x in folds])
            out[group][metric] = {"mean": None if mean != mean else mean, "sd": None if sd != sd else sd,
                                  "folds": folds}
    return out


def claims_rows(conditions: dict, claims=C.ALL_CLAIMS) -> list[dict]:
    """One row per claim whose run and base are both among ``conditions`` (name -> seed -> summary)."""
    rows = []
    for claim in claims:
        if claim.run not in conditions or claim.base not in conditions:
            continue
        runs, bases = conditions[claim.run], conditions[claim.base]
        diffs = C.fold_differences(runs, bases, metric=claim.metric)
        value = {name: pooled(by_seed)["overall"][claim.metric]["mean"] for name, by_seed in
                 ((claim.run, runs), (claim.base, bases))}
        rows.append({"claim": claim.text, "run": claim.run, "base": claim.base, "metric": claim.metric,
                     "expected": claim.expected, "run_value": value[claim.run], "base_value": value[claim.base],
                     **C.interval(diffs, claim.expected)})
    return rows


def write_report(conditions: dict, references: dict, out: Path) -> dict:
    """Write results.md, results.csv, comparison.csv, claims.csv and claims.png under ``out``.

    ``conditions``: name -> seed -> metrics.json ``summary``; ``references``: row label (floor, ceiling)
    -> seed -> summary. Returns {name: path} of what was written."""
    from edd_sim.io import atomic_write, markdown_table
    from viz.plots import claims_plot

    from .protocol import write_csv

    seeds = sorted({s for by_seed in conditions.values() for s in by_seed}, key=str)
    refs = {label: pooled(by_seed) for label, by_seed in references.items()}
    summaries = {name: pooled(by_seed) for name, by_seed in conditions.items()}
    n_folds = {len(next(iter(s.values()))["overall"]["rmse"]["folds"]) for s in conditions.values()}

    def table(frame):
        return markdown_table(frame.columns, frame.to_numpy()) + "\n"

    text = [f"Pooled over data seeds {', '.join(map(str, seeds))} ({'/'.join(map(str, sorted(n_folds)))} folds "
            "each): every cell is mean (SD) over all seed-folds; RMSE and BWT lower is better. The floor and the "
            "ceiling are on each seed's splits (the first run's order).\n"]
    every = M.paper_table({**summaries, **refs})
    written = {"results": out / "results.md", "results.csv": out / "results.csv"}
    write_csv(out / "results.csv", every)
    text += ["## Every run\n", table(every)]
    methods = {label: summaries[run] for run, label in COMPARISON.items() if run in summaries}
    if len(methods) > 1:
        comparison = M.comparison_table({**methods, **refs})
        write_csv(out / "comparison.csv", comparison)
        written["comparison.csv"] = out / "comparison.csv"
        text += ["## Method comparison (the paper's Table III layout; overall)\n", table(comparison)]
    for title, names in ABLATIONS.items():
        present = [n for n in names if n in summaries]
        if len(present) > 1:
            text += [f"## Ablation: {title}\n", table(M.paper_table({**{n: summaries[n] for n in present}, **refs}))]
    rows = claims_rows(conditions)
    if rows:
        frame = pd.DataFrame(rows)
        write_csv(out / "claims.csv", frame)
        shown = pd.DataFrame([[r["claim"], r["run"], r["metric"].upper(), f"{r['run_value']:.3f}",
                               f"{r['base_value']:.3f}", C.interval_text(r),
                               f"{r['mde']:.3f}" if r["mde"] == r["mde"] else "--", r["verdict"], C.unit_text(r)]
                              for r in rows],
                             columns=["claim", "run", "metric", "run value", "edd-cl value",
                                      "difference [95 % CI]", "MDE", "verdict", "unit"])
        claims_plot(frame, out / "claims.png")
        written.update({"claims.csv": out / "claims.csv", "claims.png": out / "claims.png"})
        text += ["## The claims\n",
                 "Difference = run - edd-cl, paired fold by fold; per seed the mean over its folds, then the 95 % "
                 "t-interval over the seeds' means (df = seeds - 1). *holds*: the interval is on the claim's side "
                 "of 0; *reversed*: on the other side; otherwise no difference was detected at this power. MDE: "
                 "the difference this design detects with 80 % power (two-sided 5 %). Why the seed is the unit: "
                 "docs/claims.md.\n", table(shown), "![each claim's interval](claims.png)\n"]
    atomic_write(out / "results.md", "\n".join(text).encode())
    return written
