"""Rerun logging of datasets: the entity paths, timelines, constants and contexts shared with
:mod:`viz.rerun_run` (runs) and :mod:`viz.rerun_blueprint` (the blueprints that lay them out, reading a
recording back).

Two timelines:

- ``image`` (sequence): position of an image in the logged table (dataset order:
  domain in paper order, then ref). Everything per image lives on it.
- ``step`` (sequence): training epochs counted across a fold's whole domain
  sequence (epoch 1 of the second domain comes right after the last epoch of the
  first), so one fold's curves read left to right through the order.
- ``severity`` (sequence): corruption severity of stress / probe results.

Entity paths (also in :data:`ENTITY_PATHS`)::

    /                                   static AnnotationContext: agent kinds (1 adult/human, 2 child,
                                        3 robot, 4 dog, 5 cat; 0 environment, transparent)
    images/rgb                          the RGB frame (PNG bytes as stored)
    images/instances                    instance map (SegmentationImage; id k = agent instance k) with a
                                        per-image AnnotationContext: k -> "k:kind" in the kind's colour
    images/boxes                        agent boxes (class = kind, label "k:kind"), image pixels
    views/<view>                        the strategy's views at the training resolution:
                                        bbox, silhouette: social, env; closeup: local, global; nodec: full
    views/decoys                        decoy boxes of the bbox strategy (training-resolution pixels)
    scores/true                         mean rater scores, 9 bars at x = 0..8 (the ACTIONS order)
    scores/expected                     norm-model expected scores (rendered data), bars beside them
    scores/pred                         predicted scores of a run, bars beside them
    scores/error                        pred - true per action (BarChart)
    scores/rmse                         per-image RMSE over the 9 actions (Scalars, image timeline)
    scores/table                        markdown table: action, true, expected, pred, error
    scores/scale                        static: an invisible 5-high bar that pins the charts' y axis at 5
    scores/actions                      static markdown: bar position -> short and full action name
    scene/features                      markdown: image id, domain, agents, scene terms, MannersDB features
    compare/<source>/masks              another source's Detections as a class map (same colours)
    compare/<source>/boxes              its boxes (label "class score")
    compare/<source>/diff               difference to GT: green both, red GT only (missed),
                                        blue source only (spurious), on a dimmed frame
    compare/<source>/iou                IoU of the agent unions (Scalars, image timeline)
    train/fold<k>/<domain>/loss         training loss per epoch (step timeline)
    train/fold<k>/<domain>/val          validation loss per epoch
    train/fold<k>/lr                    learning rate at the end of each epoch
    eval/fold<k>/rmse/<domain>          RMSE on each domain after each trained domain (= rows of R)
    eval/R/fold<k>/{cells,values,rows,columns}  R (rows: trained through, columns: evaluated on) as a
                                        labelled heat map as its rows fill in: colour image, cell values,
                                        domain names beside the rows and above the columns
    eval/R/mean/...                     static: the same for the mean R over folds
    eval/metrics                        static markdown: Overall/Home/Office RMSE, PCC, CCC, BWT mean (SD),
                                        per-domain scores, mean R
    stress/<source>/<corruption>/<metric>  metric vs severity (severity timeline)

The views use :func:`edd_sim.views.decomposition.decompose_image` through the small
adapter :func:`decompose_views` (one place to change if the decomposition's API
moves). Decoy pools default to the agent boxes of all logged images of a domain
(a training split's pool in a run: see :func:`viz.rerun_run.log_run`).
"""

from __future__ import annotations

import math
import os
from collections import deque
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import numpy as np
import pandas as pd

from edd_sim.constants import ACTIONS, MANNERSDB_FEATURES
from edd_sim.devices import torch_threads

from .charts import SCORE_TOP, actions_markdown
from .contact_sheet import KIND_COLORS
from .rerun_batch import ColumnBatcher, box_fields, image_fields

APP_ID = "edd-sim"

