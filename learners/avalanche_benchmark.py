"""A sequence as an Avalanche (avalanche-lib 0.6.0, the ``avalanche`` extra) domain-incremental benchmark of
regression targets: one experience per domain of the order, task labels off (every sample's task label is 0).

Each experience holds one domain's images of one fold's ``train`` (train stream) or ``test`` part (test
stream), as :class:`learners.torch_data.EddDataset` gives them: the folds of ``edd-sim train`` on the same
data, domains and seed, and its views. A sample is ``(x, y, 0)``: ``x`` the image (``views="full"``) or the
views tensor after ``transform`` (default: float32 in [0, 1]); ``y`` the nine scores, by default on the
unit scale the learners train on (``(score - 1) / 4``).

Avalanche's defaults are made for classification; for these targets pass a regression loss and metrics:

- the strategies' ``criterion`` defaults to ``CrossEntropyLoss()``: pass ``torch.nn.MSELoss()`` (the loss
  of ``edd-sim train``);
- the ``default_evaluator`` computes accuracy (an argmax over the nine outputs): pass an ``EvaluationPlugin``
  with ``loss_metrics`` (and timing or memory metrics), not ``accuracy_metrics``, ``forgetting_metrics``,
  ``bwt_metrics`` or the confusion matrix, which all compare class labels;
- class-based helpers (``nc_benchmark``, ``as_classification_dataset``, ``ClassBalancedBuffer``,
  ``targets``-based class splits) need class labels; replay works with the default
  ``ExperienceBalancedBuffer``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch

from edd_sim.views.decomposition import DECOYS, SIZE

from .torch_data import EddDataError, EddDataset


def unit_float(x: torch.Tensor) -> torch.Tensor:
    """uint8 pixels -> float32 in [0, 1]."""
    return x.float() / 255


class RegressionPairs(torch.utils.data.Dataset):
    """(pixels, targets) of an EddDataset's samples, at ``positions``; ``unit`` maps the 1-5 scores to
    0-1."""

    def __init__(self, dataset: EddDataset, positions, unit: bool = True):
        self.dataset, self.positions, self.unit = dataset, np.asarray(positions, np.int64), unit
        self.key = "image" if dataset.views == "full" else "views"

    def __len__(self) -> int:
        return len(self.positions)

    def __getitem__(self, i: int):
        sample = self.dataset[int(self.positions[i])]
        y = (sample["scores"] - 1) / 4 if self.unit else sample["scores"]
        return sample[self.key], y


def _avalanche():
    try:
        from avalanche.benchmarks.scenarios.dataset_scenario import benchmark_from_datasets
        from avalanche.benchmarks.utils import AvalancheDataset
        from avalanche.benchmarks.utils.data_attribute import DataAttribute
    except ImportError:
        raise EddDataError("an Avalanche benchmark needs the avalanche extra: pip install 'edd-sim[avalanche]' "
                           "(the avalanche-lib package)") from None
    return benchmark_from_datasets, AvalancheDataset, DataAttribute


def avalanche_benchmark(root: str | Path, order: Sequence[str], *, fold: int = 0, folds: int = 5,
                        val_fraction: float = 0.25, seed: int = 42, views: str = "bbox",
                        size: tuple[int, int] = SIZE, transform: Callable | None = unit_float, unit: bool = True,
                        train_split: str = "train", robot: str | None = None, detections: str | Path | None = None,
                        decoys: int = DECOYS):
    """An Avalanche ``CLScenario`` with ``train_stream`` (``train_split`` of fold ``fold``) and
    ``test_stream`` (its test part), one experience per domain of ``order``, in that order; see the module.

    Args:
        root: A dataset folder (rendered, or real data in the same layout).
        order: The domains, one experience each, in the order they are learnt.
        fold: The fold whose training part (``train_split``) and test part make the streams.
        folds: How many folds the images are split into (as ``edd-sim train``).
        val_fraction: The share of each domain's training part held out for validation.
        seed: The seed of the folds.
        views: ``full`` or a decomposition strategy (``bbox``, ``silhouette``, ``closeup``, ``nodec``).
        size: The views' size (height, width) in pixels.
        transform: Applied to each sample's image or views tensor (default: uint8 to float in [0, 1]).
        unit: Targets on the unit interval ((score - 1) / 4) rather than 1-5.
        train_split: The EddDataset split the train stream holds (``train``, ``val`` or ``all``).
        robot: Keep only the images of this robot (all when None).
        detections: A Detections file (``edd-sim segment``) instead of the rendered ground-truth masks.
        decoys: Decoy boxes drawn per image by strategies that draw them.
    """
    benchmark_from_datasets, AvalancheDataset, DataAttribute = _avalanche()
    order = [order] if isinstance(order, str) else list(order)
    if not order or len(set(order)) != len(order):
        raise EddDataError(f"order {order!r}: expected distinct domains, at least one")
    streams = {}
    for stream, split in (("train", train_split), ("test", "test")):
        data = EddDataset(root, domains=order, fold=fold, folds=folds, val_fraction=val_fraction, seed=seed,
                          split=split, views=views, size=size, transform=transform, robot=robot,
                          detections=detections, decoys=decoys)
        domains = data.frame["domain"].to_numpy()
        experiences = []
        for domain in order:
            pairs = RegressionPairs(data, np.flatnonzero(domains == domain), unit)
            tasks = DataAttribute([0] * len(pairs), "targets_task_labels", use_in_getitem=True)
            experiences.append(AvalancheDataset([pairs], data_attributes=[tasks]))
        streams[stream] = experiences
    return benchmark_from_datasets(**streams)
