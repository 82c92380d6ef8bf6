"""Segmentation sources, corruption models and mask quality (issue 5), on synthetic instance maps."""

from __future__ import annotations

import importlib.util
import os
from types import SimpleNamespace

import numpy as np
import pytest

from edd_sim.scene.frame import Detections
from edd_sim.segmentation import (CORRUPTIONS, CorruptedSource, SourceContext, apply_corruptions, build_source,
                                  corrupt, make_source, mask_iou_matrix, mask_quality, parse_corruption,
                                  severity_table, severity_table_markdown)
from edd_sim.segmentation import corruptions as corr
from edd_sim.segmentation import grounded_sam as gs
from edd_sim.segmentation.quality import error_counts, pq_states
from edd_sim.segmentation.sources import detections_from_boxes, detections_from_semantic

H, W = 144, 256
KINDS = ("adult", "child", "dog", "cat", "robot")


def disk_map(h, w, centres, radius):
    yy, xx = np.mgrid[:h, :w]
    inst = np.zeros((h, w), np.int32)
    for k, (cy, cx) in enumerate(centres, 1):
        inst[(yy - cy) ** 2 + (xx - cx) ** 2 <= radius ** 2] = k
    return inst


def disks(h=H, w=W, radius_frac=20 / 144):
    """Three separated disks (radius 20 px at 144) of three classes, scaled to h x w."""
    s = h / 144
    inst = disk_map(h, w, [(72 * s, 50 * s), (72 * s, 128 * s), (72 * s, 200 * s)], radius_frac * h)
    return Detections.from_instances(inst, {1: "adult", 2: "dog", 3: "robot"})


