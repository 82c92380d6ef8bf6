"""The calibration sweep (scenes/sweeps/calibration.yaml) and its report (learners/calibration.py).

The spec is checked for every condition of the paper's ablation tables under both recipes; the report on real
tiny runs of a tiny spec of the same shape (one recipe run, a subset of the runs, 2 folds)."""

from __future__ import annotations

import dataclasses
import json
import math
import textwrap
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from learners import calibration as K
from learners.sweep_spec import SweepError, load_sweep, select

DOMAINS = ["Home", "BigOffice-2"]
RUNS = {"edd-cl": ("dual", "cl", "bbox", "default"), "edd-ft": ("dual", "ft", "bbox", "default"),
        "edd-joint": ("dual", "joint", "bbox", "default"), "single-cl": ("single", "cl", "nodec", "default"),
        "single-ft": ("single", "ft", "nodec", "default"), "single-joint": ("single", "joint", "nodec", "default"),
        "edd-sil-cl": ("dual", "cl", "silhouette", "default"), "edd-close-cl": ("dual", "cl", "closeup", "default"),
        "edd-cl-cup": ("dual", "cl", "bbox", "complexity-up"),
        "edd-cl-cdown": ("dual", "cl", "bbox", "complexity-down"),
        "edd-cl-cona": ("dual", "cl", "bbox", "contrast-a"), "edd-cl-conb": ("dual", "cl", "bbox", "contrast-b")}


def test_spec_has_every_condition_of_the_papers_tables_under_both_recipes():
    sweep = load_sweep("calibration")
    assert sweep.seeds == (61,) and len(sweep.trials) == 2 * len(RUNS) + 1
    trials = {t.name: t.config for t in sweep.trials}
    for recipe in ("demo", "paper"):
        for run, (arch, regime, strategy, order) in RUNS.items():
            c = trials[f"{recipe}_{run}_s61"]
            assert (c.arch, c.regime, c.strategy, c.order, c.folds, c.weights) == (arch, regime, strategy, order, 5,
                                                                                    "sim"), (recipe, run)
    demo, paper = trials["demo_edd-cl_s61"], trials["paper_edd-cl_s61"]
    assert (demo.size, demo.freeze_blocks, demo.lr, demo.epochs, demo.patience, demo.min_delta, demo.buffer) == (
        (72, 128), 19, 0.0003, 30, 10, 0.0, 300)  # the demo's (claims.yaml's fixed block)
    assert (paper.size, paper.freeze_blocks, paper.lr, paper.warmup, paper.epochs, paper.patience,
            paper.min_delta, paper.buffer) == ((144, 256), 14, 0.003, 0.05, 60, 15, 0.003, 60)  # the paper text's
    full = trials["full_single-cl_s61"]  # the paper's fine-tuning of every block, for the single branch only
    assert (full.arch, full.strategy, full.freeze_blocks) == ("single", "nodec", 0)
    assert dataclasses.replace(full, freeze_blocks=14, threads=paper.threads) == trials["paper_single-cl_s61"]
    claims = {t.name: t.config for t in load_sweep("claims").trials}["edd-cl_s11"]
    for field in ("size", "freeze_blocks", "lr", "epochs", "patience", "min_delta", "buffer", "warmup"):
        assert getattr(demo, field) == getattr(claims, field), field
    # every difference of the report is between two of the spec's runs
    assert {d.run for d in K.DIFFERENCES} | {d.base for d in K.DIFFERENCES} <= set(RUNS)


def test_dry_run_lists_every_condition_and_only_selects():
    from typer.testing import CliRunner

    from edd_sim.cli import app

    from .fixtures import cli_error

    runner = CliRunner()
    res = runner.invoke(app, ["sweep", "calibration", "--dry-run"])
    assert res.exit_code == 0, res.output
    listed = [line.split()[0] for line in res.output.splitlines()[:-1]]
    assert sorted(listed) == sorted([f"{r}_{run}_s61" for r in ("demo", "paper") for run in RUNS]
                                    + ["full_single-cl_s61"])
    assert "25 trial(s)" in res.output.splitlines()[-1]
    demo = runner.invoke(app, ["sweep", "calibration", "--dry-run", "--only", "demo_*"])
    assert demo.exit_code == 0 and "12 trial(s)" in demo.output and "paper_" not in demo.output
    assert [t.name for t in select(load_sweep("calibration"), "*_edd-cl_s61").trials] == [
        "demo_edd-cl_s61", "paper_edd-cl_s61"]
    line = cli_error(runner, app, ["sweep", "calibration", "--dry-run", "--only", "nothing*"])
    assert line.startswith("error: --only: 'nothing*' matches none of the 25 trials")
    with pytest.raises(SweepError, match="matches none"):
        select(load_sweep("calibration"), "x")


