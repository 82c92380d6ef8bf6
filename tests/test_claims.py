"""The claims' statistics (learners/claims.py), the sweep over data seeds and its pooled report (issue 26).

The interval and the minimum detectable difference are checked against values worked out by hand (only the
t quantiles from scipy); the grouping by data seed on real tiny runs of two rendered datasets."""

from __future__ import annotations

import importlib.util
import json
import math
import re
import subprocess
import sys
import textwrap
import types
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from learners import claims as C
from learners.sweep_spec import SweepError, load_sweep

ROOT = Path(__file__).resolve().parents[1]
DOMAINS = ["Home", "BigOffice-2"]


# ---------------------------------------------------------------- statistics
def test_interval_is_a_t_interval_over_the_seeds_means():
    by_seed = {11: [0.1, 0.3], 12: [0.2, 0.4], 13: [0.6, 0.8]}  # seed means 0.2, 0.3, 0.7
    r = C.interval(by_seed, expected=+1)
    sd = math.sqrt(((0.2 - 0.4) ** 2 + (0.3 - 0.4) ** 2 + (0.7 - 0.4) ** 2) / 2)  # sqrt(0.07)
    half = stats.t.ppf(0.975, 2) * sd / math.sqrt(3)  # t = 4.3027
    assert (r["n"], r["unit"], r["df"], r["note"]) == (3, "seed", 2, "")
    assert r["mean"] == pytest.approx(0.4) and r["sd"] == pytest.approx(sd)
    assert (r["low"], r["high"]) == (pytest.approx(0.4 - half), pytest.approx(0.4 + half))
    assert r["low"] == pytest.approx(-0.2572, abs=1e-4) and r["verdict"] == C.NO_DIFFERENCE
    assert r["mde"] == pytest.approx((4.302653 + 1.060660) * sd / math.sqrt(3), rel=1e-5)  # t_.975,2 + t_.8,2
    assert r["mde"] == pytest.approx(0.8193, abs=1e-4)


def test_verdict_follows_the_intervals_side_and_the_claims_direction():
    tight = {1: [0.10, 0.12], 2: [0.11, 0.13], 3: [0.12, 0.10]}  # means 0.11, 0.12, 0.11: clearly > 0
    assert C.interval(tight, expected=+1)["verdict"] == "holds"
    assert C.interval(tight, expected=-1)["verdict"] == "reversed"
    negative = {s: [-x for x in d] for s, d in tight.items()}
    assert C.interval(negative, expected=-1)["verdict"] == "holds"
    assert C.verdict(-0.1, 0.1, +1) == C.NO_DIFFERENCE and C.verdict(float("nan"), 1, +1) == C.NO_DIFFERENCE
    assert (C.better_sign("rmse"), C.better_sign("bwt"), C.better_sign("pcc")) == (1, 1, -1)


def test_one_seed_falls_back_to_folds_and_says_so():
    r = C.interval({11: [0.1, 0.2, 0.3, 0.2, 0.2]}, expected=+1)
    sd = np.std([0.1, 0.2, 0.3, 0.2, 0.2], ddof=1)
    assert (r["unit"], r["n"], r["df"], r["note"]) == ("fold", 5, 4, C.FOLDS_ONLY)
    assert r["low"] == pytest.approx(0.2 - stats.t.ppf(0.975, 4) * sd / math.sqrt(5))
    assert C.unit_text(r) == "5 folds (folds only: not independent)"
    single = C.interval({11: [0.3]}, expected=+1)
    assert math.isnan(single["low"]) and single["verdict"] == C.NO_DIFFERENCE and "one unit" in single["note"]


