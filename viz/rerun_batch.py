"""Per-image Rerun logs gathered into columns and sent with ``send_columns``.

``rec.log`` costs a message per entity and image (archetype to Arrow, one chunk,
one write); a dataset of N images logs ~15 entities each. :class:`ColumnBatcher`
keeps the ``log`` / ``set_time`` calls the per-image code makes, and every ``chunk``
images sends one column per (entity, component) with the image timeline as its
index: the same data in the recording, read back the same way, in far fewer and
larger chunks. Static logs go straight through. Pixel buffers and encoded files, the bulk
of the bytes, leave every ``blob_chunk`` images, so that Rerun's writer compresses them
while logging goes on rather than after the last image.

Converting an archetype in Python costs more than sending it, so the per-image code
hands over plain fields instead (:meth:`ColumnBatcher.log_fields`: numpy arrays,
bytes, strings) and the batcher converts a whole chunk's at once with the archetype's
own ``columns`` (Rerun's columnar API). :func:`image_fields` and :func:`box_fields`
give the fields ``rr.Image(array)`` and ``rr.Boxes2D(array=xyxy)`` would hold (tested).
Bar-chart values, whose tensor conversion is slow even in bulk, are built for a chunk in
one Arrow array (:func:`tensor_column`).
"""

from __future__ import annotations

from collections import defaultdict
from functools import lru_cache

import numpy as np


@lru_cache(maxsize=1)
def _bar_values():
    """(component descriptor, Arrow type) of ``BarChart:values``, from Rerun's own conversion of one chart."""
    import rerun as rr

    batch = next(b for b in rr.BarChart(np.zeros(1)).as_component_batches()
                 if str(b.component_descriptor()).endswith(":values"))
    return batch.component_descriptor(), batch.as_arrow_array().type


def tensor_column(vectors: list[np.ndarray]):
    """One row of Rerun's TensorData per 1-D float64 vector, as Rerun's converter writes it (tested)."""
    import pyarrow as pa

    kind = _bar_values()[1]
    shape_t, names_t, buffer_t = (kind.field(i).type for i in range(3))
    n = len(vectors)
    sizes = np.array([len(v) for v in vectors], np.int64)
    offsets = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int32)
    flat = np.concatenate([np.asarray(v, np.float64).ravel() for v in vectors]) if n else np.zeros(0)
    children = []
    for f in buffer_t:  # the dense union: every row is the F64 member
        if f.name == "F64":
            children.append(pa.ListArray.from_arrays(pa.array(offsets), pa.array(flat)).cast(f.type))
        else:
            children.append(pa.nulls(0) if pa.types.is_null(f.type) else pa.array([], f.type))
    code = buffer_t.type_codes[[f.name for f in buffer_t].index("F64")]
    buffer = pa.Array.from_buffers(buffer_t, n, [None, pa.py_buffer(np.full(n, code, np.int8)),
                                                 pa.py_buffer(np.arange(n, dtype=np.int32))], children=children)
    shape = pa.ListArray.from_arrays(pa.array(np.arange(n + 1, dtype=np.int32)),
                                     pa.array(sizes.astype(np.uint64))).cast(shape_t)
    return pa.StructArray.from_arrays([shape, pa.nulls(n, names_t), buffer], fields=list(kind))


def image_fields(image: np.ndarray, *, segmentation: bool = False) -> dict:
    """The fields of ``rr.Image(image)`` (H x W, H x W x 1, 3 or 4) or, with ``segmentation``, of
    ``rr.SegmentationImage(image)`` (H x W), any integer or float dtype: the pixel buffer and its
    format, without Rerun's per-image conversion."""
    image = np.ascontiguousarray(image)
    dtype = image.dtype
    kind = {"u": "U", "i": "I", "f": "F"}[dtype.kind]
    color = None if segmentation else {1: "L", 3: "RGB", 4: "RGBA"}[image.shape[-1] if image.ndim == 3 else 1]
    fmt = _image_format(image.shape[1], image.shape[0], color, f"{kind}{8 * dtype.itemsize}")
    return {"buffer": image.view(np.uint8).reshape(-1), "format": fmt}


@lru_cache(maxsize=64)
def _image_format(width: int, height: int, color: str | None, datatype: str):  # one per shape, not per image
    import rerun as rr

    return rr.components.ImageFormat(width=width, height=height, color_model=color, channel_datatype=datatype)