def blob_scene(seed, h=H, w=W, n=6):
    """``n`` non-overlapping ellipse agents of random kinds (rejection sampled), as GT Detections."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[:h, :w]
    inst = np.zeros((h, w), np.int32)
    kinds, k = {}, 0
    while k < n:
        ry, rx = rng.uniform(10, 22), rng.uniform(5, 12)
        cy, cx = rng.uniform(ry + 1, h - ry - 1), rng.uniform(rx + 1, w - rx - 1)
        m = ((yy - cy) / ry) ** 2 + ((xx - cx) / rx) ** 2 <= 1
        if (inst[m] == 0).all() and not (np.pad(inst, 3)[3:-3, 3:-3][m] != 0).any():
            k += 1
            inst[m] = k
            kinds[k] = KINDS[rng.integers(len(KINDS))]
    return Detections.from_instances(inst, kinds), inst, kinds


@pytest.fixture(scope="module")
def scenes():
    return [blob_scene(i)[0] for i in range(60)]  # 360 agents


def same(a: Detections, b: Detections) -> bool:
    return (a.classes == b.classes and np.array_equal(a.masks, b.masks) and np.array_equal(a.boxes, b.boxes)
            and np.array_equal(a.scores, b.scores))


def iou(a, b):
    return float(mask_iou_matrix(a[None], b[None])[0, 0])


# --- corruption mechanics -------------------------------------------------------------------------


@pytest.mark.parametrize("name", list(CORRUPTIONS))
def test_severity_zero_is_identity_and_seeded(name):
    gt = blob_scene(1)[0]
    rgb = np.random.default_rng(0).integers(0, 255, (H, W, 3), dtype=np.uint8)
    assert same(corrupt(gt, f"{name}:0", seed=5, image_id="a", rgb=rgb), gt)
    for sev in range(1, 6):
        a = corrupt(gt, f"{name}:{sev}", seed=5, image_id="a", rgb=rgb)
        b = corrupt(gt, f"{name}:{sev}", seed=5, image_id="a", rgb=rgb)
        assert same(a, b), f"{name}:{sev} not reproducible"
        assert a.shape == gt.shape and a.masks.dtype == bool and a.boxes.dtype == np.float32
    empty = corrupt(Detections.empty(H, W), f"{name}:5", rgb=rgb)  # no agents: nothing breaks
    assert empty.shape == (H, W) and (name == "spurious" or len(empty) == 0)


def test_seed_and_image_change_the_draws(scenes):
    a = [len(corrupt(g, "missed:3", seed=0, image_id=str(i))) for i, g in enumerate(scenes)]
    b = [len(corrupt(g, "missed:3", seed=1, image_id=str(i))) for i, g in enumerate(scenes)]
    c = [len(corrupt(g, "missed:3", seed=0, image_id=f"x{i}")) for i, g in enumerate(scenes)]
    assert a != b and a != c


def test_missed_rate(scenes):
    n = sum(len(g) for g in scenes)
    prev = None
    for sev, p in enumerate(CORRUPTIONS["missed"].levels, 1):
        kept = [corrupt(g, f"missed:{sev}", image_id=str(i)) for i, g in enumerate(scenes)]
        rate = 1 - sum(len(k) for k in kept) / n
        assert abs(rate - p) < 0.07, (sev, rate, p)
        # common random numbers: what is missed at a severity is missed at every higher one
        counts = [len(k) for k in kept]
        if prev is not None:
            assert all(c <= q for c, q in zip(counts, prev))
        prev = counts


def test_confuse_rate_and_swaps(scenes):
    n = sum(len(g) for g in scenes)
    for sev, p in enumerate(CORRUPTIONS["confuse"].levels, 1):
        swapped = 0
        for i, g in enumerate(scenes):
            c = corrupt(g, f"confuse:{sev}", image_id=str(i))
            assert np.array_equal(c.masks, g.masks)
            for a, b in zip(g.classes, c.classes):
                assert b in (a, corr.SWAP[a])
                swapped += a != b
        assert abs(swapped / n - p) < 0.06, (sev, swapped / n, p)


def test_split_rate_and_parts(scenes):
    n = sum(len(g) for g in scenes)
    for sev, (p, parts) in enumerate(CORRUPTIONS["split"].levels, 1):
        split = 0
        for i, g in enumerate(scenes):
            c = corrupt(g, f"split:{sev}", image_id=str(i))
            assert np.array_equal(c.union_mask(), g.union_mask())
            split += (len(c) - len(g)) // (parts - 1)
            # each part lies on one agent and the parts of an agent have about equal areas
            inter = (c.masks.reshape(len(c), -1).astype(int) @ g.masks.reshape(len(g), -1).T.astype(int))
            assert ((inter > 0).sum(1) == 1).all()
            for j in range(len(g)):
                areas = inter[:, j][inter[:, j] > 0]
                assert areas.max() - areas.min() <= 0.1 * areas.sum() + 2
        assert abs(split / n - p) < 0.08, (sev, split / n, p)


def test_erode_dilate_move_boundary_by_documented_pixels_at_both_resolutions():
    for h, w in [(H, W), (1080, 1920)]:
        gt = disks(h, w)
        radius = 20 * h / 144
        for sev in range(1, 6):
            r = CORRUPTIONS["erode"].value(sev, h)
            e = corrupt(gt, f"erode:{sev}")
            want = ((radius - r) / radius) ** 2
            assert all(abs(iou(a, b) - want) < 0.03 for a, b in zip(gt.masks, e.masks)), (h, sev)
            assert not any((b & ~a).any() for a, b in zip(gt.masks, e.masks))  # inside the original
            r = CORRUPTIONS["dilate"].value(sev, h)
            d = corrupt(gt, f"dilate:{sev}")
            want = (radius / (radius + r)) ** 2
            assert all(abs(iou(a, b) - want) < 0.03 for a, b in zip(gt.masks, d.masks)), (h, sev)
            assert not any((a & ~b).any() for a, b in zip(gt.masks, d.masks))  # contains the original


def test_erode_drops_masks_that_vanish():
    inst = np.zeros((H, W), np.int32)
    inst[10:13, 10:40] = 1  # 3 px thick
    inst[50:90, 50:90] = 2
    e = corrupt(Detections.from_instances(inst, {1: "cat", 2: "adult"}), "erode:2")
    assert e.classes == ["human"]


def test_jitter_displacement_within_amplitude():
    for h, w in [(H, W), (1080, 1920)]:
        gt = disks(h, w)
        prev = 1.0
        for sev in range(1, 6):
            a = CORRUPTIONS["jitter"].value(sev, h)
            j = corrupt(gt, f"jitter:{sev}", image_id="j")
            ious = []
            for m, n in zip(gt.masks, j.masks):
                changed = m ^ n
                signed = np.where(m, corr._dist_in(m) - 0.5, 0.5 - corr._dist_out(m))
                assert np.abs(signed[changed]).max() <= a + 0.75, (h, sev)
                ious.append(iou(m, n))
            # mean |displacement| ~ 0.6 a: changed area / perimeter
            moved = sum((m ^ n).sum() for m, n in zip(gt.masks, j.masks)) / (3 * 2 * np.pi * 20 * h / 144)
            assert 0.35 * a < moved < 0.85 * a, (h, sev, moved / a)
            assert np.mean(ious) < prev
            prev = np.mean(ious)


def test_holes_remove_documented_fraction():
    for h, w in [(H, W), (1080, 1920)]:
        gt = disks(h, w)
        for sev, f in enumerate(CORRUPTIONS["holes"].levels, 1):
            c = corrupt(gt, f"holes:{sev}", image_id="h")
            for m, n in zip(gt.masks, c.masks):
                assert not (n & ~m).any()
                assert abs(1 - n.sum() / m.sum() - f) < 0.01


def test_box_jitter_and_scale_have_documented_spread(scenes):
    for sev, s in enumerate(CORRUPTIONS["box"].levels, 1):
        shift, scale = [], []
        for i, g in enumerate(scenes):
            c = corrupt(g, f"box:{sev}", image_id=str(i))
            assert len(c) == len(g)
            bw, bh = g.boxes[:, 2] - g.boxes[:, 0], g.boxes[:, 3] - g.boxes[:, 1]
            shift += list(((c.boxes[:, 0] + c.boxes[:, 2]) - (g.boxes[:, 0] + g.boxes[:, 2])) / 2 / bw)
            scale += list(np.log((c.boxes[:, 3] - c.boxes[:, 1]) / bh))
            # the mask moved with its box
            tight = corr.boxes_from_masks(c.masks)
            assert np.abs(tight - c.boxes).max() <= 2 + 0.5 * s * bh.max()
        assert abs(np.std(shift) / s - 1) < 0.2, (sev, np.std(shift), s)
        assert abs(np.std(scale) / s - 1) < 0.2, (sev, np.std(scale), s)


def test_merge_exactly_the_pairs_within_the_gap():
    # pairs of 12 x 30 px rectangles separated by 0, 2, 5, 10 and 20 px of background, rows 16 px apart
    gaps = (0, 2, 5, 10, 20)
    inst = np.zeros((H, W), np.int32)
    kinds = {}
    x = 2
    for i, gap in enumerate(gaps):
        a, b = 2 * i + 1, 2 * i + 2
        y = 2 + 28 * i
        inst[y:y + 12, x:x + 30] = a
        inst[y:y + 12, x + 30 + gap:x + 60 + gap] = b
        kinds[a], kinds[b] = "adult", "dog"
    gt = Detections.from_instances(inst, kinds)
    for sev, g in enumerate(CORRUPTIONS["merge"].levels, 1):
        m = corrupt(gt, f"merge:{sev}")
        merged = sum(gap <= g for gap in gaps)
        assert len(m) == len(gt) - merged, (sev, g, len(m))
        assert m.classes.count("human") == len(gaps)  # a merged pair keeps the larger's class (ties: first)
    assert corr.mask_gap(gt.masks[0], gt.masks[1]) == 0
    assert corr.mask_gap(gt.masks[4], gt.masks[5]) == 5


def test_spurious_rate_and_placement():
    rgb = np.full((H, W, 3), 128, np.uint8)
    rgb[:, W // 2:] = np.random.default_rng(0).integers(0, 255, (H, W - W // 2, 3), dtype=np.uint8)  # textured half
    gt, _, _ = blob_scene(3, n=3)
    for sev, lam in enumerate(CORRUPTIONS["spurious"].levels, 1):
        added, right, total = 0, 0, 0
        for i in range(100):
            c = corrupt(gt, f"spurious:{sev}", image_id=str(i), rgb=rgb)
            new = c.masks[len(gt):]
            added += len(new)
            assert not (new & gt.union_mask()).any(), "a spurious agent overlaps a real one"
            right += new[:, :, W // 2:].sum()
            total += new.sum()
        assert abs(added / 100 - lam) < 4 * np.sqrt(lam / 100) + 0.05, (sev, added / 100, lam)
        assert right / total > 0.7  # drawn where there are edges
    assert set(c.classes[len(gt):]) <= {"human", "robot", "dog", "cat"}


def test_compose_and_source_wrapper():
    gt, inst, kinds = blob_scene(4)
    ctx = SourceContext(image_id="Home_4", instances=inst, kinds=kinds)
    src = build_source("gt", corruptions=["missed:3", "erode:1"], seed=2)
    assert isinstance(src, CorruptedSource) and src.name == "gt+missed:3+erode:1"
    d = src.describe()
    assert d["settings"]["corruptions"] == ["missed:3", "erode:1"] and d["settings"]["seed"] == 2
    rgb = np.zeros((H, W, 3), np.uint8)
    out = src(rgb, ctx)
    assert same(out, apply_corruptions(gt, ["missed:3", "erode:1"], seed=2, image_id="Home_4", rgb=rgb))
    # a corruption's draws do not depend on what ran before it
    alone = corrupt(gt, "confuse:5", seed=2, image_id="Home_4")
    after = apply_corruptions(gt, ["holes:2", "confuse:5"], seed=2, image_id="Home_4")
    assert alone.classes == after.classes


def test_parse_corruption_errors():
    assert str(parse_corruption(" missed:3 ")) == "missed:3"
    for bad, words in [("missed", "KIND:SEVERITY"), ("nope:2", "unknown kind"), ("erode:x", "integer"),
                       ("erode:6", "0-5"), ("erode:-1", "0-5")]:
        with pytest.raises(ValueError, match=words):
            parse_corruption(bad)


def test_severity_table_matches_docstring():
    rows = severity_table()
    assert [r["corruption"] for r in rows] == list(CORRUPTIONS)
    assert all(set(r) >= {"1", "2", "3", "4", "5"} for r in rows)
    assert severity_table_markdown() in corr.__doc__
    assert dict((r["corruption"], r["1"]) for r in rows)["erode"] == "1 (7.5)"


# --- sources --------------------------------------------------------------------------------------


def test_gt_source():
    gt, inst, kinds = blob_scene(5)
    src = make_source("gt")
    out = src(np.zeros((H, W, 3), np.uint8), SourceContext(instances=inst, kinds=kinds))
    assert same(out, gt) and src.describe()["source"] == "gt"
    with pytest.raises(ValueError, match="instance map"):
        src(np.zeros((H, W, 3), np.uint8), SourceContext())
    with pytest.raises(ValueError, match="unknown segmentation source"):
        make_source("nope")


def test_hog_source_types():
    src = make_source("hog")
    rgb = np.random.default_rng(0).integers(0, 255, (H, W, 3), dtype=np.uint8)
    rgb[40:130, 110:140] = 30  # a dark upright figure
    out = src(rgb)
    assert isinstance(out, Detections) and out.shape == (H, W) and set(out.classes) <= {"human"}
    assert (out.boxes[:, [0, 2]] <= W).all() and (out.boxes[:, [1, 3]] <= H).all()
    assert src.describe()["settings"]["work_height"] == 432


def test_detections_from_boxes_nms_and_silhouettes():
    boxes = np.array([[10, 10, 50, 100], [12, 12, 52, 102], [100, 20, 130, 90], [240, 100, 300, 200]], np.float32)
    d = detections_from_boxes(boxes, np.array([0.9, 0.8, 0.7, 0.6]), shape=(H, W))
    assert len(d) == 3 and list(d.scores) == pytest.approx([0.9, 0.7, 0.6])
    assert d.boxes[2].tolist() == [240, 100, 256, 144]  # clipped
    assert d.masks[0].sum() == 40 * 90 and d.masks[0][10:100, 10:50].all()


def test_semantic_mask_split_into_instances_touching_merge():
    prob = np.zeros((H, W), np.float32)
    prob[20:80, 20:40] = 0.9
    prob[20:80, 40:60] = 0.8  # touching the first: one instance
    prob[20:80, 150:170] = 0.7
    prob[0:2, 250:252] = 0.9  # too small
    d = detections_from_semantic(prob)
    assert d.classes == ["human", "human"]
    assert d.masks[0].sum() == 60 * 40 and d.scores[0] == pytest.approx(0.85)


@pytest.mark.skipif(importlib.util.find_spec("mediapipe") is None,
                    reason="mediapipe not installed (optional: pip install --no-deps mediapipe==0.10.21 ...)")
def test_mediapipe_source_types():
    src = make_source("mediapipe")
    try:
        out = src(np.random.default_rng(0).integers(0, 255, (H, W, 3), dtype=np.uint8))
    finally:
        src.close()
    assert isinstance(out, Detections) and out.shape == (H, W) and set(out.classes) <= {"human"}
    assert src.describe()["version"].startswith("mediapipe-")


def test_mediapipe_missing_message(monkeypatch):
    import builtins

    real = builtins.__import__

    def fake(name, *args, **kwargs):
        if name == "mediapipe":
            raise ImportError("No module named 'mediapipe'")
        return real(name, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", fake)
    with pytest.raises(ImportError, match="pip install --no-deps mediapipe==0.10.21"):
        make_source("mediapipe")


def fake_grounded_sam():
    """What autodistill's GroundedSAM.predict returns: supervision Detections fields."""
    masks = np.zeros((5, H, W), bool)
    masks[0, 20:80, 20:50] = True  # human prompt
    masks[1, 21:80, 20:50] = True  # same person found by the "robot" prompt, less confident
    masks[2, 30:60, 150:190] = True  # dog
    masks[3, 90:120, 200:230] = True  # below threshold
    masks[4, 90:120, 60:90] = True  # unknown prompt id
    xyxy = np.array([[20, 20, 50, 80], [20, 21, 50, 80], [150, 30, 190, 60], [200, 90, 230, 120], [60, 90, 90, 120]])
    return SimpleNamespace(xyxy=xyxy.astype(np.float32), mask=masks, confidence=np.array([0.8, 0.5, 0.6, 0.2, 0.9]),
                           class_id=np.array([0, 1, 2, 0, 7]))


