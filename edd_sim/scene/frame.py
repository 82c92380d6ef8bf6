"""Frame and Detections: what the renderer and any segmentation source hand on."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from edd_sim.constants import DETECTION_CLASSES, KIND_TO_CLASS
from edd_sim.errors import EddSimError


@dataclass(frozen=True)
class InstanceInfo:
    """One social agent in a frame's instance map."""

    kind: str  # adult | child | dog | cat | robot
    agent: int  # index into SceneConfig.agents
    pixels: int  # visible pixel count (0 = hidden behind furniture or out of view)


@dataclass
class Frame:
    """A rendered image with its ground-truth instance map.

    ``instances`` is int32 HxW: 0 is the environment, k > 0 is the social agent
    ``table[k]``.
    """

    rgb: np.ndarray  # uint8 HxWx3
    instances: np.ndarray  # int32 HxW
    table: dict[int, InstanceInfo] = field(default_factory=dict)
    semantic: np.ndarray | None = None  # uint8 HxW class index (render.semantic_classes), dense frames only
    depth: np.ndarray | None = None  # float32 HxW metres along the view axis, dense frames only

    @property
    def hidden(self) -> list[int]:
        """Agent indices that are in the scene but have no visible pixel."""
        return [info.agent for info in self.table.values() if info.pixels == 0]


@dataclass
class Detections:
    """Per-instance class, box (xyxy, pixels), boolean mask and confidence.

    Every segmentation source (ground truth, corrupted ground truth, mediapipe,
    HOG, Grounded-SAM) returns this one type for one image.
    """

    classes: list[str]
    boxes: np.ndarray  # float32 Nx4, xyxy in pixels, x2/y2 exclusive
    masks: np.ndarray  # bool NxHxW
    scores: np.ndarray  # float32 N

    def __post_init__(self) -> None:
        n = len(self.classes)
        if self.boxes.shape != (n, 4) or self.masks.ndim != 3 or len(self.masks) != n or self.scores.shape != (n,):
            raise EddSimError(
                f"Detections: inconsistent shapes for {n} classes: boxes {self.boxes.shape}, "
                f"masks {self.masks.shape}, scores {self.scores.shape}"
            )
        unknown = set(self.classes) - set(DETECTION_CLASSES)
        if unknown:
            raise EddSimError(f"Detections: unknown classes {sorted(unknown)}; allowed: {DETECTION_CLASSES}")

    def __len__(self) -> int:
        return len(self.classes)

    @property
    def shape(self) -> tuple[int, int]:
        return self.masks.shape[1:]

    @classmethod
    def empty(cls, height: int, width: int) -> "Detections":
        return cls([], np.zeros((0, 4), np.float32), np.zeros((0, height, width), bool), np.zeros(0, np.float32))

    @classmethod
    def from_instances(cls, instances: np.ndarray, kinds: dict[int, str], *, boxes: np.ndarray | None = None,
                       ids: list[int] | None = None) -> "Detections":
        """Ground truth: one detection per instance id present in the map.

        ``boxes``: their tight boxes where already known (K x 4, ascending id: the scene sidecar's,
        :func:`edd_sim.data.dataset.sidecar_boxes`); computed from the masks when None or of another length.
        ``ids``: :func:`present_ids` of the map where the caller already has them.
        """
        ids = present_ids(instances, kinds) if ids is None else ids
        if not ids:
            return cls.empty(*instances.shape)
        masks = instances[None] == np.asarray(ids, instances.dtype)[:, None, None]
        known = boxes is not None and len(boxes) == len(ids)
        return cls(
            classes=[KIND_TO_CLASS[kinds[k]] for k in ids],
            boxes=np.asarray(boxes, np.float32).reshape(-1, 4) if known else boxes_from_masks(masks),
            masks=masks,
            scores=np.ones(len(ids), np.float32),
        )

    def union_mask(self) -> np.ndarray:
        """The union of the masks (bool HxW), OR-ed eight pixels at a time where the layout allows."""
        masks = self.masks
        if len(self) > 1 and masks.flags.c_contiguous and masks.dtype == bool and masks.shape[2] % 8 == 0:
            return np.bitwise_or.reduce(masks.view(np.uint64), axis=0).view(bool)
        return masks.any(axis=0) if len(self) else np.zeros(self.shape, bool)


def present_ids(instances: np.ndarray, kinds: dict[int, str]) -> list[int]:
    """The ids of ``kinds`` (> 0) that an instance map holds, ascending: one :class:`Detections` row each."""
    # one comparison per known id (a scene has a handful): cheaper here than counting every value with bincount
    return [k for k in sorted(kinds) if k > 0 and (instances == k).any()]


def boxes_from_masks(masks: np.ndarray) -> np.ndarray:
    """Tight xyxy boxes (x2, y2 exclusive) of boolean masks NxHxW; empty masks give zeros."""
    n = len(masks)
    boxes = np.zeros((n, 4), np.float32)
    rows = masks.any(axis=2)
    cols = masks.any(axis=1)
    for i in range(n):
        ys, xs = np.flatnonzero(rows[i]), np.flatnonzero(cols[i])
        if len(ys):
            boxes[i] = (xs[0], ys[0], xs[-1] + 1, ys[-1] + 1)
    return boxes