# Class ids of the static annotation context (kinds; detection classes map onto them).
KIND_IDS = {"adult": 1, "child": 2, "robot": 3, "dog": 4, "cat": 5}
CLASS_TO_KIND_ID = {"human": 1, "robot": 3, "dog": 4, "cat": 5}
VIEW_NAMES = {"bbox": ("social", "env"), "silhouette": ("social", "env"), "closeup": ("local", "global"),
              "nodec": ("full",)}
TRUE_COLOR, EXPECTED_COLOR, PRED_COLOR, ERROR_COLOR = (66, 133, 244), (150, 150, 150), (244, 140, 40), (220, 60, 60)
DECOY_COLOR = (255, 0, 255)
DOMAIN_COLORS = [(31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
                 (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207)]

ENTITY_PATHS: dict[str, str] = {
    "images/rgb": "RGB frame",
    "images/instances": "instance map (SegmentationImage), per-image annotation context k -> 'k:kind'",
    "images/boxes": "agent boxes, class = kind",
    "views/<view>": "decomposed views at the training resolution (strategy's names)",
    "views/decoys": "bbox decoy boxes",
    "scores/true": "mean rater scores (BarChart)",
    "scores/expected": "norm-model expected scores (BarChart)",
    "scores/pred": "predicted scores (BarChart)",
    "scores/error": "pred - true (BarChart)",
    "scores/rmse": "per-image RMSE (Scalars)",
    "scores/table": "markdown score table",
    "scores/scale": "invisible 5-high bar pinning the score charts' y axis at 5 (BarChart, static)",
    "scores/actions": "bar position -> short and full action name (markdown, static)",
    "scene/features": "markdown: domain, agents, MannersDB features",
    "compare/<source>/masks": "another source's detections as a class map",
    "compare/<source>/boxes": "its boxes",
    "compare/<source>/diff": "difference to GT (green both, red missed, blue spurious)",
    "compare/<source>/iou": "IoU of agent unions (Scalars)",
    "train/fold<k>/<domain>/loss": "training loss per epoch (step timeline)",
    "train/fold<k>/<domain>/val": "validation loss per epoch (step timeline)",
    "train/fold<k>/lr": "learning rate (step timeline)",
    "eval/fold<k>/rmse/<domain>": "RMSE per domain after each trained domain (step timeline)",
    "eval/R/fold<k>": "R matrix as it fills in: labelled heat map (cells, values, rows, columns; step timeline)",
    "eval/R/mean": "mean R over folds: labelled heat map (static)",
    "eval/metrics": "metrics table (markdown, static)",
    "stress/<source>/<corruption>/<metric>": "metric vs severity (severity timeline)",
}


def rerun_sdk():
    """The ``rerun`` SDK module, imported on first use (it is an optional dependency)."""
    import rerun as rr

    return rr


def view_names(strategy: str, n_views: int | None = None) -> tuple[str, ...]:
    """Entity names of a strategy's views under ``views/``."""
    if strategy in VIEW_NAMES:
        return VIEW_NAMES[strategy]
    return tuple(f"view{i}" for i in range(n_views or 1))


def entity_part(text: str) -> str:
    """A string made safe as one entity-path part (letters, digits, '-', '_', '.')."""
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in str(text)) or "_"


# ---------------------------------------------------------------- annotation contexts
def kind_context():
    rr = rerun_sdk()
    return rr.AnnotationContext([(0, "environment", (0, 0, 0, 0))] +
                                [(i, "adult (human)" if k == "adult" else k, KIND_COLORS[k]) for k, i in KIND_IDS.items()])


def instance_context(kinds: Mapping[int, str]):
    return _instance_context(tuple(sorted((int(k), str(v)) for k, v in kinds.items())))


@lru_cache(maxsize=256)
def _instance_context(kinds: tuple[tuple[int, str], ...]):  # scenes repeat their kind lists: convert each once
    rr = rerun_sdk()
    kinds = dict(kinds)
    return rr.AnnotationContext([(0, "environment", (0, 0, 0, 0))] +
                                [(int(k), f"{k}:{kind}", KIND_COLORS.get(kind, (200, 200, 200))) for k, kind in
                                 sorted(kinds.items())])


