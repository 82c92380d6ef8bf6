"""The calibration report: edd-sim's differences beside the paper's real-data ones, per training recipe.

``python -m learners.calibration OUT`` reads the finished trials of ``edd-sim sweep calibration --out OUT``
(``scenes/sweeps/calibration.yaml``: trials ``<recipe>_<run>[_s<seed>]``, any subset of them) and writes
``OUT/calibration.json`` (:mod:`edd_sim.results`) with the tables

- ``differences``: each of the paper's ablation differences (:data:`DIFFERENCES`: ``run - base`` on one
  metric, positive = worse than ``base``), the paper's value (its tables, mean over 5 folds on
  MannersDB+/OfficeDB) and, per recipe, edd-sim's paired difference with its 95 % interval
  (:func:`learners.claims.interval`: folds paired, the data seed as the unit where there are several,
  the folds otherwise) and the verdict against the paper (:func:`learners.claims.against_paper`), or
  ``not run`` where a recipe lacks one of the two runs; then the absolute RMSE of bbox EDD-CL, of the
  no-image floor and of the noise-free ceiling (:mod:`learners.references`, on EDD-CL's splits and order)
  and the fraction of the floor-to-ceiling gap EDD-CL and the single branch close;
- ``differences-by-domain``: the same differences on Home and on the pooled offices, where the paper's
  tables give them per domain;
- ``tally``: how many of each recipe's overall differences got each verdict;
- ``single-branch``: the single full-image branch under each recipe that ran it, the spec's ``full`` recipe
  (every block fine-tuned, single branch only) included: its RMSE and the fraction of the gap it closes.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from . import claims as C

CODE = ("edd_sim", "learners", "scenes", "assets")
RECIPES = {"demo": "demo recipe", "paper": "paper-like recipe"}  # the differences tables' columns
# the single-branch table's rows: the two recipes, and the paper's fine-tuning of every block (single branch only)
SINGLE_BRANCH = {**RECIPES, "full": "paper-like, every block fine-tuned"}
GAP_RUNS = ("edd-cl", "single-cl")  # the runs whose fraction of the floor-to-ceiling gap the report gives
NOT_RUN = "not run"
IGNORED = ("data", "cache", "workers", "threads")  # settings a trial's inputs set, not its condition


@dataclass(frozen=True)
class Difference:
    """``run - base`` on ``metric``; ``paper``: the paper's difference (overall, Home, pooled offices; None where
    its tables do not give one)."""
    key: str
    text: str
    run: str
    base: str
    metric: str
    paper: float
    home: float | None = None
    office: float | None = None


def _d(a: float, b: float) -> float:
    return round(a - b, 2)  # the paper's tables give two decimals


# The paper's tables (../shared/seeds/mind-the-context-edd-paper.tex): training regimes (overall only),
# decomposition strategies and domain orders (overall, Home, Office), each against bbox EDD with replay.
DIFFERENCES = (
    Difference("single-dual", "single - dual branch, CL (RMSE)", "single-cl", "edd-cl", "rmse", _d(0.79, 0.78)),
    Difference("ft-cl", "FT - CL (BWT)", "edd-ft", "edd-cl", "bwt", _d(0.08, 0.02)),
    Difference("joint-cl", "joint - CL (RMSE)", "edd-joint", "edd-cl", "rmse", _d(0.76, 0.78)),
    Difference("silhouette-bbox", "silhouette - bbox (RMSE)", "edd-sil-cl", "edd-cl", "rmse", _d(0.82, 0.78),
               _d(0.93, 0.88), _d(0.80, 0.76)),
    Difference("silhouette-bbox-bwt", "silhouette - bbox (BWT)", "edd-sil-cl", "edd-cl", "bwt", _d(0.04, 0.02),
               _d(0.04, 0.02), _d(0.04, 0.02)),
    Difference("closeup-bbox", "close-up - bbox (RMSE)", "edd-close-cl", "edd-cl", "rmse", _d(0.79, 0.78),
               _d(0.90, 0.88), _d(0.77, 0.76)),
    Difference("nodec-bbox", "no decomposition - bbox (RMSE)", "single-cl", "edd-cl", "rmse", _d(0.79, 0.78),
               _d(0.89, 0.88), _d(0.77, 0.76)),
    Difference("cup-default", "Complexity-up - Default (RMSE)", "edd-cl-cup", "edd-cl", "rmse", _d(0.80, 0.78),
               _d(0.84, 0.88), _d(0.79, 0.76)),
    Difference("cdown-default", "Complexity-down - Default (RMSE)", "edd-cl-cdown", "edd-cl", "rmse",
               _d(0.79, 0.78), _d(0.89, 0.88), _d(0.77, 0.76)),
    Difference("cona-default", "Contrast-A - Default (RMSE)", "edd-cl-cona", "edd-cl", "rmse", _d(0.80, 0.78),
               _d(0.93, 0.88), _d(0.77, 0.76)),
    Difference("conb-default", "Contrast-B - Default (RMSE)", "edd-cl-conb", "edd-cl", "rmse", _d(0.80, 0.78),
               _d(0.93, 0.88), _d(0.78, 0.76)),
)
PAPER_EDD_CL_RMSE = 0.78  # bbox EDD-CL overall, the base of every difference


# ---------------------------------------------------------------- the finished trials
def _comparable(config: dict) -> dict:
    config = {k: v for k, v in config.items() if k not in IGNORED}
    return yaml.safe_load(yaml.safe_dump(config, sort_keys=True))


def finished_trials(out: Path, spec: str | Path = "calibration") -> tuple[dict, list[str]]:
    """recipe -> run -> seed -> metrics.json of every finished trial under ``out/runs`` that the spec defines,
    with the settings the spec gives it; and the names of run folders left out (unfinished or stale)."""
    from .protocol import read_run_yaml
    from .sweep_spec import load_sweep

    sweep = load_sweep(spec)
    base = {}  # trial name without its seed -> (recipe, run, the settings the spec gives it)
    for t in sweep.trials:
        name = re.sub(r"_s\d+$", "", t.name) if t.seed is not None else t.name
        base[name] = (t.axes["recipe"], t.axes["run"], _comparable(t.config.to_dict()))
    found: dict = {}
    left_out = []
    for run in sorted((out / "runs").glob("*")) if (out / "runs").is_dir() else []:
        match = re.fullmatch(r"(.+?)(?:_s(\d+))?", run.name)
        name = match.group(1) if match.group(1) in base else run.name
        if name not in base or not (run / "metrics.json").exists():
            left_out.append(run.name)
            continue
        recipe, label, settings = base[name]
        if _comparable(read_run_yaml(run)["config"]) != settings:
            left_out.append(f"{run.name} (settings differ from the spec)")
            continue
        found.setdefault(recipe, {}).setdefault(label, {})[C.data_seed(run)] = (
            run, json.loads((run / "metrics.json").read_text()))
    return found, left_out


# ---------------------------------------------------------------- the statistics
def difference_row(runs: dict, diff: Difference, group: str = "overall") -> dict | None:
    """The interval of ``diff`` on ``group`` (:func:`learners.claims.interval`) from one recipe's runs
    (run -> seed -> (folder, metrics)), None where either run is missing."""
    if diff.run not in runs or diff.base not in runs:
        return None
    a = {s: m["summary"] for s, (_, m) in runs[diff.run].items()}
    b = {s: m["summary"] for s, (_, m) in runs[diff.base].items()}
    diffs = C.fold_differences(a, b, metric=diff.metric, group=group)
    if not any(diffs.values()):
        return None
    paper = {"overall": diff.paper, "home": diff.home, "office": diff.office}[group]
    row = C.interval(diffs, int(np.sign(paper)) if paper else +1)
    return {**row, "against": C.against_paper(row, paper)}


def _mean_text(values: list[float], digits: int = 3) -> str:
    values = [v for v in values if math.isfinite(v)]
    if not values:
        return "--"
    sd = np.std(values, ddof=1) if len(values) > 1 else math.nan
    return f"{np.mean(values):.{digits}f}" + (f" ({sd:.{digits}f})" if math.isfinite(sd) else "")


def _rmse_folds(summary: dict) -> list[float]:
    return [float("nan") if v is None else float(v) for v in summary["overall"]["rmse"]["folds"]]


def gap_folds(by_seed: dict, tables: dict) -> list[float]:
    """Per fold of every seed (seed -> (folder, metrics) of one run): the fraction of the floor-to-ceiling gap
    the run closes, against its own folds' floor and ceiling; [] on real data (no noise-free truth)."""
    from .references import LABELS, fraction_of_gap
    from .sweep_report import run_references

    out = []
    for run, metrics in by_seed.values():
        refs = run_references(run, tables)
        floor, ceiling = refs[LABELS["floor"]]["summary"], refs.get(LABELS["ceiling"])
        if ceiling is not None:
            out += [fraction_of_gap(v, f, c) for v, f, c in zip(
                _rmse_folds(metrics["summary"]), _rmse_folds(floor), _rmse_folds(ceiling["summary"]))]
    return out