def test_grounded_sam_conversion():
    assert list(gs.PAPER_PROMPTS.items()) == [("human . child . person", "human"), ("robot", "robot"),
                                              ("dog", "dog")]
    d = gs.from_supervision(fake_grounded_sam(), (H, W))
    assert d.classes == ["human", "dog"] and d.scores.tolist() == pytest.approx([0.8, 0.6])
    assert d.boxes.tolist() == [[20, 20, 50, 80], [150, 30, 190, 60]]
    # without deduplication both prompts' copies of the person stay
    assert len(gs.from_supervision(fake_grounded_sam(), (H, W), nms_iou=1.0)) == 3
    # without masks (boxes only) the boxes become silhouettes
    f = fake_grounded_sam()
    f.mask = None
    d = gs.from_supervision(f, (H, W))
    assert d.masks[0].sum() == 30 * 60
    assert len(gs.convert_grounded_sam(np.zeros((0, 4)), None, confidence=None, class_id=None, shape=(H, W))) == 0


def test_grounded_sam_missing_weights_message(tmp_path, monkeypatch):
    monkeypatch.setenv("HOME", str(tmp_path))
    root = tmp_path / ".cache" / "autodistill"
    msg = gs.grounded_sam_requirements()
    for rel, url, _ in gs.WEIGHTS:
        assert str(root / rel) in msg and url in msg
    assert "sam_vit_h_4b8939.pth" in msg and "groundingdino_swint_ogc.pth" in msg
    with pytest.raises(RuntimeError) as err:
        make_source("grounded-sam")
    assert str(err.value) == msg
    # weights present: only the packages (if any) are asked for
    for rel, _, _ in gs.WEIGHTS:
        (root / rel).parent.mkdir(parents=True, exist_ok=True)
        (root / rel).write_bytes(b"x")
    assert gs.missing_weights() == []
    msg = gs.grounded_sam_requirements()
    assert msg is None or ("autodistill-grounded-sam" in msg and ".pth" not in msg)