# ---------------------------------------------------------------- decomposition adapter
@dataclass
class ViewSettings:
    """How views are made: strategy, training size (H, W), decoys m and their seed, decoy pools.

    ``pools`` maps domain -> boxes (float32 K x 4 at the training size), or is a
    callable ``(image_id, domain) -> boxes``; None computes pools from the agent
    boxes of all logged images of each domain.
    """

    strategy: str = "bbox"
    size: tuple[int, int] = (144, 256)
    decoys: int = 10
    seed: int = 42
    pools: Mapping[str, np.ndarray] | Callable[[str, str], np.ndarray] | None = None


def decompose_views(rgb: np.ndarray, det, *, settings: ViewSettings, pool, domain: str, image_id: str):
    """(views {name: uint8 HxWx3}, decoys float32 m x 4 or None) of one image.

    The adapter over :mod:`edd_sim.views.decomposition`: ``draw_decoys`` once (as training draws
    them: same seed, same pool) and ``decompose_image`` with those decoys.
    """
    from edd_sim.views import decomposition as D
    strat = D.STRATEGIES.get(settings.strategy)
    pool = pool if pool is not None else np.zeros((0, 4), np.float32)
    drawn = D.draw_decoys([image_id], [domain], pools={domain: pool}, m=settings.decoys, seed=settings.seed)[0] \
        if strat.uses_pool else None
    views = D.decompose_image(rgb, det, strategy=settings.strategy, pool=pool if strat.uses_pool else None,
                              domain=domain, image_id=image_id,
                              size=tuple(settings.size), m=settings.decoys, seed=settings.seed, decoys=drawn)
    decoys = None
    if drawn is not None and settings.decoys:
        decoys = drawn[(drawn[:, 2] > drawn[:, 0]) & (drawn[:, 3] > drawn[:, 1])]
    names = view_names(settings.strategy, len(views))
    return dict(zip(names, views)), decoys


def domain_pools(rows: list[dict], infos: list[dict | None], *, detections: Mapping | None,
                 size: tuple[int, int]) -> dict[str, np.ndarray]:
    """Per domain, the agent boxes (training size) of the given rows: the default decoy pool.

    Rendered rows whose scene sidecar records the boxes (``infos``: the rows' :func:`scene_info`)
    take them from it; the others from their masks (or ``detections``), as
    :func:`_view_detections` gives them.
    """
    from edd_sim.views.decomposition import resize_boxes, resize_detections

    pools: dict[str, list] = {}
    for row, info in zip(rows, infos):
        if info is not None and info["boxes"] is not None:
            pools.setdefault(row["domain"], []).append(resize_boxes(info["boxes"].boxes, info["boxes"].shape, size))
            continue
        det = _view_detections(row, detections)
        if det is not None:
            pools.setdefault(row["domain"], []).append(resize_detections(det, size)[1])
    return {d: np.concatenate(v).astype(np.float32) for d, v in pools.items()}


def scene_info(row: dict) -> dict | None:
    """What a rendered row logs from its scene sidecar, parsed once: ``kinds`` (instance id -> kind),
    ``expected`` (the norm model's 9 scores or None), ``features`` (the scene's markdown) and
    ``boxes`` (:func:`edd_sim.data.dataset.sidecar_boxes`). None for a row without sidecars."""
    from edd_sim.data.dataset import instance_kinds, read_scene, sidecar_boxes

    if not (row.get("mask_path") and row.get("scene_path")):
        return None
    scene = read_scene(row["scene_path"])
    kinds = instance_kinds(row["scene_path"], scene)
    expected = scene.get("expected")
    if isinstance(expected, dict) and all(a in expected for a in ACTIONS):
        expected = np.array([expected[a] for a in ACTIONS], float)
    else:
        expected = None
    return {"kinds": kinds, "expected": expected, "features": _markdown_features(row, scene, kinds),
            "boxes": sidecar_boxes(scene)}


