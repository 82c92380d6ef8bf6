"""COCO in and out: any segmenter's COCO results as Detections, and any source's Detections as COCO.

Import (``edd-sim segment DATA --source coco RESULTS.json --out dets.npz``): the ``coco``
source reads a COCO *results* file (a JSON list of instances, as Detectron2, MMDetection,
YOLO's ``--save-json`` and pycocotools' ``loadRes`` use) or a COCO *dataset* file (a dict
with ``images``, ``annotations``, ``categories``, as Grounded-SAM/autodistill and labelling
tools write). Each instance has ``image_id``, ``category_id``, optionally ``segmentation``
(RLE, compressed or not, or polygons), ``bbox`` (``[x, y, w, h]``) and ``score`` (default 1).
Without a segmentation the mask is the box; without a box the box is the mask's.

Images are matched to the dataset by file name: an ``image_id`` that the file's (or
``images=``'s) ``images`` list names is its ``file_name``; a string ``image_id`` is the
dataset's IMAGE_ID, a file name or a file stem (YOLO writes stems). Masks are brought to
the image's own size (nearest neighbour) when the segmenter ran at another one.

Categories map to human | robot | dog | cat (:func:`parse_categories`): ``1=human,18=dog``,
``person=human,robot=robot`` (names from the file's ``categories``), ``coco`` (COCO 2017's
person 1, cat 17, dog 18) or a YAML file of such pairs. Without a mapping the file's
category names human, person, robot, dog and cat are used. Unmapped categories are dropped.

Export (``--export-coco OUT.json``, :func:`export_coco`): ``OUT.json`` holds the Detections as
COCO results (compressed RLE, bbox, score, category ids :data:`CATEGORY_IDS`) and
``OUT.gt.json`` a COCO dataset file of the same images (ids, file names, sizes, the four
categories) with, for rendered data, the ground-truth instances as annotations, so
``pycocotools.cocoeval.COCOeval`` scores the results (:func:`coco_evaluate`). The GT file
also tells another segmenter which ``image_id`` each image has.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pycocotools import mask as coco_mask

from edd_sim.constants import DETECTION_CLASSES
from edd_sim.scene.frame import Detections, boxes_from_masks
from edd_sim.segmentation.base import Source, SourceContext, box_masks, check_rgb, make_detections, register_source
from edd_sim.errors import EddSimError

CATEGORY_IDS = {"human": 1, "robot": 2, "dog": 3, "cat": 4}  # what --export-coco writes
PRESETS = {"coco": {1: "human", 17: "cat", 18: "dog"}}  # COCO 2017: person, cat, dog (it has no robot)
NAMES = {"human": "human", "person": "human", "robot": "robot", "dog": "dog", "cat": "cat"}  # used without a mapping


class CocoError(EddSimError):
    """A COCO file or category mapping that cannot be used; the message names it and what is wrong."""


# ---------------------------------------------------------------- category mapping
def parse_categories(spec: str | Mapping | None) -> dict[int | str, str]:
    """``"1=human,person=human"``, a preset name (``coco``), a YAML file of ``key: class`` or a mapping.

    Keys are category ids (ints) or category names; values human | robot | dog | cat.
    """
    if spec is None or spec == "":
        return {}
    if isinstance(spec, Mapping):
        pairs, where = list(spec.items()), "categories"
    elif spec in PRESETS:
        return dict(PRESETS[spec])
    elif str(spec).endswith((".yaml", ".yml")):
        import yaml

        path = Path(spec)
        try:
            loaded = yaml.safe_load(path.read_text())
        except (OSError, yaml.YAMLError) as exc:
            raise CocoError(f"--categories {path}: cannot read it ({exc})") from None
        if not isinstance(loaded, dict) or not loaded:
            raise CocoError(f"--categories {path}: expected a mapping like '1: human' or 'person: human'")
        pairs, where = list(loaded.items()), f"--categories {path}"
    else:
        pairs, where = [], f"--categories {spec!r}"
        for item in str(spec).split(","):
            key, sep, value = item.partition("=")
            if not sep or not key.strip():
                raise CocoError(f"{where}: expected ID=CLASS or NAME=CLASS pairs (e.g. 1=human,18=dog), a YAML "
                                f"file or one of: {', '.join(PRESETS)}")
            pairs.append((key.strip(), value.strip()))
    out: dict[int | str, str] = {}
    for key, value in pairs:
        if value not in DETECTION_CLASSES:
            raise CocoError(f"{where}: {key} -> {value!r}: classes are {', '.join(DETECTION_CLASSES)}")
        key = int(key) if isinstance(key, int) or str(key).lstrip("-").isdigit() else str(key)
        out[key] = value
    return out


def resolve_categories(mapping: Mapping[int | str, str], names: Mapping[int, str], *, ids: set,
                       where: str) -> dict[int, str]:
    """category_id -> class for the ``ids`` seen, from ``mapping`` (ids or names) or, without one, the names."""
    if mapping:
        out = {}
        for cid in ids:
            if cid in mapping:
                out[cid] = mapping[cid]
            elif names.get(cid) in mapping:
                out[cid] = mapping[names[cid]]
        return out
    out = {cid: NAMES[names[cid].strip().lower()] for cid in ids if str(names.get(cid, "")).strip().lower() in NAMES}
    if not out and ids:
        listed = ", ".join(f"{c} ({names[c]})" if c in names else str(c) for c in sorted(ids, key=str)[:8])
        raise CocoError(f"{where}: no category is named human, person, robot, dog or cat (category ids: {listed}); "
                        "pass --categories, e.g. --categories 1=human,18=dog or --categories coco")
    return out


# ---------------------------------------------------------------- reading COCO files
def _read_json(path: Path, what: str):
    if not path.is_file():
        raise CocoError(f"{what} {path}: no such file")
    try:
        return json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise CocoError(f"{what} {path}: not a JSON file ({exc})") from None


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


@dataclass
class CocoImages:
    """A COCO file's image list and category names."""

    files: dict = field(default_factory=dict)  # image id -> file name (basename)
    sizes: dict = field(default_factory=dict)  # image id -> (height, width)
    names: dict = field(default_factory=dict)  # category id -> name

    def add(self, data: dict, where: str) -> None:
        for i, image in enumerate(data.get("images") or []):
            if not isinstance(image, dict) or "id" not in image or "file_name" not in image:
                raise CocoError(f"{where}: images[{i}] needs 'id' and 'file_name'")
            self.files[image["id"]] = Path(str(image["file_name"])).name
            if image.get("height") and image.get("width"):
                self.sizes[image["id"]] = (int(image["height"]), int(image["width"]))
        for i, cat in enumerate(data.get("categories") or []):
            if not isinstance(cat, dict) or "id" not in cat:
                raise CocoError(f"{where}: categories[{i}] needs an 'id'")
            self.names[cat["id"]] = str(cat.get("name", ""))


