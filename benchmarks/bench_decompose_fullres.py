"""Benchmark: 1080p image + Detections -> both EDD views at 144x256, this project vs the paper's routine.

    nice -n 10 .venv/bin/python benchmarks/bench_decompose_fullres.py            # 6 rendered 1080p scenes
    .venv/bin/python benchmarks/bench_decompose_fullres.py --data ROOT --n 12    # a dataset of your own

The paper's routine, as its released code does it (described in :func:`paper_views`; our
own code): per detection a full-resolution uint8 mask (``cv2.rectangle`` for boxes), unions
by ``np.maximum``, the decoys pasted into the environmental mask, mu filled into a float copy
of the image, each view resized with PIL's bilinear filter. This project: :func:`edd_sim.views.decomposition.resize_image`
and :func:`~edd_sim.views.decomposition.resize_detections` (exact integer area downscaling,
the union at the target resolution) and the ``bbox`` strategy, on the same images,
Detections and decoy boxes. Both are timed end to end per image, with the PNG decode
excluded and included. Then the thread discipline: decomposition of a ready 144x256
batch with torch at 1 and at 2 threads, guarded (as ``decompose`` runs) and unguarded;
and what ``cv2.IMREAD_REDUCED_COLOR_2`` saves on a PNG.

Images: a rendered dataset (``--data``; made once into out/bench/fullres-data at
1920x1080 when missing) with its ground-truth Detections.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import cv2
import numpy as np
import torch
from PIL import Image

sys.path.insert(0, str(Path(__file__).resolve().parent))
from measure import alternate, peak_memory_mib, record  # noqa: E402

from edd_sim.constants import MU_RGB  # noqa: E402
from edd_sim.data.dataset import gt_detections, load_dataset  # noqa: E402
from edd_sim.views import decomposition as D  # noqa: E402

SIZE = (144, 256)
TARGET_MEDIAN, TARGET_MIN = 20.0, 15.0  # decode excluded: the speed-up over the paper's routine this path promises
DOMAINS = ("Home", "MeetingRoom", "BigOffice-2")


# ---------------------------------------------------------------- the paper's routine (reference)
def _box_mask(shape: tuple[int, int], box) -> np.ndarray:
    """One uint8 mask with a filled rectangle, as the paper's code draws each box (cv2.rectangle)."""
    mask = np.zeros(shape, np.uint8)
    x1, y1, x2, y2 = (int(round(float(v))) for v in box)
    cv2.rectangle(mask, (x1, y1), (x2 - 1, y2 - 1), 1, thickness=-1)
    return mask


def paper_views(rgb: np.ndarray, det, decoys: np.ndarray, size=SIZE) -> tuple[np.ndarray, np.ndarray]:
    """(x^S, x^E) uint8 at ``size``, the way the paper's released code makes them (described, not copied):

    per detection a full-resolution uint8 mask drawn with ``cv2.rectangle`` (boxes) or taken from the
    segmenter (silhouettes), unions by ``np.maximum``; the decoy masks pasted into the environmental mask;
    mu filled into a float copy of the image; each view resized with PIL's bilinear filter. The paper's
    code pastes 15 decoys; here the same ``decoys`` boxes (xyxy at ``size``, the pool's resolution, m = 10
    as the paper's text and edd-sim) are pasted, so both sides make the same views.
    """
    h, w = rgb.shape[:2]
    mu = np.asarray(MU_RGB, np.float32)
    scale = np.array([w / size[1], h / size[0]] * 2, np.float32)
    env = np.zeros((h, w), np.uint8)
    for box in np.concatenate([det.boxes, decoys * scale]):
        env = np.maximum(env, _box_mask((h, w), box))
    social = np.zeros((h, w), np.uint8)
    for mask in det.masks:
        social = np.maximum(social, mask.astype(np.uint8))
    x_env = rgb.astype(np.float32)
    x_env[env > 0] = mu
    x_soc = rgb.astype(np.float32)
    x_soc[social == 0] = mu
    views = []
    for view in (x_soc, x_env):
        pil = Image.fromarray(view.astype(np.uint8))
        views.append(np.asarray(pil.resize((size[1], size[0]), Image.BILINEAR)))
    return views[0], views[1]


