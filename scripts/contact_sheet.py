"""Make docs/contact-sheet.jpg: two rendered scenes per paper domain with mask overlays.

    .venv/bin/python scripts/contact_sheet.py [--out docs/contact-sheet.jpg] [--per-domain 2]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2

from edd_sim.constants import PAPER_DOMAINS
from edd_sim.io import atomic_write
from edd_sim.scene.render import Renderer
from edd_sim.scene.sampling import sample_scene, scene_seed
from edd_sim.scene.spec import get_spec
from viz.contact_sheet import contact_sheet


def robots_sheet(out: str) -> None:
    """The three robot embodiments side by side in an empty living room."""
    import dataclasses

    import numpy as np

    from edd_sim.scene.sampling import ROBOT_HEIGHT
    from edd_sim.scene.scene_config import Camera

    renderer = Renderer(512, 288)
    config = sample_scene(get_spec("Home"), 2)
    tiles = []
    for model, height in ROBOT_HEIGHT.items():
        robot = dataclasses.replace(config.robot, model=model, height=height)
        ahead = np.radians(robot.yaw)
        camera = Camera((robot.x + 2.2 * np.cos(ahead), robot.y + 2.2 * np.sin(ahead), 1.6), (robot.x, robot.y, 0.6), 50)
        tiles.append(renderer.render(config.replace(agents=(robot,), camera=camera)).rgb)
    image = cv2.resize(cv2.cvtColor(np.concatenate(tiles, axis=1), cv2.COLOR_RGB2BGR), None, fx=0.6, fy=0.6)
    atomic_write(out, cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 85])[1].tobytes())
    print(f"wrote {out}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/contact-sheet.jpg")
    parser.add_argument("--per-domain", type=int, default=2)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--robots", default="docs/robots.jpg", help="Also write the robot embodiments here.")
    args = parser.parse_args()
    robots_sheet(args.robots)
    renderer = Renderer(512, 288)
    frames, labels = [], []
    for domain in PAPER_DOMAINS:
        for i in range(args.per_domain):
            config = sample_scene(get_spec(domain), scene_seed(args.seed, domain, i))
            frames.append(renderer.render(config))
            kinds = [a.kind for a in config.agents]
            labels.append(f"{domain} #{i}: " + ", ".join(f"{kinds.count(k)} {k}" for k in dict.fromkeys(kinds)))
    sheet = cv2.cvtColor(contact_sheet(frames, labels, columns=2, tile_width=240), cv2.COLOR_RGB2BGR)
    ok, data = cv2.imencode(Path(args.out).suffix or ".jpg", sheet, [cv2.IMWRITE_JPEG_QUALITY, 82])
    atomic_write(args.out, data.tobytes())
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
