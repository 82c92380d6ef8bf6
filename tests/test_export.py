"""edd-sim export: a sequence ``generate`` wrote, read back with the real ``datasets`` and ``webdataset``
libraries, gives the source's scores, domains, raters and masks."""

import json
import sys

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

from edd_sim.cli import app
from edd_sim.constants import ACTIONS
from edd_sim.data.dataset import gt_detections, load_dataset
from edd_sim.data.samples import rater_answers
from tests.fixtures import cli_error

datasets = pytest.importorskip("datasets", reason="the hf extra (scripts/setup.sh installs it)")
wds = pytest.importorskip("webdataset", reason="the webdataset extra (scripts/setup.sh installs it)")


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    return float((a & b).sum() / max(1, (a | b).sum()))


def _check_record(record: dict, row, answers) -> None:
    from edd_sim.data.detections_io import decode_masks

    assert record["domain"] == row["domain"] and record["ref"] == str(row["ref"])
    np.testing.assert_allclose(record["scores"], [row[a] for a in ACTIONS], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(np.asarray(record["rater_scores"], np.float32), answers.scores)
    assert record["raters"] == answers.raters == ["sim-0", "sim-1", "sim-2"]
    det = gt_detections(row)
    assert record["classes"] == det.classes and len(record["masks"]) == len(det) > 0
    for mask, truth in zip(record["masks"], det.masks):
        decoded = decode_masks([mask["counts"].encode()], mask["size"])[0]
        assert decoded.shape == truth.shape and _iou(decoded, truth) == 1.0
    np.testing.assert_allclose(record["boxes"], det.boxes, rtol=0, atol=1e-4)
    assert record["expected"] is not None and 1 <= min(record["expected"]) <= max(record["expected"]) <= 5


def test_hf_export_round_trips_through_datasets(rendered_sequence, tmp_path):
    out = tmp_path / "hf"
    result = CliRunner().invoke(app, ["export", str(rendered_sequence), str(out), "--format", "hf",
                                      "--shard-mb", "0.05"])
    assert result.exit_code == 0, result.output
    shards = sorted((out / "data").glob("train-*.parquet"))
    assert len(shards) >= 2  # 0.05 MB shards of twelve ~10 kB images
    ds = datasets.load_dataset("parquet", data_files=str(out / "data" / "*.parquet"), split="train")
    assert isinstance(ds.features["image"], datasets.Image)
    source = load_dataset(rendered_sequence)
    answers = rater_answers(source)
    assert ds["image_id"] == list(source["image_id"]) and ds["domain"] == list(source["domain"])
    for record, row in zip(ds, source.to_dict("records")):
        _check_record(record, row, answers[row["image_id"]])
        image = np.asarray(record["image"].convert("RGB"))
        assert image.shape == (54, 96, 3)
    card = (out / "README.md").read_text()
    meta = yaml.safe_load(card.split("---\n")[1])
    assert meta["license"] == "mit" and meta["configs"][0]["data_files"][0]["path"] == "data/train-*.parquet"
    generated = meta["edd_sim"]["generated"]["Rendered"]
    manifest = json.loads((rendered_sequence / "Rendered" / "manifest.json").read_text())
    assert generated["seed"] == manifest["seed"] == 3
    assert generated["specs"] == {d: s["sha256"] for d, s in manifest["specs"].items()}
    assert "not human judgements" in card.replace("**", "").replace("\n", " ")
    by_card = datasets.load_dataset(str(out), split="train")  # the card's configs find the shards
    assert by_card.num_rows == len(source)


def test_webdataset_shards_read_back(rendered_sequence, tmp_path):
    out = tmp_path / "wds"
    result = CliRunner().invoke(app, ["export", str(rendered_sequence), str(out), "--format", "webdataset",
                                      "--shard-mb", "0.04"])
    assert result.exit_code == 0, result.output
    shards = sorted(out.glob("shard-*.tar"))
    assert len(shards) >= 2
    source = load_dataset(rendered_sequence)
    answers = rater_answers(source)
    rows = {r["image_id"]: r for r in source.to_dict("records")}
    ds = wds.WebDataset([str(p) for p in shards], shardshuffle=False).decode("rgb8")
    seen = []
    for sample in ds:
        meta = sample["json"]
        seen.append(meta["image_id"])
        assert sample["png"].shape == (54, 96, 3) and sample["png"].dtype == np.uint8
        _check_record(meta, rows[meta["image_id"]], answers[meta["image_id"]])
    assert seen == list(source["image_id"])


def test_export_errors_are_one_line(rendered_sequence, tmp_path, monkeypatch):
    runner = CliRunner()
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("")
    message = cli_error(runner, app, ["export", str(rendered_sequence), str(tmp_path / "full"), "--format", "hf"])
    assert "OUT is not empty" in message
    message = cli_error(runner, app, ["export", str(rendered_sequence), str(tmp_path / "o"), "--format", "tfrecord"])
    assert "--format 'tfrecord': expected one of hf, webdataset" in message
    monkeypatch.setitem(sys.modules, "datasets", None)  # what an environment without the extra imports
    message = cli_error(runner, app, ["export", str(rendered_sequence), str(tmp_path / "o"), "--format", "hf"])
    assert message == "error: --format hf needs the hf extra: pip install 'edd-sim[hf]' (the datasets package)"