# ---------------------------------------------------------------- this project
def project_views(rgb: np.ndarray, det, decoys: np.ndarray, size=SIZE) -> np.ndarray:
    """uint8 2 x 3 x H x W: the ``bbox`` strategy's (social, environmental) views of one image."""
    sil, boxes, robot = D.resize_detections(det, size)
    image = D.resize_image(rgb, size).transpose(2, 0, 1)
    out = torch.empty((1, 2, 3, *size), dtype=torch.uint8)
    batch = D.ViewBatch(torch.from_numpy(image[None]), torch.from_numpy(sil[None]), torch.from_numpy(boxes[None]),
                        torch.from_numpy(robot[None]), torch.from_numpy(decoys[None]))
    with D.single_threaded():
        D.STRATEGIES["bbox"].fn(batch, out)
    return out[0].numpy()


def read_rgb(path: str) -> np.ndarray:
    """A contiguous RGB array, as a loader hands both sides (a BGR view [..., ::-1] would slow numpy's copies)."""
    return cv2.cvtColor(cv2.imread(path, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def dataset(root: Path, n: int):
    if not root.exists():
        from edd_sim.data.generate import generate

        per = -(-n // len(DOMAINS))
        print(f"rendering {per * len(DOMAINS)} scenes at 1920x1080 into {root} (once; reused afterwards) ...",
              flush=True)
        generate(list(DOMAINS), per, seed=0, out=root, width=1920, height=1080, progress=False)
    df = load_dataset(root)
    df = df[df["scene_path"].notna()].head(n).reset_index(drop=True)
    if df.empty:
        raise SystemExit(f"{root}: no rendered images with Masks/ and Scenes/ sidecars")
    return df


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", type=Path, default=Path("out/bench/fullres-data"))
    ap.add_argument("--n", type=int, default=6, help="images per round")
    ap.add_argument("--rounds", type=int, default=7)
    ap.add_argument("--batch", type=int, default=256, help="images of the 144x256 batch in the thread comparison")
    args = ap.parse_args()

    df = dataset(args.data, args.n)
    rows = df.to_dict("records")
    rgbs = [read_rgb(r["image_path"]) for r in rows]
    dets = [gt_detections(r) for r in rows]
    h, w = rgbs[0].shape[:2]
    pool = np.concatenate([D.resize_detections(d, SIZE)[1] for d in dets])
    decoys = D.draw_decoys(df["image_id"], ["pool"] * len(df), pools={"pool": pool})
    print(f"{len(df)} images at {w}x{h}, {np.mean([len(d) for d in dets]):.1f} agents each, "
          f"{decoys.shape[1]} decoys; views at {SIZE[1]}x{SIZE[0]}; torch threads {torch.get_num_threads()}")

    def paper(decode: bool):
        return lambda: [paper_views(read_rgb(r["image_path"]) if decode else rgb, d, b)
                        for r, rgb, d, b in zip(rows, rgbs, dets, decoys)]

    def ours(decode: bool):
        return lambda: [project_views(read_rgb(r["image_path"]) if decode else rgb, d, b)
                        for r, rgb, d, b in zip(rows, rgbs, dets, decoys)]

    n = len(df)
    print("\n1. both views per image, decode excluded (images and Detections in memory)")
    t = alternate({"paper": paper(False), "edd-sim": ours(False)}, rounds=args.rounds)
    print(t.report("edd-sim", "paper", unit="img/s", work=n))
    excl = (f"{1e3 * t.median('edd-sim') / n:.2f} vs {1e3 * t.median('paper') / n:.1f} ms/image, "
            f"speed {t.headline('edd-sim', 'paper', 1)}")
    excl_load = t.load_text()
    ratios = t.ratios("edd-sim", "paper")
    target = (f"target median ≥ {TARGET_MEDIAN:.0f}×, min ≥ {TARGET_MIN:.0f}×: "
              + ("met" if statistics.median(ratios) >= TARGET_MEDIAN and min(ratios) >= TARGET_MIN else "not met"))
    print(target)

    print("\n2. the same with the PNG decode included")
    t2 = alternate({"paper + decode": paper(True), "edd-sim + decode": ours(True)}, rounds=args.rounds)
    print(t2.report("edd-sim + decode", "paper + decode", unit="img/s", work=n))
    incl = (f"{1e3 * t2.median('edd-sim + decode') / n:.1f} vs {1e3 * t2.median('paper + decode') / n:.1f} "
            f"ms/image, speed {t2.headline('edd-sim + decode', 'paper + decode', 1)}")

    print(f"\n3. decomposition of a ready {SIZE[1]}x{SIZE[0]} batch of {args.batch}, torch at 1 vs 2 threads")
    reps = -(-args.batch // n)
    one = D.Prepared(np.array([f"i{k}" for k in range(n * reps)]), np.array(["pool"] * n * reps),
                     np.stack([D.resize_image(rgb, SIZE).transpose(2, 0, 1) for rgb in rgbs] * reps),
                     np.stack([D.resize_detections(d, SIZE)[0] for d in dets] * reps),
                     np.concatenate([D.resize_detections(d, SIZE)[1] for d in dets] * reps),
                     np.concatenate([[0], np.cumsum([len(d) for d in dets] * reps)]).astype(np.int64),
                     np.stack([D.resize_detections(d, SIZE)[2] for d in dets] * reps))
    pools = {"pool": pool}

    def at(threads: int, guarded: bool):
        run = (lambda: D.decompose(one, "bbox", pools=pools)) if guarded else \
            (lambda: D._decompose(one, "bbox", pools, D.DECOYS, 42, None, 256))

        def fn():
            torch.set_num_threads(threads)
            run()
        return fn

    before = torch.get_num_threads()
    t3 = alternate({"1 thread": at(1, True), "2 threads": at(2, True)}, rounds=args.rounds)
    print(t3.report("2 threads", "1 thread", unit="img/s", work=len(one)))
    t4 = alternate({"1 thread, unguarded": at(1, False), "2 threads, unguarded": at(2, False)}, rounds=args.rounds)
    print(t4.report("2 threads, unguarded", "1 thread, unguarded", unit="img/s", work=len(one)))
    torch.set_num_threads(before)
    threads = (f"{1e3 * t3.median('1 thread') / len(one):.3f} ms/image; 2 threads / 1 thread speed "
               f"{t3.headline('2 threads', '1 thread')} (without the guard: "
               f"{t4.headline('2 threads, unguarded', '1 thread, unguarded')})")

    print("\n4. decoding the PNGs: full vs cv2.IMREAD_REDUCED_COLOR_2")
    paths = [r["image_path"] for r in rows]
    t5 = alternate({"full": lambda: [cv2.imread(p, cv2.IMREAD_COLOR) for p in paths],
                    "reduced 2": lambda: [cv2.imread(p, cv2.IMREAD_REDUCED_COLOR_2) for p in paths]},
                   rounds=args.rounds)
    print(t5.report("reduced 2", "full", unit="img/s", work=n))
    peak = peak_memory_mib()
    print(f"\npeak memory of this process (VmHWM): {peak:.0f} MiB")

    record("bench_decompose_fullres.py", f"{w}×{h} image + Detections → both bbox views at 256×144, "
               "this project vs the paper's routine (as its code: uint8 masks by cv2.rectangle, np.maximum unions, "
               "float fill, PIL bilinear) on the same inputs",
               f"decode excluded: {excl} ({target}); PNG decode included: {incl}; {excl_load}; peak {peak:.0f} MiB")
    record("bench_decompose_fullres.py (threads)", f"`decompose` of a ready 256×144 batch ({len(one)} images), "
               "torch 1 vs 2 threads", f"{threads}; {t3.load_text()}")
    record("bench_decompose_fullres.py (decode)", "PNG decode: full vs `cv2.IMREAD_REDUCED_COLOR_2`",
               f"reduced / full speed {t5.headline('reduced 2', 'full')}: OpenCV decodes the whole PNG, then "
               f"resizes (and its pixels differ), so it is not used; {t5.load_text()}")


if __name__ == "__main__":
    main()
