"""Networks, replay, training loop, folds, metrics, and a CL run end to end through the CLI."""

import json
import shutil
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch
from torch import nn

sys.path.insert(0, str(Path(__file__).parent))
from fixtures import tiny_net, tiny_run_config, write_fixture_dataset  # noqa: E402

from learners import metrics as M  # noqa: E402
from learners.networks import DualBranch, SingleBranch, build_model, load_encoder_weights  # noqa: E402
from learners.protocol import RunConfig, load_inputs, make_folds, split_sizes, ProtocolError  # noqa: E402
from learners.replay import ReplayBuffer, even_split, quotas  # noqa: E402
from learners.train import TrainSettings, epoch_indices, linear_schedule, train_step  # noqa: E402

# torchvision's MobileNetV2: 3,504,872 parameters, of which the classifier Linear(1280, 1000) has 1,281,000.
MOBILENET_FEATURES = 3_504_872 - (1280 * 1000 + 1000)


def _linear(i, o):
    return i * o + o


def _head(inp):
    widths = [inp, 512, 256, 128]
    return sum(_linear(a, b) + 2 * b for a, b in zip(widths, widths[1:])) + _linear(128, 9)


# ---------------------------------------------------------------- networks
def test_dual_branch_layers_and_parameter_count():
    model = DualBranch()
    linears = [(m.in_features, m.out_features) for m in model.head if isinstance(m, nn.Linear)]
    assert linears == [(2560, 512), (512, 256), (256, 128), (128, 9)]
    assert [m.normalized_shape for m in model.head if isinstance(m, nn.LayerNorm)] == [(512,), (256,), (128,)]
    assert [m.p for m in model.head if isinstance(m, nn.Dropout)] == [0.3] * 3
    assert [type(m).__name__ for m in model.head][:4] == ["Linear", "LayerNorm", "ReLU", "Dropout"]
    for enc in model.encoders():
        assert enc.norm.normalized_shape == (1280,)
        assert sum(p.numel() for p in enc.features.parameters()) == MOBILENET_FEATURES
    expected = 2 * (MOBILENET_FEATURES + 2 * 1280) + _head(2560)
    assert sum(p.numel() for p in model.parameters()) == expected == 5_931_273
    model.eval()
    out = model(torch.randint(0, 255, (2, 2, 3, 32, 64), dtype=torch.uint8))
    assert out.shape == (2, 9)


def test_single_branch_parameter_count():
    model = SingleBranch()
    assert sum(p.numel() for p in model.parameters()) == MOBILENET_FEATURES + 2 * 1280 + _head(1280)
    assert model.head[0].in_features == 1280
    model.eval()
    assert model(torch.zeros(1, 1, 3, 32, 32, dtype=torch.uint8)).shape == (1, 9)


def test_social_view_feeds_the_social_branch():
    model = DualBranch().eval()
    x = torch.randint(0, 255, (1, 2, 3, 32, 32), dtype=torch.uint8)
    with torch.no_grad():
        h = model.social(model.normalise(x[:, 0]))
        model.social.norm.bias.data += 1.0  # shifts h_S only: the output must change via the first 1280 inputs
        h2 = model.social(model.normalise(x[:, 0]))
    assert torch.allclose(h2 - h, torch.ones_like(h))