def test_fold_differences_pair_folds_and_leave_out_folds_without_a_value():
    def summary(folds):
        return {"overall": {"pcc": {"folds": folds}}}

    runs = {11: summary([0.5, None, 0.7]), 12: summary([0.4, 0.6, 0.8]), 13: summary([0.1])}
    bases = {11: summary([0.4, 0.5, float("nan")]), 12: summary([0.5, 0.5, 0.5])}
    diffs = C.fold_differences(runs, bases, metric="pcc")  # seed 13 has no base: left out
    assert list(diffs) == [11, 12] and diffs[11] == [pytest.approx(0.1)]
    assert diffs[12] == [pytest.approx(-0.1), pytest.approx(0.1), pytest.approx(0.3)]
    assert C.seed_means(diffs) == {11: pytest.approx(0.1), 12: pytest.approx(0.1)}
    with pytest.raises(ValueError, match="same folds"):
        C.fold_differences({11: summary([0.1, 0.2])}, {11: summary([0.1])}, metric="pcc")


# ---------------------------------------------------------------- the spec
def test_against_the_paper_compares_the_interval_with_the_papers_difference():
    row = {"mean": 0.03, "low": 0.01, "high": 0.05}
    assert C.against_paper(row, 0.04) == "agrees"
    assert C.against_paper(row, 0.10) == "same sign"
    assert C.against_paper({"mean": -0.03, "low": -0.05, "high": -0.01}, 0.04) == "opposite"
    assert C.against_paper({"mean": -0.002, "low": -0.010, "high": 0.006}, 0.04) == "no difference detected"
    assert C.against_paper(row, None) == "--" and C.against_paper({**row, "low": float("nan")}, 0.04) == "--"
    assert {c.run: round(c.paper, 2) for c in C.CLAIMS} == {"edd-ft": 0.06, "edd-joint": -0.02, "single-cl": 0.01,
                                                         "edd-sil-cl": 0.04, "edd-cl-cup": 0.02}


def test_claims_spec_is_the_demos_runs_and_the_methods_on_three_seeds():
    sweep = load_sweep("claims")
    assert sweep.seeds == (11, 12, 13) and len(sweep.trials) == 14 * 3
    trials = {t.name: t for t in sweep.trials}
    cl, cup, text, code = (trials[f"{n}_s12"].config for n in ("edd-cl", "edd-cl-cup", "edd-cl-text", "edd-cl-code"))
    assert (cl.folds, cl.size, cl.weights, cl.freeze_blocks, cl.threads) == (5, (72, 128), "sim", 19, 1)
    assert (cl.lr, cl.epochs, cl.patience, cl.min_delta, cl.buffer) == (0.0003, 30, 10, 0.0, 300)  # the demo's
    assert (text.lr, text.epochs, text.patience, text.min_delta, text.buffer, text.method) == (
        0.003, 60, 15, 0.003, 60, "er")  # the paper's text (recipes.yaml's text block)
    assert (code.min_delta, code.method_options) == (0.001, {"refill": "full", "mix": "domain"})
    assert cup.order == "complexity-up" and trials["edd-sil-cl_s11"].config.strategy == "silhouette"
    from edd_sim.demo import RUNS

    for name, (arch, regime, strategy, order) in RUNS.items():  # the demo's six runs, as the demo runs them
        c = trials[f"{name}_s13"].config
        assert (c.arch, c.regime, c.strategy, c.order) == (arch, regime, strategy, order), name
    assert {trials[f"{m}_s11"].config.method for m in C.METHODS} == set(C.METHODS)
    assert trials["edd-cl_s11"].axes == {"run": "edd-cl", "data_seed": "11"} and trials["edd-cl_s11"].seed == 11
    two = load_sweep("claims", data_seeds=[1, 2])
    assert two.seeds == (1, 2) and "seed" not in two.generate and two.trials[-1].name == "edd-cl-code_s2"
    with pytest.raises(SweepError, match="--data-seeds: .* gives a dataset path"):
        load_sweep("demo", data="some/data", data_seeds=[1])


def test_spec_seeds_are_checked(tmp_path):
    for body, expected in {"{per_domain: 3, seeds: [1, 1]}": "distinct integers",
                           "{per_domain: 3, seeds: [a]}": "distinct integers",
                           "{per_domain: 3, seed: 1, seeds: [2]}": "seed or seeds, not both"}.items():
        spec = tmp_path / "s.yaml"
        spec.write_text(f"data: {{generate: {body}}}\ngrid: {{regime: [cl]}}\n")
        with pytest.raises(SweepError, match=expected):
            load_sweep(spec)


