"""Run a segmentation source over a dataset and cache its Detections in one file (resumable).

    from edd_sim.segmentation.segment import segment_dataset
    segment_dataset("data/", "gt", ["missed:3"], seed=0, out="dets/gt-missed3.npz")

The file is :mod:`edd_sim.data.detections_io`'s format; its ``meta`` records what made it::

    {"source": "gt+missed:3", "version": "1", "settings": {...},      # source.describe()
     "base": {"source": "gt", "version": "1", "settings": {}},        # the uncorrupted source
     "corruptions": ["missed:3"], "seed": 0,
     "dataset": "/abs/data", "robot": null, "domains": null, "images": 120, "edd_sim": "0.1.0"}

Resuming: while it runs, finished images go to chunk files in ``.<OUT name>.partial/``
beside OUT (``state.json`` holds the meta; a chunk is written every ``chunk`` images,
atomically). Run the same command again and it continues after the last chunk; a
different source, settings, corruptions or seed in the same folder is refused.
At the end the chunks are merged into OUT (atomically) and the folder is removed.
An OUT that already holds the same meta for the same images is left as it is.
While it runs, ``.<OUT name>.lock`` beside OUT is locked: a second ``segment`` to the
same OUT is refused (:func:`edd_sim.guard.output_lock`).
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

from edd_sim.scene.frame import Detections
from edd_sim.segmentation.base import Source, SourceContext
from edd_sim.errors import EddSimError


class SegmentError(EddSimError):
    """Bad input to ``segment``; the message names the file and what is wrong."""


def source_context(row) -> SourceContext:
    """The :class:`SourceContext` of a dataset row (ground-truth map and kinds where sidecars exist)."""
    from edd_sim.data.dataset import instance_kinds, read_instance_map

    instances = kinds = None
    if row.get("mask_path") and row.get("scene_path"):
        instances, kinds = read_instance_map(row["mask_path"]), instance_kinds(row["scene_path"])
    return SourceContext(image_id=str(row["image_id"]), domain=str(row["domain"]), image_path=str(row["image_path"]),
                         instances=instances, kinds=kinds)


def run_source(source: Source, rows: Iterable[dict]) -> Iterator[tuple[str, Detections]]:
    """(image_id, Detections) of each dataset row (dicts of :func:`edd_sim.data.dataset.load_dataset`)."""
    from edd_sim.io import read_rgb

    for row in rows:
        rgb = read_rgb(row["image_path"])
        yield str(row["image_id"]), source(rgb, source_context(row))


def source_meta(source: Source) -> dict:
    """What a Detections file records about the source that made it."""
    from edd_sim.segmentation.corruptions import CorruptedSource

    meta = dict(source.describe())
    if isinstance(source, CorruptedSource):
        meta.update(base=source.source.describe(), corruptions=[str(c) for c in source.corruptions],
                    seed=source.seed)
    else:
        meta.update(base=source.describe(), corruptions=[], seed=None)
    return meta


class ChainedDetections(Mapping):
    """Read-only union of several Detections mappings (later ones win), decoded lazily."""

    def __init__(self, parts: Iterable[Mapping[str, Detections]]):
        self._where: dict[str, Mapping] = {}
        for part in parts:
            for key in part:
                self._where[key] = part

    def __getitem__(self, key: str) -> Detections:
        return self._where[key][key]

    def __iter__(self):
        return iter(self._where)

    def __len__(self) -> int:
        return len(self._where)


def partial_dir(out: Path) -> Path:
    return out.parent / f".{out.name}.partial"


def _version() -> str:
    try:
        from importlib.metadata import version

        return version("edd-sim")
    except Exception:  # not installed (a plain checkout)
        return "unknown"


def _same_run(a: dict, b: dict) -> list[str]:
    """Keys that differ between two metas, ignoring the package version."""
    keys = (set(a) | set(b)) - {"edd_sim"}
    return sorted(k for k in keys if a.get(k) != b.get(k))


def segment_dataset(data: str | Path, source: str | Source, *, corruptions: Iterable = (), seed: int = 0,
                    out: str | Path = "detections.npz", robot: str | None = None, domains=None,
                    settings: dict | None = None, chunk: int = 32, overwrite: bool = False, progress: bool = True,
                    stop_after: int | None = None, export_coco: str | Path | None = None,
                    log=print) -> Path | None:
    """Run ``source`` (a registered name, or a built :class:`Source`) over the images of ``data``.

    ``corruptions`` (``"missed:3"`` …, composed in order, seeded by ``seed``) wrap
    the source. ``export_coco`` also writes the Detections as COCO results and a COCO
    ground-truth file (:func:`edd_sim.segmentation.coco.export_coco`). Returns OUT, or
    None when ``stop_after`` images were done (as an interruption would leave it; tests
    of resuming).
    """
    from edd_sim.data.dataset import image_warnings, load_dataset
    from edd_sim.guard import output_lock
    from edd_sim.segmentation.coco import CocoSource
    from edd_sim.segmentation.corruptions import CorruptedSource, build_source, parse_corruption

    out = Path(out)
    if out.is_dir():
        raise SegmentError(f"--out {out}: is a folder; expected the Detections file to write, e.g. {out}/dets.npz")
    if export_coco is not None and (Path(export_coco).suffix != ".json" or Path(export_coco).is_dir()):
        raise SegmentError(f"--export-coco {export_coco}: expected the COCO results file to write, e.g. coco.json")
    corruptions = [parse_corruption(c) for c in corruptions]
    if isinstance(source, Source):
        src = CorruptedSource(source, corruptions, seed) if corruptions else source
    else:
        src = build_source(source, corruptions, seed, **(settings or {}))
    try:
        df = load_dataset(data, robot=robot, domains=domains)
        for warning in image_warnings(df):
            log(f"warning: {warning}")
        base = src.source if isinstance(src, CorruptedSource) else src
        if isinstance(base, CocoSource):
            for line in base.match_report(df):
                log(line)
        with output_lock(out, "edd-sim segment", file=True):
            written = _segment(df, src, out, data, robot, domains, chunk, overwrite, progress, stop_after, log)
            if written is not None and export_coco is not None:
                _export(written, df, data, Path(export_coco), log)
            return written
    finally:
        src.close()


def _export(dets_path: Path, df, data, path: Path, log) -> None:
    """``--export-coco``: results + ground-truth file, and pycocotools' COCOeval where there is ground truth."""
    from edd_sim.data.dataset import load_dataset
    from edd_sim.data.detections_io import load_detections
    from edd_sim.segmentation.coco import coco_evaluate, coco_image_ids, export_coco

    ids = coco_image_ids(load_dataset(data)["image_id"])  # ids of the whole dataset: the same for every subset
    results, gt, n_results, n_gt = export_coco(load_detections(dets_path), df, out=path, ids=ids)
    log(f"wrote {results} ({n_results} COCO results) and {gt} (COCO images and categories"
        f"{f', {n_gt} ground-truth instances' if n_gt else '; no ground truth: real data'})")
    if n_gt and n_results:
        stats = coco_evaluate(gt, results, "segm")
        log(f"COCOeval (segm, pycocotools): AP {stats['AP']:.3f}, AP50 {stats['AP50']:.3f}, "
            f"AR100 {stats['AR100']:.3f}")


