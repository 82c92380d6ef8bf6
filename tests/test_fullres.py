"""The fast full-resolution path gives the same views as OpenCV's area resizing did (issue 14)."""

import cv2
import numpy as np
import pytest
import torch

from edd_sim.views.area import any_area, axis_plan, exact, resize_area
from edd_sim.constants import MU_RGB
from edd_sim.views.decomposition import (STRATEGIES, Prepared, decompose, fit, resize_detections, resize_image,
                                   single_threaded)
from edd_sim.scene.frame import Detections


def _cv2_image(rgb, size):
    """Today's resize_image before issue 14: cv2.INTER_AREA, letterboxed with mu."""
    _, nh, nw, top, left = fit(rgb.shape[:2], size)
    out = np.empty((*size, 3), np.uint8)
    out[:] = MU_RGB
    out[top:top + nh, left:left + nw] = cv2.resize(rgb, (nw, nh), interpolation=cv2.INTER_AREA)
    return out


def _cv2_silhouette(det, size):
    """Today's union at the training size: the full-resolution union, float32 INTER_AREA, > 0."""
    _, nh, nw, top, left = fit(det.shape, size)
    sil = np.zeros(size, bool)
    sil[top:top + nh, left:left + nw] = cv2.resize(det.masks.any(0).astype(np.float32), (nw, nh),
                                                   interpolation=cv2.INTER_AREA) > 0
    return sil


@pytest.fixture(scope="module")
def frames():
    """Two scenes rendered at 1920x1080 (a crowded meeting room and a home with a pet)."""
    from edd_sim.scene.render import Renderer
    from edd_sim.scene.sampling import sample_scene, scene_seed
    from edd_sim.scene.spec import get_spec

    renderer = Renderer(1920, 1080)
    out = []
    for domain, i in (("MeetingRoom", 0), ("Home", 1)):
        frame = renderer.render(sample_scene(get_spec(domain), scene_seed(0, domain, i)))
        kinds = {k: info.kind for k, info in frame.table.items()}
        out.append((frame.rgb, Detections.from_instances(frame.instances, kinds)))
    return out


@pytest.mark.parametrize("size", [(144, 256), (72, 128), (108, 192), (150, 256), (144, 300)])
def test_rendered_1080p_images_and_masks_match_opencv(frames, size):
    for rgb, det in frames:
        assert len(det) >= 2
        assert np.array_equal(resize_image(rgb, size), _cv2_image(rgb, size))
        assert np.array_equal(resize_image(np.ascontiguousarray(rgb[..., ::-1])[..., ::-1], size),
                              _cv2_image(rgb, size)), "a channel-reversed view (BGR decoded) resizes alike"
        assert np.array_equal(resize_detections(det, size)[0], _cv2_silhouette(det, size))


def test_views_of_every_strategy_are_todays(frames):
    size = (144, 256)
    ids, images, sils, boxes, robots = [], [], [], [], []
    today = []
    for n, (rgb, det) in enumerate(frames):
        sil, b, robot = resize_detections(det, size)
        ids.append(f"img{n}")
        images.append(resize_image(rgb, size).transpose(2, 0, 1))
        sils.append(sil)
        boxes.append(b)
        robots.append(robot)
        today.append((_cv2_image(rgb, size).transpose(2, 0, 1), _cv2_silhouette(det, size)))
    first = np.concatenate([[0], np.cumsum([len(b) for b in boxes])])
    fast = Prepared(np.array(ids), np.array(["Home"] * 2), np.stack(images), np.stack(sils), np.concatenate(boxes),
                    first, np.stack(robots))
    old = Prepared(fast.image_ids, fast.domains, np.stack([t[0] for t in today]), np.stack([t[1] for t in today]),
                   fast.boxes, first, fast.robot)
    pools = {"Home": fast.boxes}
    for name in STRATEGIES:
        assert torch.equal(decompose(fast, name, pools=pools), decompose(old, name, pools=pools)), name


def test_random_sizes_match_opencv():
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(400):
        h, w = (int(v) for v in rng.integers(8, 500, 2))
        nh, nw = int(rng.integers(1, h + 1)), int(rng.integers(1, w + 1))
        image = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
        mask = rng.random((h, w)) > 0.995
        assert np.array_equal(resize_area(image, (nh, nw)), cv2.resize(image, (nw, nh), interpolation=cv2.INTER_AREA))
        assert np.array_equal(any_area(mask, (nh, nw)),
                              cv2.resize(mask.astype(np.float32), (nw, nh), interpolation=cv2.INTER_AREA) > 0)
        checked += exact((h, w), (nh, nw))
    assert checked >= 20, "too few sizes took the integer path"


def test_integer_path_is_taken_for_the_papers_sizes():
    assert exact((1080, 1920), (144, 256)) and exact((1080, 1920), (72, 128))
    assert (axis_plan(1080, 144).p, axis_plan(1080, 144).q) == (15, 2)
    assert not exact((100, 100), (50, 50)), "an even denominator can tie: OpenCV decides"
    assert not exact((10, 10), (20, 20)), "upscaling is OpenCV's"


def test_union_mask_ors_words_like_any():
    rng = np.random.default_rng(1)
    masks = rng.random((4, 24, 40)) > 0.9
    det = Detections(["human"] * 4, np.zeros((4, 4), np.float32), masks, np.ones(4, np.float32))
    assert np.array_equal(det.union_mask(), masks.any(0))
    odd = Detections(["human"] * 4, np.zeros((4, 4), np.float32), masks[:, :, :37], np.ones(4, np.float32))
    assert np.array_equal(odd.union_mask(), masks[:, :, :37].any(0))


def test_single_threaded_restores_the_thread_count():
    before = torch.get_num_threads()
    with single_threaded():
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == before


def test_numpy_views_of_one_image_equal_the_torch_strategies(frames):
    from edd_sim.views import decomposition as D
    rng = np.random.default_rng(2)
    for rgb, det in frames:
        pool = np.concatenate([D.resize_detections(det, (144, 256))[1],
                               rng.uniform(0, 140, (6, 4)).astype(np.float32).cumsum(1) % 256])
        for name in ("bbox", "silhouette", "nodec"):
            fast = D.decompose_image(rgb, det, strategy=name, pool=pool, domain="Home", image_id="x1")
            sil, boxes, robot = D.resize_detections(det, (144, 256))
            prepared = Prepared(np.array(["x1"]), np.array(["Home"]), D.resize_image(rgb).transpose(2, 0, 1)[None],
                                sil[None], boxes, np.array([0, len(boxes)]), robot[None])
            slow = D.decompose(prepared, name, pools={"Home": pool})[0].permute(0, 2, 3, 1).numpy()
            assert np.array_equal(fast, slow), name


def test_axis_plan_weights_sum_to_the_block():
    for n, m in ((1080, 144), (1917, 256), (7, 3), (10, 10)):
        plan = axis_plan(n, m)
        per_target = [sum(w[j] * (stop - start) for start, stop, w in plan.runs) for j in range(plan.q)]
        assert per_target == [plan.p] * plan.q, (n, m)