# --- quality --------------------------------------------------------------------------------------


@pytest.mark.parametrize("backend", ["torchmetrics", "numpy"])
def test_pq_of_gt_is_one_and_of_empty_is_zero(backend):
    scenes = [blob_scene(200 + i, h=72, w=128, n=4)[0] for i in range(2)]  # small: torchmetrics is slow
    r = mask_quality([("Home", g, g) for g in scenes], backend=backend)
    o = r.overall
    assert o["pq"] == o["sq"] == o["rq"] == o["miou"] == pytest.approx(1.0)
    assert o["matched"] == o["n_gt"] and o["missed"] == o["spurious"] == o["merged"] == o["split"] == 0
    r = mask_quality([("Home", g, Detections.empty(*g.shape)) for g in scenes[:1]], backend=backend)
    assert r.overall["pq"] == 0 and r.overall["missed"] == r.overall["n_gt"] > 0


def test_pq_numpy_backend_matches_torchmetrics():
    # torchmetrics takes ~0.1-0.4 s per 144x256 image here: compare on 72x128 scenes
    for i in range(3):
        g = blob_scene(100 + i, h=72, w=128, n=4)[0]
        for specs in (["erode:5"], ["spurious:5", "merge:5"], ["confuse:4", "split:5", "jitter:5"], ["dilate:5"]):
            p = apply_corruptions(g, specs, seed=i, image_id=str(i))
            assert np.allclose(pq_states(g, p, "torchmetrics"), pq_states(g, p, "numpy")), specs


