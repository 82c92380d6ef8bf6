"""Per-image Rerun logs gathered into columns and sent with ``send_columns``.

``rec.log`` costs a message per entity and image (archetype to Arrow, one chunk,
one write); a dataset of N images logs ~15 entities each. :class:`ColumnBatcher`
keeps the ``log`` / ``set_time`` calls the per-image code makes, converts each
archetype to its component batches at once, and every ``chunk`` images sends one
column per (entity, component) with the image timeline as its index: the same data
in the recording, read back the same way, in far fewer and larger chunks. Static
logs go straight through.

Bar-chart values are the exception to "convert at once": Rerun converts a tensor in
Python, ~0.25 ms each, more than all other components of an image together. They
are kept as numpy (:meth:`ColumnBatcher.log_bar_values`) and built for a whole chunk
in one Arrow array (:func:`tensor_column`).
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

    def __init__(self, rec, timeline: str = "image", chunk: int = 64):
        self.rec, self.timeline, self.chunk = rec, timeline, chunk
        self._time: int | None = None
        self._rows: dict[tuple[str, object], list] = defaultdict(list)  # (entity, descriptor) -> [(t, arrow)]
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
        if self._time is not None and sequence != self._time and len(self._times) >= self.chunk:
            self.flush()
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

    def log_bar_values(self, entity: str, values) -> None:
        """``rr.BarChart(values)`` (values only) for the current image, converted at flush with the chunk's."""
        self._row(entity, _bar_values()[0], np.asarray(values, np.float64))

    def flush(self) -> None:
        """Send everything gathered so far, one ``send_columns`` per entity."""
        import rerun as rr

        by_entity: dict[str, list] = defaultdict(list)
        for (entity, descriptor), rows in self._rows.items():
            by_entity[entity].append((descriptor, rows))
        for entity, components in by_entity.items():
            # one call per distinct set of times (components logged on the same images share it)
            groups: dict[tuple[int, ...], list] = defaultdict(list)
            for descriptor, rows in components:
                groups[tuple(t for t, _ in rows)].append((descriptor, rows))
            for times, parts in groups.items():
                columns = [_column(descriptor, [v for _, v in rows]) for descriptor, rows in parts]
                rr.send_columns(entity, indexes=[rr.TimeColumn(self.timeline, sequence=list(times))],
                                columns=columns, recording=self.rec)
        self._rows.clear()
        self._times.clear()


def _column(descriptor, values: list):
    """A ``ComponentColumn`` of one row per value: Arrow arrays (any length each) or bar-value vectors."""
    import rerun as rr

    if all(isinstance(v, np.ndarray) for v in values):
        return rr.ComponentColumn(descriptor, _Concatenated(descriptor, [tensor_column(values)]),
                                  lengths=[1] * len(values))
    arrays = [tensor_column([v]) if isinstance(v, np.ndarray) else v for v in values]
    return rr.ComponentColumn(descriptor, _Concatenated(descriptor, arrays), lengths=[len(a) for a in arrays])