def test_papers_differences_are_its_tables():
    by_key = {d.key: d for d in K.DIFFERENCES}
    assert len(by_key) == 11
    assert (by_key["single-dual"].paper, by_key["ft-cl"].paper, by_key["joint-cl"].paper) == (0.01, 0.06, -0.02)
    assert (by_key["silhouette-bbox"].paper, by_key["silhouette-bbox"].home, by_key["silhouette-bbox"].office) == (
        0.04, 0.05, 0.04)
    assert [by_key[k].paper for k in ("cup-default", "cdown-default", "cona-default", "conb-default")] == [
        0.02, 0.01, 0.02, 0.02]
    assert by_key["cup-default"].home == -0.04 and by_key["single-dual"].home is None


# ---------------------------------------------------------------- the report on real tiny runs
@pytest.fixture(scope="module")
def tiny_sweep(tmp_path_factory):
    """A tiny spec of the calibration spec's shape, its three demo-recipe trials and the full recipe's single
    branch run (2 domains x 6 scenes, 2 folds) into OUT/runs/<recipe>_<run>_s5, as the sweep names them."""
    pytest.importorskip("torch")
    from edd_sim.data.generate import generate
    from learners.runner import run_experiment

    out = tmp_path_factory.mktemp("calibration")
    spec = out / "tiny.yaml"
    spec.write_text(textwrap.dedent(f"""
        name: calibration
        data: {{generate: {{domains: {DOMAINS}, per_domain: 6, seeds: [5], size: 64x36}}}}
        fixed: {{domains: {DOMAINS}, folds: 2, weights: none, precise_bn: "off", workers: 1}}
        grid:
          - recipe:
              - {{label: demo, size: 32x18, epochs: 1}}
              - {{label: paper, size: 32x18, epochs: 2}}
            run:
              - {{label: edd-cl, regime: cl, strategy: bbox}}
              - {{label: edd-ft, regime: ft, strategy: bbox}}
              - {{label: edd-sil-cl, regime: cl, strategy: silhouette}}
          - recipe: [{{label: full, size: 32x18, freeze_blocks: 0, epochs: 1}}]
            run: [{{label: single-cl, arch: single, regime: cl, strategy: nodec}}]
    """))
    generate(DOMAINS, 6, seed=5, out=out / "data-s5", width=64, height=36, progress=False)
    runs = {}
    for trial in load_sweep(spec).trials:
        if trial.axes["recipe"] == "paper":
            continue
        cfg = dataclasses.replace(trial.config, data=str(out / "data-s5"), cache=str(out / "cache-s5"))
        name = trial.axes["run"] if trial.axes["recipe"] == "demo" else "full_single-cl"
        runs[name] = run_experiment(cfg, out / "runs" / trial.name, progress=False, log=lambda *_: 0)
    (out / "runs" / "paper_edd-cl_s5").mkdir()  # an unfinished trial: left out
    return out, spec, runs


def _folds(run: Path, metric: str, group: str = "overall") -> np.ndarray:
    return np.array(json.loads((run / "metrics.json").read_text())["summary"][group][metric]["folds"], float)