def read_coco(path: str | Path, images: str | Path | None = None) -> tuple[list[dict], CocoImages]:
    """The instances of a COCO results or dataset file and the image list / category names it (or ``images``) has."""
    path = Path(path)
    data = _read_json(path, "COCO file")
    listing = CocoImages()
    if images:
        extra = _read_json(Path(images), "--coco-images")
        if not isinstance(extra, dict) or not extra.get("images"):
            raise CocoError(f"--coco-images {images}: expected a COCO dataset file with an 'images' list")
        listing.add(extra, f"--coco-images {images}")
    if isinstance(data, dict):
        if not isinstance(data.get("annotations"), list):
            raise CocoError(f"COCO file {path}: a dict must be a COCO dataset with an 'annotations' list "
                            "(or give a results file: a list of instances)")
        listing.add(data, f"COCO file {path}")
        results = data["annotations"]
    elif isinstance(data, list):
        results = data
    else:
        raise CocoError(f"COCO file {path}: expected a list of instances or a COCO dataset dict")
    for i, r in enumerate(results):
        if not isinstance(r, dict) or "image_id" not in r or "category_id" not in r:
            raise CocoError(f"COCO file {path}: instance {i} needs 'image_id' and 'category_id'")
    return results, listing


def _image_key(image_id, listing: CocoImages, where: str) -> str:
    if image_id in listing.files:
        return listing.files[image_id]
    if isinstance(image_id, str):
        return Path(image_id).name
    raise CocoError(f"{where}: instances name images by number (image_id {image_id!r}) that no image list gives a "
                    "file name: pass --coco-images with the COCO file listing the images (id, file_name), e.g. "
                    "the .gt.json that --export-coco writes")


