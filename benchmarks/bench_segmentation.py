"""Benchmark: Detections per second of each segmentation source that runs here, and the cost of
each corruption per image, both relative to the ``gt`` source in the same run.

    python benchmarks/bench_segmentation.py                 # synthetic 144x256 scenes
    python benchmarks/bench_segmentation.py --images DIR    # your images (resized), synthetic GT maps
    python benchmarks/bench_segmentation.py --height 1080 --width 1920 --n 10

Sources (and then corruptions) alternate over ``--rounds`` rounds
(``benchmarks/measure.py``); ratios are medians of per-round ratios.

Synthetic scenes: a textured room-like background with 6 ellipse agents of
random kinds painted in flat colours (the instance map is exact).
"""

from __future__ import annotations

import argparse
import glob
import os
import statistics
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from measure import alternate, record  # noqa: E402

from edd_sim.scene.frame import Detections
from edd_sim.segmentation import CORRUPTIONS, SourceContext, corrupt, make_source
from edd_sim.segmentation import grounded_sam as gs

KINDS = ("adult", "child", "dog", "cat", "robot")


def synthetic_scene(seed: int, h: int, w: int, n: int = 6):
    rng = np.random.default_rng(seed)
    s = h / 144
    rgb = np.full((h, w, 3), 180, np.uint8)
    for _ in range(12):  # furniture and posters: textured rectangles
        y, x = rng.integers(0, h), rng.integers(0, w)
        bh, bw = rng.integers(int(10 * s), int(50 * s)), rng.integers(int(10 * s), int(60 * s))
        patch = rng.integers(0, 255, (1, 1, 3)) + rng.integers(-40, 40, (min(bh, h - y), min(bw, w - x), 3))
        rgb[y:y + bh, x:x + bw] = patch.clip(0, 255)
    inst = np.zeros((h, w), np.int32)
    yy, xx = np.mgrid[:h, :w]
    kinds = {}
    for k in range(1, n + 1):
        ry, rx = rng.uniform(10, 25) * s, rng.uniform(5, 12) * s
        cy, cx = rng.uniform(ry, h - ry), rng.uniform(rx, w - rx)
        m = ((yy - cy) / ry) ** 2 + ((xx - cx) / rx) ** 2 <= 1
        inst[m] = k
        rgb[m] = rng.integers(0, 255, 3)
        kinds[k] = KINDS[rng.integers(len(KINDS))]
    kinds = {k: v for k, v in kinds.items() if (inst == k).any()}
    return rgb, inst, kinds


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--images", help="folder of PNG/JPG images (resized to --height x --width)")
    ap.add_argument("--n", type=int, default=40, help="images per measurement")
    ap.add_argument("--height", type=int, default=144)
    ap.add_argument("--width", type=int, default=256)
    ap.add_argument("--severity", type=int, default=3, help="corruption severity to time")
    ap.add_argument("--rounds", type=int, default=5, help="alternating rounds (benchmarks/measure.py)")
    args = ap.parse_args()
    h, w = args.height, args.width

    scenes = [synthetic_scene(i, h, w) for i in range(args.n)]
    images = [rgb for rgb, _, _ in scenes]
    if args.images:
        paths = sorted(glob.glob(os.path.join(args.images, "*.png")) + glob.glob(os.path.join(args.images, "*.jpg")))
        if not paths:
            raise SystemExit(f"no .png or .jpg images in {args.images}")
        images = [cv2.resize(cv2.imread(p)[..., ::-1], (w, h), interpolation=cv2.INTER_AREA)
                  for p in (paths * args.n)[:args.n]]
    contexts = [SourceContext(image_id=str(i), instances=inst, kinds=kinds) for i, (_, inst, kinds) in
                enumerate(scenes)]

    print(f"segmentation sources at {h}x{w}, {args.n} images ({'from ' + args.images if args.images else 'synthetic'})")
    sides, sources, counts = {}, {}, {}
    for name in ("gt", "hog", "mediapipe", "grounded-sam"):
        try:
            src = make_source(name)
        except (ImportError, RuntimeError) as exc:
            why = str(exc).splitlines()[0]
            if name == "grounded-sam":
                why = (f"missing packages {', '.join(gs.missing_packages()) or 'none'}; "
                       f"missing weights {', '.join(os.path.basename(p) for p, _, _ in gs.missing_weights()) or 'none'}")
            print(f"{name:<14} not run: {why}")
            continue
        rgbs = [s[0] for s in scenes] if name == "gt" else images
        sources[name] = src
        counts[name] = []
        sides[name] = (lambda src=src, rgbs=rgbs, name=name:
                       counts[name].append(np.mean([len(src(r, c)) for r, c in zip(rgbs, contexts)])))
    t = alternate(sides, rounds=args.rounds)  # (the warm-up call loads models)
    for src in sources.values():
        src.close()
    print(t.summary("images/s", args.n))
    print(f"{'source':<14}{'ms/image':>10}{'x gt time':>11}  detections/image")
    rows = []
    for name in sides:
        slow = [1 / r for r in t.ratios(name, "gt")]  # time(source) / time(gt) per round
        print(f"{name:<14}{1e3 * t.median(name) / args.n:>10.2f}{statistics.median(slow):>11.1f}  "
              f"{np.mean(counts[name]):.1f}")
        rows.append(f"{name} {1e3 * t.median(name) / args.n:.2f} ms"
                    + (f" ({statistics.median(slow):.0f}×, min {min(slow):.0f}, max {max(slow):.0f})"
                       if name != "gt" else ""))

    gt = [Detections.from_instances(inst, kinds) for _, inst, kinds in scenes]
    print(f"\ncorruptions at severity {args.severity} on gt Detections (cost added to the gt source's)")
    sides = {name: (lambda spec=f"{name}:{args.severity}": [corrupt(d, spec, image_id=str(i), rgb=s[0])
                                                              for i, (d, s) in enumerate(zip(gt, scenes))])
             for name in CORRUPTIONS}
    tc = alternate(sides, rounds=args.rounds)
    print(tc.summary("images/s", args.n))
    print(f"{'corruption':<14}{'ms/image':>10}")
    for name in CORRUPTIONS:
        print(f"{name:<14}{1e3 * tc.median(name) / args.n:>10.2f}")
    cost = {name: 1e3 * tc.median(name) / args.n for name in CORRUPTIONS}
    cheap, dear = min(cost, key=cost.get), max(cost, key=cost.get)
    record("bench_segmentation.py", "Detections per second of each source vs `gt` (same rounds); cost of each "
               f"corruption at severity {args.severity}",
               f"{', '.join(rows)} per {h}×{w} image; corruptions {cost[cheap]:.2f} ms ({cheap}) to "
               f"{cost[dear]:.2f} ms ({dear}); {t.load_text()}")


if __name__ == "__main__":
    main()