def reference_rows(runs: dict, tables: dict) -> dict:
    """Per fold of every seed: the overall RMSE of EDD-CL, the floor and the ceiling, from one recipe's runs;
    {} without EDD-CL."""
    from .references import LABELS
    from .sweep_report import run_references

    if "edd-cl" not in runs:
        return {}
    out = {"rmse.edd-cl": [], "rmse.floor": [], "rmse.ceiling": []}
    for run, metrics in runs["edd-cl"].values():
        refs = run_references(run, tables)
        out["rmse.edd-cl"] += _rmse_folds(metrics["summary"])
        out["rmse.floor"] += _rmse_folds(refs[LABELS["floor"]]["summary"])
        if LABELS["ceiling"] in refs:  # real data: no noise-free truth
            out["rmse.ceiling"] += _rmse_folds(refs[LABELS["ceiling"]]["summary"])
    return out


def blocks_text(k: int) -> str:
    """Which MobileNetV2 blocks train when the first ``k`` are frozen."""
    from .frozen import BLOCKS

    if k >= BLOCKS:
        return f"none of {BLOCKS} (the head and LayerNorm)"
    return f"all {BLOCKS}" if k == 0 else f"the last {BLOCKS - k} (blocks {k}..{BLOCKS - 1})"


def single_branch(found: dict, gaps: dict) -> dict:
    """The ``single-branch`` table: per recipe that ran the single branch (:data:`SINGLE_BRANCH`), its training
    size and trained blocks (as its run recorded them), the single branch's RMSE and the fraction of the
    floor-to-ceiling gap it closes, beside EDD-CL's (``gaps``: recipe -> run -> :func:`gap_folds`)."""
    from edd_sim import results

    from .protocol import load_config

    rows = []
    for recipe, label in SINGLE_BRANCH.items():
        runs = found.get(recipe, {})
        if "single-cl" not in runs:
            continue
        cfg = load_config(next(iter(runs["single-cl"].values()))[0])
        rmse = [v for _, m in runs["single-cl"].values() for v in _rmse_folds(m["summary"])]
        shown = [_mean_text(gaps[recipe][run], 2) if run in runs else NOT_RUN for run in ("single-cl", "edd-cl")]
        rows.append([label, f"{cfg.size[1]}×{cfg.size[0]}", blocks_text(cfg.freeze_blocks), _mean_text(rmse),
                     *shown])
    return results.table(["recipe", "training size", "blocks fine-tuned", "single-CL RMSE",
                          "gap closed by single-CL", "gap closed by EDD-CL"], rows,
                         "The single full-image branch with replay (single-CL) under each recipe that ran it, on the "
                         "differences table's data and folds; mean (SD) over folds, the gap per fold as above.")


