"""A close-up picture of people, pets and the robot in every posture, for looking at the agent models.

    PYTHONPATH=. .venv/bin/python scripts/agent_gallery.py [--out out/gallery.png] [--size 1280x720] [--seed 0]

One room, a sofa with one person sitting and one lying, a chair with a child, people standing,
walking and talking, a dog, a cat and the robot; the looks are drawn from ``--seed`` as in
generated scenes (a different seed gives other hair, clothes and coats).
"""

from __future__ import annotations

import argparse
from pathlib import Path

from edd_sim.io import write_png
from edd_sim.scene.render import Renderer, parse_size
from edd_sim.scene.scene_config import Agent, Camera, Furniture, Light, Lighting, Room, SceneConfig


def gallery_scene(seed: int) -> SceneConfig:
    room = Room(8.0, 6.0, 2.8, (0.86, 0.82, 0.74), (0.55, 0.38, 0.24), "wood")
    furniture = (Furniture("sofa", 4.0, 5.2, 270.0, (2.1, 0.9, 0.85), (0.35, 0.33, 0.38), (0.5, 0.45, 0.42)),
                 Furniture("chair", 6.6, 4.6, 225.0, (0.5, 0.5, 0.9), (0.45, 0.3, 0.2), (0.3, 0.2, 0.1)))
    skins = [(0.96, 0.82, 0.71), (0.82, 0.61, 0.45), (0.55, 0.35, 0.23), (0.69, 0.48, 0.32), (0.29, 0.18, 0.11)]
    tops = [(0.12, 0.31, 0.47), (0.75, 0.22, 0.17), (0.15, 0.68, 0.38), (0.95, 0.77, 0.06), (0.56, 0.27, 0.68)]
    hair = [(0.1, 0.1, 0.1), (0.4, 0.26, 0.15), (0.85, 0.72, 0.48), (0.23, 0.14, 0.08), (0.54, 0.54, 0.54)]

    def person(kind, x, y, yaw, height, k, **kw):
        return Agent(kind, x, y, yaw, height, skin=skins[k % 5], top=tops[k % 5], hair=hair[(k + 2) % 5],
                     bottom=(0.11, 0.16, 0.2) if k % 2 else (0.3, 0.25, 0.2), **kw)

    sofa = furniture[0]
    agents = (
        Agent("robot", 2.0, 2.2, 305.0, 1.2, model="pepper", top=(0.93, 0.93, 0.92), bottom=(0.55, 0.56, 0.58)),
        person("adult", 3.2, 2.6, 250.0, 1.76, 0),
        person("adult", 4.2, 2.5, 290.0, 1.66, 1, group=0),
        person("adult", 4.9, 3.1, 200.0, 1.82, 2, group=0),
        person("child", 5.8, 2.4, 260.0, 1.18, 3),
        person("adult", sofa.x - 0.6, sofa.y - 0.09, 270.0, 1.7, 4, posture="sitting", seat=0, seat_height=0.45),
        person("adult", sofa.x + 0.55, sofa.y - 0.09, 270.0, 1.72, 5, posture="lying", seat=0, seat_height=0.45),
        person("child", 6.55, 4.55, 225.0, 1.1, 6, posture="sitting", seat=1, seat_height=0.46),
        Agent("dog", 2.6, 3.6, 300.0, 0.5, top=(0.78, 0.6, 0.36), bottom=(0.91, 0.86, 0.78)),
        Agent("cat", 5.6, 3.6, 250.0, 0.26, top=(0.94, 0.63, 0.29), bottom=(0.94, 0.63, 0.29)),
    )
    lighting = Lighting((0.45, 0.42, 0.38), (Light("directional", (1.6, 1.5, 1.35), direction=(0.3, 0.4, -1.0)),
                                              Light("point", (3.0, 2.8, 2.4), position=(4.0, 2.0, 2.6))))
    return SceneConfig("Home", seed, room, furniture, agents, (), False, 1.0, lighting,
                       Camera((4.0, 0.25, 2.5), (4.0, 3.8, 0.5), 60.0))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/gallery.png"))
    parser.add_argument("--size", default="1280x720")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    height, width = parse_size(args.size)
    frame = Renderer(width, height).render(gallery_scene(args.seed))
    write_png(args.out, frame.rgb)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
