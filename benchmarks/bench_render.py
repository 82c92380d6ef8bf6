"""Scene building + rendering vs rendering already-built scenes, in the same run.

    .venv/bin/python benchmarks/bench_render.py [--per-domain 3] [--large-per-domain 1]

Prints frames per second of build+render (a new SceneConfig each frame: what
generation does) beside render-only (drawing scenes already built), the ratio of
build time to render time, at 256x144 and 1920x1080, and the peak memory.
The aim (issue 2): building costs no more than rendering.
"""

from __future__ import annotations

import argparse
import resource
import time

from edd_sim.render import Renderer
from edd_sim.sampling import sample_scene, scene_seed
from edd_sim.spec import get_spec, spec_files


def bench(width: int, height: int, per_domain: int) -> dict:
    configs = [sample_scene(get_spec(d), scene_seed(0, d, i)) for d in spec_files() for i in range(per_domain)]
    renderer = Renderer(width, height)
    for config in configs:  # warm-up: shader compile and the mesh cache
        renderer.render(config)
    t0 = time.perf_counter()
    for config in configs:
        renderer.render(config)
    full = (time.perf_counter() - t0) / len(configs)
    build = draw = 0.0
    for config in configs:
        t0 = time.perf_counter()
        instance_of = renderer.build(config)
        t1 = time.perf_counter()
        renderer.draw(config, instance_of)
        t2 = time.perf_counter()
        build, draw = build + t1 - t0, draw + t2 - t1
    n = len(configs)
    return {"size": f"{width}x{height}", "scenes": n, "build+render fps": 1 / full, "render-only fps": n / draw,
            "build ms": 1000 * build / n, "render ms": 1000 * draw / n, "build/render": build / draw}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--per-domain", type=int, default=3)
    parser.add_argument("--large-per-domain", type=int, default=1)
    args = parser.parse_args()
    rows = [bench(256, 144, args.per_domain), bench(1920, 1080, args.large_per_domain)]
    print(f"{'size':>10} {'scenes':>6} {'build+render fps':>17} {'render-only fps':>16} {'build ms':>9} {'render ms':>10} {'build/render':>13}")
    for r in rows:
        print(f"{r['size']:>10} {r['scenes']:>6} {r['build+render fps']:>17.1f} {r['render-only fps']:>16.1f} "
              f"{r['build ms']:>9.1f} {r['render ms']:>10.1f} {r['build/render']:>13.2f}")
    print(f"peak memory (max RSS): {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB")


if __name__ == "__main__":
    main()
