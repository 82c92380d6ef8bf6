"""Batched Rerun logging (send_columns) records what per-image ``rec.log`` calls recorded (issue 14)."""

from __future__ import annotations

import subprocess
import sys

import pytest

from edd_sim.data.dataset import load_dataset


@pytest.fixture(scope="module")
def table(tmp_path_factory):
    from edd_sim.data.generate import generate

    root = tmp_path_factory.mktemp("batch-data")
    generate(["Home", "Hallway"], 2, seed=0, out=root, progress=False)
    return load_dataset(root)


def _contents(path) -> dict:
    """{(entity, component, image index or 'static'): value} of a recording's data (not its blueprint)."""
    from rerun.chunk import RrdReader

    out = {}
    for chunk in RrdReader(str(path)).stream().to_chunks():
        if chunk.entity_path.startswith("/__properties"):  # recording info (start time)
            continue
        cols = chunk.to_record_batch().to_pydict()
        times = cols.get("image")
        for name, values in cols.items():
            if ":" not in name or name.startswith("rerun.") or name.endswith("RowId"):
                continue
            for row, value in enumerate(values):
                if value is not None:
                    out[(chunk.entity_path, name, "static" if times is None else times[row])] = value
    return out


def _record(table, path):
    from viz import rerun_log as RL
    from viz.rerun_blueprint import new_recording

    rec = new_recording()
    rec.save(path)
    RL.log_dataset(table, rec)
    rec.flush()
    rec.disconnect()
    return path


def test_batched_recording_holds_what_per_image_logs_held(table, tmp_path, monkeypatch):
    import functools

    from viz import rerun_log as RL
    from viz.rerun_batch import ColumnBatcher

    batched = _record(table, tmp_path / "batched.rrd")
    # chunks of 3 images, pixel buffers and files every 2: what a long dataset does, on 4 images
    monkeypatch.setattr(RL, "ColumnBatcher", functools.partial(ColumnBatcher, chunk=3, blob_chunk=2))
    assert _contents(_record(table, tmp_path / "small-chunks.rrd")) == _contents(batched)

    class Direct:  # what log_dataset did before: every call straight to the recording
        def __init__(self, rec, timeline="image", chunk=64):
            self.rec = rec

        def set_time(self, timeline, *, sequence):
            self.rec.set_time(timeline, sequence=sequence)

        def log(self, entity, *archetypes, static=False):
            self.rec.log(entity, *archetypes, static=static)

        def log_fields(self, entity, archetype, many=None, **fields):
            self.rec.log(entity, archetype.from_fields(**fields))

        def static_once(self, entity, key, make):  # no static layout: every image logs it all
            self.rec.log(entity, make())
            return True

        def log_bar_values(self, entity, values):
            import rerun as rr

            self.rec.log(entity, rr.BarChart.from_fields(values=values))

        def flush(self):
            pass

    monkeypatch.setattr(RL, "ColumnBatcher", Direct)
    direct = _record(table, tmp_path / "direct.rrd")

    got, want = _contents(batched), _contents(direct)
    assert {k[2] for k in want} >= set(range(len(table))), "every image is on the image timeline"
    # the bar layout (abscissa, widths, colour) and the decoys' style are static once in the batched file,
    # per image in the direct one
    layout = ("BarChart:abscissa", "BarChart:widths", "BarChart:color", "Boxes2D:colors", "Boxes2D:show_labels")
    for (entity, comp, t), value in want.items():
        if comp in layout and t != "static":
            assert got[(entity, comp, "static")] == value, (entity, comp, t)
        else:
            assert got[(entity, comp, t)] == value, (entity, comp, t)
    assert {k for k in got if k[1] not in layout} == {k for k in want if k[1] not in layout}


