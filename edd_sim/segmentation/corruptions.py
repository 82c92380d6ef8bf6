"""Mask-error models: corruptions of any source's Detections, five severities each (ImageNet-C style).

A corruption is a registered function ``fn(dets, value, rng, rgb) -> Detections``;
severity 0 is the identity, 1-5 pick ``value`` from the table below. Pixel
amounts are given for a 144-pixel-high image (the learner's 144x256) and are
scaled by ``height / 144``, so a level means the same at 1080x1920 (x7.5,
the value in brackets) as at 144x256. Rates and fractions do not scale.

Each call draws from its own ``numpy`` Generator seeded by (seed, image id,
corruption name), so the same seed gives the same corruption, adding a
corruption to a composition changes no other one, and the severities of one
corruption share their random draws (a missed agent at severity 2 is also
missed at 3).

Severity table (``severity_table_markdown()`` prints it; a test keeps it in sync):

| corruption | what it does | level parameter | 1 | 2 | 3 | 4 | 5 |
| --- | --- | --- | --- | --- | --- | --- | --- |
| missed | drops agents (false negatives) | P(agent dropped) | 0.1 | 0.2 | 0.3 | 0.45 | 0.6 |
| spurious | adds agents on high-edge environment regions away from agents (furniture, posters): rectangles or ellipses 0.15-0.45 of image height, class human 60 %, robot 15 %, dog 15 %, cat 10 %, score 0.3-0.7 | mean spurious agents per image (Poisson) | 0.25 | 0.5 | 1 | 1.5 | 2.5 |
| erode | moves every boundary inward; masks that vanish are dropped | px @144 (@1080) | 1 (7.5) | 2 (15) | 3 (22.5) | 4 (30) | 5 (37.5) |
| dilate | moves every boundary outward (masks may overlap) | px @144 (@1080) | 1 (7.5) | 2 (15) | 3 (22.5) | 5 (37.5) | 8 (60) |
| jitter | moves each boundary point by a*n, n a smooth noise field in [-1, 1] (correlation 6 px @144, mean abs n ~ 0.6) | max displacement a, px @144 (@1080) | 1 (7.5) | 2 (15) | 3 (22.5) | 4 (30) | 6 (45) |
| box | shifts each box and its mask by N(0, s) x box size and rescales width and height by exp(N(0, s)) | s (shift SD / box size = log-scale SD) | 0.02 | 0.05 | 0.08 | 0.12 | 0.18 |
| merge | merges agents separated by at most g px (0 = touching) into one: union mask, class of the largest, best score | max gap g, px @144 (@1080) | 0 (0) | 1 (7.5) | 3 (22.5) | 6 (45) | 12 (90) |
| split | cuts an agent into equal-area parts along a random direction | P(agent split), parts | 0.1, 2 | 0.2, 2 | 0.35, 2 | 0.5, 3 | 0.7, 3 |
| confuse | swaps the class: human <-> robot, dog <-> cat (child <-> adult is not representable in 4 classes) | P(class swapped) | 0.05 | 0.1 | 0.2 | 0.3 | 0.5 |
| holes | removes blobs (smooth noise, correlation 3 px @144) from each mask | fraction of mask area removed | 0.05 | 0.1 | 0.2 | 0.3 | 0.4 |

Spec strings ``"missed:3"`` are parsed by :func:`parse_corruption`; compose
several with :func:`apply_corruptions` or wrap a source in :class:`CorruptedSource`.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from typing import Callable, Iterable

import cv2
import numpy as np

from edd_sim.scene.frame import Detections, boxes_from_masks
from edd_sim.segmentation.base import Source, SourceContext, make_detections, make_source
from edd_sim.errors import EddSimError
from edd_sim.registry import Registry

REF_HEIGHT = 144
MAX_SEVERITY = 5
NATIVE_HEIGHT = 1080


@dataclass(frozen=True)
class Corruption:
    name: str
    summary: str  # what it does
    parameter: str  # what a level's value means
    levels: tuple  # values for severities 1..5
    pixels: bool  # values are px at a 144-high image, scaled by height / 144
    fn: Callable

    def value(self, severity: int, height: int):
        v = self.levels[severity - 1]
        return v * height / REF_HEIGHT if self.pixels else v


CORRUPTIONS: Registry[Corruption] = Registry("corruption")
"""The mask corruptions by name (``CORRUPTIONS.get(name)``, ``CORRUPTIONS.names()``)."""


def register_corruption(name: str, *, summary: str, parameter: str, levels: tuple, pixels: bool = False):
    """Function decorator: ``fn(dets, value, rng, rgb) -> Detections`` becomes corruption ``name``
    (``CORRUPTIONS.register(name, Corruption(...))`` with its severity levels)."""
    if len(levels) != MAX_SEVERITY:
        raise ValueError(f"corruption {name!r}: need {MAX_SEVERITY} levels, got {len(levels)}")

    def deco(fn):
        if name in CORRUPTIONS:
            raise ValueError(f"corruption {name!r} is registered twice")
        CORRUPTIONS.register(name, Corruption(name, summary, parameter, tuple(levels), pixels, fn))
        return fn

    return deco


@dataclass(frozen=True)
class CorruptionSpec:
    name: str
    severity: int

    def __str__(self) -> str:
        return f"{self.name}:{self.severity}"


def parse_corruption(text: str | CorruptionSpec) -> CorruptionSpec:
    """``"kind:severity"`` -> CorruptionSpec, with an error naming what is wrong."""
    if isinstance(text, CorruptionSpec):
        spec = text
    else:
        known = ", ".join(CORRUPTIONS)
        name, sep, sev = str(text).strip().partition(":")
        if not sep:
            raise EddSimError(f"corruption {text!r} must be KIND:SEVERITY, e.g. 'missed:3'; kinds: {known}")
        try:
            severity = int(sev)
        except ValueError:
            raise EddSimError(f"corruption {text!r}: severity {sev!r} must be an integer 0-{MAX_SEVERITY}") from None
        spec = CorruptionSpec(name.strip(), severity)
    if spec.name not in CORRUPTIONS:
        raise EddSimError(f"corruption {str(spec)!r}: unknown kind {spec.name!r}; kinds: {', '.join(CORRUPTIONS)}")
    if not 0 <= spec.severity <= MAX_SEVERITY:
        raise EddSimError(f"corruption {str(spec)!r}: severity {spec.severity} must be 0-{MAX_SEVERITY}")
    return spec


def _hash(text: str) -> int:
    return int.from_bytes(hashlib.blake2b(text.encode(), digest_size=8).digest(), "little")


def corruption_rng(seed: int, image_id: str, name: str) -> np.random.Generator:
    """The Generator of one corruption on one image, derived from (seed, image id, corruption name)."""
    return np.random.default_rng([int(seed), _hash(str(image_id)), _hash(name)])


def corrupt(dets: Detections, spec, *, seed: int = 0, image_id: str = "", rgb: np.ndarray | None = None) -> Detections:
    """Apply one corruption (a spec string or CorruptionSpec); severity 0 returns ``dets`` itself."""
    spec = parse_corruption(spec)
    if spec.severity == 0:
        return dets
    c = CORRUPTIONS[spec.name]
    return c.fn(dets, c.value(spec.severity, dets.shape[0]), corruption_rng(seed, image_id, spec.name), rgb)


def apply_corruptions(dets: Detections, specs: Iterable, *, seed: int = 0, image_id: str = "",
                      rgb: np.ndarray | None = None) -> Detections:
    """Compose corruptions in the order given."""
    for spec in specs:
        dets = corrupt(dets, spec, seed=seed, image_id=image_id, rgb=rgb)
    return dets


class CorruptedSource(Source):
    """Any source followed by corruptions: ``CorruptedSource(make_source("gt"), ["missed:3"], seed=1)``."""

    def __init__(self, source: Source, corruptions: Iterable, seed: int = 0):
        self.source, self.seed = source, int(seed)
        self.corruptions = [parse_corruption(c) for c in corruptions]
        self.name = "+".join([source.name] + [str(c) for c in self.corruptions])
        self.version = source.version

    def settings(self) -> dict:
        return {"base": self.source.describe(), "corruptions": [str(c) for c in self.corruptions], "seed": self.seed}

    def __call__(self, rgb: np.ndarray, context: SourceContext | None = None) -> Detections:
        dets = self.source(rgb, context)
        image_id = context.image_id if context is not None else ""
        return apply_corruptions(dets, self.corruptions, seed=self.seed, image_id=image_id, rgb=rgb)

    def close(self) -> None:
        self.source.close()


def build_source(name: str, corruptions: Iterable = (), seed: int = 0, **settings) -> Source:
    """A registered source, wrapped in its corruptions when any is given."""
    source = make_source(name, **settings)
    corruptions = list(corruptions)
    return CorruptedSource(source, corruptions, seed) if corruptions else source


# --- the severity table ---------------------------------------------------------------------------


def _fmt(v) -> str:
    if isinstance(v, tuple):
        return ", ".join(_fmt(x) for x in v)
    return f"{v:g}"


def severity_table() -> list[dict]:
    """One row per corruption: name, summary, parameter, and the five levels as text (px at 144 (1080))."""
    rows = []
    for c in CORRUPTIONS.values():
        row = {"corruption": c.name, "what it does": c.summary, "level parameter": c.parameter}
        for s in range(1, MAX_SEVERITY + 1):
            v = c.levels[s - 1]
            row[str(s)] = f"{_fmt(v)} ({_fmt(c.value(s, NATIVE_HEIGHT))})" if c.pixels else _fmt(v)
        rows.append(row)
    return rows


def severity_table_markdown() -> str:
    rows = severity_table()
    head = list(rows[0])
    lines = ["| " + " | ".join(head) + " |", "| " + " | ".join("---" for _ in head) + " |"]
    lines += ["| " + " | ".join(r[k] for k in head) + " |" for r in rows]
    return "\n".join(lines)


# --- helpers --------------------------------------------------------------------------------------


def _window(mask: np.ndarray, margin: int) -> tuple[slice, slice]:
    """The mask's bounding box grown by ``margin`` px, clipped to the image."""
    ys, xs = np.flatnonzero(mask.any(1)), np.flatnonzero(mask.any(0))
    h, w = mask.shape
    return (slice(max(0, ys[0] - margin), min(h, ys[-1] + 1 + margin)),
            slice(max(0, xs[0] - margin), min(w, xs[-1] + 1 + margin)))


