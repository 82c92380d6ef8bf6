"""The flat and the textured look side by side: image statistics per domain and a picture pair.

    PYTHONPATH=. .venv/bin/python scripts/look_figures.py [--reference FRAME.png] [--per-domain 5]
        [--size 256x144] [--picture docs/look-flat-textured.jpg]

For each of the six paper domains, ``--per-domain`` scenes (dataset seed 0) are rendered
in both styles at ``--size``; printed per domain and averaged: texture energy (mean
|Laplacian| of the grey image at 256 px wide, away from strong edges: Sobel magnitude
> 100, dilated by one pixel) and mean HSV saturation (OpenCV's 0-255 scale), and the
same for ``--reference`` if given (only its numbers are printed). The picture shows the
first scene of three domains, flat on the left and textured on the right, at 512x288.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from edd_sim.scene.render import Renderer, parse_size  # noqa: E402
from edd_sim.scene.sampling import sample_scene, scene_seed  # noqa: E402
from edd_sim.scene.spec import get_spec  # noqa: E402

PAPER_DOMAINS = ("Home", "BigOffice-2", "BigOffice-3", "Hallway", "MeetingRoom", "SmallOffice")
PICTURE_DOMAINS = ("Home", "SmallOffice", "Hallway")


def statistics(rgb: np.ndarray) -> tuple[float, float]:
    """(texture energy, mean saturation) of an RGB uint8 image."""
    h = round(rgb.shape[0] * 256 / rgb.shape[1])
    small = cv2.resize(rgb, (256, h), interpolation=cv2.INTER_AREA)
    grey = cv2.cvtColor(small, cv2.COLOR_RGB2GRAY).astype(np.float32)
    lap = np.abs(cv2.Laplacian(grey, cv2.CV_32F))
    strong = np.hypot(cv2.Sobel(grey, cv2.CV_32F, 1, 0), cv2.Sobel(grey, cv2.CV_32F, 0, 1)) > 100
    strong = cv2.dilate(strong.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    return float(lap[~strong].mean()), float(cv2.cvtColor(small, cv2.COLOR_RGB2HSV)[..., 1].mean())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--reference", type=Path, default=None)
    parser.add_argument("--per-domain", type=int, default=5)
    parser.add_argument("--size", default="256x144")
    parser.add_argument("--picture", type=Path, default=None)
    args = parser.parse_args()
    height, width = parse_size(args.size)
    renderers = {style: Renderer(width, height, style=style) for style in ("flat", "textured")}
    rows = {style: [] for style in renderers}
    print(f"{'domain':12} {'flat energy':>12} {'textured':>9} {'flat sat':>9} {'textured':>9}")
    for domain in PAPER_DOMAINS:
        spec = get_spec(domain)
        per = {style: [] for style in renderers}
        for i in range(args.per_domain):
            config = sample_scene(spec, scene_seed(0, domain, i))
            for style, renderer in renderers.items():
                per[style].append(statistics(renderer.render(config).rgb))
        means = {style: np.mean(v, axis=0) for style, v in per.items()}
        for style in renderers:
            rows[style].append(means[style])
        print(f"{domain:12} {means['flat'][0]:12.2f} {means['textured'][0]:9.2f} {means['flat'][1]:9.1f} "
              f"{means['textured'][1]:9.1f}")
    avg = {style: np.mean(v, axis=0) for style, v in rows.items()}
    print(f"{'mean':12} {avg['flat'][0]:12.2f} {avg['textured'][0]:9.2f} {avg['flat'][1]:9.1f} {avg['textured'][1]:9.1f}")
    if args.reference:
        bgr = cv2.imread(str(args.reference), cv2.IMREAD_COLOR)
        if bgr is None:
            raise SystemExit(f"{args.reference}: not an image")
        energy, sat = statistics(bgr[..., ::-1].copy())
        print(f"reference: energy {energy:.2f}, saturation {sat:.1f}; textured/reference: energy "
              f"{avg['textured'][0] / energy:.2f}, saturation {avg['textured'][1] / sat:.2f}; flat/reference: "
              f"energy {avg['flat'][0] / energy:.2f}, saturation {avg['flat'][1] / sat:.2f}")
    if args.picture:
        big = {style: Renderer(512, 288, style=style) for style in ("flat", "textured")}
        strips = []
        for domain in PICTURE_DOMAINS:
            config = sample_scene(get_spec(domain), scene_seed(0, domain, 0))
            strips.append(np.concatenate([big[s].render(config).rgb for s in ("flat", "textured")], axis=1))
        picture = np.concatenate(strips, axis=0)
        args.picture.parent.mkdir(parents=True, exist_ok=True)
        cv2.imwrite(str(args.picture), picture[..., ::-1], [cv2.IMWRITE_JPEG_QUALITY, 88])
        print(f"wrote {args.picture}")


if __name__ == "__main__":
    main()
