"""Decomposition strategies: what each view hides and keeps, decoys, resizing, caches."""

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))
from fixtures import write_fixture_dataset  # noqa: E402

from edd_sim.constants import MU_RGB  # noqa: E402
from edd_sim.data.dataset import gt_detections, load_dataset  # noqa: E402
from edd_sim.views.decomposition import (STRATEGIES, DecompositionError, box_mask, box_pools, cached_views,  # noqa: E402
                                   closeup_windows, decompose, decompose_image, draw_decoys, fit, prepare,
                                   resize_image)
from edd_sim.data.detections_io import load_detections, save_detections  # noqa: E402
from edd_sim.scene.frame import Detections  # noqa: E402

MU = torch.tensor(MU_RGB, dtype=torch.uint8).view(1, 3, 1, 1)


@pytest.fixture(scope="module")
def df(tmp_path_factory):
    root = write_fixture_dataset(tmp_path_factory.mktemp("data"), ("Home", "BigOffice-2"), 6, size=(72, 128), seed=3)
    return load_dataset(root)


@pytest.fixture(scope="module")
def prepared(df):
    return prepare(df, size=(72, 128))


def _is_mu(views):
    return (views == MU).all(1)


def test_bbox_hides_every_agent_pixel_and_social_keeps_only_agents(prepared):
    pools = box_pools(prepared, range(len(prepared)))
    views = decompose(prepared, "bbox", pools=pools)
    images = torch.from_numpy(prepared.images)
    sil = torch.from_numpy(prepared.silhouettes)
    assert views.shape == (len(prepared), 2, 3, 72, 128) and views.dtype == torch.uint8
    social, env = views[:, 0], views[:, 1]
    assert sil.any(), "fixture has agents"
    assert _is_mu(env)[sil].all(), "an agent pixel survives in the environmental view"
    assert (social == images).all(1)[sil].all(), "the social view changes an agent pixel"
    assert _is_mu(social)[~sil].all(), "a non-agent pixel survives in the social view"
    boxes = box_mask(torch.from_numpy(np.stack([np.pad(prepared.boxes[prepared.first[i]:prepared.first[i + 1]],
                                                       ((0, 8 - np.diff(prepared.first)[i]), (0, 0)))
                                                for i in range(len(prepared))])), 72, 128)
    assert _is_mu(env)[boxes].all(), "an agent box pixel survives in the environmental view"
    assert _is_mu(env).float().mean() > _is_mu(decompose(prepared, "silhouette")[:, 1]).float().mean()


