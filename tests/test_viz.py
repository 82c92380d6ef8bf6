"""Rerun recordings of a dataset and a run, read back; the static plots; the view command's guards.

One tiny rendered dataset (Home + Hallway, 2 images each; ~10 s for SAPIEN's first
frame) is shared by the module. The run folder is written by the learner's own
writers (prediction_frame, r_matrix, write_metrics) with made-up predictions.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from typer.testing import CliRunner

from edd_sim.cli import app
from edd_sim.data.dataset import gt_detections, load_dataset

runner = CliRunner()
DOMAINS = ["Home", "Hallway"]


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    from edd_sim.data.generate import generate

    root = tmp_path_factory.mktemp("viz-data")
    generate(DOMAINS, 2, seed=0, out=root, progress=False)
    return root


@pytest.fixture(scope="module")
def table(data):
    return load_dataset(data)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, data, table):
    """A finished 2-fold CL run over Home -> Hallway in the protocol's layout (fake numbers)."""
    from learners import metrics as M
    from learners.protocol import RunConfig, prediction_frame, write_csv
    from learners.runner import write_metrics

    with pytest.MonkeyPatch.context() as mp:  # numpy PCC/CCC: the numbers are made up, torchmetrics costs ~3 s
        mp.setattr(M, "_corr", _numpy_corr)
        return _write_run(tmp_path_factory.mktemp("viz-run"), data, table, M, RunConfig, prediction_frame,
                          write_csv, write_metrics)


def _write_run(run, data, table, M, RunConfig, prediction_frame, write_csv, write_metrics):
    cfg = RunConfig(data=str(data), domains=tuple(DOMAINS), order=None, folds=2, epochs=3, weights="none",
                    size=(36, 64))
    (run / "config.yaml").write_text(yaml.safe_dump({"config": cfg.to_dict(), "resolved": {"order": DOMAINS}},
                                                    sort_keys=False))
    rng = np.random.default_rng(0)
    preds, hist = [], []
    for k in range(2):
        test = table.groupby("domain", sort=False).nth(k)  # one test image per domain and fold
        fold = []
        for s, name in enumerate(DOMAINS):
            fold.append(prediction_frame(k, s, through=name, rows=test.reset_index(drop=True),
                                         pred01=rng.uniform(0, 1, (len(test), 9))))
            for e in range(3):
                hist.append({"fold": k, "step": s, "trained_through": name, "epoch": e + 1,
                             "train_loss": 0.3 / (e + 1 + s), "val_loss": 0.2 / (e + 1) + 0.01 * s,
                             "best_val": 0.0, "improved": True, "lr": 0.003 * (1 - e / 3), "samples": 4,
                             "train_s": 0.1, "epoch_s": 0.1})
        fold = pd.concat(fold, ignore_index=True)
        fdir = run / "folds" / f"fold{k}"
        for s in range(2):
            write_csv(fdir / f"predictions-step{s}.csv", fold[fold["step"] == s])
        write_csv(fdir / "R.csv", M.r_matrix(fold, DOMAINS).rename_axis("trained_through").reset_index())
        preds.append(fold)
    predictions = pd.concat(preds, ignore_index=True)
    write_csv(run / "predictions.csv", predictions)
    write_csv(run / "history.csv", pd.DataFrame(hist))
    write_metrics(run, predictions, order=DOMAINS)
    return run


