"""Mask quality of any source against ground truth: panoptic quality and TIDE-style error counts.

Panoptic quality (SQ, RQ, PQ) is torchmetrics' ``PanopticQuality`` with the four
agent classes as things and the environment as the one stuff class; ``pq`` is
the mean over the agent classes present (PQ^Th), the environment's own PQ is
``pq_env``. Overlapping predicted masks are painted most confident on top.
``backend="numpy"`` computes the same statistics without torchmetrics, fast at
native resolution (a test checks both agree).

Error counts (class-agnostic matching, as TIDE does, so a wrong class is one
error and not a miss plus a spurious agent); with I = intersection area:

- matched: one-to-one pairs with IoU > 0.5 (greedy, best IoU first); ``miou`` is their mean IoU;
- misclassified: matched pairs whose classes differ (counted under the ground-truth class);
- merged: predictions that cover >= 2 ground-truth agents (I / GT area >= 0.5 for each);
- split: ground-truth agents that >= 2 predictions lie on (I / prediction area >= 0.5 for each);
- mislocated: unmatched agents whose best IoU with an unmatched, unexplained prediction is 0.1-0.5;
- missed: ground-truth agents not matched, merged, split or mislocated;
- spurious: predictions not matched, merging, part of a split or mislocated (on the environment).

Ground-truth-side counts are keyed by the GT class, prediction-side ones
(merged, spurious) by the predicted class.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from typing import Iterable

import numpy as np

from edd_sim.constants import DETECTION_CLASSES
from edd_sim.scene.frame import Detections
from edd_sim.segmentation.base import mask_overlaps
from edd_sim.errors import EddSimError

ENVIRONMENT = 0
CLASS_IDS = {c: i + 1 for i, c in enumerate(DETECTION_CLASSES)}  # things; 0 = environment (stuff)
COUNTS = ("n_gt", "n_pred", "matched", "misclassified", "merged", "split", "mislocated", "missed", "spurious")


def panoptic_map(dets: Detections) -> np.ndarray:
    """HxWx2 int64 (category id, instance id): environment (0, 0), agent i (class id, i + 1)."""
    out = np.zeros((*dets.shape, 2), np.int64)
    areas = dets.masks.reshape(len(dets), -1).sum(1) if len(dets) else np.zeros(0)
    # lowest score first, larger first among equals, so the most confident (then smallest) ends on top
    for i in sorted(range(len(dets)), key=lambda k: (dets.scores[k], -areas[k])):
        out[dets.masks[i]] = (CLASS_IDS[dets.classes[i]], i + 1)
    return out


def match_agents(gt: Detections, pred: Detections, iou_threshold: float = 0.5):
    """Class-agnostic one-to-one matching by IoU > threshold: [(gt index, pred index, iou)], plus the
    intersection matrix and both area vectors."""
    inter, area_g, area_p = mask_overlaps(gt.masks, pred.masks)
    union = area_g[:, None] + area_p[None, :] - inter
    iou = np.divide(inter, union, out=np.zeros_like(inter), where=union > 0)
    pairs, used_g, used_p = [], set(), set()
    for flat in np.argsort(-iou, axis=None, kind="stable"):
        g, p = np.unravel_index(flat, iou.shape)
        if iou[g, p] <= iou_threshold:
            break
        if g not in used_g and p not in used_p:
            pairs.append((int(g), int(p), float(iou[g, p])))
            used_g.add(g)
            used_p.add(p)
    return pairs, iou, inter, area_g, area_p


def error_counts(gt: Detections, pred: Detections, *, iou_threshold: float = 0.5, cover: float = 0.5):
    """TIDE-style counts of one image: ({class: {count: n}}, [(gt class, iou) of matched agents])."""
    counts: dict[str, dict[str, float]] = defaultdict(lambda: dict.fromkeys(COUNTS, 0))
    for c in gt.classes:
        counts[c]["n_gt"] += 1
    for c in pred.classes:
        counts[c]["n_pred"] += 1
    if not len(gt) or not len(pred):
        for c in gt.classes:
            counts[c]["missed"] += 1
        for c in pred.classes:
            counts[c]["spurious"] += 1
        return dict(counts), []
    pairs, iou, inter, area_g, area_p = match_agents(gt, pred, iou_threshold)
    matched_g, matched_p = {g for g, _, _ in pairs}, {p for _, p, _ in pairs}
    covers = inter / np.maximum(area_g[:, None], 1) >= cover  # pred p covers most of gt g
    lies_on = inter / np.maximum(area_p[None, :], 1) >= cover  # pred p lies mostly on gt g
    merging = {p for p in range(len(pred)) if covers[:, p].sum() >= 2}
    split = {g for g in range(len(gt)) if lies_on[g].sum() >= 2}
    explained_g = matched_g | split | {g for g in range(len(gt)) if covers[g, list(merging)].any()}
    explained_p = matched_p | merging | {p for p in range(len(pred)) if lies_on[list(split), p].any()}
    mislocated_g, mislocated_p = set(), set()
    for g in range(len(gt)):
        if g in explained_g:
            continue
        free = [p for p in range(len(pred)) if p not in explained_p and p not in mislocated_p]
        if free and iou[g, free].max() >= 0.1:
            mislocated_g.add(g)
            mislocated_p.add(free[int(np.argmax(iou[g, free]))])
    ious = []
    for g, p, v in pairs:
        counts[gt.classes[g]]["matched"] += 1
        counts[gt.classes[g]]["misclassified"] += gt.classes[g] != pred.classes[p]
        ious.append((gt.classes[g], v))
    for g in range(len(gt)):
        c = gt.classes[g]
        counts[c]["split"] += g in split
        counts[c]["mislocated"] += g in mislocated_g
        counts[c]["missed"] += g not in explained_g and g not in mislocated_g
    for p in range(len(pred)):
        c = pred.classes[p]
        counts[c]["merged"] += p in merging
        counts[c]["spurious"] += p not in explained_p and p not in mislocated_p
    return dict(counts), ious


N_CATEGORIES = len(CLASS_IDS) + 1  # torchmetrics' order: things sorted by id (human, robot, dog, cat), then stuff


def _category_index(category: np.ndarray) -> np.ndarray:
    return np.where(category == ENVIRONMENT, len(CLASS_IDS), category - 1)


def pq_states(gt: Detections, pred: Detections, backend: str = "torchmetrics") -> np.ndarray:
    """Panoptic-quality statistics of one image: 4 x categories (iou sum, TP, FP, FN).

    ``backend="torchmetrics"`` runs torchmetrics' ``PanopticQuality``; ``"numpy"``
    computes the same numbers (its algorithm, without void pixels) with bincounts, for
    large frames where torchmetrics' ``torch.unique(dim=0)`` dominates.
    """
    if backend == "torchmetrics":
        import torch
        from torchmetrics.detection import PanopticQuality

        metric = PanopticQuality(things=set(CLASS_IDS.values()), stuffs={ENVIRONMENT})
        metric.update(torch.from_numpy(panoptic_map(pred))[None], torch.from_numpy(panoptic_map(gt))[None])
        return np.stack([metric.iou_sum.double().numpy(), metric.true_positives.double().numpy(),
                         metric.false_positives.double().numpy(), metric.false_negatives.double().numpy()])
    if backend != "numpy":
        raise EddSimError(f"panoptic quality backend {backend!r}: use 'torchmetrics' or 'numpy'")
    k = max(len(gt), len(pred)) + 1
    p_map, g_map = panoptic_map(pred), panoptic_map(gt)
    p = (p_map[..., 0] * k + p_map[..., 1]).ravel()
    g = (g_map[..., 0] * k + g_map[..., 1]).ravel()
    n = (len(CLASS_IDS) + 1) * k
    inter = np.bincount(p * n + g, minlength=n * n).reshape(n, n)
    p_area, g_area = inter.sum(1), inter.sum(0)
    states = np.zeros((4, N_CATEGORIES))
    pi, gi = np.nonzero(inter)
    same = pi // k == gi // k
    pi, gi = pi[same], gi[same]
    iou = inter[pi, gi] / (p_area[pi] + g_area[gi] - inter[pi, gi])
    tp = iou > 0.5
    cat = _category_index(gi[tp] // k)
    np.add.at(states[0], cat, iou[tp])
    np.add.at(states[1], cat, 1)
    np.add.at(states[2], _category_index(np.setdiff1d(np.flatnonzero(p_area), pi[tp]) // k), 1)
    np.add.at(states[3], _category_index(np.setdiff1d(np.flatnonzero(g_area), gi[tp]) // k), 1)
    return states


@dataclass
class QualityAccumulator:
    """Feed ``add(domain, gt, pred)`` image by image; ``report()`` aggregates per class and domain."""

    iou_threshold: float = 0.5
    backend: str = "torchmetrics"  # or "numpy": same numbers, fast at native resolution (see pq_states)
    _pq: dict = field(default_factory=dict)  # domain -> 4 x categories PQ statistics
    _counts: dict = field(default_factory=lambda: defaultdict(lambda: dict.fromkeys(COUNTS, 0)))
    _iou: dict = field(default_factory=lambda: defaultdict(float))  # (domain, class) -> sum of matched IoU
    _images: dict = field(default_factory=lambda: defaultdict(int))

    def add(self, domain: str, gt: Detections, pred: Detections) -> None:
        if gt.shape != pred.shape:
            raise EddSimError(f"mask quality, domain {domain!r}: prediction {pred.shape} vs ground truth {gt.shape}")
        self._pq[domain] = self._pq.get(domain, 0) + pq_states(gt, pred, self.backend)
        counts, ious = error_counts(gt, pred, iou_threshold=self.iou_threshold)
        for c, row in counts.items():
            for k, v in row.items():
                self._counts[domain, c][k] += v
        for c, v in ious:
            self._iou[domain, c] += v
        self._images[domain] += 1

    def report(self) -> "QualityReport":
        rows = []
        domains = sorted(self._pq)
        states = dict(self._pq)
        states["all"] = sum(states.values()) if domains else np.zeros((4, N_CATEGORIES))
        for d in domains + ["all"]:
            ds = domains if d == "all" else [d]
            for c in list(DETECTION_CLASSES) + ["all"]:
                cs = DETECTION_CLASSES if c == "all" else [c]
                counts = {k: sum(self._counts[x, y][k] for x in ds for y in cs if (x, y) in self._counts)
                          for k in COUNTS}
                iou_sum = sum(self._iou.get((x, y), 0.0) for x in ds for y in cs)
                pq, sq, rq = _pq(states[d], [CLASS_IDS[y] - 1 for y in cs])
                env = _pq(states[d], [len(CLASS_IDS)])
                rows.append({"domain": d, "class": c, "images": sum(self._images[x] for x in ds),
                             "pq": pq, "sq": sq, "rq": rq, "pq_env": env[0],
                             "miou": iou_sum / counts["matched"] if counts["matched"] else float("nan"), **counts})
        return QualityReport(rows)


def _pq(states: np.ndarray, idx: list[int]) -> tuple[float, float, float]:
    """Mean PQ, SQ, RQ over the categories ``idx`` that occur (TP + FP + FN > 0), NaN when none does."""
    iou, tp, fp, fn = states[:, idx]
    den = tp + 0.5 * fp + 0.5 * fn
    present = den > 0
    if not present.any():
        return float("nan"), float("nan"), float("nan")
    sq = np.divide(iou, tp, out=np.zeros_like(iou), where=tp > 0)
    rq = np.divide(tp, den, out=np.zeros_like(tp), where=present)
    return float((sq * rq)[present].mean()), float(sq[present].mean()), float(rq[present].mean())


@dataclass
class QualityReport:
    """Rows per (domain, class) with "all" aggregates: pq, sq, rq, pq_env, miou and the error counts."""

    rows: list[dict]

    def get(self, domain: str = "all", cls: str = "all") -> dict:
        for r in self.rows:
            if r["domain"] == domain and r["class"] == cls:
                return r
        raise KeyError(f"no mask-quality row for domain {domain!r}, class {cls!r}")

    @property
    def overall(self) -> dict:
        return self.get()

    def per_class(self) -> dict[str, dict]:
        return {r["class"]: r for r in self.rows if r["domain"] == "all" and r["class"] != "all"}

    def per_domain(self) -> dict[str, dict]:
        return {r["domain"]: r for r in self.rows if r["class"] == "all" and r["domain"] != "all"}


def mask_quality(items: Iterable[tuple[str, Detections, Detections]], iou_threshold: float = 0.5,
                 backend: str = "torchmetrics") -> QualityReport:
    """Mask quality over (domain, ground truth, prediction) triples."""
    acc = QualityAccumulator(iou_threshold, backend)
    for domain, gt, pred in items:
        acc.add(domain, gt, pred)
    return acc.report()
