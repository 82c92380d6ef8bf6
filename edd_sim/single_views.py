"""One image's views in numpy, without importing torch: what viewers and notebooks need.

The built-in strategies ``bbox``, ``silhouette`` and ``nodec`` are a handful of
element-wise operations on one 144x256 image; torch's import (seconds) and its
per-op overhead would cost more than the work. These functions give the same pixels
as the registered torch strategies of :mod:`edd_sim.decomposition` (tested);
strategies without a numpy form here (``closeup``, anything registered later) go
through torch.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import numpy as np

from .constants import MU_RGB

_MU = np.asarray(MU_RGB, np.uint8)


def box_mask(boxes: np.ndarray, height: int, width: int) -> np.ndarray:
    """Union of xyxy boxes K x 4 as bool H x W (pixels floor(x1) <= x < ceil(x2)), as the torch ``box_mask``."""
    out = np.zeros((height, width), bool)
    for x1, y1, x2, y2 in np.asarray(boxes, np.float32).reshape(-1, 4):
        c0, r0 = max(0, int(np.floor(x1))), max(0, int(np.floor(y1)))
        c1, r1 = min(width, int(np.ceil(x2))), min(height, int(np.ceil(y2)))
        if c1 > c0 and r1 > r0:
            out[r0:r1, c0:c1] = True
    return out


def _keep(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``image`` where ``mask``, the mean colour elsewhere (OpenCV's masked copy: faster than ``np.where``)."""
    import cv2

    out = _mean_image(image.shape).copy()  # copying a ready image is much cheaper than filling by broadcast
    cv2.copyTo(np.ascontiguousarray(image), np.ascontiguousarray(mask, dtype=np.uint8), out)
    return out


@lru_cache(maxsize=8)
def _mean_image(shape: tuple[int, ...]) -> np.ndarray:
    out = np.empty(shape, np.uint8)
    out[:] = _MU
    out.flags.writeable = False
    return out


def _hide(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """The mean colour where ``mask``, ``image`` elsewhere."""
    return _keep(image, ~mask)


def _bbox(image, sil, boxes, decoys):
    env = box_mask(np.concatenate([boxes, decoys]), *sil.shape) | sil
    return [_keep(image, sil), _hide(image, env)]


def _silhouette(image, sil, boxes, decoys):
    return [_keep(image, sil), _hide(image, sil)]


def _nodec(image, sil, boxes, decoys):
    return [image.copy()]


NUMPY_STRATEGIES: dict[str, Callable] = {"bbox": _bbox, "silhouette": _silhouette, "nodec": _nodec}


def views(strategy: str, image: np.ndarray, sil: np.ndarray, boxes: np.ndarray, decoys: np.ndarray) -> np.ndarray:
    """uint8 V x H x W x 3 views of one image (H x W x 3) from its silhouette union, boxes and decoys."""
    return np.stack(NUMPY_STRATEGIES[strategy](image, sil, np.asarray(boxes, np.float32).reshape(-1, 4),
                                               np.asarray(decoys, np.float32).reshape(-1, 4)))
