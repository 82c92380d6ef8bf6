"""One image's views in numpy, without importing torch: what viewers and notebooks need.

The built-in strategies ``bbox``, ``silhouette`` and ``nodec`` are a handful of
element-wise operations on one 144x256 image; torch's import (seconds) and its
per-op overhead would cost more than the work. These functions give the same pixels
as the registered torch strategies of :mod:`edd_sim.views.decomposition` (tested);
strategies without a numpy form here (``closeup``, anything registered later) go
through torch.
"""

from __future__ import annotations

from collections.abc import Callable
from functools import lru_cache

import numpy as np

from edd_sim.constants import MU_RGB

_MU = np.asarray(MU_RGB, np.uint8)


def box_mask(boxes: np.ndarray, height: int, width: int) -> np.ndarray:
    """Union of xyxy boxes K x 4 as bool H x W (pixels floor(x1) <= x < ceil(x2)), as the torch ``box_mask``."""
    out = np.zeros((height, width), bool)
    boxes = np.asarray(boxes, np.float32).reshape(-1, 4)
    lo = np.maximum(np.floor(boxes[:, :2]), 0).astype(np.int64)  # the bounds of all boxes in two numpy calls
    hi = np.minimum(np.ceil(boxes[:, 2:]), (width, height)).astype(np.int64)
    for c0, r0, c1, r1 in np.concatenate([lo, hi], axis=1).tolist():
        if c1 > c0 and r1 > r0:
            out[r0:r1, c0:c1] = True
    return out


def _keep(image: np.ndarray, mask: np.ndarray, out: np.ndarray) -> None:
    """``out`` = ``image`` where ``mask``, the mean colour elsewhere (OpenCV's masked copy: faster than ``np.where``)."""
    import cv2

    out[:] = _mean_image(image.shape)  # copying a ready image is much cheaper than filling by broadcast
    cv2.copyTo(np.ascontiguousarray(image), np.ascontiguousarray(mask, dtype=np.uint8), out)


@lru_cache(maxsize=8)
def _mean_image(shape: tuple[int, ...]) -> np.ndarray:
    out = np.empty(shape, np.uint8)
    out[:] = _MU
    out.flags.writeable = False
    return out


def _hide(image: np.ndarray, mask: np.ndarray, out: np.ndarray) -> None:
    """``out`` = the mean colour where ``mask``, ``image`` elsewhere."""
    _keep(image, ~mask, out)


def _bbox(image, sil, boxes, decoys, out):
    env = box_mask(np.concatenate([boxes, decoys]), *sil.shape) | sil
    _keep(image, sil, out[0])
    _hide(image, env, out[1])


def _silhouette(image, sil, boxes, decoys, out):
    _keep(image, sil, out[0])
    _hide(image, sil, out[1])


def _nodec(image, sil, boxes, decoys, out):
    out[0] = image


NUMPY_STRATEGIES: dict[str, Callable] = {"bbox": _bbox, "silhouette": _silhouette, "nodec": _nodec}


def views(strategy: str, image: np.ndarray, *, sil: np.ndarray, boxes: np.ndarray, decoys: np.ndarray,
          n_views: int) -> np.ndarray:
    """uint8 V x H x W x 3 views (V = the strategy's ``n_views``) of one image (H x W x 3) from its
    silhouette union, boxes and decoys."""
    out = np.empty((n_views, *image.shape), np.uint8)  # each view written in place: nothing to stack
    NUMPY_STRATEGIES[strategy](image, sil, np.asarray(boxes, np.float32).reshape(-1, 4),
                               np.asarray(decoys, np.float32).reshape(-1, 4), out)
    return out
