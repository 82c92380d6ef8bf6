"""A cached Detections file: what a segmentation source computed for every image of a dataset.

Format (one ``.npz`` per dataset and source, written atomically, read without pickle)::

    format      uint8 bytes of JSON  {"format": "edd-sim-detections", "version": 2, "meta": {...}}
                meta: whatever the source records: at least "source" (name), and e.g.
                "version", "settings" (prompts, thresholds, corruption + severity + seed)
    image_ids   <U  [N]       dataset IMAGE_IDs (``Pepper_BigOffice-2_17``), unique
    shape       int32 [N, 2]  (H, W) of the masks of each image (the resolution the source ran at)
    first       int64 [N+1]   image i owns instances first[i] : first[i+1]
    classes     <U  [M]       human | robot | dog | cat
    boxes       float32 [M,4] xyxy pixels (x2, y2 exclusive) at that image's mask resolution
    scores      float32 [M]   confidence
    rle         uint8 [B]     all instances' masks as COCO compressed RLE strings (ASCII), concatenated
    rle_first   int64 [M+1]   instance j's string is bytes(rle[rle_first[j] : rle_first[j+1]])

The masks are COCO RLE exactly as ``pycocotools.mask.encode`` writes them (column-major
run lengths, LEB128-like compressed string): ``{"size": [H, W], "counts": string}``
decodes with ``pycocotools.mask.decode`` to the stored mask, and COCO results from any
segmenter can be stored without converting their masks (:mod:`edd_sim.segmentation.coco`).

Version 1 files (written before COCO RLE) are still read: their ``rle`` is uint32 run
lengths of the mask flattened row-major, alternating and starting with a run of False;
:func:`rle_encode` / :func:`rle_decode` are that legacy codec. Files are always written
as version 2.

``load_detections`` returns a lazy read-only mapping ``image_id -> Detections`` that
decodes an image's masks only when it is looked up (a full-resolution dataset would
not fit in memory decoded).
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Mapping
from pathlib import Path

import numpy as np
from pycocotools import mask as coco_mask

from edd_sim.scene.frame import Detections
from edd_sim.io import atomic_path
from edd_sim.errors import EddSimError

FORMAT, VERSION = "edd-sim-detections", 2
READABLE_VERSIONS = (1, 2)


# ---------------------------------------------------------------- COCO RLE (version 2)
def encode_masks(masks: np.ndarray) -> list[bytes]:
    """COCO compressed RLE strings of boolean masks NxHxW (``pycocotools.mask.encode``)."""
    masks = np.asarray(masks, bool)
    if not len(masks):
        return []
    rles = coco_mask.encode(np.asfortranarray(masks.transpose(1, 2, 0), dtype=np.uint8))
    return [r["counts"] for r in rles]


def decode_masks(counts: list[bytes], shape: tuple[int, int]) -> np.ndarray:
    """Boolean masks NxHxW from COCO compressed RLE strings of one image size.

    Only for strings checked by :func:`rle_string_sums` or written by edd-sim (pycocotools does not
    check that the runs cover the image).

    Args:
        counts: The masks' RLE ``counts`` strings, as bytes.
        shape: The image size (height, width) every mask has.
    """
    h, w = int(shape[0]), int(shape[1])
    if not counts:
        return np.zeros((0, h, w), bool)
    with warnings.catch_warnings():  # pycocotools 2.0.11's decode passes copy=False to its own __array__
        warnings.filterwarnings("ignore", "__array__ implementation doesn't accept a copy", DeprecationWarning)
        decoded = coco_mask.decode([{"size": [h, w], "counts": c} for c in counts])  # HxWxN, column-major
    return np.ascontiguousarray(decoded.transpose(2, 0, 1), dtype=bool)


def rle_string_sums(data: np.ndarray, first: np.ndarray) -> np.ndarray:
    """The number of pixels each COCO compressed RLE string covers (the sum of its runs), -1 if malformed.

    ``data`` holds the strings concatenated (uint8), string j is ``data[first[j]:first[j+1]]``.
    The compressed form (pycocotools' ``rleToString``) writes each run as 5-bit groups
    (0x20 = more groups follow, 0x10 in the last group = negative) offset by 48, and
    from the fourth run on stores the difference to the run two before.
    """
    first = np.asarray(first, np.int64)
    m = len(first) - 1
    sums = np.zeros(m, np.int64)
    if not len(data):
        return sums
    c = np.asarray(data, np.int64) - 48
    string_of = np.searchsorted(first, np.arange(len(c)), side="right") - 1  # the string each char is in
    bad = np.zeros(m, bool)
    np.logical_or.at(bad, string_of, (c < 0) | (c > 63))
    c = c.clip(0, 63)
    end = (c & 0x20) == 0  # the last char of a run
    nonempty = first[1:] > first[:-1]
    bad[nonempty] |= ~end[first[1:][nonempty] - 1]  # a string must end with a whole run
    is_start = np.concatenate([[True], end[:-1]])  # a run starts after a run's last char ...
    is_start[first[:-1][nonempty]] = True  # ... and where a string starts
    starts = np.flatnonzero(is_start)
    run_of = np.cumsum(is_start) - 1
    k = np.arange(len(c)) - starts[run_of]  # 5-bit group index within the run
    np.logical_or.at(bad, string_of, k > 11)  # > 60 bits: not a run length
    k = k.clip(0, 11)
    value = np.add.reduceat((c & 0x1F) << (5 * k), starts)
    last = np.append(starts[1:], len(c)) - 1
    negative = (c[last] & 0x10) != 0
    value[negative] -= np.int64(1) << (5 * (k[last[negative]] + 1))
    # delta decoding: run r (r > 2) of a string adds run r - 2
    run_string = string_of[starts]
    first_run = np.searchsorted(run_string, np.arange(m), side="left")
    r = np.arange(len(starts)) - first_run[run_string]
    chain = np.where(r == 0, 0, np.where(r % 2 == 1, 1, 2))  # run 0 alone, odd runs, even runs from 2 on
    order = np.lexsort((r, chain, run_string))
    v = value[order]
    group = run_string[order] * 3 + chain[order]
    csum = np.cumsum(v)
    group_start = np.flatnonzero(np.concatenate([[True], group[1:] != group[:-1]]))
    base = np.repeat(csum[group_start] - v[group_start], np.diff(np.append(group_start, len(v))))
    runs = np.empty_like(value)
    runs[order] = csum - base
    np.logical_or.at(bad, run_string, runs < 0)
    np.add.at(sums, run_string, runs)
    sums[bad] = -1
    return sums


# ---------------------------------------------------------------- legacy row-major runs (version 1)
def rle_encode(mask: np.ndarray) -> np.ndarray:
    """Version 1's run lengths of a boolean mask (row-major), starting with a False run."""
    flat = np.asarray(mask, bool).ravel()
    change = np.flatnonzero(flat[1:] != flat[:-1]) + 1
    bounds = np.concatenate([[0], change, [flat.size]])
    runs = np.diff(bounds)
    if flat.size and flat[0]:
        runs = np.concatenate([[0], runs])
    return runs.astype(np.uint32)


def rle_decode(runs: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Version 1's row-major run lengths back to a boolean mask."""
    values = np.arange(len(runs)) % 2 == 1
    flat = np.repeat(values, runs.astype(np.int64))
    if flat.size != shape[0] * shape[1]:
        raise EddSimError(f"run lengths sum to {flat.size}, expected {shape[0]}x{shape[1]}")
    return flat.reshape(shape)


def _legacy_sums(runs: np.ndarray, first: np.ndarray) -> np.ndarray:
    cum = np.concatenate([[0], np.cumsum(runs, dtype=np.int64)])
    return cum[first[1:]] - cum[first[:-1]]


# ---------------------------------------------------------------- the file
def save_detections(path: str | Path, detections: Mapping[str, Detections], meta: dict) -> Path:
    """Write ``{image_id: Detections}`` with the source's ``meta`` (JSON-serialisable) atomically."""
    path = Path(path)
    if "source" not in meta:
        raise EddSimError("save_detections: meta must name the 'source' that produced the detections")
    ids = list(detections)
    first, classes, boxes, scores, strings, shape = [0], [], [], [], [], []
    for image_id in ids:
        det = detections[image_id]
        shape.append(det.shape)
        classes += det.classes
        boxes.append(det.boxes.astype(np.float32).reshape(-1, 4))
        scores.append(det.scores.astype(np.float32))
        strings += encode_masks(det.masks)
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
        "rle": np.frombuffer(b"".join(strings), np.uint8),
        "rle_first": np.concatenate([[0], np.cumsum([len(s) for s in strings], dtype=np.int64)]),
    }
    with atomic_path(path, ".npz") as tmp:
        np.savez(tmp, **arrays)
    return path


ARRAYS = {"image_ids": "U", "shape": "i", "first": "i", "classes": "U", "boxes": "f", "scores": "f", "rle": "u",
          "rle_first": "i"}  # name -> numpy dtype kind


def _check_arrays(a: dict, version: int) -> str | None:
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
    sums = _legacy_sums(a["rle"], rle_first) if version == 1 else rle_string_sums(a["rle"], rle_first)
    bad = np.flatnonzero(sums != pixels)
    if len(bad):
        image = int(np.searchsorted(first, bad[0], side="right") - 1)
        what = "malformed RLE" if sums[bad[0]] < 0 else f"runs cover {int(sums[bad[0]])} of {int(pixels[bad[0]])} px"
        return f"the mask of instance {int(bad[0])} ({a['image_ids'][image]}) does not cover its image ({what})"
    return None


class DetectionsFile(Mapping):
    """Lazy mapping image_id -> Detections over a file written by :func:`save_detections`."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        if not self.path.is_file():
            raise EddSimError(f"{self.path}: no such file")
        with open(self.path, "rb") as f:
            magic = f.read(4)
        if magic != b"PK\x03\x04":  # an .npz is a zip archive; anything else is another kind of file
            kind = "an empty file" if not magic else ("a .npy array" if magic == b"\x93NUM" else
                                                      "a text or other file")
            raise EddSimError(f"{self.path}: not a Detections file: expected the .npz archive that `edd-sim segment` "
                             f"or `edd-sim segment --from-coco` writes, found {kind}")
        try:  # a truncated file fails in zipfile, numpy or json: all of them mean the same here
            with np.load(self.path, allow_pickle=False) as data:
                header = json.loads(bytes(data["format"]).decode())
                arrays = {k: data[k] for k in data.files if k != "format"}
        except Exception as exc:  # noqa: BLE001
            raise EddSimError(f"{self.path}: not a Detections file (empty, truncated or corrupt: "
                             f"{type(exc).__name__}: {exc})") from None
        if (not isinstance(header, dict) or header.get("format") != FORMAT
                or header.get("version") not in READABLE_VERSIONS):
            found = header if not isinstance(header, dict) else f"{header.get('format')} v{header.get('version')}"
            raise EddSimError(f"{self.path}: not a {FORMAT} v{'/'.join(map(str, READABLE_VERSIONS))} file "
                             f"(found {found})")
        self.version: int = int(header["version"])
        self.meta: dict = header.get("meta") if isinstance(header.get("meta"), dict) else {}
        problem = _check_arrays(arrays, self.version)
        if problem:
            raise EddSimError(f"{self.path}: corrupt Detections file: {problem}")
        self._a = arrays
        self._index = {str(k): i for i, k in enumerate(self._a["image_ids"])}

    def rle_strings(self, image_id: str) -> list[bytes]:
        """The COCO compressed RLE strings of an image's masks (encoded from version 1's runs if need be)."""
        a, i = self._a, self._index[image_id]
        lo, hi = int(a["first"][i]), int(a["first"][i + 1])
        if self.version == 1:
            return encode_masks(self._masks(lo, hi, i))
        return [a["rle"][a["rle_first"][j]: a["rle_first"][j + 1]].tobytes() for j in range(lo, hi)]

    def _masks(self, lo: int, hi: int, i: int) -> np.ndarray:
        a = self._a
        h, w = (int(v) for v in a["shape"][i])
        if self.version == 1:
            runs = [a["rle"][a["rle_first"][j]: a["rle_first"][j + 1]] for j in range(lo, hi)]
            return np.stack([rle_decode(r, (h, w)) for r in runs]) if runs else np.zeros((0, h, w), bool)
        return decode_masks([a["rle"][a["rle_first"][j]: a["rle_first"][j + 1]].tobytes() for j in range(lo, hi)],
                            (h, w))

    def __getitem__(self, image_id: str) -> Detections:
        i = self._index[image_id]
        a = self._a
        lo, hi = int(a["first"][i]), int(a["first"][i + 1])
        if hi == lo:
            return Detections.empty(*(int(v) for v in a["shape"][i]))
        return Detections([str(c) for c in a["classes"][lo:hi]], a["boxes"][lo:hi].copy(), self._masks(lo, hi, i),
                          a["scores"][lo:hi].copy())

    def __iter__(self):
        return iter(self._index)

    def __len__(self) -> int:
        return len(self._index)

    def __contains__(self, image_id) -> bool:
        return image_id in self._index


def load_detections(path: str | Path) -> DetectionsFile:
    """Open a Detections file (version 2, or version 1 as written before COCO RLE); ``.meta`` holds the source."""
    return DetectionsFile(path)
