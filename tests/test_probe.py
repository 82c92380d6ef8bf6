"""``edd-sim probe``: counterfactual consistency, branch attribution, the metric tables, end to end."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from edd_sim.constants import ACTIONS
from edd_sim.probe.run import (BRANCHES, attribution_table, consistency, consistency_by_action, consistency_table,
                           pair_changes, shift_metrics, sim_to_real)
from edd_sim.probe.model import branch_features, feature_means, head_output, predict_and_attribute
from edd_sim.probe.sets import ProbeError, parse_shift_list

torch.set_num_threads(1)
PRED = [f"pred:{a}" for a in ACTIONS]
TRUE = [f"true:{a}" for a in ACTIONS]


# ---------------------------------------------------------------- consistency
def test_consistency_is_one_for_the_norm_model_and_zero_for_a_constant_model():
    rng = np.random.default_rng(0)
    true = rng.normal(0, 0.8, (40, len(ACTIONS)))
    assert consistency(true, true) == pytest.approx(1.0, abs=1e-12)
    assert consistency(2 * true + 0.3, true) == pytest.approx(1.0, abs=1e-12)  # scale and offset do not matter
    assert consistency(-true, true) == pytest.approx(-1.0, abs=1e-12)
    # a constant model predicts the same score on a and b: its change is 0 everywhere
    const = np.full(len(ACTIONS), 3.2)
    assert consistency(np.tile(const, (40, 1)) - np.tile(const, (40, 1)), true) == 0.0
    assert consistency(np.zeros_like(true), true) == 0.0
    assert consistency(np.full_like(true, 1e-8) * rng.normal(size=true.shape), true) == 0.0  # float noise only
    # a random model: near 0
    big = rng.normal(0, 1, (400, len(ACTIONS)))
    assert abs(consistency(rng.normal(0, 1, big.shape), big)) < 0.1
    by_action = consistency_by_action(true, true)
    assert set(by_action) == {"all", *ACTIONS} and all(v == pytest.approx(1.0) for v in by_action.values())
    assert np.isnan(consistency(true[:, 0], np.zeros(40)))  # no true change: undefined
    with pytest.raises(ValueError, match="shapes differ"):
        consistency(true, true[:3])


def _pair_frames(n: int, change_of):
    """Pair records and side predictions where pred(b) - pred(a) = change_of(true change)."""
    rng = np.random.default_rng(1)
    records, rows = [], []
    for kind in ("environment", "social"):
        for i in range(n):
            true = rng.normal(0, 0.7, len(ACTIONS))
            a = rng.uniform(1.5, 4.5, len(ACTIONS))
            b = a + change_of(true)
            records.append({"kind": kind, "index": i, "domain_a": "Home", "domain_b": "Hallway",
                            "image_a": f"Pepper_Home_{i}", "image_b": f"Pepper_Hallway_{i}",
                            "root_a": f"{kind}/a", "root_b": f"{kind}/b", "true_change": dict(zip(ACTIONS, true))})
            for side, pred, image in (("a", a, f"Pepper_Home_{i}"), ("b", b, f"Pepper_Hallway_{i}")):
                for fold in (0, 1):
                    rows.append({"set": f"{kind}/{side}", "fold": fold, "image_id": image, **dict(zip(PRED, pred))})
    return records, pd.DataFrame(rows)


def test_pair_changes_and_consistency_table():
    records, preds = _pair_frames(6, lambda t: t)  # the norm model itself
    changes = pair_changes(records, preds)
    assert len(changes) == 2 * 6 * 2 * len(ACTIONS)  # kinds x pairs x folds x actions
    assert np.allclose(changes["pred_change"], changes["true_change"])
    table = consistency_table(changes)
    assert list(table.columns) == ["kind", "action", "consistency", "consistency_sd", "pairs", "folds"]
    assert set(table["kind"]) == {"environment", "social"} and set(table["action"]) == {"all", *ACTIONS}
    assert np.allclose(table["consistency"], 1.0)
    records, preds = _pair_frames(6, lambda t: np.zeros_like(t))  # a constant model
    table = consistency_table(pair_changes(records, preds))
    assert np.allclose(table["consistency"], 0.0)


# ---------------------------------------------------------------- branch attribution
def _dual_model():
    from learners.networks import DualBranch

    torch.manual_seed(0)
    return DualBranch().eval()


def test_branch_features_reproduce_the_forward_pass():
    model = _dual_model()
    views = torch.randint(0, 256, (3, 2, 3, 36, 64), dtype=torch.uint8)
    with torch.no_grad():
        feats = branch_features(model, views)
        assert [f.shape for f in feats] == [(3, 1280), (3, 1280)]
        assert torch.allclose(head_output(model, feats), model(views), atol=1e-6)


@pytest.mark.parametrize("ignored", [0, 1])
def test_branch_attribution_is_zero_for_a_branch_the_head_ignores(ignored: int):
    model = _dual_model()
    with torch.no_grad():
        model.head[0].weight[:, ignored * 1280 : (ignored + 1) * 1280] = 0  # the head's first layer ignores it
    train = torch.randint(0, 256, (4, 2, 3, 36, 64), dtype=torch.uint8)
    views = torch.randint(0, 256, (5, 2, 3, 36, 64), dtype=torch.uint8)
    means = feature_means(model, train)
    assert [m.shape for m in means] == [(1280,), (1280,)]
    pred, delta = predict_and_attribute(model, views, means=means)
    assert pred.shape == (5, len(ACTIONS)) and delta.shape == (5, len(BRANCHES))
    with torch.no_grad():
        assert np.allclose(pred, model(views).double().numpy(), atol=1e-6)
    assert np.all(delta[:, ignored] == 0)
    assert np.all(delta[:, 1 - ignored] > 0)
    _, none = predict_and_attribute(model, views, means=None)
    assert none is None


# ---------------------------------------------------------------- tables
def test_parse_shift_list():
    assert parse_shift_list("dim:3,camera-low:1,3") == [("dim", 3), ("camera-low", 1), ("camera-low", 3)]
    assert parse_shift_list(["dim:2", "nao"]) == [("dim", 2), ("nao", 1)]
    assert parse_shift_list("dim") == [("dim", s) for s in (1, 2, 3, 4, 5)]
    assert parse_shift_list("dim:0,dim:3,dim:3") == [("dim", 3)]  # 0 is the baseline; no repeats
    with pytest.raises(ProbeError, match="unknown shift 'moon'"):
        parse_shift_list("moon:3")
    with pytest.raises(ProbeError, match="severity 3 is not allowed"):
        parse_shift_list("nao:3")
    with pytest.raises(ProbeError, match="before any shift"):
        parse_shift_list("3,dim")


def _predictions(offsets: dict[str, float], folds=(0, 1), n=4):
    rng = np.random.default_rng(2)
    rows = []
    for name, offset in offsets.items():
        for fold in folds:
            for domain in ("Home", "Hallway"):
                for i in range(n):
                    true = rng.uniform(1, 5, len(ACTIONS))
                    rows.append({"set": name, "shift": name.split(":")[0], "kind": "lighting" if ":" in name else
                                 "none", "severity": int(name.split(":")[1]) if ":" in name else 0, "fold": fold,
                                 "step": 1, "image_id": f"Pepper_{domain}_{i}", "domain": domain,
                                 **dict(zip(PRED, true + offset)), **dict(zip(TRUE, true)),
                                 "delta:social": 0.1 + offset, "delta:environment": 0.3})
    return pd.DataFrame(rows)


def test_shift_metrics_and_change_vs_baseline():
    preds = _predictions({"baseline": 0.0, "dim:3": 0.5})
    table = shift_metrics(preds)
    for col in ("set", "shift", "kind", "severity", "domain", "n", "folds", "rmse", "rmse_sd", "d_rmse", "pcc",
                "d_pcc", "ccc", "d_ccc"):
        assert col in table.columns
    assert list(table["set"][:3]) == ["baseline"] * 3 and table["domain"].iloc[0] == "overall"
    dim = table[(table["set"] == "dim:3") & (table["domain"] == "overall")].iloc[0]
    assert dim["rmse"] == pytest.approx(0.5) and dim["d_rmse"] == pytest.approx(0.5)  # a constant offset of 0.5
    assert dim["d_pcc"] == pytest.approx(0.0, abs=1e-9)  # an offset keeps the correlation
    att = attribution_table(preds)
    row = att[(att["set"] == "dim:3") & (att["domain"] == "overall") & (att["branch"] == "social")].iloc[0]
    assert row["delta"] == pytest.approx(0.6) and row["share"] == pytest.approx(0.6 / 0.9)


def test_sim_to_real_labels_and_gap():
    base = _predictions({"baseline": 0.5})
    test = _predictions({"test": 0.0}).drop(columns=["set"])
    gap = sim_to_real(test, base, order=["Home", "Hallway"], rendered_train=False)
    assert list(gap["domain"]) == ["Home", "Hallway", "overall"] and set(gap["comparison"]) == {"sim-to-real"}
    assert gap["gap_rmse"].to_numpy() == pytest.approx([0.5, 0.5, 0.5])
    assert set(sim_to_real(test, base, order=["Home"], rendered_train=True)["comparison"]) == {"rendered-vs-rendered"}


# ---------------------------------------------------------------- end to end
def test_probe_end_to_end_through_the_cli(tmp_path: Path):
    from typer.testing import CliRunner

    from edd_sim.cli import app
    from edd_sim.probe.sets import norm_model_predictions, pair_sets, read_pairs

    runner = CliRunner()
    data, run, out = tmp_path / "data", tmp_path / "run", tmp_path / "probe"
    r = runner.invoke(app, ["generate", "--out", str(data), "--domains", "Home,Hallway", "--per-domain", "6",
                            "--size", "256x144"])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["train", str(data), "--regime", "cl", "--arch", "dual", "--strategy", "bbox", "--domains",
                            "Home,Hallway", "--folds", "2", "--epochs", "1", "--weights", "none", "--size", "64x36",
                            "--threads", "1", "--workers", "1", "--quiet", "--out", str(run)])
    assert r.exit_code == 0, r.output
    t0 = time.perf_counter()
    r = runner.invoke(app, ["probe", str(run), "--shifts", "dim:3,camera-low:3", "--per-shift", "2", "--pairs", "2",
                            "--threads", "1", "--out", str(out), "--quiet"])
    elapsed = time.perf_counter() - t0
    assert r.exit_code == 0, r.output
    print(f"probe took {elapsed:.1f} s")

    for name in ("summary.md", "shift_metrics.csv", "predictions.csv", "attribution.csv", "counterfactual.csv",
                 "counterfactual_pairs.csv", "sim_to_real.csv", "probe.json", "probe.rrd", "shift_metrics.png",
                 "shift_change.png", "counterfactual.png", "attribution.png", "sim_to_real.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    metrics = pd.read_csv(out / "shift_metrics.csv")
    assert {"set", "shift", "severity", "domain", "rmse", "pcc", "ccc", "d_rmse", "d_pcc", "d_ccc"} <= set(metrics)
    assert set(metrics["set"]) == {"baseline", "dim:3", "camera-low:3"}
    assert set(metrics["domain"]) == {"overall", "Home", "Hallway"}
    assert (metrics[metrics["domain"] != "overall"]["n"] == 2).all() and (metrics["folds"] == 2).all()
    preds = pd.read_csv(out / "predictions.csv")
    assert len(preds) == 3 * 2 * 2 * 2  # sets x domains x per-shift x folds
    assert {*PRED, *TRUE, "delta:social", "delta:environment"} <= set(preds)
    cf = pd.read_csv(out / "counterfactual.csv")
    assert set(cf["kind"]) == {"environment", "social"} and (cf["pairs"] == 2).all()
    assert np.isfinite(cf[cf["action"] == "all"]["consistency"]).all()
    assert len(pd.read_csv(out / "counterfactual_pairs.csv")) == 2 * 2 * 2 * len(ACTIONS)
    att = pd.read_csv(out / "attribution.csv")
    assert set(att["branch"]) == set(BRANCHES) and (att["delta"] >= 0).all()
    gap = pd.read_csv(out / "sim_to_real.csv")
    assert set(gap["comparison"]) == {"rendered-vs-rendered"} and list(gap["domain"]) == ["Home", "Hallway", "overall"]
    summary = (out / "summary.md").read_text()
    for heading in ("## Metrics per shift", "## Counterfactual consistency", "## Branch attribution",
                    "## Rendered-vs-rendered", "shift_change.png", "counterfactual.png", "attribution.png"):
        assert heading in summary
    info = json.loads((out / "probe.json").read_text())
    assert info["seed"] == 1 and info["folds"] == [0, 1]  # the training data's seed (0) + 1: not the training scenes

    from viz.rerun_blueprint import read_recording

    rec = read_recording(out / "probe.rrd")
    assert rec.rows["/scores/pred"] == 3 * 2 * 2 and "/probe/summary" in rec.static

    # the rendered pairs, predicted by the norm model itself (sidecar expected scores): consistency 1
    pairs_dir = Path(info["pairs_dir"])
    records = read_pairs(pairs_dir)
    table = consistency_table(pair_changes(records, norm_model_predictions(pair_sets(pairs_dir, records))))
    assert np.allclose(table[table["action"] == "all"]["consistency"], 1.0)

    # reading the rendered sets back (--data-dir), last fold only, no pairs, no recording
    again = tmp_path / "again"
    r = runner.invoke(app, ["probe", str(run), "--data-dir", str(out / "render"), "--shifts", "dim:3", "--pairs", "0",
                            "--folds", "last", "--rrd-images", "0", "--threads", "1", "--out", str(again), "--quiet"])
    assert r.exit_code == 0, r.output
    metrics2 = pd.read_csv(again / "shift_metrics.csv")
    assert set(metrics2["set"]) == {"baseline", "dim:3"} and (metrics2["folds"] == 1).all()
    assert not (again / "render").exists() and not (again / "probe.rrd").exists()  # nothing rendered again
    # the last fold's numbers agree with the first probe's predictions of that fold
    first = pd.read_csv(out / "predictions.csv")
    second = pd.read_csv(again / "predictions.csv")
    key = ["set", "image_id"]
    merged = first[first["fold"] == 1].merge(second, on=key, suffixes=("", "_2"))
    assert len(merged) == len(second) and np.allclose(merged[PRED[0]], merged[PRED[0] + "_2"], atol=1e-5)


def test_branch_means_from_a_frozen_runs_cache_equal_the_forward_pass(tmp_path: Path, monkeypatch):
    """A run with every block frozen stored its trunk outputs; the probe's branch means read from them equal the
    means of the whole network's features on the views (up to float rounding), and the cache is left as it was.
    Without a matching cache the probe runs the network."""
    import dataclasses

    from tests.fixtures import write_fixture_dataset

    from edd_sim.probe import run as probe
    from learners.protocol import RunConfig
    from learners.runner import run_experiment

    data = write_fixture_dataset(tmp_path / "data", ("Home", "BigOffice-2"), 6, size=(36, 64), seed=2)
    cfg = RunConfig(data=str(data), domains=("Home", "BigOffice-2"), order=None, folds=2, epochs=1, weights="none",
                    size=(36, 64), workers=1, threads=1, freeze_blocks=19, cache=str(tmp_path / "cache"))
    run = run_experiment(cfg, tmp_path / "run", progress=False, log=lambda *_: None)
    stamps = {p: p.stat().st_mtime_ns for p in (tmp_path / "cache").iterdir()}
    forward = []
    monkeypatch.setattr(probe, "feature_means", lambda *a, **k: forward.append(1) or feature_means(*a, **k))

    stored = probe.load_probe_run(run)
    assert probe._training_means(stored, 1, lambda *_: None) and forward == []  # both folds from the cache
    computed = probe.load_probe_run(run)
    computed.cfg = dataclasses.replace(computed.cfg, threads=2)  # the cache holds 1-thread outputs: not these
    assert probe._training_means(computed, 1, lambda *_: None) and len(forward) == 2
    for k in (0, 1):
        for a, b in zip(stored.means[k], computed.means[k]):
            assert torch.allclose(a, b, atol=1e-5, rtol=1e-5)
    assert {p: p.stat().st_mtime_ns for p in (tmp_path / "cache").iterdir()} == stamps
