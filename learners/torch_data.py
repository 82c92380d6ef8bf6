"""A rendered (or real) sequence as a ``torch.utils.data.Dataset``, for a researcher's own model.

:class:`EddDataset` reads any MannersDB+/OfficeDB-layout root (what ``edd-sim generate`` writes) through
:func:`edd_sim.data.dataset.load_dataset`, takes its folds from :func:`learners.protocol.make_folds` (the
splitter of ``edd-sim train``, on the same rows) and makes its views with the learners' own decomposition
(:func:`edd_sim.views.decomposition.reduce_image` and :func:`~edd_sim.views.decomposition.decompose`), so
a sample's pixels, its fold and its decoy boxes are those a run of the same data, domains, seed and size
trains on.

A sample is a dict:

- ``image`` (``views="full"``): uint8 3 x H x W, the image resized to ``size`` (aspect kept, padded with
  the mean colour); or ``views`` (a strategy: ``bbox``, ``silhouette``, ``closeup``, ``nodec``, any
  registered one): uint8 V x 3 x H x W, view 0 the social (or local) view;
- ``scores``: float32 9, the raters' mean (1-5, columns in ``edd_sim.constants.ACTIONS`` order);
- ``expected``: float32 9, the noise-free expected scores of a rendered image (NaN for real data);
- ``domain``, ``image_id`` (str) and ``index`` (the row in :attr:`EddDataset.frame`);
- with ``raters=True``: ``rater_scores`` float32 R x 9, each rater's answers;
- with ``annotations=True``: ``masks`` bool K x H x W (the instances at ``size``), ``boxes`` float32 K x 4
  (xyxy at ``size``) and ``classes`` (K names: human, robot, dog, cat). K differs between images: batch
  these with :func:`collate`.

Every sample depends only on its image and the settings (decoys are seeded per image id), so any number of
``DataLoader`` workers gives the same batches.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np
import torch

from edd_sim.errors import EddSimError
from edd_sim.constants import ACTIONS
from edd_sim.data.dataset import DatasetError, load_dataset
from edd_sim.data.samples import expected_scores, rater_answers
from edd_sim.views.decomposition import (DECOYS, SIZE, Prepared, box_pools, decompose, STRATEGIES, reduce_image,
                                         resize_boxes, resize_mask)

from .protocol import make_folds, seed_of

SPLITS = ("all", "train", "val", "test")


class EddDataError(EddSimError):
    """Bad EddDataset input; the message names the argument and what is allowed."""


class EddDataset(torch.utils.data.Dataset):
    """The images of ``root`` (``domains``, ``robot``) in one ``split`` of fold ``fold``; see the module.

    ``folds``, ``val_fraction`` and ``seed`` are those of ``edd-sim train`` (5, 0.25, 42); ``split="all"``
    keeps every image. Strategies that draw decoy boxes (``bbox``) draw them from the boxes of the fold's
    training images of each domain, as a run does (from all images when ``fold`` is None), ``decoys`` per
    image. ``detections``: a Detections file (``edd-sim segment``), for real data or another segmenter; the
    ground-truth masks of rendered data otherwise. ``transform`` is applied to the ``image`` (or ``views``)
    tensor.
    """

    def __init__(self, root: str | Path, *, domains: Sequence[str] | str | None = None, split: str = "all",
                 fold: int | None = None, folds: int = 5, val_fraction: float = 0.25, seed: int = 42,
                 views: str = "full", size: tuple[int, int] = SIZE, transform: Callable | None = None,
                 raters: bool = False, annotations: bool = False, robot: str | None = None,
                 detections: str | Path | None = None, decoys: int = DECOYS):
        if split not in SPLITS:
            raise EddDataError(f"split {split!r}: expected one of {', '.join(SPLITS)}")
        if views != "full":
            try:
                self.strategy = STRATEGIES.get(views)
            except ValueError:
                raise EddDataError(f"views {views!r}: expected full or a decomposition strategy "
                                   f"({', '.join(_strategies())})") from None
        if len(tuple(size)) != 2 or min(size) < 1:
            raise EddDataError(f"size {size!r}: expected (height, width) in pixels")
        if split != "all" and fold is None:
            raise EddDataError(f"split {split!r} needs a fold (0 to {folds - 1})")
        if fold is not None and not (isinstance(fold, int) and 0 <= fold < folds):
            raise EddDataError(f"fold {fold!r}: expected an integer from 0 to {folds - 1} (folds={folds})")
        self.root, self.views, self.size, self.transform = Path(root), views, tuple(size), transform
        self.decoys, self.seed = decoys, seed
        frame = load_dataset(root, robot=robot, domains=domains)
        self.detections = None
        if detections is not None:
            from edd_sim.data.detections_io import load_detections

            self.detections = load_detections(detections)
        elif any(not m or not s for m, s in zip(frame["mask_path"], frame["scene_path"])) and views != "full":
            raise EddDataError(f"{root}: images without Masks/ + Scenes/ sidecars (real data) need detections=")
        counts = frame["domain"].value_counts()
        if fold is not None and counts.min() < folds:
            raise EddDataError(f"folds={folds}: domain {counts.idxmin()!r} has only {counts.min()} image(s); every "
                               "domain needs at least one image per fold")
        parts = make_folds(frame["domain"].to_numpy(), folds=folds, val_fraction=val_fraction,
                           seed=seed) if fold is not None else None
        self.positions = np.arange(len(frame)) if split == "all" else parts[fold][split]
        self.pools = None
        if views != "full" and self.strategy.uses_pool:
            pool_rows = frame if parts is None else frame.iloc[parts[fold]["train"]]
            self.pools = box_pools(self._boxes(pool_rows), np.arange(len(pool_rows)))
        self.frame = frame.iloc[self.positions].reset_index(drop=True)
        self._rows = self.frame.to_dict("records")
        self.answers = rater_answers(self.frame) if raters else None
        self.annotations = annotations

    def _boxes(self, frame) -> Prepared:
        """The agent boxes at ``size`` of the images of ``frame`` (what the decoy pools are made of), without
        reading their pixels."""
        from edd_sim.data.dataset import gt_detections

        n, boxes = len(frame), []
        for row in frame.to_dict("records"):
            det = self.detections[row["image_id"]] if self.detections is not None else gt_detections(row)
            boxes.append(resize_boxes(det.boxes, det.shape, self.size))
        counts = [len(b) for b in boxes]
        return Prepared(frame["image_id"].to_numpy(str), frame["domain"].to_numpy(str),
                        np.zeros((n, 3, 0, 0), np.uint8), np.zeros((n, 0, 0), bool),
                        np.concatenate(boxes) if boxes else np.zeros((0, 4), np.float32),
                        np.concatenate([[0], np.cumsum(counts)]).astype(np.int64), np.zeros((n, 4), np.float32))

    @staticmethod
    def collate(batch: list[dict]) -> dict:
        """Batch samples as a DataLoader's ``collate_fn`` (:func:`collate`): needed with ``annotations=True``."""
        return collate(batch)

    def __len__(self) -> int:
        return len(self._rows)

    def __getitem__(self, i: int) -> dict:
        row = self._rows[i]
        image, sil, boxes, robot, det = reduce_image(row, self.detections, self.size)
        sample = {"image_id": row["image_id"], "domain": row["domain"], "index": int(i),
                  "scores": torch.tensor([row[a] for a in ACTIONS], dtype=torch.float32)}
        expected = expected_scores(row)
        sample["expected"] = torch.from_numpy(expected) if expected is not None else torch.full((9,), float("nan"))
        if self.views == "full":
            pixels = torch.from_numpy(np.ascontiguousarray(image.transpose(2, 0, 1)))
        else:
            one = Prepared(np.array([row["image_id"]]), np.array([row["domain"]]), image.transpose(2, 0, 1)[None],
                           sil[None], boxes, np.array([0, len(boxes)], np.int64), robot[None])
            pixels = decompose(one, self.views, pools=self.pools, m=self.decoys, seed=seed_of(self.seed, "decoys"))[0]
        sample["image" if self.views == "full" else "views"] = self.transform(pixels) if self.transform else pixels
        if self.answers is not None:
            sample["rater_scores"] = torch.from_numpy(self.answers[row["image_id"]].scores)
        if self.annotations:
            masks = [resize_mask(m, self.size) for m in det.masks]
            sample["masks"] = torch.from_numpy(np.stack(masks) if masks else np.zeros((0, *self.size), bool))
            sample["boxes"] = torch.from_numpy(resize_boxes(det.boxes, det.shape, self.size))
            sample["classes"] = list(det.classes)
        return sample


def _strategies() -> list[str]:
    from edd_sim.views.decomposition import STRATEGIES

    return list(STRATEGIES)


def collate(batch: list[dict]) -> dict:
    """Batch EddDataset samples: tensors of one shape stacked, numbers as a tensor, anything else (strings,
    the per-image masks, boxes and classes of ``annotations=True``) as a list."""
    out = {}
    for key in batch[0]:
        values = [b[key] for b in batch]
        if isinstance(values[0], torch.Tensor) and all(v.shape == values[0].shape for v in values):
            out[key] = torch.stack(values)
        elif isinstance(values[0], int):
            out[key] = torch.tensor(values)
        else:
            out[key] = values
    return out


__all__ = ["EddDataset", "EddDataError", "collate", "DatasetError"]