def _numpy_corr(kind, pred, true):
    """Column-wise PCC or CCC of two n x d arrays (stand-in for the learner's torchmetrics kernels)."""
    p, t = np.asarray(pred, float), np.asarray(true, float)
    pc, tc = p - p.mean(0), t - t.mean(0)
    cov = (pc * tc).sum(0) / max(1, len(p) - 1)
    vp, vt = p.var(0, ddof=1), t.var(0, ddof=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        if kind == "pcc":
            return cov / np.sqrt(vp * vt)
        return 2 * cov / (vp + vt + (p.mean(0) - t.mean(0)) ** 2)


@pytest.fixture(scope="module")
def detections_file(tmp_path_factory, table):
    """GT detections with the first instance of every image dropped: a source that misses agents."""
    from edd_sim.data.detections_io import save_detections
    from edd_sim.scene.frame import Detections

    dets = {}
    for row in table.to_dict("records"):
        gt = gt_detections(row)
        dets[row["image_id"]] = Detections(gt.classes[1:], gt.boxes[1:], gt.masks[1:], gt.scores[1:] * 0.9)
    return save_detections(tmp_path_factory.mktemp("viz-det") / "missing-one.npz", dets, {"source": "drop-first"})


def _save(args, tmp_path, name="out.rrd"):
    from viz.rerun_blueprint import read_recording

    path = tmp_path / name
    result = runner.invoke(app, ["view", *map(str, args), "--save", str(path)])
    assert result.exit_code == 0, result.output + repr(result.exception)
    assert path.is_file() and f"wrote {path}" in result.output
    return read_recording(path)


def test_dataset_recording_holds_images_masks_views_and_scores(data, table, tmp_path):
    rec = _save([data], tmp_path)
    n = len(table)
    assert n == 4 and rec.application_id == "edd-sim"
    for entity in ("images/rgb", "images/instances", "images/boxes", "views/social", "views/env", "views/decoys",
                   "scores/true", "scores/expected", "scores/table", "scene/features"):
        assert rec.rows.get(f"/{entity}") == n, (entity, rec.rows)
        assert rec.timelines[f"/{entity}"] == {"image"}
    assert "/" in rec.static  # the kinds' annotation context
    assert not rec.entities("/scores/pred") and not rec.entities("/train")
    classes = {cls for cls, _, _ in rec.views}
    assert {"2D", "BarChart", "TextDocument"} <= classes
    origins = {origin for _, _, origin in rec.views}
    assert {"/images", "/views", "/scores", "/scene/features"} <= origins


def test_detections_are_compared_with_gt(data, table, detections_file, tmp_path):
    rec = _save([data, "--detections", detections_file, "--limit", "2"], tmp_path)
    for part in ("masks", "boxes", "diff", "iou"):
        assert rec.rows.get(f"/compare/drop-first/{part}") == 2, rec.rows
    assert rec.rows["/images/rgb"] == 2
    assert any("drop-first" in name for _, name, _ in rec.views)


def test_difference_image_and_iou_show_what_the_source_missed(table):
    from viz.rerun_blueprint import new_recording
    from viz.rerun_log import difference_image, log_dataset

    row = table.iloc[0].to_dict()
    gt = gt_detections(row)
    rgb = np.zeros((*gt.shape, 3), np.uint8)
    union = gt.union_mask()
    missed = gt.masks[0]
    diff = difference_image(rgb, union, union & ~missed)
    assert (diff[missed] == (235, 40, 40)).all() and (diff[union & ~missed] == (60, 200, 60)).all()
    assert (diff[~union] == 0).all()
    rec = new_recording()
    rec.memory_recording()  # keep it off disk
    counts = log_dataset(table.head(1), rec, strategy="silhouette", detections={"gt": {row["image_id"]: gt}})
    assert counts == {"images": 1, "views": 1, "compared": 1, "predicted": 0}


def test_run_recording_holds_curves_r_metrics_and_predictions(run_dir, table, tmp_path):
    rec = _save([run_dir], tmp_path, "run.rrd")
    for k in range(2):
        for d in DOMAINS:
            assert rec.rows[f"/train/fold{k}/{d}/loss"] == 3 and rec.rows[f"/train/fold{k}/{d}/val"] == 3
            assert rec.timelines[f"/train/fold{k}/{d}/loss"] == {"step"}
            assert rec.rows[f"/eval/fold{k}/rmse/{d}"] == 2  # one R row per trained domain
        for part in ("cells", "values", "rows", "columns"):  # R as a labelled heat map, a row per trained domain
            assert rec.rows[f"/eval/R/fold{k}/{part}"] == 2
    assert {"/eval/R/mean/cells", "/eval/R/mean/rows", "/eval/R/mean/columns", "/eval/metrics"} <= rec.static
    assert rec.rows["/scores/pred"] == len(table) == rec.rows["/scores/error"] == rec.rows["/images/rgb"]
    assert rec.timelines["/scores/pred"] == {"image"}
    classes = [cls for cls, _, _ in rec.views]
    assert classes.count("TimeSeries") == 3 and "BarChart" in classes and "Tensor" not in classes
    names = {name for _, name, _ in rec.views}
    assert "scores 1-5: blue true · grey expected · orange pred" in names
    assert any(n.startswith("R mean over folds (rows: trained through, columns: evaluated on") for n in names)


def test_record_run_writes_what_view_save_writes(run_dir, tmp_path):
    from edd_sim import record_run
    from viz.rerun_blueprint import read_recording

    path = record_run(run_dir, tmp_path / "api" / "run.rrd", log=lambda line: None)
    rec, saved = read_recording(path), _save([run_dir], tmp_path, "cli.rrd")
    assert rec.rows == saved.rows and rec.static == saved.static
    assert sorted(rec.views) == sorted(saved.views)
    few = read_recording(record_run(run_dir, tmp_path / "few.rrd", limit=1, images=True))
    assert few.rows["/scores/pred"] == 1


def test_score_charts_name_the_actions_and_keep_the_1_to_5_scale(data, tmp_path):
    from edd_sim.constants import ACTIONS
    from viz.charts import ACTION_SHORT, SCORE_TOP, actions_markdown

    rec = _save([data], tmp_path)
    assert {"/scores/scale", "/scores/actions"} <= rec.static
    text = actions_markdown()
    assert all(f"| {i} | {s} | {a} |" in text for i, (s, a) in enumerate(zip(ACTION_SHORT, ACTIONS)))
    assert text.startswith("**bars:** 0 Vacuum · 1 Mop") and SCORE_TOP == 5.0
    views = {name: origin for _, name, origin in rec.views}
    assert views["actions at bars 0-8"] == "/scores/actions"
    # the bar charts' legends are off (the titles name the series): nothing covers the bars
    from rerun.chunk import RrdReader

    reader = RrdReader(str(tmp_path / "out.rrd"))
    hidden = [c.to_record_batch().to_pydict()["PlotLegend:visible"] for bp in reader.blueprints()
              for c in reader.stream(store=bp).to_chunks() if c.entity_path.endswith("/PlotLegend")]
    bar_views = [cls for cls, _, _ in rec.views if cls == "BarChart"]
    assert hidden == [[[False]]] * len(bar_views) and len(bar_views) == 1


def test_r_heatmap_labels_rows_columns_and_cells():
    from viz.charts import R_CELL, r_heatmap

    order = ["Home", "BigOffice-2", "Hallway"]
    R = pd.DataFrame([[0.7, 0.8, 0.9], [0.75, 0.6, 0.85], [0.8, 0.7, 0.5]], index=order, columns=order)
    parts = r_heatmap(R, order, upto=1)
    cw, ch = R_CELL
    assert parts["cells"].shape == (4 * ch, 4 * cw, 3)  # a margin row and column for the names
    assert parts["rows"][1] == order and parts["columns"][1] == order
    centres, texts, colors = parts["values"]
    assert texts == ["0.70", "0.80", "0.90", "0.75", "0.60", "0.85"]  # the third row has not been trained yet
    assert (parts["cells"][3 * ch + 5, 1 * cw + 5] == 40).all()  # its cells are grey
    np.testing.assert_allclose(centres[0], [1.5 * cw, 1.5 * ch])
    x_rows, y_cols = parts["rows"][0][:, 0], parts["columns"][0][:, 1]
    assert (x_rows < cw).all() and (y_cols < ch).all()  # names sit in the margins, on the image
    lo, hi = parts["range"]
    assert (lo, hi) == (0.6, 0.9)
    low = parts["cells"][2 * ch + 5, 2 * cw + 5]  # 0.60: the lowest RMSE is viridis_r's yellow end
    assert low[0] > 200 and low[1] > 200 and low[2] < 100


def test_run_predictions_are_each_images_last_step(run_dir):
    from viz.rerun_run import read_run, run_predictions

    run = read_run(run_dir)
    pred = run_predictions(run)
    assert pred.index.is_unique and set(pred["step"]) == {1}
    assert run.folds == [0, 1] and run.order == DOMAINS
    assert list(run.R[0].columns) == DOMAINS


def test_metrics_markdown_has_the_groups_and_r(run_dir):
    from viz.rerun_run import metrics_markdown, read_run

    run = read_run(run_dir)
    text = metrics_markdown(run.metrics, run.R, order=run.order, config=run.config)
    for word in ("overall", "home", "office", "BWT", "Home → Hallway", "trained through"):
        assert word in text, word


def test_plots_write_pngs(run_dir, tmp_path):
    import cv2

    from viz.plots import r_matrix_heatmap, robustness_curves, training_curves
    from viz.run_plots import run_report
    from viz.rerun_run import mean_r, read_run

    run = read_run(run_dir)
    written = run_report(run_dir, tmp_path / "plots")
    assert [p.name for p in written] == ["training-curves.png", "R-matrix.png"]
    training_curves(run.history, path=tmp_path / "t.png")
    r_matrix_heatmap(mean_r(run.R, run.order), path=tmp_path / "r.png")
    stress = pd.DataFrame([{"source": s, "corruption": c, "severity": v, "rmse": 0.8 + 0.05 * v, "pcc": 0.5 - 0.04 * v,
                            "rmse_sd": 0.02} for s in ("gt", "hog") for c in ("erode", "missed") for v in range(4)])
    robustness_curves(stress, path=tmp_path / "rob.png")
    for p in [*written, tmp_path / "t.png", tmp_path / "r.png", tmp_path / "rob.png"]:
        image = cv2.imread(str(p))
        assert image is not None and image.shape[0] > 100, p
    with pytest.raises(ValueError, match="severity"):
        robustness_curves(stress.drop(columns="severity"))


def test_robustness_is_logged_on_a_severity_timeline(tmp_path):
    from viz.rerun_blueprint import new_recording, read_recording
    from viz.rerun_run import log_robustness

    rec = new_recording()
    rec.save(tmp_path / "s.rrd")
    stress = pd.DataFrame([{"source": "gt", "corruption": "erode", "severity": v, "rmse": 1.0 + v} for v in range(3)])
    assert log_robustness(rec, stress) == 3
    rec.flush()
    rec.disconnect()
    summary = read_recording(tmp_path / "s.rrd")
    assert summary.rows["/stress/gt/erode/rmse"] == 3
    assert summary.timelines["/stress/gt/erode/rmse"] == {"severity"}


def test_native_viewer_without_display_says_what_to_do(data, monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setattr("sys.platform", "linux")
    result = runner.invoke(app, ["view", str(data)])
    assert result.exit_code == 2
    assert "--save" in result.output and "--web" in result.output


def test_bad_inputs_fail_clearly(tmp_path, data):
    result = runner.invoke(app, ["view", str(tmp_path / "nothing"), "--save", str(tmp_path / "x.rrd")])
    assert result.exit_code == 2 and "nothing" in result.output
    result = runner.invoke(app, ["view", str(data), "--strategy", "blur", "--save", str(tmp_path / "x.rrd")])
    assert result.exit_code == 2 and "blur" in result.output and "bbox" in result.output


@pytest.mark.parametrize("broken", ["image_path", "mask_path"])
def test_an_unreadable_image_or_mask_fails_in_one_line_and_writes_no_recording(tmp_path, data, table, broken):
    import shutil

    copy = tmp_path / "data"
    shutil.copytree(data, copy)
    path = copy / Path(table[broken].iloc[-1]).relative_to(data)
    path.write_bytes(b"not a png")
    out = tmp_path / "out" / "x.rrd"
    result = runner.invoke(app, ["view", str(copy), "--save", str(out)])
    assert result.exit_code == 2, result.output + repr(result.exception)
    errors = [line for line in result.output.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and str(path) in errors[0] and "Traceback" not in result.output
    assert list((tmp_path / "out").iterdir()) == []  # no recording, no temporary


def test_entity_paths_are_documented():
    from viz import rerun_log

    for path in rerun_log.ENTITY_PATHS:
        assert path.split("/<")[0] in rerun_log.__doc__, path
    assert json.dumps(rerun_log.ENTITY_PATHS)


def test_web_serves_the_viewer_and_prints_its_address(data):
    import socket
    import threading
    import urllib.request

    def free_port():
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            return s.getsockname()[1]

    port, grpc = free_port(), free_port()
    got = {}

    def fetch():
        for _ in range(100):
            try:
                with urllib.request.urlopen(f"http://localhost:{port}/", timeout=1) as r:
                    got["status"], got["html"] = r.status, r.read(4000).decode("utf-8", "replace")
                    return
            except OSError:
                threading.Event().wait(0.1)

    thread = threading.Thread(target=fetch, daemon=True)
    thread.start()
    result = runner.invoke(app, ["view", str(data), "--web", "--port", str(port), "--grpc-port", str(grpc),
                                 "--limit", "1", "--serve-seconds", "1"])
    thread.join(5)
    assert result.exit_code == 0, result.output + repr(result.exception)
    assert f"http://localhost:{port}/?url=rerun%2Bhttp%3A%2F%2F" in result.output
    assert got.get("status") == 200 and "rerun" in got["html"].lower()


def _probe_metrics():
    rows = [("baseline", "baseline", "none", 0, 0.80, 0.03), ("dim:1", "dim", "lighting", 1, 0.805, 0.03),
            ("dim:3", "dim", "lighting", 3, 0.81, 0.04), ("nao:1", "nao", "embodiment", 1, 0.79, 0.02)]
    out = []
    for s, shift, kind, sev, rmse, sd in rows:
        out.append({"set": s, "shift": shift, "kind": kind, "severity": sev, "domain": "overall", "n": 10, "folds": 2,
                    "rmse": rmse, "rmse_sd": sd, "d_rmse": rmse - 0.80, "d_rmse_sd": sd,
                    "pcc": 0.5, "pcc_sd": 0.01, "d_pcc": 0.0, "d_pcc_sd": 0.01,
                    "ccc": 0.4, "ccc_sd": 0.01, "d_ccc": 0.0, "d_ccc_sd": 0.01})
    return pd.DataFrame(out)


def test_probe_plots_draw_unordered_shifts_as_points_with_the_fold_sd_band(tmp_path):
    import matplotlib.pyplot as plt

    from edd_sim.probe.report import MIN_SPAN, plot_shift_change, robustness_frame, shift_metrics_figure

    metrics = _probe_metrics()
    frame = robustness_frame(metrics)
    assert sorted(frame.loc[frame["corruption"] == "dim", "severity"]) == [0, 1, 3]  # a line from the baseline
    assert frame.loc[frame["corruption"] == "nao", "severity"].tolist() == [1]  # no step from the baseline
    fig = shift_metrics_figure(metrics)
    ax = fig.axes[0]  # RMSE
    lines = {c.get_label(): c.lines[0] for c in ax.containers}  # errorbar containers: their data line
    dim, nao = lines["dim"], lines["nao (embodiment, no severity)"]
    assert list(dim.get_xdata()) == [0, 1, 3] and dim.get_linestyle() == "-"
    assert len(nao.get_xdata()) == 1 and nao.get_linestyle() == "None" and nao.get_xdata()[0] > 3
    band = [p for p in ax.patches if p.get_label() == "baseline ± fold SD"][0]
    assert np.isclose(band.get_y(), 0.77) and np.isclose(band.get_y() + band.get_height(), 0.83)
    # the PCC panel's changes are 0 +- 0.01: its axis still spans MIN_SPAN, not 0.02
    y0, y1 = fig.axes[1].get_ylim()
    assert y1 - y0 >= MIN_SPAN
    assert [t.get_text() for t in ax.get_xticklabels()][-1] == "nao:1"
    plt.close(fig)
    assert plot_shift_change(metrics, tmp_path / "change.png").stat().st_size > 5000
