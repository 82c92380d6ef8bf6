"""Rendered frames' image statistics against real frames, per paper domain.

    nice -n 10 .venv/bin/python benchmarks/bench_realism.py --real REAL_DIR [--data DATA] [--per-domain 6]
        [--size 256x144] [--detectors hog,mediapipe] [--real-boxes BOXES.csv] [--out out/bench-realism]

Without ``--data`` it generates ``--per-domain`` scenes of each of the six paper domains (seed 0)
with the code as it is into a temporary folder. It runs ``edd-sim realism``'s comparison and
prints its table, then two figures on the six domains' mean: texture inside
surfaces as a share of the real frames' (aim >= 0.6) and mean saturation's distance from
theirs (aim within 30 %), and the seconds per image of the statistics and detectors.
REAL_DIR is the user's (for the public reference frame: a temporary copy of it outside the
repository; never commit it or anything made from it).
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from measure import load, record  # noqa: E402

from edd_sim.constants import PAPER_DOMAINS  # noqa: E402
from edd_sim.probe.realism import compare, parse_detectors  # noqa: E402
from edd_sim.scene.render import parse_size  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--real", type=Path, required=True)
    parser.add_argument("--data", type=Path)
    parser.add_argument("--per-domain", type=int, default=6)
    parser.add_argument("--size", default="256x144")
    parser.add_argument("--detectors", default="hog,mediapipe")
    parser.add_argument("--real-boxes", type=Path)
    parser.add_argument("--out", type=Path, default=Path("out/bench-realism"))
    args = parser.parse_args()
    load_before = load()
    with tempfile.TemporaryDirectory() as tmp:
        data = args.data
        if data is None:
            from edd_sim.data.generate import generate

            height, width = parse_size(args.size)
            t0 = time.perf_counter()
            generate(list(PAPER_DOMAINS), args.per_domain, seed=0, out=Path(tmp) / "data", width=width, height=height,
                     progress=False)
            print(f"generated {args.per_domain} x {len(PAPER_DOMAINS)} scenes at {args.size} in "
                  f"{time.perf_counter() - t0:.0f} s")
            data = Path(tmp) / "data"
        t0 = time.perf_counter()
        paths = compare(args.real, data, out=args.out, detectors=parse_detectors(args.detectors),
                        real_boxes=args.real_boxes,
                        log=print)
        seconds = time.perf_counter() - t0
    import pandas as pd

    table = pd.read_csv(paths["table"])
    print(paths["markdown"].read_text().split("\n\n", 2)[-1])
    real = table[(table["source"] == "real")].iloc[-1]  # the real frames over all their domains
    rendered = table[(table["source"] == "rendered") & (table["domain"].isin(PAPER_DOMAINS))]
    texture = rendered["texture"].mean() / real["texture"]
    saturation = rendered["saturation"].mean() / real["saturation"] - 1
    images = pd.read_csv(paths["images"])
    print(f"texture inside surfaces: {texture:.2f}x the real frames' (aim >= 0.6); mean saturation "
          f"{saturation:+.0%} from theirs (aim within 30 %); {seconds / len(images):.2f} s per image "
          f"(statistics and detectors {args.detectors})")
    record("bench_realism.py", "rendered frames' image statistics vs real frames (six paper domains)",
               f"texture {rendered['texture'].mean():.2f} vs {real['texture']:.2f} ({texture:.2f}x); saturation "
               f"{rendered['saturation'].mean():.0f} vs {real['saturation']:.0f} ({saturation:+.0%}); spectrum slope "
               f"{rendered['spectrum_slope'].mean():.2f} vs {real['spectrum_slope']:.2f}; {len(images)} images, "
               f"{seconds / len(images):.2f} s each; load {load_before:.2f}->{load():.2f}")


if __name__ == "__main__":
    main()
