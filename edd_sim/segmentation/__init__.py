"""Segmentation sources (one interface, a registry) and mask-error models.

    from edd_sim.segmentation import build_source, SourceContext
    source = build_source("gt", corruptions=["missed:3", "erode:2"], seed=0)
    dets = source(rgb, SourceContext(image_id="Home_17", instances=inst, kinds=kinds))

Sources: ``gt``, ``hog``, ``mediapipe`` (optional extra), ``coco`` and ``detections`` (files), ``grounded-sam``
(optional extra, weights in ~/.cache/autodistill). Corruptions and their
severity table: :mod:`.corruptions`. Mask quality against ground truth:
:mod:`.quality`.
"""

from edd_sim.segmentation.base import (SOURCES, Source, SourceContext, make_source, mask_iou_matrix,
                   register_source)
from . import sources as _sources  # noqa: F401  (registers gt, hog, mediapipe)
from . import grounded_sam as _grounded_sam  # noqa: F401  (registers grounded-sam)
from . import coco as _coco  # noqa: F401  (registers coco: a segmenter's COCO results)
from edd_sim.segmentation.corruptions import (CORRUPTIONS, CorruptedSource, CorruptionSpec, apply_corruptions,
                          build_source, corrupt, parse_corruption, register_corruption, severity_table,
                          severity_table_markdown)
from edd_sim.segmentation.quality import QualityAccumulator, QualityReport, mask_quality

__all__ = [
    "SOURCES", "Source", "SourceContext", "make_source", "register_source", "mask_iou_matrix",
    "CORRUPTIONS", "CorruptedSource", "CorruptionSpec", "apply_corruptions", "build_source",
    "corrupt", "parse_corruption", "register_corruption", "severity_table", "severity_table_markdown",
    "QualityAccumulator", "QualityReport", "mask_quality",
]