def _view_detections(row, detections: Mapping | None):
    """GT detections where the row has sidecars, else the given source's, else None."""
    from edd_sim.data.dataset import gt_detections

    if row.get("mask_path") and row.get("scene_path"):
        return gt_detections(row)
    if detections is not None and row["image_id"] in detections:
        return detections[row["image_id"]]
    return None


# ---------------------------------------------------------------- per-image pieces
def _markdown_features(row: dict, scene: dict | None, kinds: Mapping[int, str]) -> str:
    lines = [f"## {row['image_id']}", "",
             f"**domain** {row['domain']} · **robot** {row['robot']} · **ref** {row['ref']} · "
             f"**raters** {row['n_raters']}", ""]
    if scene is None:
        lines += ["*(real image: no scene sidecar, no MannersDB features)*"]
        return "\n".join(lines)
    config = scene.get("config", {})
    if kinds:
        lines += ["### agents", "", "| id | kind | pixels |", "|---|---|---|"]
        inst = scene.get("instances", {})
        for k, kind in sorted(kinds.items()):
            info = inst.get(str(k), {})
            lines.append(f"| {k} | {kind} | {info.get('pixels', '')} |" if isinstance(info, dict) else f"| {k} | {kind} | |")
        lines.append("")
    if config:
        room = config.get("room", {})
        extra = [f"music {'on' if config.get('music') else 'off'}", f"{len(config.get('furniture', []))} furniture",
                 f"{len(config.get('groups', []))} groups"]
        if room:
            extra.insert(0, f"room {room.get('width', '?')} x {room.get('depth', '?')} m")
        lines += [" · ".join(extra), ""]
    terms = scene.get("scene_terms") or {}
    if terms:
        lines += ["### scene terms", "", "| term | value |", "|---|---|"]
        lines += [f"| {k} | {_fmt(v)} |" for k, v in terms.items()]
        lines.append("")
    features = scene.get("features") or {}
    if features:
        lines += ["### MannersDB features", "", "| feature | value |", "|---|---|"]
        order = [f for f in MANNERSDB_FEATURES if f in features] + sorted(set(features) - set(MANNERSDB_FEATURES))
        lines += [f"| {f} | {_fmt(features[f])} |" for f in order]
    return "\n".join(lines)


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:g}" if abs(v) >= 1000 or v == int(v) else f"{v:.3f}"
    return str(v)


def _markdown_scores(true: np.ndarray, expected, pred) -> str:
    head = "| action | true |" + (" expected |" if expected is not None else "") + (
        " pred | error |" if pred is not None else "")
    sep = "|---|---|" + ("---|" if expected is not None else "") + ("---|---|" if pred is not None else "")
    lines = [head, sep]
    for i, action in enumerate(ACTIONS):
        cells = [action, f"{true[i]:.2f}"]
        if expected is not None:
            cells.append(f"{expected[i]:.2f}")
        if pred is not None:
            cells += [f"{pred[i]:.2f}", f"{pred[i] - true[i]:+.2f}"]
        lines.append("| " + " | ".join(cells) + " |")
    if pred is not None:
        lines.append(f"\n**RMSE** {math.sqrt(float(np.mean((pred - true) ** 2))):.3f}")
    return "\n".join(lines)


def _bars(values, offset: float, width: float, color):
    rr = rerun_sdk()
    n = len(values)
    return rr.BarChart(np.asarray(values, np.float64), abscissa=np.arange(n) + offset,
                       widths=np.full(n, width, np.float32), color=color)


def log_score_scale(rec) -> None:
    """Static: the invisible bar that keeps the score charts' y axis at 1-5 (Rerun 0.41's bar chart
    view has no axis range), and the bar-position -> action-name table."""
    rr = rerun_sdk()
    rec.log("scores/scale", rr.BarChart(np.array([SCORE_TOP]), abscissa=np.array([-0.5]),
                                        widths=np.array([1e-3], np.float32), color=(0, 0, 0, 0)), static=True)
    rec.log("scores/actions", rr.TextDocument(actions_markdown(), media_type=rr.MediaType.MARKDOWN), static=True)