# ---------------------------------------------------------------- masks
def _check_rle(rle: dict, where: str) -> tuple[dict, tuple[int, int]]:
    """A compressed COCO RLE dict whose runs cover its size (pycocotools does not check that)."""
    from edd_sim.data.detections_io import rle_string_sums

    try:
        h, w = (int(v) for v in rle["size"])
        counts = rle["counts"]
    except (KeyError, TypeError, ValueError):
        raise CocoError(f"{where}: an RLE segmentation needs 'size' [H, W] and 'counts'") from None
    if isinstance(counts, list):
        if sum(int(c) for c in counts) != h * w or any(int(c) < 0 for c in counts):
            raise CocoError(f"{where}: RLE counts do not sum to its size {h}x{w}")
        return coco_mask.frPyObjects({"size": [h, w], "counts": [int(c) for c in counts]}, h, w), (h, w)
    counts = counts.encode("ascii") if isinstance(counts, str) else bytes(counts)
    if rle_string_sums(np.frombuffer(counts, np.uint8), np.array([0, len(counts)]))[0] != h * w:
        raise CocoError(f"{where}: the compressed RLE string does not cover its size {h}x{w}")
    return {"size": [h, w], "counts": counts}, (h, w)


def _polygons(seg: list, where: str) -> list[list[float]]:
    try:
        polygons = [[float(v) for v in p] for p in seg]
    except (TypeError, ValueError):
        polygons = []
    if not polygons or any(len(p) < 6 or len(p) % 2 for p in polygons):
        raise CocoError(f"{where}: polygons must be lists of at least 3 x, y pairs")
    return polygons


def _box(result: dict, where: str) -> np.ndarray | None:
    if result.get("bbox") is None:
        return None
    try:
        x, y, bw, bh = (float(v) for v in result["bbox"])
    except (TypeError, ValueError):
        raise CocoError(f"{where}: bbox must be [x, y, width, height]") from None
    return np.array([x, y, x + bw, y + bh], np.float32)


def check_instance(result: dict, where: str) -> None:
    """Fail now (before anything is written) on an instance :func:`instance_mask` could not read."""
    seg = result.get("segmentation")
    if isinstance(seg, dict):
        _check_rle(seg, where)
    elif isinstance(seg, list) and seg:
        _polygons(seg, where)
    elif seg not in (None, []):
        raise CocoError(f"{where}: segmentation must be an RLE dict or a list of polygons")
    if _box(result, where) is None and not seg:
        raise CocoError(f"{where}: has neither a segmentation nor a bbox")
    try:
        float(result.get("score", 1.0))
    except (TypeError, ValueError):
        raise CocoError(f"{where}: score must be a number") from None


def instance_mask(result: dict, frame: tuple[int, int], where: str) -> tuple[np.ndarray, np.ndarray]:
    """(boolean mask, xyxy box) of one COCO instance in the pixel frame it gives (RLE size, else ``frame``)."""
    from edd_sim.data.detections_io import decode_masks

    seg = result.get("segmentation")
    mask = None
    if isinstance(seg, dict):
        rle, frame = _check_rle(seg, where)
        mask = decode_masks([rle["counts"]], frame)[0]
    elif isinstance(seg, list) and seg:
        rles = coco_mask.frPyObjects(_polygons(seg, where), *frame)
        mask = decode_masks([coco_mask.merge(rles)["counts"]], frame)[0]
    box = _box(result, where)
    if box is None:
        box = boxes_from_masks(mask[None])[0]
    if mask is None:
        mask = box_masks(box[None], frame)[0]
    return mask, box