def test_bbox_at_a_lower_resolution_still_hides_agents(df):
    small = prepare(df.iloc[:4], size=(36, 64))  # 2x area downscale of the 128x72 fixture
    views = decompose(small, "bbox", pools=box_pools(small, range(4)))
    sil = torch.from_numpy(small.silhouettes)
    assert _is_mu(views[:, 1])[sil].all() and _is_mu(views[:, 0])[~sil].all()
    images = torch.from_numpy(small.images)
    assert (views[:, 0] == images).all(1)[sil].all()
    # every full-resolution agent pixel lands on a hidden training pixel
    for i, (_, row) in enumerate(df.iloc[:4].iterrows()):
        ys, xs = np.nonzero(gt_detections(row).union_mask())
        assert small.silhouettes[i][ys // 2, xs // 2].all()


def test_silhouette_hides_silhouettes_only(prepared):
    views = decompose(prepared, "silhouette")
    images = torch.from_numpy(prepared.images)
    sil = torch.from_numpy(prepared.silhouettes)
    env = views[:, 1]
    assert _is_mu(env)[sil].all()
    assert (env == images).all(1)[~sil].all()


def test_nodec_and_closeup(prepared):
    images = torch.from_numpy(prepared.images)
    nodec = decompose(prepared, "nodec")
    assert nodec.shape[1] == 1 and torch.equal(nodec[:, 0], images)
    close = decompose(prepared, "closeup")
    assert close.shape[1] == 2 and torch.equal(close[:, 1], images)
    robot = torch.from_numpy(prepared.robot)
    windows = closeup_windows(robot, 72, width=128)
    centre = (robot[:, :2] + robot[:, 2:]) / 2
    assert ((windows[:, :2] <= centre) & (centre <= windows[:, 2:])).all()
    assert (windows[:, 0] >= 0).all() and (windows[:, 2] <= 128 + 1e-4).all() and (windows[:, 3] <= 72 + 1e-4).all()
    ratio = (windows[:, 2] - windows[:, 0]) / (windows[:, 3] - windows[:, 1])
    assert torch.allclose(ratio, torch.full_like(ratio, 128 / 72))
    nan = closeup_windows(torch.full((1, 4), float("nan")), 72, width=128)  # no robot: centred half-size window
    assert torch.allclose(nan, torch.tensor([[32.0, 18.0, 96.0, 54.0]]))


def test_decoys_are_seeded_and_come_from_the_pool(prepared):
    train = np.arange(0, len(prepared), 2)
    pools = box_pools(prepared, train)
    pool_rows = {d: {tuple(b) for b in p} for d, p in pools.items()}
    expected = {d: {tuple(b) for i in train if prepared.domains[i] == d
                    for b in prepared.boxes[prepared.first[i]:prepared.first[i + 1]]} for d in pools}
    assert pool_rows == expected
    a = draw_decoys(prepared.image_ids, prepared.domains, pools=pools, m=10, seed=1)
    b = draw_decoys(prepared.image_ids[::-1], prepared.domains[::-1], pools=pools, m=10, seed=1)[::-1]
    assert np.array_equal(a, b), "an image's decoys depend only on (seed, image id)"
    assert not np.array_equal(a, draw_decoys(prepared.image_ids, prepared.domains, pools=pools, m=10, seed=2))
    for i, d in enumerate(prepared.domains):
        assert all(tuple(box) in pool_rows[d] for box in a[i])
    views = decompose(prepared, "bbox", pools=pools, m=10, seed=1)
    decoy_mask = box_mask(torch.from_numpy(a), 72, 128)
    assert _is_mu(views[:, 1])[decoy_mask].all()
    assert np.all(draw_decoys(["x"], ["Nowhere"], pools=pools, m=10) == 0)
    with pytest.raises(DecompositionError, match="pools"):
        decompose(prepared, "bbox")


def test_box_mask_matches_a_loop():
    rng = np.random.default_rng(0)
    boxes = rng.uniform(0, 30, (3, 4, 4)).astype(np.float32)
    boxes[..., 2:] = boxes[..., :2] + rng.uniform(0, 10, (3, 4, 2))
    boxes[0, 3] = 0  # padding
    got = box_mask(torch.from_numpy(boxes), 20, 40).numpy()
    want = np.zeros((3, 20, 40), bool)
    for b in range(3):
        for x1, y1, x2, y2 in boxes[b]:
            want[b, int(np.floor(y1)):int(np.ceil(y2)), int(np.floor(x1)):int(np.ceil(x2))] = True
    np.testing.assert_array_equal(got, want)


def test_resize_keeps_aspect_ratio_and_letterboxes_with_mu():
    assert fit((1080, 1920)) == (144 / 1080, 144, 256, 0, 0)
    square = np.full((100, 100, 3), 7, np.uint8)
    out = resize_image(square, (144, 256))
    assert out.shape == (144, 256, 3)
    assert (out[:, :56] == MU_RGB).all() and (out[:, -56:] == MU_RGB).all() and (out[:, 56:200] == 7).all()


def test_detections_file_gives_the_same_views_as_gt(tmp_path, df):
    sub = df.iloc[:4]
    dets = {row["image_id"]: gt_detections(row) for _, row in sub.iterrows()}
    path = save_detections(tmp_path / "d.npz", dets, {"source": "gt"})
    a, b = prepare(sub, size=(72, 128)), prepare(sub, detections=load_detections(path), size=(72, 128))
    for name in STRATEGIES:
        pools = box_pools(a, range(4))
        assert torch.equal(decompose(a, name, pools=pools), decompose(b, name, pools=pools))
    missing = dict(dets)
    missing.pop(sub["image_id"].iloc[2])
    with pytest.raises(DecompositionError, match="no entry in the Detections file: Pepper_Home_2"):
        prepare(sub, detections=missing)


def test_decompose_image_and_view_cache(tmp_path, df, prepared):
    row = df.iloc[0]
    import cv2

    rgb = cv2.imread(row["image_path"])[..., ::-1]
    views = decompose_image(rgb, gt_detections(row), strategy="bbox", pool=np.zeros((0, 4), np.float32),
                            size=(72, 128), image_id=row["image_id"], domain="Home")
    assert views.shape == (2, 72, 128, 3)
    first, key = cached_views(prepared, "silhouette", path=tmp_path / "v.npy", key="k")
    stamp = (tmp_path / "v.npy").stat().st_mtime_ns
    again, same = cached_views(prepared, "silhouette", path=tmp_path / "v.npy", key="k")
    assert torch.equal(first, again) and (tmp_path / "v.json").exists()
    assert same == key and (tmp_path / "v.npy").stat().st_mtime_ns == stamp  # reused, not rewritten


def test_empty_detections_leave_the_image(prepared):
    det = Detections.empty(72, 128)
    rgb = prepared.images[0].transpose(1, 2, 0)
    views = decompose_image(rgb, det, strategy="bbox", pool=None, size=(72, 128))
    assert (views[0] == MU_RGB).all() and (views[1] == rgb).all()


def test_given_decoys_give_the_views_of_the_drawn_ones(df, prepared):
    pools = box_pools(prepared, range(len(prepared)))
    drawn = draw_decoys(prepared.image_ids, prepared.domains, pools=pools, m=10, seed=42)
    assert torch.equal(decompose(prepared, "bbox", pools=pools, decoys=drawn), decompose(prepared, "bbox", pools=pools))
    assert not torch.equal(decompose(prepared, "bbox", decoys=np.zeros_like(drawn)),
                           decompose(prepared, "bbox", pools=pools))
    row = df.iloc[0]
    rgb, det = prepared.images[0].transpose(1, 2, 0), gt_detections(row)
    pool, domain = pools[row["domain"]], row["domain"]
    want = decompose_image(rgb, det, strategy="bbox", pool=pool, domain=domain, image_id=row["image_id"],
                           size=(72, 128))
    got = decompose_image(rgb, det, strategy="bbox", pool=pool, domain=domain, image_id=row["image_id"],
                          size=(72, 128), decoys=drawn[0])
    np.testing.assert_array_equal(got, want)