def _segment(df, src, out: Path, data, robot, domains, chunk, overwrite, progress, stop_after, log) -> Path | None:
    """Run ``src`` on every image of ``df`` not yet in the partial folder, in chunk files, then write ``out``;
    None when it stopped after ``stop_after`` images."""
    ids = [str(i) for i in df["image_id"]]
    meta = {**source_meta(src), "dataset": str(Path(data).resolve()), "robot": robot,
            "domains": list(domains) if domains else None, "images": len(ids), "edd_sim": _version()}
    if out.exists() and not overwrite:
        return _up_to_date(out, meta, ids, log)
    state_dir = partial_dir(out)
    done, chunks = _resume_partial(state_dir, out, meta, len(ids), overwrite, log)
    todo = [r for r in df.to_dict("records") if str(r["image_id"]) not in done]
    if not _detect_in_chunks(src, todo, _ChunkWriter(state_dir, meta, chunks), len(ids), chunk, progress,
                             stop_after, log):
        return None
    _write_merged(out, state_dir, chunks, ids, meta, log)
    return out


def _up_to_date(out: Path, meta: dict, ids: list[str], log) -> Path:
    """``out`` when the Detections file there is this run's (same settings, same images); SegmentError else."""
    from edd_sim.data.detections_io import load_detections

    try:
        old = load_detections(out)
    except ValueError as exc:
        raise SegmentError(f"{out} exists and is not a Detections file ({exc}); pass --overwrite") from None
    diff = _same_run(old.meta, meta)
    if not diff and set(old) == set(ids):
        log(f"{out} is up to date ({len(ids)} images, source {meta['source']})")
        return out
    raise SegmentError(f"{out} already holds Detections of a different run (differs in: "
                       f"{', '.join(diff) or 'images'}); pass --overwrite or another --out")