def test_cli_data_seeds_errors_are_one_line():
    from typer.testing import CliRunner

    from edd_sim.cli import app

    from .fixtures import cli_error

    for value, expected in (("11,x", "comma-separated integers"), ("3,3", "distinct"), ("-1", "distinct")):
        line = cli_error(CliRunner(), app, ["sweep", "claims", "--data-seeds", value, "--dry-run"])
        assert line.startswith("error: --data-seeds") and expected in line, line


# ---------------------------------------------------------------- real tiny runs on two datasets
@pytest.fixture(scope="module")
def two_seeds(tmp_path_factory):
    """Runs cl and ft on two rendered datasets (seeds 5 and 6; 2 domains x 6 scenes), 2 folds each, named as
    a sweep over data seeds names them: OUT/runs/<run>_s<seed>."""
    pytest.importorskip("torch")
    from edd_sim.data.generate import generate
    from learners.runner import run_experiment

    from .fixtures import tiny_run_config

    out = tmp_path_factory.mktemp("claims")
    runs = {}
    for seed in (5, 6):
        generate(DOMAINS, 6, seed=seed, out=out / f"data-s{seed}", width=64, height=36, progress=False)
        for name, regime in (("edd-cl", "cl"), ("edd-ft", "ft")):
            cfg = tiny_run_config(out / f"data-s{seed}", regime=regime, domains=tuple(DOMAINS), cache=str(out / f"cache-s{seed}"))
            runs[name, seed] = run_experiment(cfg, out / "runs" / f"{name}_s{seed}", progress=False, log=lambda *_: 0)
    return out, runs


def _folds(run: Path, metric: str) -> np.ndarray:
    return np.array(json.loads((run / "metrics.json").read_text())["summary"]["overall"][metric]["folds"], float)


def test_runs_are_grouped_by_their_data_seed_and_condition(two_seeds):
    _, runs = two_seeds
    assert [C.data_seed(runs["edd-cl", s]) for s in (5, 6)] == [5, 6]  # from config.yaml's data -> manifest
    assert C.condition_key(runs["edd-cl", 5]) == C.condition_key(runs["edd-cl", 6])
    assert C.condition_key(runs["edd-cl", 5]) != C.condition_key(runs["edd-ft", 5])


def test_table_versus_prints_the_interval_over_seeds(two_seeds):
    from typer.testing import CliRunner

    from edd_sim.cli import app

    from .fixtures import cli_error

    _, runs = two_seeds
    runner = CliRunner()
    args = ["table", *(str(runs[k]) for k in sorted(runs)), "--references", "none",
            "--versus", str(runs["edd-cl", 5]), "--versus", str(runs["edd-cl", 6])]
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    diff = [np.mean(_folds(runs["edd-ft", s], "bwt") - _folds(runs["edd-cl", s], "bwt")) for s in (5, 6)]
    line = next(line for line in res.output.splitlines() if "edd-ft - edd-cl" in line and "BWT" in line)
    assert f"{np.mean(diff):+.3f}" in line and "2 seeds" in line, line
    half = stats.t.ppf(0.975, 1) * np.std(diff, ddof=1) / math.sqrt(2)
    assert f"[{np.mean(diff) - half:+.3f}, {np.mean(diff) + half:+.3f}]" in line, line
    one = runner.invoke(app, ["table", str(runs["edd-ft", 5]), "--references", "none", "--versus", str(runs["edd-cl", 5])])
    assert one.exit_code == 0 and "folds only: not independent" in one.output, one.output
    same = cli_error(runner, app, ["table", str(runs["edd-ft", 5]), "--versus", str(runs["edd-cl", 5]),
                                   "--versus", str(runs["edd-ft", 5])])
    assert "same data seed (5)" in same
    missing = cli_error(runner, app, ["table", str(runs["edd-ft", 6]), "--versus", str(runs["edd-cl", 5])])
    assert "no run on the data seed" in missing and "(6)" in missing


