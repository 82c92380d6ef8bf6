"""``grounded-sam``: the paper's segmenter (GroundingDINO boxes + SAM masks via autodistill).

Everything around the model is plain functions testable without it:
:func:`convert_grounded_sam` maps prompt ids to our classes, thresholds the
confidence and removes duplicates across prompts by mask-IoU NMS;
:func:`missing_weights` and :func:`grounded_sam_requirements` say what must be
downloaded. The model itself is imported only when the source is built.
"""

from __future__ import annotations

import os
from importlib import metadata

import numpy as np

from edd_sim.scene.frame import Detections
from edd_sim.segmentation.base import (Source, SourceContext, box_masks, check_rgb, make_detections, mask_iou_matrix, nms,
                   register_source)
from edd_sim.errors import MissingPackageError

# The paper's prompts, in order: autodistill's class_id is the index of the prompt here.
PAPER_PROMPTS: dict[str, str] = {"human . child . person": "human", "robot": "robot", "dog": "dog"}
PAPER_THRESHOLD = 0.3

# Where autodistill-grounded-sam loads its weights from (it hard-codes ~/.cache/autodistill) and
# where it would download them from at run time (this machine cannot).
WEIGHTS = (
    ("groundingdino/GroundingDINO_SwinT_OGC.py",
     "https://raw.githubusercontent.com/roboflow/GroundingDINO/main/groundingdino/config/GroundingDINO_SwinT_OGC.py",
     "GroundingDINO Swin-T config"),
    ("groundingdino/groundingdino_swint_ogc.pth",
     "https://github.com/IDEA-Research/GroundingDINO/releases/download/v0.1.0-alpha/groundingdino_swint_ogc.pth",
     "GroundingDINO Swin-T weights, 662 MB"),
    ("segment_anything/sam_vit_h_4b8939.pth",
     "https://dl.fbaipublicfiles.com/segment_anything/sam_vit_h_4b8939.pth",
     "SAM ViT-H weights, 2.4 GB"),
)
PACKAGES = ("autodistill_grounded_sam", "autodistill", "groundingdino", "segment_anything", "supervision")


def cache_dir() -> str:
    return os.path.join(os.path.expanduser("~"), ".cache", "autodistill")


def missing_weights(root: str | None = None) -> list[tuple[str, str, str]]:
    """(path, url, what) for each weight file not present (or empty) under ``root``."""
    root = root or cache_dir()
    out = []
    for rel, url, what in WEIGHTS:
        path = os.path.join(root, rel)
        if not (os.path.isfile(path) and os.path.getsize(path) > 0):
            out.append((path, url, what))
    return out


def missing_packages() -> list[str]:
    import importlib.util

    return [p for p in PACKAGES if importlib.util.find_spec(p) is None]


def grounded_sam_requirements(root: str | None = None) -> str | None:
    """One message listing everything missing to run Grounded-SAM, or None when all is present."""
    files, packages = missing_weights(root), missing_packages()
    if not files and not packages:
        return None
    lines = ["the 'grounded-sam' segmentation source cannot run here; missing:"]
    if packages:
        lines.append(f"  python packages {', '.join(packages)}: pip install autodistill-grounded-sam "
                     "(or the project's 'grounded-sam' extra)")
    if files:
        lines.append(f"  weights (autodistill loads them from {root or cache_dir()}; it would download them at "
                     "run time, which this machine cannot): download each URL to the path after it")
        for path, url, what in files:
            lines.append(f"    {what}: {url}\n      -> {path}")
    return "\n".join(lines)


def convert_grounded_sam(
    xyxy: np.ndarray,
    mask: np.ndarray | None,
    *, confidence: np.ndarray | None,
    class_id: np.ndarray | None,
    shape: tuple[int, int],
    prompts: dict[str, str] = PAPER_PROMPTS,
    threshold: float = PAPER_THRESHOLD,
    nms_iou: float = 0.5,
) -> Detections:
    """Grounded-SAM's output (supervision ``Detections`` fields) -> our Detections.

    ``class_id[i]`` indexes ``prompts`` (autodistill overwrites it with the prompt's
    position); detections with an unknown id or confidence below ``threshold``
    are dropped; duplicates (mask IoU > ``nms_iou``, any class: the same person
    found by two prompts) keep the most confident. Without masks the boxes are
    the silhouettes.
    """
    h, w = shape
    xyxy = np.asarray(xyxy, np.float32).reshape(-1, 4)
    n = len(xyxy)
    if n == 0:
        return Detections.empty(h, w)
    conf = np.ones(n, np.float32) if confidence is None else np.asarray(confidence, np.float32).reshape(n)
    ids = np.full(n, -1) if class_id is None else np.asarray(class_id).reshape(n)
    masks = box_masks(xyxy, shape) if mask is None else np.asarray(mask, bool).reshape(n, h, w)
    classes = list(prompts.values())
    keep = [i for i in range(n) if 0 <= ids[i] < len(classes) and conf[i] >= threshold and masks[i].any()]
    if not keep:
        return Detections.empty(h, w)
    masks, conf, ids, xyxy = masks[keep], conf[keep], ids[keep], xyxy[keep]
    order = nms(mask_iou_matrix(masks, masks), conf, nms_iou)
    xyxy = xyxy[order].copy()
    xyxy[:, [0, 2]] = xyxy[:, [0, 2]].clip(0, w)
    xyxy[:, [1, 3]] = xyxy[:, [1, 3]].clip(0, h)
    return make_detections([classes[ids[i]] for i in order], masks[order], scores=conf[order], boxes=xyxy, shape=shape)


def from_supervision(dets, shape: tuple[int, int], **kwargs) -> Detections:
    """Convert any object with supervision's ``xyxy, mask, confidence, class_id`` attributes."""
    return convert_grounded_sam(dets.xyxy, dets.mask, confidence=dets.confidence, class_id=dets.class_id, shape=shape,
                                **kwargs)


@register_source("grounded-sam")
class GroundedSAMSource(Source):
    """GroundingDINO + SAM through autodistill-grounded-sam, the paper's prompts and threshold.

    Fails at construction, before anything is downloaded, with one message
    listing every missing package and weight file.
    """

    def __init__(self, prompts: dict[str, str] | None = None, threshold: float = PAPER_THRESHOLD,
                 text_threshold: float = 0.25, nms_iou: float = 0.5):
        self.prompts = dict(prompts or PAPER_PROMPTS)
        self.threshold, self.text_threshold, self.nms_iou = float(threshold), float(text_threshold), float(nms_iou)
        problem = grounded_sam_requirements()
        if problem:
            raise MissingPackageError(problem)
        from autodistill.detection import CaptionOntology
        from autodistill_grounded_sam import GroundedSAM

        self.version = f"autodistill-grounded-sam-{metadata.version('autodistill-grounded-sam')}"
        self._model = GroundedSAM(ontology=CaptionOntology(self.prompts), box_threshold=self.threshold,
                                  text_threshold=self.text_threshold)

    def settings(self) -> dict:
        return {"prompts": self.prompts, "threshold": self.threshold, "text_threshold": self.text_threshold,
                "nms_iou": self.nms_iou}

    def __call__(self, rgb: np.ndarray, context: SourceContext | None = None) -> Detections:
        check_rgb(rgb, "grounded-sam source")
        # autodistill's GroundedSAM expects a BGR array (what cv2.imread gives).
        out = self._model.predict(np.ascontiguousarray(rgb[..., ::-1]))
        return from_supervision(out, rgb.shape[:2], prompts=self.prompts, threshold=self.threshold,
                                nms_iou=self.nms_iou)
