"""Area downscaling in exact integer arithmetic: the same pixels as ``cv2.INTER_AREA``, several times faster.

A downscale from ``n`` to ``m`` pixels along an axis splits into ``g = gcd(n, m)``
identical blocks of ``p = n/g`` source pixels and ``q = m/g`` target pixels (1080 ->
144: 72 blocks of 15 -> 2). In units of ``1/q`` source pixel every overlap between a
source and a target pixel is an integer ``w`` in 0..q, and each target pixel's
weights sum to ``p``; a target pixel is therefore ``S / (p_y * p_x)`` with ``S`` the
integer sum of ``w_y * w_x * pixel`` over its window. Runs of source pixels with the
same weights are summed once (numpy reductions over contiguous rows, single-threaded),
the runs are combined with their integer weights, and the result is rounded once.

OpenCV computes the same quantity in float32 and rounds to the nearest integer. When
``D = p_y * p_x`` is odd, ``S / D`` is never halfway between two integers (it is at
least ``1 / (2D)`` away), which float32's error (< 1e-3 here) cannot cross, so
``round(S / D)`` is exactly OpenCV's pixel. Otherwise (an even ``D``, upscaling, or
windows too fine for that margin) the functions call OpenCV itself. The tests check
the equality on rendered 1080p frames and on random sizes.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from math import gcd

import numpy as np

MAX_DENOMINATOR = 4095  # exactness margin 1/(2D) must stay far above float32's accumulated error


@dataclass(frozen=True)
class AxisPlan:
    """How one axis of ``n`` source pixels reduces to ``m``: blocks of ``p`` -> ``q``, runs of equal weights."""

    n: int
    m: int
    p: int
    q: int
    runs: tuple[tuple[int, int, tuple[int, ...]], ...]  # (start, stop, weight for each of the q target pixels)


@lru_cache(maxsize=64)
def axis_plan(n: int, m: int) -> AxisPlan:
    g = gcd(n, m)
    p, q = n // g, m // g
    i, j = np.arange(p, dtype=np.int64)[:, None], np.arange(q, dtype=np.int64)[None, :]
    # source i covers [i*q, (i+1)*q), target j covers [j*p, (j+1)*p): their overlap in 1/q source pixels
    weights = np.clip(np.minimum((i + 1) * q, (j + 1) * p) - np.maximum(i * q, j * p), 0, None)
    runs, start = [], 0
    for i in range(1, p + 1):
        if i == p or not np.array_equal(weights[i], weights[start]):
            runs.append((start, i, tuple(int(w) for w in weights[start])))
            start = i
    return AxisPlan(n, m, p, q, tuple(runs))


def exact(src_hw: tuple[int, int], dst_hw: tuple[int, int]) -> bool:
    """Whether the integer path reproduces ``cv2.INTER_AREA`` for this downscale (see the module)."""
    (h, w), (nh, nw) = src_hw, dst_hw
    if not (0 < nh <= h and 0 < nw <= w):
        return False
    d = axis_plan(h, nh).p * axis_plan(w, nw).p
    return d % 2 == 1 and d <= MAX_DENOMINATOR


def _reduce(x: np.ndarray, axis: int, plan: AxisPlan, dtype) -> np.ndarray:
    """Weighted integer sums along ``axis`` (length n -> m)."""
    shape = x.shape
    blocks = x.reshape(*shape[:axis], shape[axis] // plan.p, plan.p, *shape[axis + 1:])
    ax = axis + 1
    index = [slice(None)] * blocks.ndim
    out = np.zeros((*shape[:axis], shape[axis] // plan.p, plan.q, *shape[axis + 1:]), dtype)
    for start, stop, weights in plan.runs:
        index[ax] = slice(start, stop)
        run = blocks[tuple(index)].sum(axis=ax, dtype=dtype) if stop - start > 1 else \
            blocks[tuple(index[:ax] + [start])].astype(dtype)
        for j, w in enumerate(weights):
            if w:
                index[ax] = j
                target = out[tuple(index)]
                target += run * dtype(w) if w != 1 else run
    return out.reshape(*shape[:axis], plan.m, *shape[axis + 1:])


def _transpose(a: np.ndarray) -> np.ndarray:
    """H x W [x C] -> W x H [x C], contiguous (OpenCV's transpose: numpy's copy is several times slower)."""
    import cv2

    return cv2.transpose(a)


def area_sums(a: np.ndarray, dst_hw: tuple[int, int], top: int | None = None) -> tuple[np.ndarray, int]:
    """Integer window sums ``S`` (``dst_hw`` [x C]) and the denominator ``D`` of an exact area downscale.

    Both passes sum contiguous slabs: rows on the source, columns on the (small)
    row-reduced image transposed.
    """
    (h, w), (nh, nw) = a.shape[:2], dst_hw
    py, px = axis_plan(h, nh), axis_plan(w, nw)
    top = np.iinfo(a.dtype).max if top is None else top  # the largest value ``a`` may hold
    if top * py.p * px.p >= 2 ** 31:
        raise ValueError(f"area_sums: {h}x{w} -> {nh}x{nw} with values up to {top} overflows int32")
    rows = _reduce(a, 0, py, np.uint16 if top * py.p < 2 ** 16 else np.int32)  # nh x w [x C]
    dtype = np.uint16 if top * py.p * px.p < 2 ** 16 else np.int32  # (OpenCV transposes no uint32)
    cols = _reduce(_transpose(rows), 0, px, dtype)  # nw x nh [x C]
    return _transpose(cols), py.p * px.p


def resize_area(image: np.ndarray, dst_hw: tuple[int, int]) -> np.ndarray:
    """uint8 H x W [x C] -> ``dst_hw``, pixel for pixel ``cv2.resize(..., interpolation=cv2.INTER_AREA)``."""
    if image.shape[:2] == tuple(dst_hw):
        return image.copy()
    if image.dtype != np.uint8 or not exact(image.shape[:2], dst_hw):
        import cv2

        return cv2.resize(image, (dst_hw[1], dst_hw[0]), interpolation=cv2.INTER_AREA)
    sums, d = area_sums(image, dst_hw)
    return ((sums.astype(np.int32) * 2 + d) // (2 * d)).astype(np.uint8)


def any_area(mask: np.ndarray, dst_hw: tuple[int, int]) -> np.ndarray:
    """bool H x W -> ``dst_hw``: True where the target pixel covers any True source pixel.

    The same as ``cv2.resize(mask.astype(float32), ..., cv2.INTER_AREA) > 0``; a
    target pixel of a fine window (``q`` > 1000) may miss a source pixel it covers by
    less than 1/1000 (OpenCV's threshold), which OpenCV's own call then decides.
    """
    if mask.shape == tuple(dst_hw):
        return mask.astype(bool, copy=True)
    (h, w), (nh, nw) = mask.shape, dst_hw
    if (not (0 < nh <= h and 0 < nw <= w) or axis_plan(h, nh).q > 1000 or axis_plan(w, nw).q > 1000
            or axis_plan(h, nh).p * axis_plan(w, nw).p >= 2 ** 31):
        import cv2

        return cv2.resize(mask.astype(np.float32), (nw, nh), interpolation=cv2.INTER_AREA) > 0
    sums, _ = area_sums(np.asarray(mask, bool).view(np.uint8), dst_hw, top=1)
    return sums > 0
