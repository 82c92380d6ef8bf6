"""learners.torch_data.EddDataset on a sequence ``generate`` wrote: the learners' own views, folds and
labels, through torch's DataLoader with worker processes."""

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from edd_sim.constants import ACTIONS
from edd_sim.data.dataset import load_dataset
from learners.torch_data import EddDataError, EddDataset, collate
from tests.conftest import RENDERED_DOMAINS
from tests.fixtures import tiny_run_config

SIZE = (36, 64)


def test_bbox_views_are_the_learners_view_cache(rendered_sequence, tmp_path):
    from learners.protocol import load_inputs, make_folds
    from learners.runner import _prepare_views, prepared_images

    cfg = tiny_run_config(rendered_sequence, domains=RENDERED_DOMAINS, size=SIZE, cache=str(tmp_path))
    df, order, detections = load_inputs(cfg)
    prepared, key = prepared_images(cfg, df, detections=detections, cache=tmp_path)
    folds = make_folds(df["domain"].to_numpy(), folds=cfg.folds, val_fraction=cfg.val_fraction, seed=cfg.seed)
    for k in range(cfg.folds):
        views, _ = _prepare_views(cfg, folds[k], k, tmp_path, prepared, key)
        for split in ("train", "val", "test"):
            ds = EddDataset(rendered_sequence, domains=order, fold=k, folds=cfg.folds, split=split, views="bbox",
                            size=SIZE)
            assert list(ds.frame["image_id"]) == list(df["image_id"].to_numpy()[folds[k][split]])
            got = torch.stack([ds[i]["views"] for i in range(len(ds))])
            assert got.dtype == torch.uint8 and got.shape[1:] == (2, 3, *SIZE)
            assert torch.equal(got, views[folds[k][split]])
    assert not torch.equal(views[:, 0], views[:, 1])  # the two views differ (the check above can fail)


def test_samples_carry_labels_masks_and_expected_scores(rendered_sequence):
    table = load_dataset(rendered_sequence)
    ds = EddDataset(rendered_sequence, size=SIZE, raters=True, annotations=True)
    assert len(ds) == len(table) == 12
    for i in (0, 7):
        sample, row = ds[i], table.iloc[i]
        assert sample["image"].shape == (3, *SIZE) and sample["image"].dtype == torch.uint8
        assert sample["image_id"] == row["image_id"] and sample["domain"] == row["domain"]
        np.testing.assert_allclose(sample["scores"].numpy(), row[list(ACTIONS)].to_numpy(float), rtol=0, atol=1e-6)
        assert sample["rater_scores"].shape == (3, 9)
        torch.testing.assert_close(sample["rater_scores"].mean(0), sample["scores"])
        assert torch.isfinite(sample["expected"]).all() and ((sample["expected"] >= 1) & (sample["expected"] <= 5)).all()
        k = len(sample["classes"])
        assert k and sample["masks"].shape == (k, *SIZE) and sample["boxes"].shape == (k, 4)
        assert "robot" in sample["classes"] and sample["masks"].any(dim=(1, 2)).all()


def test_dataloader_with_two_workers_is_deterministic(rendered_sequence):
    ds = EddDataset(rendered_sequence, domains=["MeetingRoom"], fold=0, folds=2, split="train", views="bbox",
                    size=SIZE, annotations=True)
    batches = []
    for workers in (0, 2):
        loader = DataLoader(ds, batch_size=3, num_workers=workers, collate_fn=collate)
        batches.append([b for b in loader])
    assert len(batches[0]) == len(batches[1]) == int(np.ceil(len(ds) / 3))
    for a, b in zip(*batches):
        assert torch.equal(a["views"], b["views"]) and torch.equal(a["scores"], b["scores"])
        assert a["image_id"] == b["image_id"] and a["domain"] == ["MeetingRoom"] * len(a["domain"])
        assert all(torch.equal(x, y) for x, y in zip(a["masks"], b["masks"]))


def test_transform_and_the_default_collate(rendered_sequence):
    ds = EddDataset(rendered_sequence, size=SIZE, transform=lambda x: x.float() / 255)
    batch = next(iter(DataLoader(ds, batch_size=4, num_workers=0)))
    assert batch["image"].dtype == torch.float32 and batch["image"].shape == (4, 3, *SIZE)
    assert float(batch["image"].max()) <= 1.0


@pytest.mark.parametrize("kwargs, match", [
    ({"views": "crop"}, "views 'crop': expected full or a decomposition strategy"),
    ({"split": "test"}, "split 'test' needs a fold"),
    ({"split": "holdout"}, "split 'holdout'"),
    ({"split": "test", "fold": 5}, "fold 5: expected an integer from 0 to 4"),
    ({"split": "test", "fold": 0, "folds": 7}, "folds=7: domain '(Home|MeetingRoom)' has only 6 image"),
])
def test_bad_arguments_are_one_line_errors(rendered_sequence, kwargs, match):
    with pytest.raises(EddDataError, match=match):
        EddDataset(rendered_sequence, **kwargs)