def cell(row: dict | None) -> tuple[str, str]:
    """(difference [interval], verdict) of a :func:`difference_row`, or ``not run`` twice."""
    if row is None:
        return NOT_RUN, NOT_RUN
    return C.interval_text(row), row["against"]


def unit_note(found: dict) -> str:
    """What the intervals' unit is, per recipe that ran."""
    parts = []
    for recipe, label in RECIPES.items():
        seeds = sorted({s for by_seed in found.get(recipe, {}).values() for s in by_seed}, key=str)
        if seeds:
            unit = "the seeds' fold means" if len(seeds) > 1 else "the folds (folds only: not independent)"
            parts.append(f"{label}: data seed{'s' if len(seeds) > 1 else ''} {', '.join(map(str, seeds))}, "
                         f"interval over {unit}")
    return "; ".join(parts)


def tables(found: dict) -> tuple[dict, dict]:
    """The ``differences`` and ``differences-by-domain`` tables and the values of :func:`write`."""
    from edd_sim import results

    columns = ["difference (positive: worse than bbox EDD-CL)", "paper (real data)"]
    for label in RECIPES.values():
        columns += [f"{label}: edd-sim [95 % interval]", f"{label}: against the paper"]
    rows, values = [], {}
    verdicts: dict[str, list[str]] = {recipe: [] for recipe in RECIPES}
    for diff in DIFFERENCES:
        row = [diff.text, f"{diff.paper:+.2f}"]
        for recipe in RECIPES:
            r = difference_row(found.get(recipe, {}), diff)
            text, verdict = cell(r)
            row += [text, verdict]
            verdicts[recipe].append(verdict)
            if r is not None:
                values[f"{recipe}.{diff.key}"] = f"{r['mean']:+.3f}"
                values[f"{recipe}.{diff.key}.verdict"] = r["against"]
        rows.append(row)
    references: dict = {}  # datasets and references, read once for every table
    refs = {recipe: reference_rows(found.get(recipe, {}), references) for recipe in RECIPES}
    gaps = {recipe: {run: gap_folds(found.get(recipe, {}).get(run, {}), references) for run in GAP_RUNS}
            for recipe in SINGLE_BRANCH}
    for recipe, by_run in gaps.items():
        for run, folds in by_run.items():
            if folds:
                values[f"{recipe}.gap.{run}"] = _mean_text(folds, 2).split(" ")[0]
    for key, text, paper in (("rmse.edd-cl", "bbox EDD-CL, RMSE", f"{PAPER_EDD_CL_RMSE:.2f}"),
                             ("rmse.floor", "no-image floor (train mean), RMSE", "--"),
                             ("rmse.ceiling", "noise-free ceiling (norm model), RMSE", "--"),
                             ("gap.edd-cl", "floor-to-ceiling gap closed by EDD-CL", "--"),
                             ("gap.single-cl", "floor-to-ceiling gap closed by single-CL", "--")):
        row = [text, paper]
        for recipe in RECIPES:
            if not refs[recipe]:
                row += [NOT_RUN, ""]
            elif key.startswith("gap."):
                row += [_mean_text(gaps[recipe][key.removeprefix("gap.")], 2), ""]
            else:
                shown = _mean_text(refs[recipe][key])
                row += [shown, ""]
                if shown != "--":
                    values[f"{recipe}.{key}"] = shown.split(" ")[0]
        rows.append(row)
    note = ("Each difference is run - bbox EDD-CL, paired fold by fold; mean (SD) over folds for the absolute "
            "rows. " + unit_note(found) + ".")
    by_domain_columns = ["difference", "metric"]
    for group in ("Home", "Office"):
        by_domain_columns += [f"{group}: paper"] + [f"{group}: {label}" for label in RECIPES.values()]
    by_domain = []
    for diff in DIFFERENCES:
        if diff.home is None:
            continue
        row = [diff.text, diff.metric.upper()]
        for group, paper in (("home", diff.home), ("office", diff.office)):
            row.append(f"{paper:+.2f}")
            for recipe in RECIPES:
                text, verdict = cell(difference_row(found.get(recipe, {}), diff, group))
                row.append(text if text == NOT_RUN else f"{text} ({verdict})")
        by_domain.append(row)
    out = {"differences": results.table(columns, rows, note),
           "differences-by-domain": results.table(by_domain_columns, by_domain, note),
           "tally": tally(verdicts, values), "single-branch": single_branch(found, gaps)}
    return out, values