def _resume_partial(state_dir: Path, out: Path, meta: dict, n_images: int, overwrite: bool,
                    log) -> tuple[dict[str, Mapping], list[Path]]:
    """``(image id -> its chunk's Detections, chunk files)`` of an unfinished run of the same settings in
    ``state_dir`` (an unreadable state, or ``overwrite``, discards it; other settings are a SegmentError);
    the folder is then (re)started with this run's ``state.json``."""
    from edd_sim.data.detections_io import load_detections
    from edd_sim.io import write_json

    done: dict[str, Mapping] = {}
    chunks: list[Path] = []
    if state_dir.exists():
        state_file = state_dir / "state.json"
        try:
            old = json.loads(state_file.read_text()) if state_file.exists() else None
        except (OSError, json.JSONDecodeError):  # written by an older version, not atomically: start over
            old = None
        if old is not None and not _same_run(old, meta):
            chunks = sorted(state_dir.glob("chunk-*.npz"))
            for c in chunks:
                part = load_detections(c)
                done.update({k: part for k in part})
            log(f"resuming {out}: {len(done)} of {n_images} images already done")
        elif old is not None and not overwrite:
            raise SegmentError(f"{state_dir} holds an unfinished run with other settings (differs in: "
                               f"{', '.join(_same_run(old, meta))}); pass --overwrite to discard it")
        else:
            shutil.rmtree(state_dir)
    state_dir.mkdir(parents=True, exist_ok=True)
    write_json(state_dir / "state.json", meta)
    return done, chunks


@dataclass
class _ChunkWriter:
    """Detections gathered in ``pending`` and written as the partial folder's next ``chunk-<n>.npz``."""

    folder: Path
    meta: dict
    paths: list[Path]  # the chunk files written so far, in order
    pending: dict[str, Detections] = field(default_factory=dict)

    def flush(self) -> None:
        """Write the pending Detections (if any) as the next chunk file."""
        from edd_sim.data.detections_io import save_detections

        if self.pending:
            path = self.folder / f"chunk-{len(self.paths):05d}.npz"
            save_detections(path, self.pending, {**self.meta, "chunk": len(self.paths)})
            self.paths.append(path)
            self.pending.clear()


def _detect_in_chunks(src, todo: list[dict], writer: _ChunkWriter, total: int, chunk: int, progress: bool,
                      stop_after: int | None, log) -> bool:
    """Run ``src`` on the rows ``todo``, writing a chunk every ``chunk`` images; False when it stopped after
    ``stop_after`` images (what was detected is written first)."""
    from tqdm import tqdm

    bar = tqdm(total=total, initial=total - len(todo), desc=f"segment {writer.meta['source']}", unit="img",
               disable=not progress)
    count = 0
    try:
        for image_id, det in run_source(src, todo):
            writer.pending[image_id] = det
            count += 1
            bar.update(1)
            if len(writer.pending) >= chunk:
                writer.flush()
            if stop_after is not None and count >= stop_after:
                writer.flush()
                log(f"stopped after {count} image(s) as asked; run again with the same --out to resume")
                return False
        writer.flush()
    finally:
        bar.close()
    return True


def _write_merged(out: Path, state_dir: Path, chunks: list[Path], ids: list[str], meta: dict, log) -> None:
    """Merge the chunk files into the Detections file ``out`` (in ``ids``' order) and remove the partial folder."""
    from edd_sim.data.detections_io import load_detections, save_detections

    merged = ChainedDetections(load_detections(c) for c in chunks)
    missing = [i for i in ids if i not in merged]
    if missing:  # cannot happen unless the chunk folder was tampered with
        raise SegmentError(f"{state_dir}: {len(missing)} image(s) missing after the run: {missing[:3]}")
    save_detections(out, _Ordered(merged, ids), meta)
    shutil.rmtree(state_dir)
    log(f"wrote {out}: {len(ids)} images, source {meta['source']} (version {meta['version']})")


class _Ordered(Mapping):
    """A mapping over ``ids`` in their order, values looked up lazily in ``inner``."""

    def __init__(self, inner: Mapping, ids: list[str]):
        self._inner, self._ids = inner, ids

    def __getitem__(self, key):
        return self._inner[key]

    def __iter__(self):
        return iter(self._ids)

    def __len__(self):
        return len(self._ids)