def _log_bars(rec, entity: str, values, offset: float, width: float, color) -> None:
    """Bars of one series. Under a :class:`ColumnBatcher` the layout (abscissa, widths, colour: Rerun's
    slow conversions) is logged static once per entity and each image logs only its values."""
    n = len(values)
    layout = (n, round(offset, 6), round(width, 6), tuple(color))
    if rec.static_once(entity, layout, lambda: [  # (from_fields cannot convert abscissa)
            b for b in _bars(np.zeros(n), offset, width, color).as_component_batches()
            if not str(b.component_descriptor()).endswith(":values")]):
        rec.log_bar_values(entity, values)
    else:
        rec.log(entity, _bars(values, offset, width, color))


def _log_decoys(rec, decoys: np.ndarray) -> None:
    """The hidden decoy boxes; their colour and hidden labels static once under a :class:`ColumnBatcher`."""
    rr = rerun_sdk()
    rec.static_once("views/decoys", "style", lambda: rr.Boxes2D.from_fields(colors=DECOY_COLOR, show_labels=False))
    rec.log_fields("views/decoys", rr.Boxes2D, many=len(decoys), **box_fields(decoys), labels=["decoy"] * len(decoys))


def _log_scores(rec, true, expected, pred) -> None:
    rr = rerun_sdk()
    series = [("true", true, TRUE_COLOR), ("expected", expected, EXPECTED_COLOR), ("pred", pred, PRED_COLOR)]
    series = [s for s in series if s[1] is not None]
    width = 0.8 / len(series)
    for j, (name, values, color) in enumerate(series):
        _log_bars(rec, f"scores/{name}", values, -0.4 + width * (j + 0.5), width * 0.95, color)
    if pred is not None:
        _log_bars(rec, "scores/error", pred - true, 0.0, 0.8, ERROR_COLOR)
        rec.log_fields("scores/rmse", rr.Scalars, scalars=math.sqrt(float(np.mean((pred - true) ** 2))))
    rec.log_fields("scores/table", rr.TextDocument, text=_markdown_scores(true, expected, pred),
                   media_type=rr.MediaType.MARKDOWN)