VERDICTS = ("agrees", "same sign", "no difference detected", "opposite")


def tally(verdicts: dict[str, list[str]], values: dict) -> dict:
    """Per recipe, how many of its overall differences' ``verdicts`` (recipe -> one per :data:`DIFFERENCES`,
    :func:`cell`'s) are each verdict; adds the ``{recipe}.tally.*`` values."""
    from edd_sim import results

    rows = []
    for recipe, label in RECIPES.items():
        counts = [verdicts[recipe].count(v) for v in (*VERDICTS, NOT_RUN)]
        near = counts[0] + counts[1]
        rows.append([label, *counts, f"{near} of {len(verdicts[recipe])}"])
        values[f"{recipe}.tally.agrees-or-same-sign"] = str(near)
        values[f"{recipe}.tally.run"] = str(len(verdicts[recipe]) - counts[-1])
    return results.table(["recipe", *VERDICTS, NOT_RUN, "agrees or same sign"], rows,
                         f"Verdicts of the {len(DIFFERENCES)} overall differences above (the silhouette's RMSE and "
                         "BWT are two).")


def write(out: Path, command: str, spec: str | Path = "calibration") -> Path:
    """``out/calibration.json`` from the finished trials under ``out``; EddSimError where none is finished."""
    from edd_sim import results
    from edd_sim.errors import EddSimError

    recorder = results.start("calibration", code=CODE, command=command,
                             refresh=f"{command} && python scripts/figures.py record calibration "
                                     f"{out}/calibration.json")
    found, left_out = finished_trials(out, spec)
    if not found:
        raise EddSimError(f"{out}/runs: no finished trial of the calibration sweep "
                          f"(run: edd-sim sweep calibration --out {out})")
    shown, values = tables(found)
    values["trials"] = str(sum(len(by_seed) for runs in found.values() for by_seed in runs.values()))
    if left_out:
        values["left out"] = ", ".join(left_out)
    return recorder.write(out / "calibration.json", shown, values)


def main(argv: list[str] | None = None) -> int:
    from edd_sim.errors import EddSimError

    parser = argparse.ArgumentParser(prog="python -m learners.calibration", description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="the calibration sweep's output folder (edd-sim sweep --out)")
    parser.add_argument("--sweep", default=None, help="the sweep command the trials came from, for the results "
                        "file's provenance (default: edd-sim sweep calibration --out OUT)")
    parser.add_argument("--spec", default="calibration", help="the sweep spec (default: the shipped calibration)")
    args = parser.parse_args(argv)
    sweep = args.sweep or f"edd-sim sweep calibration --out {args.out}"
    command = f"{sweep} && python -m learners.calibration {args.out}"
    try:
        path = write(args.out, command, args.spec)
    except (EddSimError, OSError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
