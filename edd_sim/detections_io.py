"""A cached Detections file: what a segmentation source computed for every image of a dataset.

Format (one ``.npz`` per dataset and source, written atomically, read without pickle)::

    format      uint8 bytes of JSON  {"format": "edd-sim-detections", "version": 1, "meta": {...}}
                meta: whatever the source records: at least "source" (name), and e.g.
                "version", "settings" (prompts, thresholds, corruption + severity + seed)
    image_ids   <U  [N]       dataset IMAGE_IDs (``Pepper_BigOffice-2_17``), unique
    shape       int32 [N, 2]  (H, W) of the masks of each image (the resolution the source ran at)
    first       int64 [N+1]   image i owns instances first[i] : first[i+1]
    classes     <U  [M]       human | robot | dog | cat
    boxes       float32 [M,4] xyxy pixels (x2, y2 exclusive) at that image's mask resolution
    scores      float32 [M]   confidence
    rle         uint32 [R]    all instances' masks, run-length encoded (below), concatenated
    rle_first   int64 [M+1]   instance j's runs are rle[rle_first[j] : rle_first[j+1]]

Run-length encoding: the mask flattened in row-major (C) order, as alternating run
lengths starting with a run of False (which may be 0), summing to H*W.

``load_detections`` returns a lazy read-only mapping ``image_id -> Detections`` that
decodes an image's masks only when it is looked up (a full-resolution dataset would
not fit in memory decoded).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .frame import Detections
from .io import atomic_path

FORMAT, VERSION = "edd-sim-detections", 1


def rle_encode(mask: np.ndarray) -> np.ndarray:
    """Run lengths of a boolean mask (row-major), starting with a False run."""
    flat = np.asarray(mask, bool).ravel()
    change = np.flatnonzero(flat[1:] != flat[:-1]) + 1
    bounds = np.concatenate([[0], change, [flat.size]])
    runs = np.diff(bounds)
    if flat.size and flat[0]:
        runs = np.concatenate([[0], runs])
    return runs.astype(np.uint32)


def rle_decode(runs: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    values = np.arange(len(runs)) % 2 == 1
    flat = np.repeat(values, runs.astype(np.int64))
    if flat.size != shape[0] * shape[1]:
        raise ValueError(f"run lengths sum to {flat.size}, expected {shape[0]}x{shape[1]}")
    return flat.reshape(shape)


def save_detections(path: str | Path, detections: Mapping[str, Detections], meta: dict) -> Path:
    """Write ``{image_id: Detections}`` with the source's ``meta`` (JSON-serialisable) atomically."""
    path = Path(path)
    if "source" not in meta:
        raise ValueError("save_detections: meta must name the 'source' that produced the detections")
    ids = list(detections)
    first, classes, boxes, scores, rle, rle_first, shape = [0], [], [], [], [], [0], []
    for image_id in ids:
        det = detections[image_id]
        shape.append(det.shape)
        classes += det.classes
        boxes.append(det.boxes.astype(np.float32).reshape(-1, 4))
        scores.append(det.scores.astype(np.float32))
        for mask in det.masks:
            runs = rle_encode(mask)
            rle.append(runs)
            rle_first.append(rle_first[-1] + len(runs))
        first.append(first[-1] + len(det))
    header = json.dumps({"format": FORMAT, "version": VERSION, "meta": meta}).encode()
    arrays = {
        "format": np.frombuffer(header, np.uint8),
        "image_ids": np.array(ids, dtype=str),
        "shape": np.array(shape, np.int32).reshape(-1, 2),
        "first": np.array(first, np.int64),
        "classes": np.array(classes, dtype=str),
        "boxes": np.concatenate(boxes) if boxes else np.zeros((0, 4), np.float32),
        "scores": np.concatenate(scores) if scores else np.zeros(0, np.float32),
        "rle": np.concatenate(rle) if rle else np.zeros(0, np.uint32),
        "rle_first": np.array(rle_first, np.int64),
    }
    with atomic_path(path, ".npz") as tmp:
        np.savez(tmp, **arrays)
    return path


ARRAYS = {"image_ids": "U", "shape": "i", "first": "i", "classes": "U", "boxes": "f", "scores": "f", "rle": "u",
          "rle_first": "i"}  # name -> numpy dtype kind


