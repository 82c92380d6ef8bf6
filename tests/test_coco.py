"""COCO in and out: masks round-trip through pycocotools, any segmenter's COCO results import, stress runs on them."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from pycocotools import mask as coco_mask

from tests.fixtures import write_fixture_dataset

pytest.importorskip("cv2")
# pycocotools 2.0.11's decode passes copy=False to its own __array__ under numpy 2 (harmless)
pytestmark = pytest.mark.filterwarnings("ignore:__array__ implementation doesn't accept:DeprecationWarning")

from edd_sim.data.dataset import gt_detections, load_dataset  # noqa: E402
from edd_sim.data.detections_io import (FORMAT, load_detections, rle_encode, rle_string_sums,  # noqa: E402
                                   save_detections)
from edd_sim.scene.frame import Detections, boxes_from_masks  # noqa: E402
from edd_sim.segmentation import make_source  # noqa: E402
from edd_sim.segmentation.base import SourceContext  # noqa: E402
from edd_sim.segmentation.coco import CocoError, coco_evaluate, parse_categories  # noqa: E402
from edd_sim.segmentation.segment import segment_dataset  # noqa: E402


@pytest.fixture(scope="module")
def data(tmp_path_factory):
    return write_fixture_dataset(tmp_path_factory.mktemp("coco"), ("Home", "BigOffice-2"), 4, size=(54, 96), seed=5)


def _invoke(args, code=0):
    from typer.testing import CliRunner

    from edd_sim.cli import app

    res = CliRunner().invoke(app, [str(a) for a in args])
    assert res.exit_code == code, res.output
    return res


def _masks(rng, shape=(37, 53)):
    """Edge cases of run-length coding: empty, full, first/last pixel, one column, noise, a blob."""
    h, w = shape
    out = [np.zeros(shape, bool), np.ones(shape, bool), np.zeros(shape, bool), np.zeros(shape, bool),
           np.zeros(shape, bool), rng.random(shape) > 0.5]
    out[2][0, 0] = True
    out[3][-1, -1] = True
    out[4][:, w // 2] = True
    blob = np.zeros(shape, bool)
    blob[5:30, 10:40] = True
    blob[12:20, 18:25] = False
    return out + [blob]


def _iou(a: np.ndarray, b: np.ndarray) -> float:
    ra, rb = (coco_mask.encode(np.asfortranarray(m.astype(np.uint8))) for m in (a, b))
    return float(coco_mask.iou([ra], [rb], [0])[0, 0])


def test_a_mask_round_trips_through_pycocotools_and_the_detections_file(tmp_path, data):
    rng = np.random.default_rng(0)
    masks = np.stack(_masks(rng))
    det = Detections(["human"] * len(masks), boxes_from_masks(masks), masks, np.ones(len(masks), np.float32))
    path = save_detections(tmp_path / "d.npz", {"Pepper_Home_0": det}, {"source": "test"})
    # this project -> pycocotools: the stored strings are COCO RLE of the masks (column-major)
    with np.load(path) as f:
        header = json.loads(bytes(f["format"]).decode())
        rle, first, shape = f["rle"], f["rle_first"], f["shape"][0]
    assert header["format"] == FORMAT and header["version"] == 2
    for j, mask in enumerate(masks):
        counts = rle[first[j]:first[j + 1]].tobytes()
        back = coco_mask.decode({"size": [int(shape[0]), int(shape[1])], "counts": counts}).astype(bool)
        np.testing.assert_array_equal(back, mask)
        if mask.any():
            assert _iou(back, mask) == 1.0
        assert counts == coco_mask.encode(np.asfortranarray(mask.astype(np.uint8)))["counts"]
    # pycocotools -> this project: a segmenter's RLE imports as the same mask
    h, w = masks.shape[1:]
    results = [{"image_id": "Pepper_Home_0", "category_id": 1, "score": 0.9,
                "segmentation": {"size": [h, w], "counts": coco_mask.encode(
                    np.asfortranarray(m.astype(np.uint8)))["counts"].decode()}} for m in masks if m.any()]
    (tmp_path / "r.json").write_text(json.dumps(results))
    source = make_source("coco", path=tmp_path / "r.json", categories="1=human")
    got = source(np.zeros((h, w, 3), np.uint8), SourceContext(image_id="Pepper_Home_0"))
    assert len(got) == len(results)
    for a, b in zip(got.masks, [m for m in masks if m.any()]):
        assert _iou(a, b) == 1.0


def test_version_1_files_still_load(tmp_path, data):
    df = load_dataset(data)
    dets = {r["image_id"]: gt_detections(r) for r in df.to_dict("records")}
    new = load_detections(save_detections(tmp_path / "v2.npz", dets, {"source": "gt"}))
    with np.load(tmp_path / "v2.npz") as f:  # today's arrays with the masks as version 1 wrote them
        arrays = {k: f[k] for k in f.files}
    runs = [rle_encode(m) for d in dets.values() for m in d.masks]
    arrays["rle"] = np.concatenate(runs).astype(np.uint32)
    arrays["rle_first"] = np.concatenate([[0], np.cumsum([len(r) for r in runs])]).astype(np.int64)
    arrays["format"] = np.frombuffer(json.dumps({"format": FORMAT, "version": 1, "meta": {"source": "gt"}}).encode(),
                                     np.uint8)
    np.savez(tmp_path / "v1.npz", **arrays)
    old = load_detections(tmp_path / "v1.npz")
    assert old.version == 1 and new.version == 2
    for key in dets:
        np.testing.assert_array_equal(old[key].masks, dets[key].masks)
        assert old.rle_strings(key) == new.rle_strings(key)  # COCO strings for export, from the old runs
    arrays["rle"] = arrays["rle"] + 1  # runs that no longer cover the image
    np.savez(tmp_path / "bad.npz", **arrays)
    with pytest.raises(ValueError, match="does not cover its image"):
        load_detections(tmp_path / "bad.npz")


def test_malformed_rle_strings_are_found_before_pycocotools_decodes_them():
    masks = _masks(np.random.default_rng(1), (20, 30))
    strings = [coco_mask.encode(np.asfortranarray(m.astype(np.uint8)))["counts"] for m in masks]
    data = np.frombuffer(b"".join(strings), np.uint8)
    first = np.concatenate([[0], np.cumsum([len(s) for s in strings])])
    assert (rle_string_sums(data, first) == 600).all()
    truncated = np.concatenate([[0], np.cumsum([len(s) for s in strings])])
    truncated[1:] -= 1  # every string loses its last char, the first one's moves into the next
    assert (rle_string_sums(data[:-1], truncated) != 600).all()
    assert (rle_string_sums(data.copy() + 1, first) != 600).all()
    assert rle_string_sums(np.frombuffer(b"0\x7f", np.uint8), np.array([0, 2]))[0] == -1


def test_export_scores_with_cocoeval_and_imports_back(tmp_path, data):
    out = tmp_path / "gt.json"
    _invoke(["segment", data, "--source", "gt", "--out", tmp_path / "gt.npz", "--export-coco", out, "--quiet"])
    gt = json.loads((tmp_path / "gt.gt.json").read_text())
    results = json.loads(out.read_text())
    df = load_dataset(data)
    n_agents = sum(len(gt_detections(r)) for r in df.to_dict("records"))
    assert len(gt["images"]) == len(df) and len(gt["annotations"]) == len(results) == n_agents > 0
    assert {c["name"] for c in gt["categories"]} == {"human", "robot", "dog", "cat"}
    assert coco_evaluate(tmp_path / "gt.gt.json", out)["AP"] == pytest.approx(1.0)
    assert coco_evaluate(tmp_path / "gt.gt.json", out, "bbox")["AP"] == pytest.approx(1.0)
    # a corrupted source scores lower under COCOeval
    res = _invoke(["segment", data, "--source", "gt", "--corrupt", "dilate:5", "--corrupt", "missed:4", "--out",
                   tmp_path / "bad.npz", "--export-coco", tmp_path / "bad.json", "--quiet"])
    assert "COCOeval (segm, pycocotools): AP" in res.output
    assert coco_evaluate(tmp_path / "gt.gt.json", tmp_path / "bad.json")["AP"] < 0.5
    # results numbered by the GT file's ids import back to the same Detections
    _invoke(["segment", data, "--source", "coco", out, "--coco-images", tmp_path / "gt.gt.json", "--out",
             tmp_path / "back.npz", "--quiet"])
    a, b = load_detections(tmp_path / "gt.npz"), load_detections(tmp_path / "back.npz")
    for key in a:
        assert a[key].classes == b[key].classes
        np.testing.assert_array_equal(a[key].masks, b[key].masks)
        np.testing.assert_allclose(a[key].boxes, b[key].boxes, atol=0.01)
    assert b.meta["source"] == "coco" and b.meta["settings"]["categories"] == {"1": "human", "2": "robot"}


def test_import_polygons_boxes_names_sizes_and_thresholds(tmp_path, data):
    df = load_dataset(data)
    first, second = df.iloc[0], df.iloc[1]
    stem, name = Path(first["image_path"]).stem, Path(second["image_path"]).name
    h, w = 54, 96
    big = np.zeros((2 * h, 2 * w), np.uint8)  # the segmenter ran at twice the size
    big[20:60, 40:100] = 1
    results = [
        {"image_id": stem, "category_id": 1, "score": 0.9, "segmentation": [[10, 10, 30, 10, 30, 40, 10, 40]]},
        {"image_id": stem, "category_id": 18, "score": 0.8, "bbox": [50, 20, 20, 10]},
        {"image_id": stem, "category_id": 1, "score": 0.1, "bbox": [0, 0, 5, 5]},  # under the threshold
        {"image_id": stem, "category_id": 3, "score": 0.99, "bbox": [0, 0, 9, 9]},  # a car: unmapped
        {"image_id": name, "category_id": 17, "segmentation": coco_mask.encode(np.asfortranarray(big)) | {
            "counts": coco_mask.encode(np.asfortranarray(big))["counts"].decode()}},
        {"image_id": "elsewhere.png", "category_id": 1, "bbox": [0, 0, 4, 4]},
    ]
    path = tmp_path / "yolo.json"
    path.write_text(json.dumps(results))
    yaml_map = tmp_path / "cats.yaml"
    yaml_map.write_text("1: human\n17: cat\n18: dog\n")
    res = _invoke(["segment", data, "--source", "coco", path, "--categories", yaml_map, "--setting",
                   "score_threshold=0.3", "--out", tmp_path / "y.npz", "--quiet"])
    assert "2 of the dataset's 8 images have instances" in res.output
    assert "1 of the file's images are not in the dataset" in res.output and "'elsewhere.png'" in res.output
    assert "1 instances of unmapped categories dropped: 3" in res.output
    dets = load_detections(tmp_path / "y.npz")
    a, b = dets[first["image_id"]], dets[second["image_id"]]
    assert a.classes == ["human", "dog"] and a.shape == (h, w)
    assert a.masks[0, 11:40, 11:30].all() and not a.masks[0, 45:, :].any()  # the polygon, rasterised
    np.testing.assert_allclose(a.boxes[1], [50, 20, 70, 30])
    assert a.masks[1].sum() == 200  # the box as the mask
    assert b.classes == ["cat"] and b.masks[0, 10:30, 20:50].all() and b.masks[0].sum() == 20 * 30
    np.testing.assert_allclose(b.boxes[0], [20, 10, 50, 30])  # its box, from the mask at the image's size
    assert len(dets[df.iloc[2]["image_id"]]) == 0
    assert parse_categories("coco") == {1: "human", 17: "cat", 18: "dog"}
    assert parse_categories("person=human,7=robot") == {"person": "human", 7: "robot"}
    # names from a COCO dataset file's categories, without a mapping
    dataset = {"images": [{"id": 7, "file_name": f"some/dir/{name}"}],
               "categories": [{"id": 1, "name": "person"}, {"id": 2, "name": "robot"}, {"id": 3, "name": "chair"}],
               "annotations": [{"image_id": 7, "category_id": c, "bbox": [1, 1, 5, 5]} for c in (1, 2, 3)]}
    (tmp_path / "ds.json").write_text(json.dumps(dataset))
    source = make_source("coco", path=tmp_path / "ds.json")
    got = source(np.zeros((h, w, 3), np.uint8), SourceContext(image_id="x", image_path=str(second["image_path"])))
    assert got.classes == ["human", "robot"]


def test_coco_input_errors_are_one_line(tmp_path, data):
    def fails(args, *needles):
        res = _invoke(["segment", data, *args, "--out", tmp_path / "x.npz", "--quiet"], code=2)
        assert "Traceback" not in res.output and res.output.count("error:") == 1, res.output
        for needle in needles:
            assert needle in res.output, res.output
        assert not (tmp_path / "x.npz").exists() and not list(tmp_path.glob(".x.npz*"))  # nothing half-written

    good = tmp_path / "r.json"
    good.write_text(json.dumps([{"image_id": 3, "category_id": 1, "bbox": [0, 0, 2, 2]}]))
    (tmp_path / "broken.json").write_text("[{")
    (tmp_path / "nosize.json").write_text(json.dumps([{"image_id": "Home_0", "category_id": 1,
                                                       "segmentation": {"counts": "00"}}]))
    (tmp_path / "short.json").write_text(json.dumps([{"image_id": "Home_0", "category_id": 1,
                                                      "segmentation": {"size": [54, 96], "counts": [5, 3]}}]))
    (tmp_path / "nowhere.json").write_text(json.dumps([{"image_id": "x.png", "category_id": 1, "bbox": [0, 0, 2, 2]}]))
    fails(["--source", "coco"], "--source coco: give the COCO results file")
    fails(["--source", "gt", good], "only for --source coco")
    fails(["--source", "coco", tmp_path / "absent.json"], "no such file")
    fails(["--source", "coco", tmp_path / "broken.json", "--categories", "1=human"], "not a JSON file")
    fails(["--source", "coco", good, "--categories", "1=person"], "classes are human, robot, dog, cat")
    fails(["--source", "coco", good, "--categories", "1:human"], "expected ID=CLASS or NAME=CLASS")
    fails(["--source", "coco", good, "--categories", "1=human"], "image_id 3", "--coco-images")
    fails(["--source", "coco", good], "no category is named human", "--categories coco")
    fails(["--source", "coco", tmp_path / "nowhere.json", "--categories", "1=human"], "none of its 1 images")
    fails(["--source", "coco", tmp_path / "nosize.json", "--categories", "1=human"], "needs 'size'")
    fails(["--source", "coco", tmp_path / "short.json", "--categories", "1=human"], "do not sum to its size 54x96")
    fails(["--source", "gt", "--export-coco", tmp_path], "--export-coco")
    (tmp_path / "poly.json").write_text(json.dumps([{"image_id": "Home_0", "category_id": 1,
                                                     "segmentation": [[1, 2, 3, 4, 5, 6], [1, 2]]}]))
    fails(["--source", "coco", tmp_path / "poly.json", "--categories", "1=human"], "instance 0: polygons must be")
    (tmp_path / "nothing.json").write_text(json.dumps([{"image_id": "Home_0", "category_id": 1}]))
    with pytest.raises(CocoError, match="neither a segmentation nor a bbox"):
        make_source("coco", path=tmp_path / "nothing.json", categories="1=human")


def test_stress_runs_on_imported_coco_detections(tmp_path, data):
    """A segmenter's COCO file -> segment --source coco -> stress --sources gt,FILE.npz."""
    import torch

    threads = torch.get_num_threads()
    try:
        _invoke(["train", data, "--regime", "cl", "--arch", "dual", "--strategy", "bbox", "--domains",
                 "Home,BigOffice-2", "--folds", "2", "--epochs", "1", "--weights", "none", "--size", "64x36",
                 "--threads", "1", "--workers", "1", "--quiet", "--out", tmp_path / "run"])
        # the segmenter's output: ground truth with every mask dilated, written as COCO results
        segment_dataset(data, "gt", corruptions=["dilate:5"], seed=0, out=tmp_path / "seg.npz", progress=False,
                        export_coco=tmp_path / "seg.json", log=lambda *a: None)
        _invoke(["segment", data, "--source", "coco", tmp_path / "seg.json", "--coco-images",
                 tmp_path / "seg.gt.json", "--out", tmp_path / "mine.npz", "--quiet"])
        mine = str(tmp_path / "mine.npz")
        res = _invoke(["stress", tmp_path / "run", "--data", data, "--sources", f"gt,{mine}", "--corruptions",
                       "missed", "--severities", "2", "--base", mine, "--quiet"])
    finally:
        torch.set_num_threads(threads)
    assert "summary.md" in res.output
    full = pd.read_csv(tmp_path / "run/stress/details/robustness-full.csv")
    keys = set(zip(full["source"], full["corruption"], full["severity"]))
    assert keys == {("gt", "none", 0), (mine, "none", 0), (mine, "missed", 2), ("none", "none", 0)}
    clean = full[(full["source"] == "gt") & (full["corruption"] == "none")].iloc[0]
    imported = full[(full["source"] == mine) & (full["corruption"] == "none")].iloc[0]
    assert clean["pq"] == pytest.approx(1.0) and imported["pq"] < 1 and imported["n_images"] == clean["n_images"]
    # the imported masks are the dilated ones exactly: stress sees what gt+dilate:5 gives
    seg, got = load_detections(tmp_path / "seg.npz"), load_detections(mine)
    assert all((seg[k].masks == got[k].masks).all() for k in seg)