def test_weights_missing_file_and_path(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(torch.hub, "get_dir", lambda: str(tmp_path / "hub"))
    model, info = build_model("single", "imagenet")
    assert info["loaded"] is False and "RANDOM weights" in capsys.readouterr().err
    from torchvision.models import mobilenet_v2

    torch.manual_seed(0)
    ref = mobilenet_v2(weights=None)
    torch.save(ref.state_dict(), tmp_path / "w.pth")
    info = load_encoder_weights(model, str(tmp_path / "w.pth"))
    assert info["loaded"] is True
    assert torch.equal(model.encoder.features[0][0].weight, ref.features[0][0].weight)
    from learners.weights import WeightsError

    with pytest.raises(WeightsError, match="no such file"):
        load_encoder_weights(model, str(tmp_path / "nope.pth"))


# ---------------------------------------------------------------- replay
def test_quotas_with_remainder():
    assert quotas(["A", "B", "C"], 60) == {"A": 20, "B": 20, "C": 20}
    assert quotas(["A", "B", "C", "D", "E", "F", "G"], 60) == {"A": 9, "B": 9, "C": 9, "D": 9, "E": 8, "F": 8, "G": 8}
    assert even_split(7, 3) == [3, 2, 2]


def test_buffer_keeps_equal_quotas_and_its_size():
    rng = np.random.default_rng(0)
    buf = ReplayBuffer(60)
    sizes = {"Home": 480, "BigOffice-2": 96, "BigOffice-3": 96, "Hallway": 96, "MeetingRoom": 12, "SmallOffice": 96}
    start = 0
    for t, (domain, n) in enumerate(sizes.items()):
        before = {d: set(v) for d, v in buf.stored.items()}
        buf.add_domain(domain, np.arange(start, start + n), rng)
        start += n
        q = quotas(list(sizes)[: t + 1], 60)
        assert len(buf) <= 60
        for d, kept in buf.stored.items():
            assert len(kept) == min(q[d], sizes[d]), (t, d)
            assert len(set(kept)) == len(kept)
            if d in before:
                assert set(kept) <= before[d], "downsampling only removes samples"
    assert {d: len(v) for d, v in buf.stored.items()} == {"Home": 10, "BigOffice-2": 10, "BigOffice-3": 10,
                                                           "Hallway": 10, "MeetingRoom": 10, "SmallOffice": 10}
    buf7 = ReplayBuffer(60)
    for i, d in enumerate("ABCDEFG"):
        buf7.add_domain(d, np.arange(100 * i, 100 * i + 100), rng)
    assert [len(v) for v in buf7.stored.values()] == [9, 9, 9, 9, 8, 8, 8] and len(buf7) == 60
    again = ReplayBuffer.from_state(json.loads(json.dumps(buf7.state_dict())))
    assert all(np.array_equal(again.stored[d], buf7.stored[d]) for d in buf7.domains)
    with pytest.raises(ValueError, match="already"):
        buf7.add_domain("A", [1], rng)


def test_mixing_is_one_to_one_and_even_over_past_domains():
    rng = np.random.default_rng(1)
    buf = ReplayBuffer(60)
    buf.add_domain("A", np.arange(0, 100), rng)
    buf.add_domain("B", np.arange(100, 200), rng)
    buf.add_domain("C", np.arange(200, 203), rng)  # fewer than its quota: drawn repeatedly
    current = np.arange(1000, 1077)
    epoch = epoch_indices(current, buf, rng)
    assert len(epoch) == 2 * len(current)
    assert np.sum(epoch >= 1000) == len(current)
    replay = epoch[epoch < 1000]
    counts = [np.sum(replay < 100), np.sum((replay >= 100) & (replay < 200)), np.sum(replay >= 200)]
    assert counts == [26, 26, 25]
    assert set(replay) <= set(np.concatenate(list(buf.stored.values())))
    assert len(epoch_indices(current, None, rng)) == len(current)
    assert len(epoch_indices(current, ReplayBuffer(60), rng)) == len(current)


# ---------------------------------------------------------------- training loop
def test_schedule_warms_up_then_decays():
    opt = torch.optim.Adam([nn.Parameter(torch.zeros(1))], lr=1.0)
    sched = linear_schedule(opt, 100, 0.05)
    lrs = []
    for _ in range(100):
        lrs.append(sched.get_last_lr()[0])
        opt.step()
        sched.step()
    assert lrs[0] == pytest.approx(0.2) and lrs[4] == pytest.approx(1.0)
    assert lrs[50] == pytest.approx(50 / 95) and lrs[99] == pytest.approx(1 / 95)


def test_early_stopping_restores_the_best_weights():
    torch.manual_seed(0)
    views = torch.randint(0, 255, (40, 1, 3, 4, 4), dtype=torch.uint8)
    targets = torch.rand(40, 9)
    model = tiny_net()
    snapshots = []
    settings = TrainSettings(lr=0.5, batch_size=8, epochs=12, patience=3, min_delta=0.0)
    hist = train_step(model, views, targets=targets, train_idx=np.arange(30), val_idx=np.arange(30, 40),
                      settings=settings, seed=0, device="cpu",
                      on_epoch=lambda row: snapshots.append({k: v.clone() for k, v in model.state_dict().items()}))
    vals = [h["val_loss"] for h in hist]
    best = int(np.argmin(vals))
    assert len(hist) <= 12 and (len(hist) == 12 or len(hist) - 1 - best == 3)
    assert all(torch.equal(model.state_dict()[k], snapshots[best][k]) for k in snapshots[best])
    # same seed, same start: the same result
    again = tiny_net()
    again.load_state_dict(model.state_dict())
    model2 = tiny_net()
    model2.load_state_dict(again.state_dict())
    h1 = train_step(again, views, targets=targets, train_idx=np.arange(30), val_idx=np.arange(30, 40),
                    settings=settings, seed=5, device="cpu")
    h2 = train_step(model2, views, targets=targets, train_idx=np.arange(30), val_idx=np.arange(30, 40),
                    settings=settings, seed=5, device="cpu")
    assert [h["val_loss"] for h in h1] == [h["val_loss"] for h in h2]


# ---------------------------------------------------------------- folds
def test_folds_are_stratified_disjoint_with_validation():
    domains = np.array(["Home"] * 100 + ["Hallway"] * 20 + ["MeetingRoom"] * 23)
    folds = make_folds(domains, folds=5, val_fraction=0.25, seed=42)
    tests = np.concatenate([f["test"] for f in folds])
    assert sorted(tests) == list(range(len(domains))), "each image is tested in exactly one fold"
    for f in folds:
        parts = [set(f["train"]), set(f["val"]), set(f["test"])]
        assert sum(map(len, parts)) == len(domains) and len(set().union(*parts)) == len(domains)
        for d in set(domains):
            n = np.sum(domains == d)
            test = np.sum(domains[f["test"]] == d)
            rest = n - test
            assert abs(test - n / 5) < 1
            assert np.sum(domains[f["val"]] == d) == int(np.floor(0.25 * rest + 0.5))
    assert [len(f["test"]) for f in folds] == [len(f["test"]) for f in make_folds(domains, folds=5, val_fraction=0.25, seed=42)]
    assert all(np.array_equal(a["val"], b["val"]) for a,
               b in zip(folds, make_folds(domains, folds=5, val_fraction=0.25, seed=42)))
    assert split_sizes(200, 5, 0.25) == (120, 40, 40)
    assert split_sizes(3, 5, 0.25)[2] == 0 and split_sizes(6, 2, 0.25) == (2, 1, 3)


def test_folds_are_scikit_learns_stratified_kfold():
    """The test chunks are exactly StratifiedKFold's with the domain as the stratum and the run seed."""
    from sklearn.model_selection import StratifiedKFold

    domains = np.array(["Home"] * 31 + ["Hallway"] * 12 + ["MeetingRoom"] * 17)
    expected = [np.sort(test) for _, test in StratifiedKFold(5, shuffle=True, random_state=7)
                .split(np.zeros(len(domains)), domains)]
    assert all(np.array_equal(f["test"], t) for f,
               t in zip(make_folds(domains, folds=5, val_fraction=0.25, seed=7), expected))
    assert not np.array_equal(make_folds(domains, folds=5, val_fraction=0.25, seed=8)[0]["test"], expected[0])


# ---------------------------------------------------------------- metrics
def _numpy_pcc(p, t):
    p, t = p - p.mean(), t - t.mean()
    return (p * t).sum() / np.sqrt((p ** 2).sum() * (t ** 2).sum())


def _numpy_ccc(p, t):  # torchmetrics' convention: unbiased variances
    r = _numpy_pcc(p, t)
    sp, st = p.std(ddof=1), t.std(ddof=1)
    return 2 * r * sp * st / (sp ** 2 + st ** 2 + (p.mean() - t.mean()) ** 2)


def _random_predictions(rng, domains=("Home", "BigOffice-2", "Hallway"), n=(7, 5, 6)):
    rows = []
    for d, k in zip(domains, n):
        true = rng.uniform(1, 5, (k, 9))
        pred = true + rng.normal(0, 0.8, (k, 9))
        for i in range(k):
            rows.append({"fold": 0, "step": 0, "trained_through": "joint", "image_id": f"P_{d}_{i}", "domain": d,
                         **dict(zip(M.PRED, pred[i])), **dict(zip(M.TRUE, true[i]))})
    return pd.DataFrame(rows)


def test_metrics_match_an_independent_computation():
    rng = np.random.default_rng(7)
    df = _random_predictions(rng)
    scores = M.domain_scores(df)
    act = M.domain_scores(df, mode="action")
    for d, part in df.groupby("domain"):
        p, t = part[M.PRED].to_numpy(), part[M.TRUE].to_numpy()
        assert scores.at[d, "rmse"] == pytest.approx(np.sqrt(((p - t) ** 2).mean()))
        assert scores.at[d, "pcc"] == pytest.approx(np.mean([_numpy_pcc(a, b) for a, b in zip(p, t)]))
        assert scores.at[d, "ccc"] == pytest.approx(np.mean([_numpy_ccc(a, b) for a, b in zip(p, t)]))
        assert act.at[d, "pcc"] == pytest.approx(np.mean([_numpy_pcc(p[:, j], t[:, j]) for j in range(9)]))
        assert act.at[d, "ccc"] == pytest.approx(np.mean([_numpy_ccc(p[:, j], t[:, j]) for j in range(9)]))
    order = ["Home", "BigOffice-2", "Hallway"]
    m = M.fold_metrics(df, order)
    assert m["groups"]["overall"]["rmse"] == pytest.approx(scores["rmse"].mean())
    assert m["groups"]["home"]["pcc"] == pytest.approx(scores.at["Home", "pcc"])
    assert m["groups"]["office"]["ccc"] == pytest.approx(scores.loc[["BigOffice-2", "Hallway"], "ccc"].mean())
    assert np.isnan(m["groups"]["overall"]["bwt"])  # one evaluation point (joint)


def test_bwt_on_a_hand_made_r_matrix():
    R = np.array([[0.80, 1.50, 1.40],
                  [0.90, 0.70, 1.30],
                  [1.00, 0.75, 0.60]])
    # pairs (i>j): (1,0) 0.10, (2,0) 0.20, (2,1) 0.05
    assert M.bwt(R) == pytest.approx((0.10 + 0.20 + 0.05) / 3)
    assert M.bwt(R, [0]) == pytest.approx(0.15)
    assert M.bwt(R, [1, 2]) == pytest.approx(0.05)
    assert np.isnan(M.bwt(R, [2])) and np.isnan(M.bwt(R[:1, :1]))


def test_r_matrix_and_summary_over_folds():
    rng = np.random.default_rng(3)
    frames = []
    for fold in range(2):
        for step, through in enumerate(["Home", "Hallway"]):
            f = _random_predictions(rng, ("Home", "Hallway"), (4, 4))
            frames.append(f.assign(fold=fold, step=step, trained_through=through))
    preds = pd.concat(frames, ignore_index=True)
    summary = M.summarise(preds, ["Home", "Hallway"])
    per = []
    for fold in range(2):
        part = preds[preds["fold"] == fold]
        R = M.r_matrix(part, ["Home", "Hallway"]).to_numpy()
        per.append(R[1, 0] - R[0, 0])
        np.testing.assert_allclose(summary["per_fold"][str(fold)]["R"]["values"], R)
    assert summary["summary"]["overall"]["bwt"]["mean"] == pytest.approx(np.mean(per))
    assert summary["summary"]["overall"]["bwt"]["sd"] == pytest.approx(np.std(per, ddof=1))
    assert summary["summary"]["home"]["bwt"]["mean"] == pytest.approx(np.mean(per))
    assert summary["summary"]["office"]["bwt"]["mean"] is None  # Hallway is last: nothing to forget
    table = M.summary_table(summary)
    assert set(table["group"]) == set(M.GROUPS) and {"fold0", "fold1"} <= set(table.columns)


# ---------------------------------------------------------------- bad input, before training
@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
    return write_fixture_dataset(tmp_path_factory.mktemp("tiny"), ("Home", "BigOffice-2"), 6, size=(36, 64), seed=4)


_cfg = tiny_run_config


@pytest.mark.parametrize("kw, message", [
    ({"domains": ("Home", "Moonbase")}, "unknown domain 'Moonbase'"),
    ({"domains": ("Home", "Hallway")}, "domain 'Hallway' has no images"),
    ({"domains": ("Home", "Home")}, "repeats a domain"),
    ({"folds": 7}, "too few for 7 folds"),
    ({"arch": "single", "strategy": "bbox"}, "single-branch goes with --strategy nodec"),
    ({"regime": "online"}, "unknown regime"),
    ({"strategy": "blur"}, "unknown decomposition strategy"),
    ({"weights": "/nonexistent.pth"}, "no such file"),
])
def test_bad_run_input_fails_before_training(tiny_data, kw, message):
    with pytest.raises(ProtocolError, match=message):
        load_inputs(_cfg(tiny_data, **kw))


def test_missing_detections_entry(tmp_path, tiny_data):
    from edd_sim.data.dataset import gt_detections, load_dataset
    from edd_sim.data.detections_io import save_detections

    df = load_dataset(tiny_data)
    dets = {r["image_id"]: gt_detections(r) for _, r in df.iloc[1:].iterrows()}
    save_detections(tmp_path / "d.npz", dets, {"source": "gt"})
    with pytest.raises(ProtocolError, match="no entry in the Detections file: Pepper_Home_0"):
        load_inputs(_cfg(tiny_data, detections=str(tmp_path / "d.npz")))
    load_inputs(_cfg(tiny_data))  # ground truth: fine


def test_unknown_order_name(tiny_data):
    with pytest.raises(ProtocolError, match="unknown order 'sideways'"):
        load_inputs(_cfg(tiny_data, domains=(), order="sideways"))


# ---------------------------------------------------------------- end to end
def test_cl_run_end_to_end_and_resume(tmp_path, tiny_data):
    from typer.testing import CliRunner

    from edd_sim.cli import app

    runner = CliRunner()
    args = ["train", str(tiny_data), "--domains", "Home,BigOffice-2", "--folds", "2", "--epochs", "1",
            "--weights", "none", "--size", "32x18", "--workers", "1", "--threads", "1", "--quiet"]
    full = tmp_path / "full"
    res = runner.invoke(app, [*args, "--out", str(full)])
    assert res.exit_code == 0, res.output
    for name in ("config.yaml", "splits.csv", "predictions.csv", "metrics.json", "metrics.csv", "history.csv",
                 "folds/fold0/R.csv", "folds/fold1/checkpoint.pt", "folds/fold0/pools.npz"):
        assert (full / name).exists(), name
    preds = pd.read_csv(full / "predictions.csv")
    assert len(preds) == 2 * 2 * 6  # folds x steps x test images (3 per domain per fold)
    assert set(preds["trained_through"]) == {"Home", "BigOffice-2"}
    assert list(preds.columns[:5]) == ["fold", "step", "trained_through", "image_id", "domain"]
    assert ((preds[M.TRUE] >= 1) & (preds[M.TRUE] <= 5)).all().all()
    R = pd.read_csv(full / "folds/fold0/R.csv", index_col=0)
    assert list(R.index) == ["Home", "BigOffice-2"] and list(R.columns) == ["Home", "BigOffice-2"]
    metrics = json.loads((full / "metrics.json").read_text())
    assert metrics["summary"]["overall"]["rmse"]["mean"] > 0

    # interrupted after the first domain of fold 0, then resumed: the same predictions
    part = tmp_path / "part"
    res = runner.invoke(app, [*args, "--out", str(part), "--stop-after", "1"])
    assert res.exit_code == 0, res.output
    assert (part / "folds/fold0/predictions-step0.csv").exists() and not (part / "predictions.csv").exists()
    res = runner.invoke(app, [*args, "--out", str(part)])
    assert res.exit_code == 0, res.output
    pd.testing.assert_frame_equal(pd.read_csv(part / "predictions.csv"), preds)

    # a different config in the same folder is refused
    res = runner.invoke(app, [*args[:-1], "--epochs", "2", "--out", str(part)])
    assert res.exit_code == 2 and "different config" in res.output

    # everything reported is recomputable from predictions.csv
    shutil.copy(full / "metrics.json", tmp_path / "m.json")
    res = runner.invoke(app, ["evaluate", str(full)])
    assert res.exit_code == 0, res.output
    assert json.loads((full / "metrics.json").read_text()) == json.loads((tmp_path / "m.json").read_text())

    # evaluating on the run's own data reproduces the final test predictions
    res = runner.invoke(app, ["evaluate", str(full), "--data", str(tiny_data)])
    assert res.exit_code == 0, res.output
    again = pd.read_csv(full / "eval" / tiny_data.name / "predictions.csv")
    final = preds[preds["step"] == 1].sort_values(["fold", "image_id"]).reset_index(drop=True)
    again = again.sort_values(["fold", "image_id"]).reset_index(drop=True)
    np.testing.assert_allclose(again[M.PRED].to_numpy(), final[M.PRED].to_numpy(), atol=1e-5)

    res = runner.invoke(app, ["table", str(full), str(part), "--csv", str(tmp_path / "t.csv")])
    assert res.exit_code == 0, res.output
    assert list(pd.read_csv(tmp_path / "t.csv")["run"])[2:] == ["train mean (no image)"]  # fixtures: no ceiling

    # random encoders: PreciseBN is on by default and recorded
    import yaml

    assert yaml.safe_load((full / "config.yaml").read_text())["resolved"]["precise_bn"] is True

    # the no-image floor: each fold and step predicts the mean training scores of the domains seen so far
    from edd_sim.constants import ACTIONS
    from edd_sim.data.dataset import load_dataset
    from learners.references import reference_predictions

    floor = reference_predictions(full, "floor")
    assert len(floor) == len(preds) and (floor[M.TRUE].to_numpy() == preds[M.TRUE].to_numpy()).all()
    splits = pd.read_csv(full / "splits.csv")
    scores = load_dataset(tiny_data).set_index("image_id")[list(ACTIONS)]
    train = splits[(splits["fold"] == 1) & (splits["part"] == "train") & (splits["domain"] == "Home")]
    step0 = floor[(floor["fold"] == 1) & (floor["step"] == 0)]
    np.testing.assert_allclose(step0[M.PRED].to_numpy(), np.tile(scores.loc[train["image_id"]].mean(), (6, 1)))

    # the noise-free ceiling needs the norm model's expected scores, which fixture sidecars do not hold
    assert reference_predictions(full, "ceiling") is None


def test_precise_bn_gives_eval_mode_the_statistics_of_the_samples():
    """Stale running statistics make a random MobileNetV2's eval-mode features ignore the image; update_bn
    recomputes them on the given samples, so eval mode then normalises like train mode on that batch."""
    import torch

    from learners.networks import build_model
    from learners.train import update_bn

    torch.manual_seed(0)
    model, _ = build_model("single", "none")
    views = torch.randint(0, 256, (64, 1, 3, 36, 64), dtype=torch.uint8)
    x = model.normalise(views[:, 0])
    model.eval()
    with torch.no_grad():
        stale = model.encoder(x)
    assert float(stale.std(0).max()) < 1e-3  # untouched statistics (mean 0, var 1): features collapse
    update_bn(model, views, idx=np.arange(64), device="cpu", batch=64)
    with torch.no_grad():
        fresh = model.encoder(x)
        model.train()
        batch = model.encoder(x)
    assert float(fresh.std(0).mean()) > 0.1
    # equal up to the unbiased (running) vs biased (batch) variance, compounded over the layers
    assert np.corrcoef(fresh.numpy().ravel(), batch.numpy().ravel())[0, 1] > 0.99
    assert float((fresh - batch).abs().mean()) < 0.1


def test_a_model_that_ignores_its_input_is_reported(tmp_path, tiny_data):
    """Without PreciseBN a randomly initialised model trained for one step predicts one constant vector."""
    from learners.runner import run_experiment

    logged = []
    run_experiment(_cfg(tiny_data, precise_bn="off"), tmp_path / "off", progress=False, log=logged.append)
    assert any("predicts the same scores for every test image" in line for line in logged)
    preds = pd.read_csv(tmp_path / "off" / "predictions.csv")
    assert preds.groupby(["fold", "step"])[M.PRED].std().max().max() < 1e-3
    logged.clear()
    run_experiment(_cfg(tiny_data, precise_bn="on"), tmp_path / "on", progress=False, log=logged.append)
    assert not any("predicts the same scores" in line for line in logged)


def test_precise_bn_setting():
    cfg = RunConfig(data="x")
    assert cfg.settings(random_encoders=True).precise_bn and not cfg.settings(random_encoders=False).precise_bn
    assert RunConfig(data="x", precise_bn="on").settings().precise_bn
    assert not RunConfig(data="x", precise_bn="off").settings(random_encoders=True).precise_bn


def test_named_orders_resolve():
    from edd_sim.constants import PAPER_DOMAINS
    from learners.protocol import resolve_order

    assert resolve_order(RunConfig(data="x", order="default")) == list(PAPER_DOMAINS)
    for name in ("complexity-up", "complexity-down", "contrast-a", "contrast-b"):
        assert sorted(resolve_order(RunConfig(data="x", order=name))) == sorted(PAPER_DOMAINS)
    assert resolve_order(RunConfig(data="x", order="complexity-up"))[0] == "Hallway"


def test_joint_run_on_real_layout_with_a_detections_file(tmp_path):
    """Real data has no sidecars: the decomposition reads a segmentation source's Detections file."""
    from edd_sim.data.dataset import gt_detections, load_dataset
    from edd_sim.data.detections_io import save_detections
    from learners.runner import run_experiment

    rendered = write_fixture_dataset(tmp_path / "rendered", ("Home", "BigOffice-2"), 6, size=(36, 64), seed=4)
    real = write_fixture_dataset(tmp_path / "real", ("Home", "BigOffice-2"), 6, size=(36, 64), seed=4,
                                 sidecars=False)
    dets = {r["image_id"]: gt_detections(r) for _, r in load_dataset(rendered).iterrows()}
    path = save_detections(tmp_path / "dets.npz", dets, {"source": "gt"})
    with pytest.raises(ProtocolError, match="real data needs --detections"):
        load_inputs(_cfg(real, regime="joint"))
    out = run_experiment(_cfg(real, regime="joint", detections=str(path)), tmp_path / "joint",
                         progress=False, log=lambda *a: None)
    preds = pd.read_csv(out / "predictions.csv")
    assert set(preds["trained_through"]) == {"joint"} and len(preds) == 2 * 6
    R = pd.read_csv(out / "folds/fold1/R.csv", index_col=0)
    assert R.shape == (1, 2)
    summary = json.loads((out / "metrics.json").read_text())["summary"]
    assert summary["overall"]["bwt"]["mean"] is None and summary["home"]["rmse"]["mean"] > 0


def test_ft_single_branch_run(tmp_path, tiny_data):
    from learners.runner import run_experiment

    out = run_experiment(_cfg(tiny_data, regime="ft", arch="single", strategy="nodec"), tmp_path / "ft",
                         progress=False, log=lambda *a: None)
    assert not (out / "folds/fold0/pools.npz").exists()
    summary = json.loads((out / "metrics.json").read_text())["summary"]
    assert summary["overall"]["bwt"]["mean"] is not None