def test_logging_a_dataset_does_not_import_torch(table, tmp_path):
    code = ("import sys; from viz.rerun_log import log_dataset; from viz.rerun_blueprint import new_recording; "
            f"from edd_sim.data.dataset import load_dataset; rec = new_recording(); rec.save({str(tmp_path / 'x.rrd')!r}); "
            f"log_dataset(load_dataset({str(table['image_path'][0]).split('/Rendered/')[0]!r}), rec); "
            "rec.flush(); print('torch' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False", out.stderr


def test_tensor_column_is_what_rerun_writes_for_each_bar_chart():
    import numpy as np
    import pyarrow as pa
    import rerun as rr

    from viz.rerun_batch import tensor_column

    vectors = [np.arange(9, dtype=float), np.array([2.5]), np.linspace(1, 5, 4), np.zeros(0)]
    want = pa.concat_arrays([b.as_arrow_array() for v in vectors for b in rr.BarChart(v).as_component_batches()
                             if str(b.component_descriptor()).endswith(":values")])
    got = tensor_column(vectors)
    assert got.type == want.type
    assert got.equals(want)


@pytest.mark.parametrize("shape,dtype", [((5, 7, 3), "uint8"), ((5, 7), "uint16"), ((4, 6), "uint8"),
                                         ((3, 4, 4), "uint8"), ((3, 4), "float32")])
def test_image_fields_are_what_rerun_s_image_holds(shape, dtype):
    import numpy as np
    import rerun as rr

    from viz.rerun_batch import image_fields

    image = (np.arange(np.prod(shape)) % 251).reshape(shape).astype(dtype)
    for archetype in (rr.Image, rr.SegmentationImage) if len(shape) == 2 else (rr.Image,):
        want = {str(b.component_descriptor()): b.as_arrow_array() for b in archetype(image).as_component_batches()}
        fields = image_fields(image, segmentation=archetype is rr.SegmentationImage)
        got = {str(b.component_descriptor()): b.as_arrow_array()
               for b in archetype.from_fields(**fields).as_component_batches()}
        assert got.keys() == want.keys()
        for key in want:
            assert got[key].equals(want[key]), key


def test_box_fields_are_what_rerun_s_xyxy_boxes_hold():
    import numpy as np
    import rerun as rr

    from viz.rerun_batch import box_fields

    xyxy = np.array([[0.5, 1.25, 10.0, 7.75], [3, 4, 3, 9]], np.float32)
    want = rr.Boxes2D(array=xyxy, array_format=rr.Box2DFormat.XYXY)
    got = rr.Boxes2D.from_fields(**box_fields(xyxy))
    for name in ("centers", "half_sizes"):
        assert getattr(got, name).as_arrow_array().equals(getattr(want, name).as_arrow_array()), name


def test_sidecar_boxes_are_the_ground_truth_boxes_and_give_the_same_decoy_pools(table, monkeypatch):
    import numpy as np

    from edd_sim.data import dataset as D
    from edd_sim.scene.frame import present_ids
    from viz import rerun_log as RL

    rows = table.to_dict("records")
    for row in rows:
        ids, boxes, shape = D.sidecar_boxes(D.read_scene(row["scene_path"]))
        det = D.gt_detections(row)
        assert shape == det.shape
        assert ids == present_ids(D.read_instance_map(row["mask_path"]), D.instance_kinds(row["scene_path"]))
        np.testing.assert_array_equal(boxes, det.boxes)
    from_sidecars = RL.domain_pools(rows, [RL.scene_info(r) for r in rows], detections=None, size=(144, 256))
    scene = D.read_scene(rows[0]["scene_path"])
    older = {**scene, "instances": {k: {key: v for key, v in info.items() if key != "box"}
                                    for k, info in scene["instances"].items()}}
    assert D.sidecar_boxes(older) is None and D.sidecar_boxes({"instances": scene["instances"]}) is None
    monkeypatch.setattr(D, "sidecar_boxes", lambda scene: None)  # a dataset written before the boxes: from the masks
    from_masks = RL.domain_pools(rows, [RL.scene_info(r) for r in rows], detections=None, size=(144, 256))
    assert from_sidecars.keys() == from_masks.keys()
    for domain in from_masks:
        np.testing.assert_array_equal(from_sidecars[domain], from_masks[domain])


def test_a_dataset_without_sidecar_boxes_logs_the_same_recording(table, tmp_path, monkeypatch):
    from edd_sim.data import dataset as D
    with_boxes = _contents(_record(table, tmp_path / "boxes.rrd"))
    monkeypatch.setattr(D, "sidecar_boxes", lambda scene: None)  # ids, boxes and pools from the masks
    assert _contents(_record(table, tmp_path / "masks.rrd")) == with_boxes


def test_blob_column_is_what_rerun_s_columns_make():
    import numpy as np
    import rerun as rr

    from viz.rerun_batch import blob_column

    blobs = [np.arange(7, dtype=np.uint8), np.zeros(0, np.uint8), np.full(300, 9, np.uint8)]
    for archetype, field, values in ((rr.Image, "buffer", blobs), (rr.EncodedImage, "blob", [b.tobytes() for b in blobs])):
        want = next(iter(archetype.columns(**{field: values})))
        got = blob_column(archetype, field, values)
        assert str(got.component_descriptor()) == str(want.component_descriptor())
        assert got.as_arrow_array().type == want.as_arrow_array().type
        assert got.as_arrow_array().equals(want.as_arrow_array())
