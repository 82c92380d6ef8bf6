"""Draw time of the same scenes with another version's agent models and with these, alternating in one process.

    git show 504cb16:edd_sim/scene/assets.py > /tmp/old_assets.py
    nice -n 10 .venv/bin/python benchmarks/bench_agents.py --old /tmp/old_assets.py [--size 256x144]
        [--per-domain 2] [--rounds 12]

Everything but the agents' meshes is the same renderer and scene, so the ratio is the agents'
cost alone and machine load drifts out of it: each round draws every scene with the old models
and with the new ones, in alternating order. The headline is the median of the per-round ratios
new / old with their min and max (the aim: at most 1.3 at 256x144 and 1920x1080). ``--old`` is
an ``edd_sim/scene/assets.py`` of another version whose ``agent_parts(agent)`` builds the agents.
"""

from __future__ import annotations

import argparse
import importlib.util
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from measure import MIN_ROUNDS, Timings, load, record  # noqa: E402

import edd_sim.scene.assets as assets  # noqa: E402
import edd_sim.scene.render as render  # noqa: E402
from edd_sim.scene.sampling import sample_scene, scene_seed  # noqa: E402
from edd_sim.scene.spec import get_spec, spec_files  # noqa: E402


def old_agent_parts(path: Path):
    spec = importlib.util.spec_from_file_location("edd_sim._old_assets", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return lambda agent, look=None: [assets.Part(p.mesh, p.color, p.roughness, getattr(p, "metallic", 0.0),
                                                 getattr(p, "scale", 1.0)) for p in module.agent_parts(agent)]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--old", type=Path, required=True)
    parser.add_argument("--size", default="256x144")
    parser.add_argument("--per-domain", type=int, default=2)
    parser.add_argument("--rounds", type=int, default=12)
    args = parser.parse_args()
    height, width = render.parse_size(args.size)
    configs = [sample_scene(get_spec(d), scene_seed(0, d, i)) for d in spec_files() for i in range(args.per_domain)]
    variants = {"old": old_agent_parts(args.old), "new": render.agent_parts}
    renderer = render.Renderer(width, height)
    load_before = load()

    def draw_all(variant: str) -> float:
        render.agent_parts = variants[variant]
        seconds = 0.0
        for config in configs:
            instance_of = renderer.build(config)
            t0 = time.perf_counter()
            renderer.draw(config, instance_of)
            seconds += time.perf_counter() - t0
        return seconds / len(configs)

    for variant in variants:  # warm-up: shaders and both mesh caches
        draw_all(variant)
    if args.rounds < MIN_ROUNDS:
        raise SystemExit(f"--rounds must be at least {MIN_ROUNDS}")
    # measure.alternate's order, timing only the draw (each call builds its scenes first, untimed)
    times = Timings({v: [] for v in variants}, load_before=load_before)
    for i in range(args.rounds):
        for variant in (("old", "new") if i % 2 == 0 else ("new", "old")):
            times.seconds[variant].append(draw_all(variant))
    times.load_after = load()
    render.agent_parts = variants["new"]
    median = {v: 1e3 * times.median(v) for v in variants}
    text = (f"{args.size}, {len(configs)} scenes x {args.rounds} rounds: draw {median['old']:.1f} ms (old agents) vs "
            f"{median['new']:.1f} ms (these) per frame; speed of these / old {times.headline('new', 'old')}; "
            f"{times.load_text()}")
    print(text)
    record("bench_agents.py", "draw time with these agent models vs another version's, same scenes", text)


if __name__ == "__main__":
    main()
