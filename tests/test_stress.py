"""``edd-sim segment`` (cached, resumable Detections files) and ``edd-sim stress`` (issue 5)."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from fixtures import write_fixture_dataset  # noqa: E402

from edd_sim.data.dataset import gt_detections, load_dataset  # noqa: E402
from edd_sim.data.detections_io import load_detections  # noqa: E402
from edd_sim.segmentation import stress as S  # noqa: E402
from edd_sim.segmentation import stress_report as SR  # noqa: E402
from edd_sim.segmentation.segment import SegmentError, partial_dir, segment_dataset  # noqa: E402


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return write_fixture_dataset(tmp_path_factory.mktemp("seg"), ("Home", "BigOffice-2"), 5, size=(54, 96), seed=3)


@pytest.fixture(autouse=True)
def one_thread():
    import torch

    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


def _invoke(args):
    from typer.testing import CliRunner

    from edd_sim.cli import app

    res = CliRunner().invoke(app, [str(a) for a in args])
    assert res.exit_code == 0, res.output
    return res


def _same(a, b):
    assert a.classes == b.classes
    np.testing.assert_array_equal(a.masks, b.masks)
    np.testing.assert_allclose(a.boxes, b.boxes)
    np.testing.assert_allclose(a.scores, b.scores)


# ---------------------------------------------------------------- segment
def test_segment_cli_writes_a_file_the_loader_and_learner_read(tmp_path, data):
    from learners.protocol import RunConfig, load_inputs

    out = tmp_path / "gt.npz"
    res = _invoke(["segment", data, "--source", "gt", "--out", out, "--quiet"])
    assert str(out) in res.output
    dets = load_detections(out)
    df = load_dataset(data)
    assert set(dets) == set(df["image_id"]) and len(dets) == 10
    meta = dets.meta
    assert meta["source"] == "gt" and meta["version"] == "1" and meta["settings"] == {}
    assert meta["corruptions"] == [] and meta["images"] == 10 and meta["dataset"] == str(data.resolve())
    for row in df.to_dict("records"):
        _same(dets[row["image_id"]], gt_detections(row))
    assert not partial_dir(out).exists()
    # the learner's --detections takes it
    load_inputs(RunConfig(data=str(data), domains=("Home", "BigOffice-2"), folds=2, weights="none",
                          detections=str(out)))
    # the same command again: up to date; other settings into the same file: refused
    assert "up to date" in _invoke(["segment", data, "--source", "gt", "--out", out]).output
    from typer.testing import CliRunner

    from edd_sim.cli import app

    res = CliRunner().invoke(app, ["segment", str(data), "--source", "gt", "--corrupt", "missed:2", "--out", str(out)])
    assert res.exit_code == 2 and "different run" in res.output


def test_segment_resumes_after_an_interruption(tmp_path, data):
    full = segment_dataset(data, "gt", corruptions=["jitter:3", "spurious:4"], seed=7, out=tmp_path / "full.npz",
                           progress=False,
                           log=lambda *a: None)
    out = tmp_path / "part.npz"
    logs = []
    assert segment_dataset(data, "gt", corruptions=["jitter:3", "spurious:4"], seed=7, out=out, chunk=2, stop_after=3,
                           progress=False,
                           log=logs.append) is None
    state = partial_dir(out)
    assert not out.exists() and len(list(state.glob("chunk-*.npz"))) == 2  # 2 + 1 images
    # another seed in the unfinished folder is refused, nothing lost
    with pytest.raises(SegmentError, match="unfinished run with other settings.*seed"):
        segment_dataset(data, "gt", corruptions=["jitter:3", "spurious:4"], seed=8, out=out, progress=False,
                        log=logs.append)
    assert len(list(state.glob("chunk-*.npz"))) == 2
    segment_dataset(data, "gt", corruptions=["jitter:3", "spurious:4"], seed=7, out=out, chunk=2, progress=False,
                    log=logs.append)
    assert any("3 of 10 images already done" in line for line in logs)
    assert not state.exists()
    a, b = load_detections(full), load_detections(out)
    assert list(a) == list(b) and a.meta == b.meta
    for image_id in a:
        _same(a[image_id], b[image_id])


def test_corrupted_source_file_differs_from_gt_as_documented(tmp_path, data):
    gt = load_detections(segment_dataset(data, "gt", corruptions=[], seed=0, out=tmp_path / "gt.npz", progress=False,
                                         log=print))
    _invoke(["segment", data, "--source", "gt", "--corrupt", "missed:5", "--seed", "3", "--out", tmp_path / "m.npz",
             "--quiet"])
    missed = load_detections(tmp_path / "m.npz")
    assert missed.meta["source"] == "gt+missed:5" and missed.meta["corruptions"] == ["missed:5"]
    assert missed.meta["seed"] == 3 and missed.meta["base"]["source"] == "gt"
    n_gt = sum(len(gt[i]) for i in gt)
    n_kept = sum(len(missed[i]) for i in missed)
    assert 0 < n_kept < n_gt  # P(dropped) = 0.6 over ~35 agents
    for i in gt:  # every kept agent is an unchanged GT agent
        g = {m.tobytes() for m in gt[i].masks}
        assert all(m.tobytes() in g for m in missed[i].masks)

    _invoke(["segment", data, "--source", "gt", "--corrupt", "dilate:3", "--out", tmp_path / "d.npz", "--quiet"])
    dil = load_detections(tmp_path / "d.npz")
    r = 3 * 54 / 144  # px at this height
    for i in gt:
        assert dil[i].classes == gt[i].classes
        for m0, m1 in zip(gt[i].masks, dil[i].masks):
            assert (m1 | m0).sum() == m1.sum() and m1.sum() > m0.sum()  # a strict superset
            # a w x h rectangle grown by r on every side (rounded corners): at most (w + 2r)(h + 2r)
            ys, xs = np.nonzero(m0)
            w, h = np.ptp(xs) + 1, np.ptp(ys) + 1
            assert m1.sum() <= (w + 2 * r) * (h + 2 * r) + 1

    # the same seed gives the same file; another seed another corruption
    again = segment_dataset(data, "gt", corruptions=["missed:5"], seed=3, out=tmp_path / "m2.npz", progress=False,
                            log=print)
    other = segment_dataset(data, "gt", corruptions=["missed:5"], seed=4, out=tmp_path / "m3.npz", progress=False,
                            log=print)
    assert [len(missed[i]) for i in missed] == [len(load_detections(again)[i]) for i in missed]
    assert [len(missed[i]) for i in missed] != [len(load_detections(other)[i]) for i in missed]


def test_segment_settings_and_bad_input(tmp_path, data):
    from typer.testing import CliRunner

    from edd_sim.cli import app

    runner = CliRunner()
    res = runner.invoke(app, ["segment", str(data), "--source", "hog", "--setting", "hit_threshold=0.5",
                              "--out", str(tmp_path / "h.npz"), "--quiet"])
    assert res.exit_code == 0, res.output
    meta = load_detections(tmp_path / "h.npz").meta
    assert meta["source"] == "hog" and meta["settings"]["hit_threshold"] == 0.5
    assert meta["version"].startswith("opencv-")
    for args, message in [(["--source", "sam9"], "unknown segmentation source 'sam9'"),
                          (["--source", "gt", "--corrupt", "missed"], "must be KIND:SEVERITY"),
                          (["--source", "gt", "--corrupt", "missed:9"], "severity 9 must be 0-5")]:
        res = runner.invoke(app, ["segment", str(data), *args, "--out", str(tmp_path / "x.npz")])
        assert res.exit_code == 2 and message in res.output, res.output


# ---------------------------------------------------------------- stress pieces
def test_parsing_settings():
    assert S.parse_severities("1-5") == [1, 2, 3, 4, 5]
    assert S.parse_severities("5,1,3") == [1, 3, 5] and S.parse_severities("1-2,4") == [1, 2, 4]
    with pytest.raises(S.StressError, match="levels must be 1-5"):
        S.parse_severities("0-3")
    assert S.parse_corruptions("all")[:2] == ["missed", "spurious"] and S.parse_corruptions("none") == []
    with pytest.raises(S.StressError, match="unknown kind"):
        S.parse_corruptions("missed,blur")
    settings = S.build_settings(["gt", "hog"], ["missed"], severities=[1, 3], base="gt")
    assert [s.label for s in settings] == ["gt", "hog", "gt+missed:1", "gt+missed:3", "none"]


def _table(runs=("bbox", "silhouette"), folds=2):
    """A hand-made robustness table: rmse = clean + slope x severity per kind, no masks = clean + 1."""
    rows = []
    for r, run in enumerate(runs):
        clean = 1.0 + 0.1 * r
        slope = {"missed": 0.1 * (r + 1), "dilate": 0.05}
        cases = [("gt", "none", 0, clean), ("hog", "none", 0, clean + 0.5), ("none", "none", 0, clean + 1.0)]
        cases += [("gt", k, s, clean + slope[k] * s) for k in slope for s in (1, 3)]
        for source, kind, sev, rmse in cases:
            row = {"run": run, "source": source, "corruption": kind, "severity": sev, "rmse": rmse, "rmse_sd": 0.01,
                   "pcc": 0.5, "pcc_sd": 0.0, "ccc": 0.4 - (rmse - clean), "ccc_sd": 0.0,
                   "pq": 1.0 - 0.1 * sev if source == "gt" else 0.2, "miou": 0.9,
                   "d_rmse": rmse - clean, "d_rmse_sd": 0.0, "d_ccc": rmse - clean, "d_ccc_sd": 0.0}
            for k in range(folds):
                row[f"rmse_fold{k}"] = rmse + 0.01 * k
                row[f"ccc_fold{k}"] = row["ccc"]
            rows.append(row)
    return pd.DataFrame(rows)


def test_mce_summary_and_plot_table(tmp_path):
    table = _table()
    mce = SR.mce_table(table, "gt", levels=[1, 3], kinds=["missed", "dilate"], runs=["bbox", "silhouette"])
    row = mce[(mce["run"] == "bbox") & (mce["corruption"] == "missed")].iloc[0]
    assert row["rmse_increase"] == pytest.approx(0.1 * 2)  # mean of 0.1 and 0.3
    assert row["rmse_mean"] == pytest.approx(1.2 + 0.005)  # folds differ by 0.01
    assert row["ce_nomask"] == pytest.approx(0.2)
    assert row["d_ccc_mean"] == pytest.approx(0.2) and row["ce_vs_ref"] == pytest.approx(1.0)
    sil = mce[(mce["run"] == "silhouette") & (mce["corruption"] == "missed")].iloc[0]
    assert sil["ce_vs_ref"] == pytest.approx(2.0)  # twice the reference run's increase
    mean = mce[(mce["run"] == "silhouette") & (mce["corruption"] == "mean")].iloc[0]
    assert mean["rmse_increase"] == pytest.approx((0.4 + 0.1) / 2)

    plot = SR.plot_table(table[table["run"] == "bbox"], "gt", several=False)
    assert list(plot.columns[:3]) == ["source", "corruption", "severity"]
    missed = plot[(plot["source"] == "gt") & (plot["corruption"] == "missed")]
    assert list(missed["severity"]) == [0, 1, 3] and missed["rmse"].iloc[0] == pytest.approx(1.0)
    both = SR.plot_table(table, "gt", several=True)
    assert {"bbox/gt", "silhouette/gt", "bbox/hog"} <= set(both["source"])

    fig = SR.robustness_figure(table, base="gt", path=tmp_path / "r.png")
    assert (tmp_path / "r.png").stat().st_size > 10_000 and len(fig.axes) == 4
    from viz.plots import robustness_curves  # the viewer's plot reads robustness.csv as it is

    robustness_curves(plot, path=tmp_path / "c.png")
    assert (tmp_path / "c.png").exists()


# ---------------------------------------------------------------- end to end
def test_stress_end_to_end_on_a_rendered_dataset(tmp_path):
    from edd_sim.data.generate import generate
    from learners import metrics as M

    data = tmp_path / "data"
    generate(["Home", "Hallway"], 6, seed=0, out=data, width=128, height=72, progress=False)
    train = ["train", data, "--regime", "cl", "--arch", "dual", "--domains", "Home,Hallway", "--folds", "2",
             "--epochs", "1", "--weights", "none", "--size", "64x36", "--threads", "1", "--workers", "1", "--quiet"]
    _invoke([*train, "--strategy", "bbox", "--out", tmp_path / "bbox"])
    _invoke([*train, "--strategy", "silhouette", "--out", tmp_path / "sil"])

    run = tmp_path / "bbox"
    res = _invoke(["stress", run, "--data", data, "--sources", "gt", "--corruptions", "missed,dilate",
                   "--severities", "1,3", "--quiet"])
    out = run / "stress"
    assert "summary.md" in res.output
    for name in ("robustness.csv", "robustness.json", "robustness.png", "summary.md", "details/robustness-full.csv",
                 "details/mce.csv", "details/quality.csv", "details/predictions.csv"):
        assert (out / name).exists(), name
    full = pd.read_csv(out / "details/robustness-full.csv")
    keys = set(zip(full["source"], full["corruption"], full["severity"]))
    assert keys == {("gt", "none", 0), ("gt", "missed", 1), ("gt", "missed", 3), ("gt", "dilate", 1),
                    ("gt", "dilate", 3), ("none", "none", 0)}
    clean = full[(full["source"] == "gt") & (full["corruption"] == "none")].iloc[0]
    assert clean["d_rmse"] == 0 and clean["d_ccc"] == 0 and clean["pq"] == pytest.approx(1.0)
    assert clean["n_images"] == 12 and clean["folds"] == 2
    nomask = full[full["source"] == "none"].iloc[0]
    assert nomask["pq"] == 0 and nomask["missed"] == clean["n_gt"] > 0
    assert (full.loc[full["corruption"] == "missed", "missed"] > 0).all()
    assert full.loc[(full["corruption"] == "missed") & (full["severity"] == 3), "pq"].iloc[0] < 1
    plot = pd.read_csv(out / "robustness.csv")
    assert set(plot.loc[plot["corruption"] == "missed", "severity"]) == {0, 1, 3}
    assert (out / "robustness.png").stat().st_size > 10_000
    doc = json.loads((out / "robustness.json").read_text())
    assert doc["meta"]["sources"]["gt"]["source"] == "gt" and len(doc["rows"]) == len(full)
    mce = pd.read_csv(out / "details/mce.csv")
    assert set(mce["corruption"]) == {"missed", "dilate", "mean"}
    # with ground-truth masks stress reproduces the run's own final test predictions
    preds = pd.read_csv(out / "details/predictions.csv")
    mine = preds[preds["source"] == "gt"].query("corruption == 'none'").sort_values("image_id")
    ran = pd.read_csv(run / "predictions.csv")
    ran = ran[ran["step"] == ran["step"].max()].sort_values("image_id")
    np.testing.assert_allclose(mine[M.PRED].to_numpy(), ran[M.PRED].to_numpy(), atol=1e-5)
    # the viewer's run reader sees the table
    from viz.rerun_run import read_run

    assert read_run(run).stress is not None and "rmse" in read_run(run).stress.columns

    # bbox vs silhouette on the same corruptions
    res = _invoke(["stress", run, tmp_path / "sil", "--data", data, "--sources", "gt", "--corruptions", "missed",
                   "--severities", "3", "--out", tmp_path / "compare", "--quiet"])
    both = pd.read_csv(tmp_path / "compare/details/robustness-full.csv")
    assert set(both["run"]) == {"bbox", "silhouette"} and set(both["strategy"]) == {"bbox", "silhouette"}
    assert (tmp_path / "sil/stress/robustness.csv").exists() and (tmp_path / "compare/robustness.png").exists()
    assert "ce_vs_ref" in pd.read_csv(tmp_path / "compare/details/mce.csv").columns

    # a subset: the first test image of each domain in each fold (2 folds x 2 domains)
    _invoke(["stress", run, "--data", data, "--sources", "gt", "--corruptions", "none", "--per-domain", "1",
             "--out", tmp_path / "subset", "--quiet"])
    sub = pd.read_csv(tmp_path / "subset/details/predictions.csv")
    splits = pd.read_csv(run / "splits.csv")
    first = splits[splits["part"] == "test"].groupby(["fold", "domain"]).head(1)
    assert sorted(sub.loc[sub["source"] == "gt", "image_id"]) == sorted(first["image_id"])
    from typer.testing import CliRunner

    from edd_sim.cli import app

    bad = CliRunner().invoke(app, ["stress", str(run), "--per-domain", "0", "--out", str(tmp_path / "bad")])
    assert bad.exit_code == 2 and "--per-domain must be an integer of at least 1" in bad.output
    assert not (tmp_path / "bad").exists()


def test_runs_with_frozen_blocks_share_the_views_they_are_both_shown(tmp_path, monkeypatch):
    """Two runs whose frozen blocks are the same (both from one initialisation) compute the social view that
    bbox and silhouette share once per setting and fold, and predict what their whole networks predict."""
    from learners import frozen
    from learners import metrics as M

    from edd_sim.data.generate import generate
    from edd_sim.io import read_rgb
    from edd_sim.segmentation.sources import source_from_spec
    from edd_sim.views.decomposition import resize_image

    data = tmp_path / "data"
    generate(["Home", "Hallway"], 6, seed=0, out=data, width=128, height=72, progress=False)
    train = ["train", data, "--domains", "Home,Hallway", "--folds", "2", "--epochs", "1", "--weights", "none",
             "--freeze-blocks", "19", "--size", "64x36", "--threads", "1", "--workers", "1", "--quiet"]
    _invoke([*train, "--strategy", "bbox", "--out", tmp_path / "bbox"])
    _invoke([*train, "--strategy", "silhouette", "--out", tmp_path / "sil"])
    df = load_dataset(data)
    states = [S._load_run(tmp_path / name, df) for name in ("bbox", "sil")]
    rows = states[0].rows
    assert rows["image_id"].tolist() == states[1].rows["image_id"].tolist()  # the same folds
    gt = S.Setting("gt")
    reduced, _, _ = S.detect_all(rows, [gt], sources={"gt": source_from_spec("gt")}, sizes={(36, 64)}, seed=0,
                                 progress=False)
    images = np.stack([resize_image(read_rgb(p), (36, 64)).transpose(2, 0, 1) for p in rows["image_path"]])
    computed = []
    real = frozen.view_trunk
    monkeypatch.setattr(frozen, "view_trunk", lambda *a, **k: computed.append(1) or real(*a, **k))
    trunks: dict = {}
    for state in states:
        shared = S.predict_setting(state, images, reduced=reduced[gt][(36, 64)], trunks=trunks)
        whole = S.predict_setting(state, images, reduced=reduced[gt][(36, 64)])  # every view through the whole network
        np.testing.assert_allclose(shared[M.PRED].to_numpy(), whole[M.PRED].to_numpy(), atol=1e-5)
    assert len(computed) == 2 * 3  # per fold: bbox's two views, then silhouette's environmental view only