def _resize_mask(mask: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    import cv2

    if mask.shape == tuple(shape):
        return mask
    return cv2.resize(mask.astype(np.uint8), (shape[1], shape[0]), interpolation=cv2.INTER_NEAREST) > 0


def difference_image(rgb: np.ndarray, gt_union: np.ndarray, det_union: np.ndarray) -> np.ndarray:
    """RGB dimmed, green where both masks agree, red where only GT (missed), blue where only the source."""
    out = (rgb.astype(np.float32) * 0.35).astype(np.uint8)
    both, missed, extra = gt_union & det_union, gt_union & ~det_union, ~gt_union & det_union
    out[both] = (60, 200, 60)
    out[missed] = (235, 40, 40)
    out[extra] = (40, 90, 255)
    return out


def _log_compare(rec, source: str, rgb: np.ndarray, det, gt_union: np.ndarray | None) -> None:
    rr = rerun_sdk()
    base = f"compare/{entity_part(source)}"
    h, w = rgb.shape[:2]
    classes = np.zeros(det.shape, np.uint8)
    for i in np.argsort(-np.asarray([m.sum() for m in det.masks])) if len(det) else []:  # small on top
        classes[det.masks[i]] = CLASS_TO_KIND_ID.get(det.classes[i], 0)
    if det.shape != (h, w):
        import cv2

        classes = cv2.resize(classes, (w, h), interpolation=cv2.INTER_NEAREST)
    rec.log(f"{base}/masks", rr.SegmentationImage(classes))
    sy, sx = h / det.shape[0], w / det.shape[1]
    boxes = det.boxes.astype(np.float32) * np.array([sx, sy, sx, sy], np.float32)
    rec.log(f"{base}/boxes", rr.Boxes2D(array=boxes, array_format=rr.Box2DFormat.XYXY,
                                        class_ids=[CLASS_TO_KIND_ID.get(c, 0) for c in det.classes],
                                        labels=[f"{c} {s:.2f}" for c, s in zip(det.classes, det.scores)]))
    if gt_union is not None:
        det_union = _resize_mask(det.union_mask(), (h, w))
        rec.log(f"{base}/diff", rr.Image(difference_image(rgb, gt_union, det_union)))
        union = (gt_union | det_union).sum()
        rec.log(f"{base}/iou", rr.Scalars(float((gt_union & det_union).sum() / union) if union else 1.0))


# ---------------------------------------------------------------- datasets
def log_dataset(table: pd.DataFrame, rec, *, strategy: str = "bbox", predictions: pd.DataFrame | None = None,
                detections: Mapping[str, Mapping] | None = None, views: ViewSettings | None = None,
                progress: Callable[[int], None] | None = None, start: int = 0) -> dict:
    """Log every row of ``table`` (from :func:`edd_sim.data.dataset.load_dataset`) on the ``image`` timeline.

    ``predictions``: a table indexed by image_id with ``pred:<action>`` columns
    (1-5); adds ``scores/pred``, ``scores/error`` and ``scores/rmse``.
    ``detections``: ``{source name: mapping image_id -> Detections}`` (e.g.
    :func:`edd_sim.data.detections_io.load_detections`); each is logged under
    ``compare/<source>/`` beside the GT, and drives the views of images that have
    no GT sidecars. ``views`` overrides the strategy and decoy settings.
    Returns counts: images, views, compared, predicted.
    """
    settings = views or ViewSettings(strategy=strategy)
    detections = dict(detections or {})
    first_source = next(iter(detections.values()), None)
    rows = table.to_dict("records")
    counts = {"images": 0, "views": 0, "compared": 0, "predicted": 0}
    # Two helper threads read and decode the files (C code that releases the GIL), from now on: the decoy
    # pools' pass over the sidecars below overlaps the first images' decoding. Everything else is Python,
    # which holds the GIL wherever it runs, so it all runs here.
    with ThreadPoolExecutor(2) as readers, torch_threads(1, load=False):
        files = _prefetched(readers, len(rows), lambda i: _read_files(rows[i]))
        pools, infos = settings.pools, None
        if pools is None:
            from edd_sim.views.decomposition import STRATEGIES

            pools = {}
            if STRATEGIES.get(settings.strategy).uses_pool:  # every sidecar is read for the pools: keep what is logged
                infos = [scene_info(row) for row in rows]
                pools = domain_pools(rows, infos, detections=first_source, size=tuple(settings.size))
        if predictions is not None and "image_id" in predictions.columns:
            predictions = predictions.set_index("image_id")
        rec.log("/", kind_context(), static=True)
        log_score_scale(rec)
        rec.reset_time()  # no other timeline's cursor (e.g. a run's step) may stick to the images
        batcher = ColumnBatcher(rec, "image")  # per-image logs leave as columns (send_columns), in chunks
        for i, (row, read) in enumerate(zip(rows, files)):
            data = _image_data(row, read, settings, pools, first_source, infos[i] if infos is not None else None)
            _log_row(batcher, start + i, row, data, detections, predictions, counts)
            if progress:
                progress(1)
        batcher.flush()
    rec.reset_time()
    return counts


def _media_type(path: str) -> str:
    return {".jpg": "image/jpeg", ".jpeg": "image/jpeg"}.get(os.path.splitext(path)[1].lower(), "image/png")


def _read_files(row: dict) -> tuple[bytes, np.ndarray, np.ndarray | None]:
    """(the image file's bytes, its RGB uint8, the instance map as stored or None): one row's files, read
    and decoded on a helper thread."""
    from edd_sim.data.dataset import read_instance_map
    from edd_sim.io import decode_rgb

    encoded = Path(row["image_path"]).read_bytes()  # read once: logged as it is, and decoded for the views
    instances = read_instance_map(row["mask_path"], np.uint16) if row.get("mask_path") and row.get("scene_path") \
        else None  # as stored, and as logged
    return encoded, decode_rgb(encoded, row["image_path"]), instances


def _image_data(row: dict, files: tuple, settings: ViewSettings, pools, first_source, info: dict | None) -> dict:
    """Everything one image logs, from its :func:`_read_files` and its :func:`scene_info` (read here
    where ``info`` is None)."""
    from edd_sim.scene.frame import Detections, present_ids

    encoded, rgb, instances = files
    out = {"encoded": encoded, "rgb": rgb, "kinds": {}, "expected": None, "features": None, "instances": None,
           "views": None, "decoys": None}
    info = info or scene_info(row)
    if info is not None:
        kinds = info["kinds"]
        recorded = info["boxes"]
        if recorded is not None and recorded.shape == instances.shape:  # the generator's, from this map
            ids, boxes = recorded.ids, recorded.boxes
        else:
            ids, boxes = present_ids(instances, kinds), None
        det = Detections.from_instances(instances, kinds, boxes=boxes, ids=ids)  # = gt_detections(row), unread
        out.update(instances=instances, kinds=kinds, expected=info["expected"], features=info["features"],
                   ids=ids, boxes=det.boxes)
    else:
        out["features"] = _markdown_features(row, None, {})
        det = _view_detections(row, first_source)
    if det is not None:
        pool = pools(row["image_id"], row["domain"]) if callable(pools) else (pools or {}).get(row["domain"])
        out["views"], out["decoys"] = decompose_views(rgb, det, settings=settings, pool=pool, domain=row["domain"],
                                                      image_id=row["image_id"])
    return out


def _prefetched(pool, n: int, read: Callable[[int], object], ahead: int = 32):
    """An iterator over ``read(i)`` for i in 0..n-1, in order, computed on ``pool`` up to ``ahead`` items in
    advance; the first ``ahead`` are submitted before this returns. (32 ahead covers the pools' pass;
    at 1920x1080 they hold 0.2-0.3 GB of frames and file bytes.)"""
    queue = deque(pool.submit(read, i) for i in range(min(ahead, n)))

    def results():
        for i in range(n):
            data = queue.popleft().result()
            if i + ahead < n:
                queue.append(pool.submit(read, i + ahead))
            yield data

    return results()


def _log_row(rec, index: int, row: dict, data: dict, detections, predictions, counts: dict) -> None:
    rr = rerun_sdk()
    pred_cols = [f"pred:{a}" for a in ACTIONS]
    rec.set_time("image", sequence=index)
    rgb, kinds = data["rgb"], data["kinds"]
    rec.log_fields("images/rgb", rr.EncodedImage, blob=data["encoded"], media_type=_media_type(row["image_path"]))
    if data["instances"] is not None:
        rec.log("images/instances", instance_context(kinds))
        rec.log_fields("images/instances", rr.SegmentationImage, **image_fields(data["instances"], segmentation=True))
        ids = data["ids"]
        rec.log_fields("images/boxes", rr.Boxes2D, many=len(ids), **box_fields(data["boxes"]),
                       class_ids=[KIND_IDS.get(kinds[k], 0) for k in ids], labels=[f"{k}:{kinds[k]}" for k in ids])
    if data["views"] is not None:
        for name, image in data["views"].items():
            rec.log_fields(f"views/{name}", rr.Image, **image_fields(image))
        decoys = data["decoys"]
        if decoys is not None:
            _log_decoys(rec, decoys)
        counts["views"] += 1
    gt_union = data["instances"] > 0 if detections and data["instances"] is not None else None
    for source, mapping in detections.items():
        if row["image_id"] in mapping:
            _log_compare(rec, source, rgb, mapping[row["image_id"]], gt_union)
            counts["compared"] += 1
    true = np.array([row[a] for a in ACTIONS], float)
    expected = data["expected"]
    pred = None
    if predictions is not None and row["image_id"] in predictions.index:
        pred = predictions.loc[row["image_id"], pred_cols]
        pred = np.asarray(pred.iloc[-1] if isinstance(pred, pd.DataFrame) else pred, float)
        counts["predicted"] += 1
    _log_scores(rec, true, expected, pred)
    rec.log_fields("scene/features", rr.TextDocument, text=data["features"], media_type=rr.MediaType.MARKDOWN)
    counts["images"] += 1
