"""Reference predictors (floor, ceiling, perception oracle, mask geometry) and learning curves."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

pytest.importorskip("torch")

sys.path.insert(0, str(Path(__file__).parent))

from learners import metrics as M  # noqa: E402
from learners import references as R  # noqa: E402


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    """A real rendered dataset: two domains x 8 scenes at 64x36 (features, expected scores, masks)."""
    from edd_sim.data.generate import generate

    root = tmp_path_factory.mktemp("rendered")
    generate(["Home", "BigOffice-2"], 8, seed=5, out=root, width=64, height=36, progress=False)
    return root


def test_geometry_row_reads_boxes_relative_to_the_robot():
    boxes = np.array([[10, 10, 20, 30], [40, 10, 50, 30], [22, 10, 28, 30], [0, 25, 4, 30]], float)
    row = R.geometry_row(["robot", "human", "human", "dog"], boxes, height=36, width=64)
    assert row[:4] == [2.0, 1.0, 1.0, 0.0]  # humans, robots, dogs, cats
    nearest = row[9:14]  # the closest human: bottom centre 25 px right of the robot's = 1.25 robot heights
    assert nearest[0] == pytest.approx(10 / 20) and nearest[1] == 0 and nearest[3] == 1.0 and nearest[4] == 1.0
    assert R.geometry_row(["human"], boxes[:1], height=36, width=64)[1] == 0  # no robot: no geometry, same length
    assert len(R.geometry_row(["human"], boxes[:1], height=36, width=64)) == len(row)


def test_fraction_of_gap():
    assert R.fraction_of_gap(0.77, 0.77, 0.58) == 0 and R.fraction_of_gap(0.58, 0.77, 0.58) == pytest.approx(1)
    assert R.fraction_of_gap(0.675, 0.77, 0.58) == pytest.approx(0.5)
    assert R.fraction_of_gap(0.6, 0.5, 0.7) == pytest.approx(0.5)  # PCC: higher is better, same formula


def test_oracle_features_transform_sentinels(rendered):
    from edd_sim.data.dataset import load_dataset

    table = load_dataset(rendered)
    x = R.oracle_features(table)
    assert x.shape[0] == 16 and np.isfinite(x).all()
    # each distance becomes (capped distance, absent flag), each direction (sin, cos): the sentinels
    # (50 m, 1000 degrees) never reach the head
    assert x.shape[1] == 29 + len(R._DISTANCE) + len(R._DIRECTION)
    col = 0
    for name in R.MANNERSDB_FEATURES:
        if name in R._DIRECTION:
            assert np.abs(x[:, col : col + 2]).max() <= 1.0
            col += 2
        elif name in R._DISTANCE:
            assert x[:, col].max() <= 10.0 and set(np.unique(x[:, col + 1])) <= {0.0, 1.0}
            col += 2
        else:
            col += 1


def test_curve_with_every_reference(rendered, tmp_path):
    from learners.curve import run_curve
    from learners.protocol import RunConfig

    base = RunConfig(data=str(rendered), domains=("Home", "BigOffice-2"), order=None, folds=2, epochs=1,
                     workers=1, threads=1, regime="cl")
    table = run_curve(base, [8], sizes=[(18, 32)], weights=["none"], out=tmp_path, progress=False, log=lambda *_: None)
    rows = dict(zip(table["row"], table.to_dict("records")))
    assert set(rows) == {"EDD (dual)", *R.LABELS.values()}
    assert rows[R.LABELS["floor"]]["gap_rmse"] == pytest.approx(0, abs=1e-9)
    assert rows[R.LABELS["ceiling"]]["gap_rmse"] == pytest.approx(1)
    assert rows["EDD (dual)"]["init"] == "random" and rows["EDD (dual)"]["epochs_to_best"] == 1
    assert (tmp_path / "curve.csv").exists() and (tmp_path / "curve.png").stat().st_size > 1000
    run = tmp_path / "runs" / "n8-32x18-none"
    # each reference scores the run's own test images at every step
    preds = pd.read_csv(run / "predictions.csv")
    keys = ["fold", "step", "image_id"]
    for name in ("floor", "ceiling", "oracle", "geometry"):
        ref = pd.read_csv(run / "references" / f"{name}.csv")
        both = preds.merge(ref, on=keys, suffixes=("", "_ref"), validate="one_to_one")
        assert len(both) == len(preds) == len(ref)
        np.testing.assert_array_equal(both[M.TRUE].to_numpy(), both[[c + "_ref" for c in M.TRUE]].to_numpy())


def test_table_carries_floor_and_ceiling(rendered, tmp_path):
    from typer.testing import CliRunner

    from edd_sim.cli import app

    runner = CliRunner()
    run = tmp_path / "run"
    res = runner.invoke(app, ["train", str(rendered), "--domains", "Home,BigOffice-2", "--folds", "2", "--epochs",
                              "1", "--weights", "none", "--size", "32x18", "--workers", "1", "--threads", "1",
                              "--quiet", "--out", str(run)])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["table", str(run), "--csv", str(tmp_path / "t.csv")])
    assert res.exit_code == 0, res.output
    assert list(pd.read_csv(tmp_path / "t.csv")["run"])[1:] == [R.LABELS["floor"], R.LABELS["ceiling"]]
    ft = tmp_path / "ft"
    res = runner.invoke(app, ["train", str(rendered), "--domains", "Home,BigOffice-2", "--folds", "2", "--epochs",
                              "1", "--weights", "none", "--size", "32x18", "--workers", "1", "--threads", "1",
                              "--quiet", "--regime", "ft", "--out", str(ft)])
    assert res.exit_code == 0, res.output
    res = runner.invoke(app, ["table", str(run), str(ft), "--versus", str(run), "--references", "none", "--csv",
                              str(tmp_path / "v.csv")])
    assert res.exit_code == 0, res.output
    table = pd.read_csv(tmp_path / "v.csv")
    assert list(table["run"])[-1] == "ft - run (paired)" and len(table) == 3
    import json

    a, b = (json.loads((r / "metrics.json").read_text())["summary"]["overall"]["rmse"]["folds"] for r in (ft, run))
    assert table["overall rmse"].iloc[-1].startswith(f"{np.mean(np.subtract(a, b)):.2f}")
    res = runner.invoke(app, ["table", str(run), "--references", "floor,bogus"])
    assert res.exit_code == 2 and "--references" in res.output and "bogus" in res.output


def test_sweep_gap_table_is_each_folds_fraction_of_its_own_gap(rendered, tmp_path):
    """``edd-sim sweep``'s gap table (results.md, gap.csv); ``--min-delta`` reaches the run's config."""
    import json
    import types

    import yaml
    from typer.testing import CliRunner

    from edd_sim.cli import app
    from learners.sweep_report import gap_table

    run = tmp_path / "run"
    res = CliRunner().invoke(app, ["train", str(rendered), "--domains", "Home,BigOffice-2", "--folds", "2",
                                   "--epochs", "2", "--weights", "none", "--size", "32x18", "--workers", "1",
                                   "--threads", "1", "--min-delta", "0", "--quiet", "--out", str(run)])
    assert res.exit_code == 0, res.output
    assert yaml.safe_load((run / "config.yaml").read_text())["config"]["min_delta"] == 0.0
    row = gap_table([types.SimpleNamespace(name="a")], {"a": run}).iloc[0]
    refs = R.reference_summaries(run, names=("floor", "ceiling"))
    folds = json.loads((run / "metrics.json").read_text())["summary"]["overall"]["rmse"]["folds"]
    floor, ceiling = (refs[R.LABELS[k]]["summary"]["overall"]["rmse"]["folds"] for k in ("floor", "ceiling"))
    expected = [R.fraction_of_gap(v, f, c) for v, f, c in zip(folds, floor, ceiling)]
    assert row["trial"] == "a" and row["gap_rmse"] == pytest.approx(np.mean(expected))
    assert row["gap_rmse_sd"] == pytest.approx(np.std(expected, ddof=1))
    from learners.sweep_report import write_results

    trial = types.SimpleNamespace(name="a", config=types.SimpleNamespace(regime="cl"))
    written = write_results([trial], {"a": run}, tmp_path / "sweep")
    assert written["gap.csv"].exists()
    assert f"| a | {R.gap_text(row, 'rmse')} | {R.gap_text(row, 'pcc')} |" in written["results"].read_text()
    res = CliRunner().invoke(app, ["train", str(rendered), "--min-delta", "-1", "--out", str(tmp_path / "bad")])
    assert res.exit_code == 2 and "--min-delta must be a finite number >= 0" in res.output
    assert not (tmp_path / "bad").exists()


@pytest.mark.slow
def test_learned_references_in_worker_processes_equal_those_trained_here(rendered, tmp_path):
    """``workers=2`` trains the two learned references side by side, one torch thread each: the same
    predictions, byte for byte, as training them here on one thread."""
    import shutil

    import torch
    from typer.testing import CliRunner

    from edd_sim.cli import app

    run = tmp_path / "run"
    res = CliRunner().invoke(app, ["train", str(rendered), "--domains", "Home,BigOffice-2", "--folds", "2",
                                   "--epochs", "1", "--weights", "none", "--size", "32x18", "--workers", "1",
                                   "--threads", "1", "--quiet", "--out", str(run)])
    assert res.exit_code == 0, res.output
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        R.reference_summaries(run, names=R.LEARNED)
    finally:
        torch.set_num_threads(threads)
    stored = {name: (run / "references" / f"{name}.csv").read_bytes() for name in R.LEARNED}
    shutil.rmtree(run / "references")
    pooled = R.reference_summaries(run, names=R.LEARNED, workers=2)
    assert {name: (run / "references" / f"{name}.csv").read_bytes() for name in R.LEARNED} == stored
    assert set(pooled) == {R.LABELS[name] for name in R.LEARNED}