def test_pooled_report_has_the_tables_and_the_claims(two_seeds, tmp_path):
    from learners.sweep_report import write_results

    _, runs = two_seeds
    done = [types.SimpleNamespace(name=f"{n}_s{s}", seed=s, axes={"run": n, "data_seed": str(s)},
                                  config=types.SimpleNamespace(regime="cl" if n == "edd-cl" else "ft"))
            for (n, s) in sorted(runs)]
    written = write_results(done, {t.name: runs[t.axes["run"], t.seed] for t in done}, tmp_path)
    text = written["results"].read_text()
    for heading in ("## Every run", "## Method comparison", "## Ablation: CL vs FT vs joint", "## The claims"):
        assert heading in text, heading
    pooled = np.concatenate([_folds(runs["edd-cl", s], "rmse") for s in (5, 6)])
    assert f"| edd-cl | {pooled.mean():.2f} ({pooled.std(ddof=1):.2f}) |" in text
    assert "train mean (no image)" in text and "norm model (noise-free truth)" in text
    claims = pd.read_csv(written["claims.csv"])
    assert list(claims["run"]) == ["edd-ft"] and claims["unit"].iloc[0] == "seed" and claims["n"].iloc[0] == 2
    diff = [np.mean(_folds(runs["edd-ft", s], "bwt") - _folds(runs["edd-cl", s], "bwt")) for s in (5, 6)]
    assert claims["mean"].iloc[0] == pytest.approx(np.mean(diff))
    assert re.search(r"\| CL vs FT: replay reduces forgetting \(BWT\) \| edd-ft \| BWT \|", text)
    assert written["claims.png"].stat().st_size > 1000


# ---------------------------------------------------------------- end to end on Ray
@pytest.mark.slow
@pytest.mark.skipif(importlib.util.find_spec("ray") is None, reason="Ray is not installed")
def test_sweep_over_data_seeds_end_to_end(tmp_path):
    """``edd-sim sweep SPEC --data-seeds 5,6``: two rendered datasets, 2 trials x 2 folds on each, the pooled
    report; ``table --versus`` on its runs prints the interval results.md holds."""
    spec = tmp_path / "spec.yaml"
    spec.write_text(textwrap.dedent(f"""
        name: tiny-claims
        data: {{generate: {{domains: {DOMAINS}, per_domain: 6, seed: 0, size: 64x36}}}}
        fixed: {{domains: {DOMAINS}, folds: 2, epochs: 1, size: 32x18, weights: none, precise_bn: "off", workers: 1}}
        grid:
          run: [{{label: edd-cl, regime: cl}}, {{label: edd-ft, regime: ft}}]
        resources: {{cpu: 1}}
    """))
    out = tmp_path / "out"
    res = subprocess.run([sys.executable, "-m", "edd_sim.cli", "sweep", str(spec), "--data-seeds", "5,6", "--out",
                          str(out), "--quiet"], capture_output=True, text=True, cwd=ROOT, timeout=900)
    assert res.returncode == 0, res.stdout + res.stderr
    trials = pd.read_csv(out / "trials.csv")
    assert sorted(trials["trial"]) == ["edd-cl_s5", "edd-cl_s6", "edd-ft_s5", "edd-ft_s6"]
    assert set(trials["state"]) == {"done"}
    for seed in (5, 6):
        assert json.loads((out / f"data-s{seed}" / "Rendered" / "manifest.json").read_text())["seed"] == seed
        assert (out / f"cache-s{seed}").is_dir()
    text = (out / "results.md").read_text()
    assert "## The claims" in text and (out / "claims.png").exists()
    row = pd.read_csv(out / "claims.csv").iloc[0]
    table = subprocess.run([sys.executable, "-m", "edd_sim.cli", "table", *map(str, sorted((out / "runs").iterdir())),
                            "--references", "none", "--versus", str(out / "runs" / "edd-cl_s5"),
                            "--versus", str(out / "runs" / "edd-cl_s6")], capture_output=True, text=True, cwd=ROOT,
                           timeout=300)
    assert table.returncode == 0, table.stderr
    line = next(line for line in table.stdout.splitlines() if "edd-ft - edd-cl" in line and "BWT" in line)
    assert C.interval_text(row.to_dict()) in line and C.interval_text(row.to_dict()) in text