def box_fields(xyxy: np.ndarray) -> dict:
    """The centers and half sizes of ``rr.Boxes2D(array=xyxy, array_format=XYXY)``, for K x 4 boxes."""
    xyxy = np.asarray(xyxy, np.float32).reshape(-1, 4)
    centers = (xyxy[:, :2] + xyxy[:, 2:]) / 2
    return {"centers": centers, "half_sizes": xyxy[:, 2:] - centers}


class _Concatenated:
    """A component batch made of several rows' Arrow arrays (what ``ComponentColumn`` reads)."""

    def __init__(self, descriptor, arrays):
        import pyarrow as pa

        self._descriptor = descriptor
        self._array = pa.concat_arrays(arrays) if len(arrays) > 1 else arrays[0]

    def component_descriptor(self):
        return self._descriptor

    def as_arrow_array(self):
        return self._array


class ColumnBatcher:
    """Stands in for a ``RecordingStream`` in per-image logging on one sequence timeline."""

    def __init__(self, rec, timeline: str = "image", chunk: int = 64, blob_chunk: int = 16):
        self.rec, self.timeline, self.chunk, self.blob_chunk = rec, timeline, chunk, blob_chunk
        self._time: int | None = None
        self._rows: dict[tuple[str, object], list] = defaultdict(list)  # (entity, descriptor) -> [(t, arrow)]
        self._fields: dict[tuple, list] = defaultdict(list)  # (entity, archetype, many?, names) -> [(t, n, fields)]
        self._times: set[int] = set()
        self._static: dict[str, object] = {}  # entity -> key of the static layout logged for it

    def static_once(self, entity: str, key, make) -> bool:
        """Log ``make()`` static on ``entity`` the first time; True while ``key`` matches that first one
        (the caller then logs only what changes per image), False when it differs (log it all)."""
        if entity not in self._static:
            self._static[entity] = key
            self.rec.log(entity, make(), static=True)
        return self._static[entity] == key

    def set_time(self, timeline: str, *, sequence: int) -> None:
        if timeline != self.timeline:
            raise ValueError(f"ColumnBatcher batches the {self.timeline!r} timeline only, not {timeline!r}")
        if self._time is not None and sequence != self._time:
            if len(self._times) >= self.chunk:
                self.flush()
            elif max((len(rows) for key, rows in self._fields.items() if _blob_key(key)), default=0) >= self.blob_chunk:
                self.flush(blobs_only=True)
        self._time = sequence
        self._times.add(sequence)

    def _row(self, entity: str, descriptor, value) -> None:
        if self._time is None:
            raise ValueError("ColumnBatcher.log before set_time")
        self._rows[(entity, descriptor)].append((self._time, value))

    def log(self, entity: str, *archetypes, static: bool = False) -> None:
        if static:
            self.rec.log(entity, *archetypes, static=True)
            return
        for archetype in archetypes:
            for batch in archetype.as_component_batches():
                self._row(entity, batch.component_descriptor(), batch.as_arrow_array())

    def log_fields(self, entity: str, archetype, *, many: int | None = None, **fields) -> None:
        """``rec.log(entity, archetype.from_fields(**fields))`` for the current image, converted at flush with
        the chunk's by ``archetype.columns``. ``many``: every field holds that many instances (e.g. K boxes:
        arrays with K rows, lists of K); None: every field is one value (one image buffer, one text)."""
        if self._time is None:
            raise ValueError("ColumnBatcher.log_fields before set_time")
        self._fields[(entity, archetype, many is not None, tuple(sorted(fields)))].append((self._time, many, fields))

    def log_bar_values(self, entity: str, values) -> None:
        """``rr.BarChart(values)`` (values only) for the current image, converted at flush with the chunk's."""
        self._row(entity, _bar_values()[0], np.asarray(values, np.float64))

    def flush(self, blobs_only: bool = False) -> None:
        """Send everything gathered so far, one ``send_columns`` per entity. ``blobs_only``: only the pixel
        buffers and encoded files (the bulk of the bytes), so that Rerun's writer thread compresses them
        while the per-image logging goes on and little is left for it when the last image is logged."""
        import rerun as rr

        # entity -> times -> columns: one call per distinct set of times (components logged on the same images)
        out: dict[str, dict[tuple[int, ...], list]] = defaultdict(lambda: defaultdict(list))
        for (entity, descriptor), rows in ({} if blobs_only else self._rows).items():
            out[entity][tuple(t for t, _ in rows)].append(_column(descriptor, [v for _, v in rows]))
        fields = {key: rows for key, rows in self._fields.items() if not blobs_only or _blob_key(key)}
        for (entity, archetype, many, names), rows in fields.items():
            if many:
                columns = archetype.columns(**{k: _concat([f[k] for _, _, f in rows]) for k in names})
                columns = columns.partition([n for _, n, _ in rows])
            else:
                values = {k: [f[k] for _, _, f in rows] for k in names}
                blobs = [k for k, v in values.items() if k in BLOB_FIELDS and all(_is_blob(x) for x in v)]
                columns = [*archetype.columns(**{k: v for k, v in values.items() if k not in blobs}),
                           *(blob_column(archetype, k, values[k]) for k in blobs)]
            out[entity][tuple(t for t, _, _ in rows)].extend(columns)
        for entity, groups in out.items():
            for times, columns in groups.items():
                rr.send_columns(entity, indexes=[rr.TimeColumn(self.timeline, sequence=list(times))],
                                columns=columns, recording=self.rec)
        for key in fields:
            del self._fields[key]
        if not blobs_only:
            self._rows.clear()
            self._times.clear()