def test_error_counts_per_kind():
    inst = np.zeros((H, W), np.int32)
    inst[10:60, 10:30] = 1  # human, will be merged with 2
    inst[10:60, 30:50] = 2  # human
    inst[10:60, 100:130] = 3  # dog, split in two
    inst[80:130, 100:130] = 4  # robot, predicted as human
    inst[80:130, 200:230] = 5  # cat, missed
    gt = Detections.from_instances(inst, {1: "adult", 2: "child", 3: "dog", 4: "robot", 5: "cat"})
    masks = np.zeros((6, H, W), bool)
    masks[0, 10:60, 10:50] = True
    masks[1, 10:35, 100:130] = True
    masks[2, 35:60, 100:130] = True
    masks[3, 80:130, 100:130] = True
    masks[4, 5:40, 160:190] = True  # spurious
    masks[5, 80:130, 60:75] = True  # spurious
    pred = Detections(["human", "dog", "dog", "human", "cat", "robot"], corr.boxes_from_masks(masks), masks,
                      np.ones(6, np.float32))
    r = mask_quality([("Office", gt, pred), ("Home", gt, gt)], backend="numpy")
    o = r.get("Office")
    assert (o["merged"], o["split"], o["missed"], o["spurious"], o["misclassified"], o["matched"]) == (1, 1, 1, 2, 1, 1)
    assert r.get("Office", "robot")["misclassified"] == 1 and r.get("Office", "cat")["missed"] == 1
    assert r.get("Home")["pq"] == pytest.approx(1.0) and r.overall["images"] == 2
    assert set(r.per_domain()) == {"Office", "Home"} and set(r.per_class()) == {"human", "robot", "dog", "cat"}
    # an eroded agent with IoU 0.1-0.5 is mislocated, not missed plus spurious
    counts, _ = error_counts(gt, corrupt(gt, "erode:5"))
    assert sum(c["missed"] + c["spurious"] for c in counts.values()) == 0
    assert sum(c["mislocated"] for c in counts.values()) >= 1


