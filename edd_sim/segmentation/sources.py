"""Segmentation sources that run on this machine: ``gt``, ``hog``, ``mediapipe`` and cached ``detections``.

``grounded-sam`` lives in :mod:`.grounded_sam`, ``coco`` (a segmenter's COCO results) in :mod:`.coco`;
corrupted sources in :mod:`.corruptions`.
"""

from __future__ import annotations

import cv2
import numpy as np

from edd_sim.scene.frame import Detections
from edd_sim.segmentation.base import Source, SourceContext, box_iou_matrix, box_masks, check_rgb, make_detections, nms, register_source
from edd_sim.errors import EddSimError, MissingPackageError

MEDIAPIPE_INSTALL = (
    "pip install --no-deps mediapipe==0.10.21 'protobuf>=4.25.3,<5' 'flatbuffers>=2.0' absl-py attrs "
    "(--no-deps because mediapipe declares numpy<2 and opencv-contrib-python; it works beside numpy 2 "
    "and opencv-python)"
)
DETECTIONS_SUFFIX = ".npz"


def source_from_spec(spec: str) -> Source:
    """A registered source by name, or a Detections file (``PATH.npz``) as the ``detections`` source."""
    from edd_sim.segmentation.base import make_source

    if spec.endswith(DETECTIONS_SUFFIX):
        return make_source("detections", path=spec)
    return make_source(spec)


@register_source("gt")
class GTSource(Source):
    """Ground truth: one detection per visible agent of the rendered instance map, score 1."""

    def __call__(self, rgb: np.ndarray, context: SourceContext | None = None) -> Detections:
        if context is None or context.instances is None or context.kinds is None:
            raise EddSimError(
                "the 'gt' segmentation source needs the ground-truth instance map and kinds "
                "(rendered data's Masks/ and Scenes/ sidecars); real images have none: "
                "use 'mediapipe', 'hog' or 'grounded-sam' for them"
            )
        if rgb is not None and rgb.shape[:2] != context.instances.shape:
            raise EddSimError(
                f"gt source, image {context.image_id!r}: instance map {context.instances.shape} "
                f"does not match the image {rgb.shape[:2]}"
            )
        return Detections.from_instances(context.instances, context.kinds)


@register_source("detections")
class DetectionsFileSource(Source):
    """A Detections file (``edd-sim segment --out``, e.g. a segmenter's imported COCO results) looked up per image.

    ``edd-sim stress RUN --sources gt,dets/mine.npz`` evaluates a run on them; an image
    the file does not hold is an error (the file was made from another dataset).
    """

    def __init__(self, path: str | None = None):
        from edd_sim.data.detections_io import load_detections

        if not path:
            raise EddSimError("the 'detections' source needs a Detections file: path=DETS.npz")
        self._file = load_detections(path)
        self.path = str(self._file.path.resolve())

    def settings(self) -> dict:
        return {"path": self.path, "made_by": self._file.meta}

    def __call__(self, rgb: np.ndarray, context: SourceContext | None = None) -> Detections:
        image_id = context.image_id if context is not None else ""
        if image_id not in self._file:
            raise EddSimError(f"{self.path}: no detections for image {image_id!r} (made from another dataset?)")
        return self._file[image_id]


def detections_from_boxes(
    boxes: np.ndarray, scores: np.ndarray, *, shape: tuple[int, int], cls: str = "human", nms_iou: float = 0.4
) -> Detections:
    """Box-only detector output -> Detections: NMS on box IoU, clip to the image, silhouette = box."""
    h, w = shape
    boxes = np.asarray(boxes, np.float32).reshape(-1, 4).copy()
    scores = np.asarray(scores, np.float32).reshape(-1)
    if not len(boxes):
        return Detections.empty(h, w)
    boxes[:, [0, 2]] = boxes[:, [0, 2]].clip(0, w)
    boxes[:, [1, 3]] = boxes[:, [1, 3]].clip(0, h)
    keep = nms(box_iou_matrix(boxes, boxes), scores, nms_iou)
    boxes, scores = boxes[keep], scores[keep]
    return make_detections([cls] * len(keep), box_masks(boxes, shape), scores=scores, boxes=boxes, shape=shape)