BLOB_FIELDS = ("buffer", "blob")  # the archetype fields Rerun stores as bytes: pixel buffers, encoded files


def _blob_key(key: tuple) -> bool:
    """Whether a ``_fields`` key (entity, archetype, many?, names) is one value per image with a blob field."""
    return not key[2] and any(name in BLOB_FIELDS for name in key[3])


def _is_blob(value) -> bool:
    return isinstance(value, bytes) or (isinstance(value, np.ndarray) and value.ndim == 1 and value.dtype == np.uint8)


@lru_cache(maxsize=64)
def _blob_type(archetype, field: str):
    """(descriptor, Arrow type) of a blob field (an image's pixel buffer, an encoded file), from Rerun's own column."""
    column = next(iter(archetype.columns(**{field: [np.zeros(1, np.uint8)]})))
    return column.component_descriptor(), column.component_batch.as_arrow_array().type


def blob_column(archetype, field: str, blobs: list):
    """One row per blob (bytes or 1-D uint8), as ``archetype.columns(field=blobs)`` makes it (tested) with
    one copy of the bytes instead of three. The copy goes to a buffer of Arrow's own memory pool, which
    reuses its pages and is freed without the GIL when Rerun's writer is done with it."""
    import pyarrow as pa
    import rerun as rr

    descriptor, kind = _blob_type(archetype, field)
    arrays = [np.frombuffer(b, np.uint8) if isinstance(b, bytes) else b for b in blobs]
    offsets = np.concatenate([[0], np.cumsum([len(a) for a in arrays])]).astype(np.int32)
    values = pa.allocate_buffer(int(offsets[-1]))
    if arrays:
        np.concatenate(arrays, out=np.frombuffer(values, np.uint8))
    flat = pa.Array.from_buffers(pa.uint8(), int(offsets[-1]), [None, values])
    array = pa.ListArray.from_arrays(pa.array(offsets), flat, type=kind)
    return rr.ComponentColumn(descriptor, _Concatenated(descriptor, [array]), lengths=[1] * len(arrays))


def _concat(values: list):
    """Several images' instances of one field as one sequence: arrays stacked, lists joined."""
    if all(isinstance(v, np.ndarray) for v in values):
        return np.concatenate(values)
    return [x for v in values for x in v]


def _column(descriptor, values: list):
    """A ``ComponentColumn`` of one row per value: Arrow arrays (any length each) or bar-value vectors."""
    import rerun as rr

    if all(isinstance(v, np.ndarray) for v in values):
        return rr.ComponentColumn(descriptor, _Concatenated(descriptor, [tensor_column(values)]),
                                  lengths=[1] * len(values))
    arrays = [tensor_column([v]) if isinstance(v, np.ndarray) else v for v in values]
    return rr.ComponentColumn(descriptor, _Concatenated(descriptor, arrays), lengths=[len(a) for a in arrays])