def test_ground_truth_detections_keep_the_known_ids_present_in_the_map():
    from edd_sim.scene.frame import Detections

    instances = np.array([[0, 1, 1, 0], [4, 0, 2, 2], [-1, 0, 2, 7]])  # 3 unrendered, 4 and 7 not in the table
    det = Detections.from_instances(instances, {1: "adult", 2: "robot", 3: "cat", 4: "dog"})
    assert det.classes == ["human", "robot", "dog"]
    np.testing.assert_array_equal(det.boxes, [[1, 0, 3, 1], [2, 1, 4, 3], [0, 1, 1, 2]])
    np.testing.assert_array_equal(det.masks[1], instances == 2)
    assert len(Detections.from_instances(np.zeros((2, 3), np.uint8), {1: "adult"})) == 0


def test_ground_truth_detections_take_known_boxes_of_the_right_length_only():
    from edd_sim.scene.frame import Detections

    instances = np.array([[0, 1, 1, 0], [0, 0, 2, 2], [0, 0, 2, 0]])
    kinds = {1: "adult", 2: "dog"}
    computed = Detections.from_instances(instances, kinds).boxes
    known = np.array([[9, 9, 10, 10], [8, 8, 9, 9]], np.float32)
    np.testing.assert_array_equal(Detections.from_instances(instances, kinds, boxes=known).boxes, known)
    np.testing.assert_array_equal(Detections.from_instances(instances, kinds, boxes=known[:1]).boxes, computed)
    np.testing.assert_array_equal(computed, [[1, 0, 3, 1], [2, 1, 4, 3]])