@register_source("hog")
class HOGSource(Source):
    """OpenCV's built-in HOG + linear SVM people detector (Dalal-Triggs): boxes only, class human.

    The detector's window is 64x128 px, so images are resized to ``work_height``
    (default 432 = 3 x 144) before detection and the boxes mapped back. Scores
    are the SVM margins squashed by a logistic. Boxes include the detector's
    margin around the person (the window is larger than the body).
    """

    version = f"opencv-{cv2.__version__}"

    def __init__(self, work_height: int = 432, win_stride: int = 8, scale: float = 1.05,
                 hit_threshold: float = 0.0, nms_iou: float = 0.4):
        self.work_height, self.win_stride, self.scale = int(work_height), int(win_stride), float(scale)
        self.hit_threshold, self.nms_iou = float(hit_threshold), float(nms_iou)
        self._hog = cv2.HOGDescriptor()
        self._hog.setSVMDetector(cv2.HOGDescriptor_getDefaultPeopleDetector())

    def settings(self) -> dict:
        return {"work_height": self.work_height, "win_stride": self.win_stride, "scale": self.scale,
                "hit_threshold": self.hit_threshold, "nms_iou": self.nms_iou}

    def __call__(self, rgb: np.ndarray, context: SourceContext | None = None) -> Detections:
        check_rgb(rgb, "hog source")
        h, w = rgb.shape[:2]
        f = self.work_height / h
        img = cv2.resize(rgb, (round(w * f), self.work_height), interpolation=cv2.INTER_LINEAR) if f != 1 else rgb
        rects, weights = self._hog.detectMultiScale(
            np.ascontiguousarray(img[..., ::-1]), hitThreshold=self.hit_threshold,
            winStride=(self.win_stride, self.win_stride), padding=(8, 8), scale=self.scale,
        )
        rects = np.asarray(rects, np.float32).reshape(-1, 4)
        boxes = np.column_stack([rects[:, :2], rects[:, :2] + rects[:, 2:]]) / f
        scores = 1.0 / (1.0 + np.exp(-np.asarray(weights, np.float32).reshape(-1)))
        return detections_from_boxes(boxes, scores, shape=(h, w), cls="human", nms_iou=self.nms_iou)


def detections_from_semantic(
    prob: np.ndarray, *, threshold: float = 0.5, min_area: float = 0.0005, cls: str = "human"
) -> Detections:
    """A semantic foreground probability map HxW -> one detection per 8-connected component.

    Components smaller than ``min_area`` (fraction of the image) are dropped.
    Touching people form one component, so they come out merged, as a semantic
    segmenter's people do. Score = mean probability over the component.
    """
    prob = np.asarray(prob, np.float32)
    h, w = prob.shape
    fg = (prob > threshold).astype(np.uint8)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(fg, connectivity=8)
    keep = [k for k in range(1, n) if stats[k, cv2.CC_STAT_AREA] >= min_area * h * w]
    masks = [labels == k for k in keep]
    scores = [float(prob[m].mean()) for m in masks]
    return make_detections([cls] * len(keep), masks, scores=scores, shape=(h, w))


@register_source("mediapipe")
class MediapipeSource(Source):
    """MediaPipe selfie segmentation (people only), split into instances by connected components.

    ``model_selection`` 1 is the landscape model (256x144 input, matches the
    learner's resolution), 0 the general 256x256 one.
    """

    def __init__(self, model_selection: int = 1, threshold: float = 0.5, min_area: float = 0.0005):
        try:
            import mediapipe as mp
            solutions = mp.solutions.selfie_segmentation
        except (ImportError, AttributeError) as exc:
            raise MissingPackageError(
                f"the 'mediapipe' segmentation source needs mediapipe==0.10.21 ({exc}); install it with: "
                f"{MEDIAPIPE_INSTALL}"
            ) from exc
        self.version = f"mediapipe-{mp.__version__}"
        self.model_selection, self.threshold, self.min_area = int(model_selection), float(threshold), float(min_area)
        self._seg = solutions.SelfieSegmentation(model_selection=self.model_selection)

    def settings(self) -> dict:
        return {"model_selection": self.model_selection, "threshold": self.threshold, "min_area": self.min_area}

    def __call__(self, rgb: np.ndarray, context: SourceContext | None = None) -> Detections:
        check_rgb(rgb, "mediapipe source")
        result = self._seg.process(np.ascontiguousarray(rgb))
        prob = result.segmentation_mask
        if prob is None:
            return Detections.empty(*rgb.shape[:2])
        return detections_from_semantic(prob, threshold=self.threshold, min_area=self.min_area)

    def close(self) -> None:
        self._seg.close()