def _to_size(mask: np.ndarray, box: np.ndarray, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
    if mask.shape == tuple(shape):
        return mask, box
    import cv2

    sy, sx = shape[0] / mask.shape[0], shape[1] / mask.shape[1]
    resized = cv2.resize(mask.astype(np.uint8), (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST) > 0
    return resized, (box * np.array([sx, sy, sx, sy], np.float32)).astype(np.float32)


# ---------------------------------------------------------------- the source
@register_source("coco")
class CocoSource(Source):
    """A segmenter's COCO results, looked up per image (see the module's docstring)."""

    version = "1"

    def __init__(self, path: str | Path | None = None, categories=None, images: str | Path | None = None,
                 score_threshold: float = 0.0):
        if not path:
            raise CocoError("the 'coco' source needs its COCO results file: edd-sim segment DATA --source coco "
                            "RESULTS.json --out DETS.npz")
        self.path, self.images = Path(path).resolve(), (Path(images).resolve() if images else None)
        self.score_threshold = float(score_threshold)
        results, listing = read_coco(self.path, self.images)
        self.sizes = {}
        mapping = parse_categories(categories)
        self.categories = resolve_categories(mapping, listing.names, ids={r["category_id"] for r in results},
                                             where=f"COCO file {self.path}")
        self.dropped: Counter = Counter()  # category id -> instances of unmapped categories
        self.by_image: dict[str, list[tuple[int, dict]]] = {}
        for i, r in enumerate(results):
            if r["category_id"] not in self.categories:
                self.dropped[r["category_id"]] += 1
                continue
            check_instance(r, f"COCO file {self.path}, instance {i}")
            key = _image_key(r["image_id"], listing, f"COCO file {self.path}")
            self.by_image.setdefault(key, []).append((i, r))
            if r["image_id"] in listing.sizes:
                self.sizes[key] = listing.sizes[r["image_id"]]
        self.names = listing.names

    def settings(self) -> dict:
        return {"path": str(self.path), "sha256": _sha256(self.path),
                "images": str(self.images) if self.images else None,
                "images_sha256": _sha256(self.images) if self.images else None,
                "categories": {str(k): v for k, v in sorted(self.categories.items(), key=lambda kv: str(kv[0]))},
                "score_threshold": self.score_threshold}

    def key(self, context: SourceContext) -> str | None:
        """The key of an image's instances: its IMAGE_ID, file name or file stem, whichever the file uses."""
        name = Path(context.image_path).name if context.image_path else ""
        for key in (context.image_id, name, Path(name).stem):
            if key and key in self.by_image:
                return key
        return None

    def __call__(self, rgb: np.ndarray, context: SourceContext | None = None) -> Detections:
        check_rgb(rgb, "coco source")
        shape = rgb.shape[:2]
        key = self.key(context or SourceContext())
        classes, masks, boxes, scores = [], [], [], []
        for i, r in self.by_image.get(key, []) if key else []:
            score = float(r.get("score", 1.0))
            if score < self.score_threshold:
                continue
            mask, box = instance_mask(r, self.sizes.get(key, shape), f"COCO file {self.path}, instance {i}")
            mask, box = _to_size(mask, box, shape)
            if mask.any():
                classes.append(self.categories[r["category_id"]])
                masks.append(mask)
                boxes.append(box)
                scores.append(score)
        if not masks:
            return Detections.empty(*shape)
        return make_detections(classes, masks, scores=scores, boxes=np.stack(boxes), shape=shape)

    def match_report(self, rows) -> list[str]:
        """Lines saying how the file's images and categories matched the dataset ``rows``; fails if none did."""
        keys = {self.key(SourceContext(image_id=str(r["image_id"]), image_path=str(r["image_path"])))
                for r in rows.to_dict("records")} - {None}
        unknown = sorted(set(self.by_image) - keys)
        n_inst = sum(len(v) for v in self.by_image.values())
        if self.by_image and not keys:
            raise CocoError(f"COCO file {self.path}: none of its {len(self.by_image)} images is in the dataset "
                            f"(e.g. {unknown[0]!r}; matched by IMAGE_ID, file name or stem)")
        lines = [f"COCO file: {n_inst} instances on {len(self.by_image)} images; {len(keys)} of the dataset's "
                 f"{len(rows)} images have instances (the others get none)"]
        if unknown:
            lines.append(f"note: {len(unknown)} of the file's images are not in the dataset and are ignored "
                         f"(e.g. {unknown[0]!r})")
        if self.dropped:
            listed = ", ".join(f"{c} ({self.names[c]})" if self.names.get(c) else str(c)
                               for c, _ in self.dropped.most_common(5))
            lines.append(f"note: {sum(self.dropped.values())} instances of unmapped categories dropped: {listed}")
        return lines


# ---------------------------------------------------------------- export
def coco_image_ids(image_ids) -> dict[str, int]:
    """The COCO ``id`` of each IMAGE_ID: its 1-based position in the dataset's order."""
    return {str(i): n + 1 for n, i in enumerate(image_ids)}


def _image_size(path: str) -> tuple[int, int]:
    from edd_sim.data.dataset import image_format

    _, w, h = image_format(path)
    return h, w


def _rle_strings(detections: Mapping, image_id: str, det: Detections) -> list[bytes]:
    from edd_sim.data.detections_io import encode_masks

    if hasattr(detections, "rle_strings"):  # a DetectionsFile: its strings as stored
        return detections.rle_strings(image_id)
    return encode_masks(det.masks)


def _xywh(box) -> list[float]:
    x1, y1, x2, y2 = (float(v) for v in box)
    return [round(x1, 2), round(y1, 2), round(x2 - x1, 2), round(y2 - y1, 2)]


def export_coco(detections: Mapping[str, Detections], rows, *, out: str | Path, ids: Mapping[str, int] | None = None,
                ground_truth: bool = True) -> tuple[Path, Path, int, int]:
    """Write ``out`` (COCO results) and ``out``'s ``.gt.json`` (images, categories, GT annotations where known).

    ``rows`` are the dataset rows of the images (their file names and sizes), ``ids`` the
    COCO image id of each IMAGE_ID (default :func:`coco_image_ids` of ``rows``). Returns
    the two paths, the number of results and of ground-truth annotations (0 for real data).
    """
    from edd_sim.data.dataset import gt_detections
    from edd_sim.data.detections_io import encode_masks
    from edd_sim.io import atomic_write

    out = Path(out)
    gt_path = out.with_name(out.name.removesuffix(".json") + ".gt.json")
    records = rows.to_dict("records")
    ids = dict(ids) if ids is not None else coco_image_ids(r["image_id"] for r in records)
    results, images, annotations = [], [], []
    for row in records:
        image_id = str(row["image_id"])
        h, w = _image_size(row["image_path"])
        cid = ids[image_id]
        images.append({"id": cid, "file_name": Path(row["image_path"]).name, "height": h, "width": w,
                       "edd_sim_image_id": image_id, "domain": str(row["domain"])})
        det = detections[image_id]
        if det.shape == (h, w):
            strings, boxes = _rle_strings(detections, image_id, det), det.boxes
        else:  # the source ran at another size: COCO wants the image's pixels
            pairs = [_to_size(m, b, (h, w)) for m, b in zip(det.masks, det.boxes)]
            strings = encode_masks(np.stack([p[0] for p in pairs])) if pairs else []
            boxes = [p[1] for p in pairs]
        for cls, s, box, score in zip(det.classes, strings, boxes, det.scores):
            results.append({"image_id": cid, "category_id": CATEGORY_IDS[cls], "bbox": _xywh(box),
                            "score": round(float(score), 4), "segmentation": {"size": [h, w], "counts": s.decode()}})
        if ground_truth and row.get("mask_path") and row.get("scene_path"):
            gt = gt_detections(row)
            for cls, s, box, mask in zip(gt.classes, encode_masks(gt.masks), gt.boxes, gt.masks):
                annotations.append({"id": len(annotations) + 1, "image_id": cid, "category_id": CATEGORY_IDS[cls],
                                    "segmentation": {"size": [h, w], "counts": s.decode()},
                                    "area": int(mask.sum()), "bbox": _xywh(box), "iscrowd": 0})
    categories = [{"id": i, "name": n, "supercategory": "agent"} for n, i in CATEGORY_IDS.items()]
    dataset = {"info": {"description": "edd-sim dataset images", "version": "1"}, "images": images,
               "annotations": annotations, "categories": categories}
    atomic_write(gt_path, json.dumps(dataset).encode())
    atomic_write(out, json.dumps(results).encode())
    return out, gt_path, len(results), len(annotations)


STATS = ("AP", "AP50", "AP75", "AP_small", "AP_medium", "AP_large", "AR1", "AR10", "AR100", "AR_small", "AR_medium",
         "AR_large")


def coco_evaluate(gt_path: str | Path, results_path: str | Path, iou_type: str = "segm") -> dict[str, float]:
    """pycocotools' COCOeval of a results file against a COCO dataset file: its 12 summary numbers."""
    from pycocotools.coco import COCO
    from pycocotools.cocoeval import COCOeval

    results = json.loads(Path(results_path).read_text())
    if not results:
        raise CocoError(f"{results_path}: no instances to evaluate")
    with contextlib.redirect_stdout(io.StringIO()):  # pycocotools prints its progress and tables
        gt = COCO(str(gt_path))
        evaluator = COCOeval(gt, gt.loadRes(results), iou_type)
        evaluator.evaluate()
        evaluator.accumulate()
        evaluator.summarize()
    return dict(zip(STATS, (float(v) for v in evaluator.stats)))
