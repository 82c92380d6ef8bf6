"""What one image of a dataset carries beyond :func:`edd_sim.data.dataset.load_dataset`'s row: each rater's
answers, and for rendered data the noise-free expected scores and the instance masks.

Shared by the PyTorch dataset (:mod:`learners.torch_data`) and the exporters (:mod:`edd_sim.data.export`), so
that every consumer reads the same values from the same files.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import numpy as np
import pandas as pd

from edd_sim.constants import ACTIONS
from edd_sim.data.dataset import RATER_COLUMN, DatasetError, read_scene


class Answers(NamedTuple):
    """The raters of one image and their answers, in the annotation files' row order."""

    raters: list[str]  # the Rater column, or "0", "1", ... where a file has none
    scores: np.ndarray  # float32 R x 9 (1-5), columns in ACTIONS order


def rater_answers(df: pd.DataFrame) -> dict[str, Answers]:
    """image_id -> :class:`Answers` for every row of ``df`` (rows of ``load_dataset``), read from the
    ``Annotations/*.csv`` beside each image folder (the files ``load_dataset`` averaged)."""
    folders = sorted({Path(p).parent.parent for p in df["image_path"]})
    wanted = set(df["image_id"])
    found: dict[str, tuple[list, list]] = {}
    for folder in folders:
        for csv in sorted(p for p in (folder / "Annotations").glob("*.csv") if not p.name.startswith(".")):
            table = pd.read_csv(csv, dtype={"IMAGE_ID": str, RATER_COLUMN: str})
            table.columns = [str(c).strip() for c in table.columns]
            table["IMAGE_ID"] = table["IMAGE_ID"].str.strip()
            table = table[table["IMAGE_ID"].isin(wanted)]
            scores = table[list(ACTIONS)].to_numpy(np.float32)
            raters = table[RATER_COLUMN] if RATER_COLUMN in table.columns else pd.Series([None] * len(table))
            for image_id, rater, row in zip(table["IMAGE_ID"], raters, scores):
                names, rows = found.setdefault(image_id, ([], []))
                names.append(str(len(names)) if rater is None or pd.isna(rater) else str(rater))
                rows.append(row)
    missing = wanted - set(found)
    if missing:
        raise DatasetError(f"no annotation rows for {sorted(missing)[:3]} in the Annotations/ folders of the dataset")
    return {i: Answers(names, np.stack(rows).astype(np.float32)) for i, (names, rows) in found.items()}


def expected_scores(row) -> np.ndarray | None:
    """The noise-free expected scores (float32 9, 1-5) of a rendered image from its scene sidecar (the
    expectation of the label under the simulated raters); None for real data or a sidecar without them."""
    if not row.get("scene_path"):
        return None
    expected = read_scene(row["scene_path"]).get("expected")
    if not isinstance(expected, dict) or not all(a in expected for a in ACTIONS):
        return None
    return np.array([expected[a] for a in ACTIONS], np.float32)