def _check_arrays(a: dict) -> str | None:
    """What is inconsistent in a Detections file's arrays (the format above), or None."""
    missing = [k for k in ARRAYS if k not in a]
    if missing:
        return f"missing arrays {missing}"
    wrong = [f"{k} ({a[k].dtype})" for k, kind in ARRAYS.items() if a[k].dtype.kind != kind and a[k].size]
    if wrong:
        return f"arrays of the wrong type: {', '.join(wrong)}"
    n, m = len(a["image_ids"]), len(a["classes"])
    first, rle_first = a["first"].astype(np.int64), a["rle_first"].astype(np.int64)
    checks = [
        (a["image_ids"].ndim == 1 and len(set(a["image_ids"].tolist())) == n, "image_ids must be unique"),
        (a["shape"].shape == (n, 2) and (a["shape"] > 0).all(), f"shape must be {n} x 2 positive sizes"),
        (first.shape == (n + 1,) and first[0] == 0 and first[-1] == m and (np.diff(first) >= 0).all(),
         f"first must rise from 0 to {m} over {n + 1} entries"),
        (a["boxes"].shape == (m, 4) and a["scores"].shape == (m,), f"boxes must be {m} x 4 and scores {m}"),
        (rle_first.shape == (m + 1,) and rle_first[0] == 0 and rle_first[-1] == len(a["rle"])
         and (np.diff(rle_first) >= 0).all(), f"rle_first must rise from 0 to {len(a['rle'])} over {m + 1} entries"),
    ]
    for ok, message in checks:
        if not ok:
            return message
    pixels = np.repeat(a["shape"].astype(np.int64).prod(1), np.diff(first))  # each instance's H*W
    runs = np.concatenate([[0], np.cumsum(a["rle"], dtype=np.int64)])
    bad = np.flatnonzero(runs[rle_first[1:]] - runs[rle_first[:-1]] != pixels)
    if len(bad):
        image = int(np.searchsorted(first, bad[0], side="right") - 1)
        return f"the mask of instance {int(bad[0])} ({a['image_ids'][image]}) does not cover its image"
    return None


class DetectionsFile(Mapping):
    """Lazy mapping image_id -> Detections over a file written by :func:`save_detections`."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.is_file():
            raise ValueError(f"{self.path}: no such file")
        try:  # a truncated or empty file fails in zipfile, numpy or json: all of them mean the same here
            with np.load(self.path, allow_pickle=False) as data:
                header = json.loads(bytes(data["format"]).decode())
                arrays = {k: data[k] for k in data.files if k != "format"}
        except Exception as exc:  # noqa: BLE001
            raise ValueError(f"{self.path}: not a Detections file (empty, truncated or corrupt: "
                             f"{type(exc).__name__}: {exc})") from None
        if not isinstance(header, dict) or header.get("format") != FORMAT or header.get("version") != VERSION:
            found = header if not isinstance(header, dict) else f"{header.get('format')} v{header.get('version')}"
            raise ValueError(f"{self.path}: not a {FORMAT} v{VERSION} file (found {found})")
        self.meta: dict = header.get("meta") if isinstance(header.get("meta"), dict) else {}
        problem = _check_arrays(arrays)
        if problem:
            raise ValueError(f"{self.path}: corrupt Detections file: {problem}")
        self._a = arrays
        self._index = {str(k): i for i, k in enumerate(self._a["image_ids"])}

    def __getitem__(self, image_id: str) -> Detections:
        i = self._index[image_id]
        a = self._a
        lo, hi = int(a["first"][i]), int(a["first"][i + 1])
        h, w = (int(v) for v in a["shape"][i])
        if hi == lo:
            return Detections.empty(h, w)
        masks = np.stack([rle_decode(a["rle"][a["rle_first"][j] : a["rle_first"][j + 1]], (h, w))
                          for j in range(lo, hi)])
        return Detections([str(c) for c in a["classes"][lo:hi]], a["boxes"][lo:hi].copy(), masks,
                          a["scores"][lo:hi].copy())

    def __iter__(self):
        return iter(self._index)

    def __len__(self) -> int:
        return len(self._index)

    def __contains__(self, image_id) -> bool:
        return image_id in self._index


def load_detections(path: str | Path) -> DetectionsFile:
    """Open a Detections file; ``.meta`` holds the source's name and settings."""
    return DetectionsFile(path)