def _dist_in(m: np.ndarray) -> np.ndarray:
    """For mask pixels: Euclidean distance to the nearest background pixel (1 on the boundary)."""
    return cv2.distanceTransform(m.astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


def _dist_out(m: np.ndarray) -> np.ndarray:
    """For background pixels: Euclidean distance to the nearest mask pixel."""
    return cv2.distanceTransform((~m).astype(np.uint8), cv2.DIST_L2, cv2.DIST_MASK_PRECISE)


def _per_mask(dets: Detections, margin: int, fn) -> Detections:
    """Apply ``fn(window_of_mask, (ys, xs)) -> new window`` to each mask; drops masks that vanish."""
    out = []
    for m in dets.masks:
        new = np.zeros_like(m)
        if m.any():
            win = _window(m, margin)
            new[win] = fn(m[win], win)
        out.append(new)
    return make_detections(dets.classes, out, scores=dets.scores, shape=dets.shape)


def _smooth_noise(rng: np.random.Generator, shape: tuple[int, int], corr: float, clip: bool = True) -> np.ndarray:
    """Smooth noise HxW: Gaussian noise on a grid of ``corr`` px, cubic-upsampled, divided by its SD
    and (``clip``) clipped to [-1, 1]."""
    h, w = shape
    corr = max(corr, 1.0)
    grid = rng.standard_normal((math.ceil(h / corr) + 2, math.ceil(w / corr) + 2)).astype(np.float32)
    big = cv2.resize(grid, (round(grid.shape[1] * corr), round(grid.shape[0] * corr)), interpolation=cv2.INTER_CUBIC)
    field = big[round(corr):round(corr) + h, round(corr):round(corr) + w]
    field = field / (field.std() + 1e-6)
    return np.clip(field, -1.0, 1.0) if clip else field


# --- the corruptions ------------------------------------------------------------------------------


@register_corruption("missed", summary="drops agents (false negatives)", parameter="P(agent dropped)",
                     levels=(0.1, 0.2, 0.3, 0.45, 0.6))
def _missed(dets, p, rng, rgb):
    keep = rng.random(len(dets)) >= p
    return make_detections([c for c, k in zip(dets.classes, keep) if k], dets.masks[keep], scores=dets.scores[keep],
                           boxes=dets.boxes[keep], shape=dets.shape)


SPURIOUS_CLASSES = (("human", 0.6), ("robot", 0.15), ("dog", 0.15), ("cat", 0.1))


@register_corruption(
    "spurious",
    summary="adds agents on high-edge environment regions away from agents (furniture, posters): rectangles "
    "or ellipses 0.15-0.45 of image height, class human 60 %, robot 15 %, dog 15 %, cat 10 %, score 0.3-0.7",
    parameter="mean spurious agents per image (Poisson)", levels=(0.25, 0.5, 1, 1.5, 2.5))
def _spurious(dets, lam, rng, rgb):
    h, w = dets.shape
    s = h / REF_HEIGHT
    n = rng.poisson(lam)
    if n == 0:
        return dets
    edges = np.zeros((h, w), np.uint8)
    if rgb is not None:
        edges = (cv2.Canny(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY), 50, 150) > 0).astype(np.uint8)
    r = max(1, round(2 * s))
    avoid = cv2.dilate(dets.union_mask().astype(np.uint8), cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1,) * 2))
    edge_sum = cv2.integral(edges)
    stride = max(1, round(s))
    names, probs = zip(*SPURIOUS_CLASSES)
    classes, masks, scores, boxes = list(dets.classes), list(dets.masks), list(dets.scores), list(dets.boxes)
    for _ in range(n):
        bh = rng.uniform(0.15, 0.45) * h
        bw = bh * rng.uniform(0.3, 1.0)
        ellipse, cls, score, pick = rng.random() < 0.5, names[rng.choice(4, p=probs)], rng.uniform(0.3, 0.7), rng.random()
        avoid_sum = cv2.integral(avoid)
        for _attempt in range(4):
            hh, ww = max(2, min(h - 1, int(bh))), max(2, min(w - 1, int(bw)))
            ys, xs = np.arange(0, h - hh + 1, stride), np.arange(0, w - ww + 1, stride)
            a = _box_sums(avoid_sum, ys, xs, hh, ww)
            if (a == 0).any():
                weight = np.where(a == 0, _box_sums(edge_sum, ys, xs, hh, ww) + 1.0, 0.0).ravel()
                k = min(int(np.searchsorted(np.cumsum(weight) / weight.sum(), pick)), len(weight) - 1)
                y, x = ys[k // len(xs)], xs[k % len(xs)]
                break
            bh, bw = bh * 0.7, bw * 0.7
        else:
            continue
        m = np.zeros((h, w), np.uint8)
        if ellipse:
            cv2.ellipse(m, (int(x + ww / 2), int(y + hh / 2)), (max(1, ww // 2), max(1, hh // 2)), 0, 0, 360, 1, -1)
        else:
            m[y:y + hh, x:x + ww] = 1
        avoid |= m
        classes.append(cls)
        masks.append(m.astype(bool))
        scores.append(score)
        boxes.append(boxes_from_masks(m[None].astype(bool))[0])
    return make_detections(classes, masks, scores=scores, boxes=np.array(boxes), shape=dets.shape)


def _box_sums(integral: np.ndarray, ys: np.ndarray, xs: np.ndarray, hh: int, ww: int) -> np.ndarray:
    """Sums over every hh x ww box with top-left (ys[i], xs[j]) from an integral image."""
    i = integral.astype(np.float64)
    return i[np.ix_(ys + hh, xs + ww)] - i[np.ix_(ys, xs + ww)] - i[np.ix_(ys + hh, xs)] + i[np.ix_(ys, xs)]


@register_corruption("erode", summary="moves every boundary inward; masks that vanish are dropped",
                     parameter="px @144 (@1080)", levels=(1, 2, 3, 4, 5), pixels=True)
def _erode(dets, r, rng, rgb):
    return _per_mask(dets, 1, lambda m, win: _dist_in(m) > r)


@register_corruption("dilate", summary="moves every boundary outward (masks may overlap)",
                     parameter="px @144 (@1080)", levels=(1, 2, 3, 5, 8), pixels=True)
def _dilate(dets, r, rng, rgb):
    return _per_mask(dets, math.ceil(r) + 1, lambda m, win: m | (_dist_out(m) <= r))


JITTER_CORR = 6  # px at 144


@register_corruption(
    "jitter",
    summary="moves each boundary point by a*n, n a smooth noise field in [-1, 1] (correlation 6 px @144, "
    "mean abs n ~ 0.6)",
    parameter="max displacement a, px @144 (@1080)", levels=(1, 2, 3, 4, 6), pixels=True)
def _jitter(dets, a, rng, rgb):
    field = _smooth_noise(rng, dets.shape, JITTER_CORR * dets.shape[0] / REF_HEIGHT)

    def move(m, win):
        signed = np.where(m, _dist_in(m) - 0.5, 0.5 - _dist_out(m))
        return signed + a * field[win] > 0

    return _per_mask(dets, math.ceil(a) + 2, move)


@register_corruption(
    "box",
    summary="shifts each box and its mask by N(0, s) x box size and rescales width and height by exp(N(0, s))",
    parameter="s (shift SD / box size = log-scale SD)", levels=(0.02, 0.05, 0.08, 0.12, 0.18))
def _box(dets, sd, rng, rgb):
    h, w = dets.shape
    z = rng.standard_normal((len(dets), 4))
    boxes, masks, keep = [], [], []
    for i, (x1, y1, x2, y2) in enumerate(dets.boxes.astype(np.float64)):
        bw, bh = x2 - x1, y2 - y1
        cx, cy = (x1 + x2) / 2, (y1 + y2) / 2
        ncx, ncy = cx + sd * z[i, 0] * bw, cy + sd * z[i, 1] * bh
        sx, sy = math.exp(sd * z[i, 2]), math.exp(sd * z[i, 3])
        nb = np.array([ncx - sx * bw / 2, ncy - sy * bh / 2, ncx + sx * bw / 2, ncy + sy * bh / 2])
        nb[[0, 2]], nb[[1, 3]] = nb[[0, 2]].clip(0, w), nb[[1, 3]].clip(0, h)
        affine = np.float32([[sx, 0, ncx - sx * cx], [0, sy, ncy - sy * cy]])
        m = cv2.warpAffine(dets.masks[i].astype(np.uint8), affine, (w, h), flags=cv2.INTER_NEAREST) > 0
        if nb[2] > nb[0] and nb[3] > nb[1] and m.any():
            keep.append(i)
            boxes.append(nb)
            masks.append(m)
    if not keep:
        return Detections.empty(h, w)
    return make_detections([dets.classes[i] for i in keep], masks, scores=dets.scores[keep], boxes=np.array(boxes),
                           shape=dets.shape)


def mask_gap(a: np.ndarray, b: np.ndarray) -> float:
    """Background pixels between two masks: nearest pixel-centre distance minus 1 (0 = touching, -1 = overlap)."""
    if (a & b).any():
        return -1.0
    win = _window(a | b, 1)
    d = _dist_out(a[win])[b[win]]
    return float(d.min()) - 1.0


def _box_gap(p: np.ndarray, q: np.ndarray) -> float:
    return max(q[0] - p[2], p[0] - q[2], q[1] - p[3], p[1] - q[3], 0.0)


@register_corruption(
    "merge",
    summary="merges agents separated by at most g px (0 = touching) into one: union mask, class of the largest, "
    "best score", parameter="max gap g, px @144 (@1080)", levels=(0, 1, 3, 6, 12), pixels=True)
def _merge(dets, g, rng, rgb):
    n = len(dets)
    parent = list(range(n))

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    boxes = boxes_from_masks(dets.masks).astype(np.float64)  # tight: a detector's own boxes may be looser
    for i in range(n):
        for j in range(i + 1, n):
            # diagonal neighbours (gap 0.41) count as touching
            if _box_gap(boxes[i], boxes[j]) <= g + 0.5 and mask_gap(dets.masks[i], dets.masks[j]) <= g + 0.5:
                parent[root(j)] = root(i)
    groups: dict[int, list[int]] = {}
    for i in range(n):
        groups.setdefault(root(i), []).append(i)
    if len(groups) == n:
        return dets
    areas = dets.masks.reshape(n, -1).sum(1)
    classes, masks, scores = [], [], []
    for members in groups.values():
        classes.append(dets.classes[max(members, key=lambda k: areas[k])])
        masks.append(dets.masks[members].any(0))
        scores.append(float(dets.scores[members].max()))
    return make_detections(classes, masks, scores=scores, shape=dets.shape)


@register_corruption("split", summary="cuts an agent into equal-area parts along a random direction",
                     parameter="P(agent split), parts",
                     levels=((0.1, 2), (0.2, 2), (0.35, 2), (0.5, 3), (0.7, 3)))
def _split(dets, level, rng, rgb):
    p, parts = level
    u, theta = rng.random(len(dets)), rng.uniform(0, np.pi, len(dets))
    out = []  # (class, mask, score)
    for i, m in enumerate(dets.masks):
        ys, xs = np.nonzero(m)
        if u[i] >= p or len(ys) < parts:
            out.append((dets.classes[i], m, dets.scores[i]))
            continue
        proj = xs * math.cos(theta[i]) + ys * math.sin(theta[i])
        label = np.searchsorted(np.quantile(proj, np.arange(1, parts) / parts), proj, side="right")
        for k in range(parts):
            part = np.zeros_like(m)
            part[ys[label == k], xs[label == k]] = True
            out.append((dets.classes[i], part, dets.scores[i]))
    if not out:
        return dets
    classes, masks, scores = zip(*out)
    return make_detections(list(classes), list(masks), scores=list(scores), shape=dets.shape)


SWAP = {"human": "robot", "robot": "human", "dog": "cat", "cat": "dog"}


@register_corruption(
    "confuse",
    summary="swaps the class: human <-> robot, dog <-> cat (child <-> adult is not representable in 4 classes)",
    parameter="P(class swapped)", levels=(0.05, 0.1, 0.2, 0.3, 0.5))
def _confuse(dets, p, rng, rgb):
    swap = rng.random(len(dets)) < p
    classes = [SWAP[c] if s else c for c, s in zip(dets.classes, swap)]
    return Detections(classes, dets.boxes.copy(), dets.masks.copy(), dets.scores.copy())


HOLES_CORR = 3  # px at 144


@register_corruption("holes", summary="removes blobs (smooth noise, correlation 3 px @144) from each mask",
                     parameter="fraction of mask area removed", levels=(0.05, 0.1, 0.2, 0.3, 0.4))
def _holes(dets, f, rng, rgb):
    # unclipped, so the field has no ties and the quantile removes exactly f; holes are its low blobs
    field = _smooth_noise(rng, dets.shape, HOLES_CORR * dets.shape[0] / REF_HEIGHT, clip=False)

    def punch(m, win):
        values = field[win]
        return m & (values >= np.quantile(values[m], f))

    return _per_mask(dets, 0, punch)
