"""The one interface every segmentation source implements, its registry, and mask helpers.

A source is called once per image: ``source(rgb, context) -> Detections`` where
``rgb`` is uint8 HxWx3 and ``context`` (a :class:`SourceContext`) carries what
only some sources use: the image id (corruption seeds), the domain, and for
``gt`` the ground-truth instance map with its kinds.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from edd_sim.scene.frame import Detections, Frame, boxes_from_masks
from edd_sim.errors import EddSimError
from edd_sim.registry import Registry


@dataclass(frozen=True)
class SourceContext:
    """What a source may know about an image besides its pixels."""

    image_id: str = ""
    domain: str = ""
    image_path: str = ""  # the image file (sources that match by file name: coco, detections)
    instances: np.ndarray | None = None  # int32 HxW, 0 = environment (rendered data only)
    kinds: dict[int, str] | None = None  # instance id -> adult | child | dog | cat | robot

    @classmethod
    def from_frame(cls, frame: Frame, image_id: str = "", domain: str = "") -> "SourceContext":
        kinds = {k: info.kind for k, info in frame.table.items()}
        return cls(image_id=image_id, domain=domain, instances=frame.instances, kinds=kinds)


class Source:
    """Base class: subclasses set ``version`` and implement ``__call__``.

    Constructor keyword arguments are the source's settings; ``describe()``
    returns them with the name and version so a cache of Detections can record
    exactly what produced it.
    """

    name: str = ""
    version: str = "1"

    def settings(self) -> dict:
        return {}

    def describe(self) -> dict:
        return {"source": self.name, "version": self.version, "settings": self.settings()}

    def __call__(self, rgb: np.ndarray, context: SourceContext | None = None) -> Detections:
        raise NotImplementedError

    def close(self) -> None:
        """Release models; a no-op unless the source holds one."""


SOURCES: Registry[Callable[..., Source]] = Registry("segmentation source")
"""The segmentation sources by name (``SOURCES.get(name)``, ``SOURCES.names()``)."""


def register_source(name: str) -> Callable:
    """Class decorator: ``SOURCES.register(name)`` with the class's ``name`` set to it, so that
    ``make_source(name, **settings)`` builds one."""

    def deco(cls):
        if name in SOURCES:
            raise ValueError(f"segmentation source {name!r} is registered twice")
        cls.name = name
        return SOURCES.register(name, cls)

    return deco


def make_source(name: str, **settings) -> Source:
    """Build the source registered as ``name`` with its settings."""
    return SOURCES.get(name)(**settings)


def check_rgb(rgb: np.ndarray, who: str) -> None:
    if not (isinstance(rgb, np.ndarray) and rgb.dtype == np.uint8 and rgb.ndim == 3 and rgb.shape[2] == 3):
        got = f"{rgb.dtype} {rgb.shape}" if isinstance(rgb, np.ndarray) else type(rgb).__name__
        raise EddSimError(f"{who}: expected an RGB image uint8 HxWx3, got {got}")


# --- mask and box helpers shared by sources, corruptions and quality ----------------------------


def make_detections(classes, masks, *, scores, boxes=None, shape=None) -> Detections:
    """Detections from lists; drops empty masks; boxes default to the masks' tight boxes."""
    masks = [np.asarray(m, bool) for m in masks]
    if boxes is None:
        keep = [i for i, m in enumerate(masks) if m.any()]
    else:
        keep = list(range(len(masks)))
    if not keep:
        if shape is None:
            if not masks:
                raise ValueError("make_detections: no masks and no shape")
            shape = masks[0].shape
        return Detections.empty(*shape)
    m = np.stack([masks[i] for i in keep])
    b = boxes_from_masks(m) if boxes is None else np.asarray(boxes, np.float32).reshape(-1, 4)[keep]
    return Detections(
        classes=[classes[i] for i in keep],
        boxes=b.astype(np.float32),
        masks=m,
        scores=np.asarray([scores[i] for i in keep], np.float32),
    )


def mask_iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU between every mask of ``a`` (NxHxW) and of ``b`` (MxHxW): NxM float64."""
    inter, area_a, area_b = mask_overlaps(a, b)
    union = area_a[:, None] + area_b[None, :] - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def mask_overlaps(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Intersection areas NxM and the areas of ``a`` and ``b``."""
    fa = a.reshape(len(a), -1).astype(np.float32)
    fb = b.reshape(len(b), -1).astype(np.float32)
    inter = (fa @ fb.T).astype(np.float64)
    return inter, fa.sum(1).astype(np.float64), fb.sum(1).astype(np.float64)


def box_iou_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU between xyxy boxes Nx4 and Mx4."""
    a = np.asarray(a, np.float64).reshape(-1, 4)
    b = np.asarray(b, np.float64).reshape(-1, 4)
    x1 = np.maximum(a[:, None, 0], b[None, :, 0])
    y1 = np.maximum(a[:, None, 1], b[None, :, 1])
    x2 = np.minimum(a[:, None, 2], b[None, :, 2])
    y2 = np.minimum(a[:, None, 3], b[None, :, 3])
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    area_a = (a[:, 2] - a[:, 0]) * (a[:, 3] - a[:, 1])
    area_b = (b[:, 2] - b[:, 0]) * (b[:, 3] - b[:, 1])
    union = area_a[:, None] + area_b[None, :] - inter
    return np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)


def nms(iou: np.ndarray, scores: np.ndarray, threshold: float) -> list[int]:
    """Greedy non-maximum suppression given a square IoU matrix: kept indices, best score first."""
    order = list(np.argsort(-np.asarray(scores), kind="stable"))
    keep: list[int] = []
    for i in order:
        if all(iou[i, j] <= threshold for j in keep):
            keep.append(int(i))
    return keep


def box_masks(boxes: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Filled boolean masks NxHxW of xyxy boxes (rounded to pixels, clipped to the image)."""
    h, w = shape
    masks = np.zeros((len(boxes), h, w), bool)
    for i, (x1, y1, x2, y2) in enumerate(np.asarray(boxes, np.float64).reshape(-1, 4)):
        xa, ya = max(0, int(round(x1))), max(0, int(round(y1)))
        xb, yb = min(w, int(round(x2))), min(h, int(round(y2)))
        masks[i, ya:yb, xa:xb] = True
    return masks