def test_report_has_every_difference_with_the_interval_and_not_run(tiny_sweep):
    out, spec, runs = tiny_sweep
    path = K.write(out, "edd-sim sweep tiny.yaml --out OUT && python -m learners.calibration OUT", spec)
    data = json.loads(path.read_text())
    assert data["name"] == "calibration" and data["values"]["trials"] == "4"
    assert "paper_edd-cl_s5" in data["values"]["left out"]
    table = data["tables"]["differences"]
    rows = {r[0]: r for r in table["rows"]}
    assert len(rows) == len(K.DIFFERENCES) + 5
    ft = rows["FT - CL (BWT)"]
    d = _folds(runs["edd-ft"], "bwt") - _folds(runs["edd-cl"], "bwt")
    half = stats.t.ppf(0.975, len(d) - 1) * np.std(d, ddof=1) / math.sqrt(len(d))  # the folds as the unit
    assert ft[1] == "+0.06"
    assert ft[2] == f"{d.mean():+.3f} [{d.mean() - half:+.3f}, {d.mean() + half:+.3f}]"
    assert ft[3] in ("agrees", "same sign", "opposite", "no difference detected")
    assert ft[4:] == [K.NOT_RUN, K.NOT_RUN]  # the paper-like recipe's trials did not run
    assert rows["joint - CL (RMSE)"][2:] == [K.NOT_RUN] * 4  # no joint trial
    assert rows["bbox EDD-CL, RMSE"][2].startswith(f"{_folds(runs['edd-cl'], 'rmse').mean():.3f}")
    floor = float(rows["no-image floor (train mean), RMSE"][2].split()[0])
    ceiling = float(rows["noise-free ceiling (norm model), RMSE"][2].split()[0])
    assert ceiling < floor
    assert rows["floor-to-ceiling gap closed by single-CL"][2] == "--"
    from learners.references import LABELS, reference_summaries

    refs = reference_summaries(runs["edd-cl"])  # per fold: (floor - run) / (floor - ceiling), then the mean
    f, c = (np.array(refs[LABELS[k]]["summary"]["overall"]["rmse"]["folds"]) for k in ("floor", "ceiling"))
    assert (floor, ceiling) == (pytest.approx(f.mean(), abs=5e-4), pytest.approx(c.mean(), abs=5e-4))
    gap = np.mean((f - _folds(runs["edd-cl"], "rmse")) / (f - c))
    assert rows["floor-to-ceiling gap closed by EDD-CL"][2].startswith(f"{gap:.2f} (")
    assert "folds only: not independent" in table["note"]
    tally = {r[0]: r for r in data["tables"]["tally"]["rows"]}
    demo, paper = (tally[label] for label in K.RECIPES.values())
    verdicts = [r[3] for r in table["rows"][:len(K.DIFFERENCES)]]
    assert demo[1:6] == [str(verdicts.count(v)) for v in (*K.VERDICTS, K.NOT_RUN)]
    assert paper[5] == str(len(K.DIFFERENCES)) and paper[6] == f"0 of {len(K.DIFFERENCES)}"
    assert data["values"]["demo.tally.agrees-or-same-sign"] == demo[6].split()[0]
    by_domain = {r[0]: r for r in data["tables"]["differences-by-domain"]["rows"]}
    sil = by_domain["silhouette - bbox (RMSE)"]
    home = _folds(runs["edd-sil-cl"], "rmse", "home") - _folds(runs["edd-cl"], "rmse", "home")
    assert sil[2] == "+0.05" and sil[3].startswith(f"{home.mean():+.3f} [") and sil[4] == K.NOT_RUN
    # the single branch: only the full recipe ran it, against its own folds' floor and ceiling
    (full,) = data["tables"]["single-branch"]["rows"]
    refs = reference_summaries(runs["full_single-cl"])
    f, c = (np.array(refs[LABELS[k]]["summary"]["overall"]["rmse"]["folds"]) for k in ("floor", "ceiling"))
    rmse = _folds(runs["full_single-cl"], "rmse")
    assert full[:4] == [K.SINGLE_BRANCH["full"], "32×18", "all 19", K._mean_text(list(rmse))]
    assert full[4] == K._mean_text(list((f - rmse) / (f - c)), 2) and full[5] == K.NOT_RUN
    assert data["values"]["full.gap.single-cl"] == full[4].split()[0]


def test_report_leaves_out_runs_of_other_settings_and_needs_one(tiny_sweep, tmp_path):
    out, spec, runs = tiny_sweep
    found, left_out = K.finished_trials(out, spec)
    assert set(found) == {"demo", "full"} and set(found["demo"]) == {"edd-cl", "edd-ft", "edd-sil-cl"}
    assert list(found["demo"]["edd-cl"]) == [5]  # the data seed, from the dataset's manifest
    stale = spec.parent / "stale.yaml"
    stale.write_text(spec.read_text().replace("epochs: 1}", "epochs: 3}"))
    found, left_out = K.finished_trials(out, stale)
    assert not found and any("settings differ" in x for x in left_out)
    assert K.main([str(tmp_path), "--spec", str(spec)]) == 2


# ---------------------------------------------------------------- the labels' variance split
def _label_variance():
    import importlib.util

    spec = importlib.util.spec_from_file_location("label_variance", Path(__file__).parents[1] / "scripts" /
                                                  "label_variance.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_between_domain_share_is_the_between_variance_over_the_total():
    lv = _label_variance()
    # two equal groups with means 1 and 3 and variance 1 each: between 1, within 1
    assert lv.between_share(np.array([1.0, 3.0]), np.array([1.0, 1.0]), np.array([5, 5])) == pytest.approx(0.5)
    assert lv.share_stats(np.array([0.5, 0, 0, 0, 0.5])) == (pytest.approx(3.0), pytest.approx(4.0))
    values = np.repeat([1.0, 2.0, 5.0], [2, 1, 1])  # the same answers as one sample
    shares = np.array([0.5, 0.25, 0, 0, 0.25])
    assert lv.share_stats(shares) == (pytest.approx(values.mean()), pytest.approx(values.var()))


def test_label_variance_writes_its_results_file(tmp_path):
    lv = _label_variance()
    assert lv.main(["--scenes", "3", "--seed", "5", "--out", str(tmp_path / "lv.json")]) == 0
    data = json.loads((tmp_path / "lv.json").read_text())
    assert data["name"] == "label-variance" and len(data["tables"]["per-action"]["rows"]) == 9
    assert [r[0] for r in data["tables"]["pooled"]["rows"]] == ["real", "edd-sim"]
    assert 0 <= float(data["values"]["between.pooled.real"]) < 1
