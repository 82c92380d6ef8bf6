"""Scene building vs rendering, per frame, over rounds; and the textured look's cost against the flat one.

    .venv/bin/python benchmarks/bench_render.py [--per-domain 3] [--large-per-domain 1] [--rounds 5]
        [--only build|styles|shadow]

Per size (256x144 and 1920x1080), every frame builds a new SceneConfig (what
generation does) and draws it; the two steps are timed apart, so they alternate frame
by frame. Each round sums both over all scenes; the headline is the median of the
per-round ratios build time / render time with its min and max
(``benchmarks/measure.py``). The aim: building costs no more than rendering.

Styles: a flat and a textured Renderer of the same size in this process build
and draw the same scenes (build + draw per frame), the sides alternating between rounds
(``measure.alternate``); the headline is the median of the per-round ratios textured
time / flat time. The aim: at most 1.3 at 256x144 and at 1920x1080.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from measure import Timings, alternate, load, peak_memory_mib, record  # noqa: E402

from edd_sim.scene.render import Renderer  # noqa: E402
from edd_sim.scene.sampling import sample_scene, scene_seed  # noqa: E402
from edd_sim.scene.spec import get_spec, spec_files  # noqa: E402


def bench(width: int, height: int, per_domain: int, rounds: int) -> dict:
    configs = [sample_scene(get_spec(d), scene_seed(0, d, i)) for d in spec_files() for i in range(per_domain)]
    renderer = Renderer(width, height)
    for config in configs:  # warm-up: shader compile and the mesh cache
        renderer.render(config)
    t = Timings({"build": [], "render": []}, load_before=load())
    for _ in range(rounds):  # build and draw alternate frame by frame; each round sums both over all scenes
        build = draw = 0.0
        for config in configs:
            t0 = time.perf_counter()
            instance_of = renderer.build(config)
            t1 = time.perf_counter()
            renderer.draw(config, instance_of)
            build += t1 - t0
            draw += time.perf_counter() - t1
        t.seconds["build"].append(build)
        t.seconds["render"].append(draw)
    t.load_after = load()
    n = len(configs)
    print(f"\n{width}x{height}, {n} scenes per round, {rounds} rounds")
    print(t.summary("frames/s", n))
    share = t.ratios("render", "build")  # time(build) / time(render) per round
    print(f"build / render time: median {statistics.median(share):.2f} (min {min(share):.2f}, max {max(share):.2f})")
    return {"size": f"{width}×{height}", "build": 1e3 * t.median("build") / n, "render": 1e3 * t.median("render") / n,
            "share": share, "t": t}


def styles(width: int, height: int, per_domain: int, rounds: int) -> dict:
    """Textured vs flat: the same scenes built and drawn by one renderer of each style, sides alternating."""
    configs = [sample_scene(get_spec(d), scene_seed(0, d, i)) for d in spec_files() for i in range(per_domain)]
    renderers = {style: Renderer(width, height, style=style) for style in ("flat", "textured")}

    def side(style: str):
        return lambda: [renderers[style].render(config) for config in configs]

    t = alternate({style: side(style) for style in renderers}, rounds)  # the warm-up makes every texture
    n = len(configs)
    print(f"\nstyles at {width}x{height}, {n} scenes per round, {rounds} rounds (build + draw per frame)")
    print(t.summary("frames/s", n))
    cost = t.ratios("flat", "textured")  # time(textured) / time(flat) per round
    print(f"textured / flat time per frame: median {statistics.median(cost):.2f} (min {min(cost):.2f}, "
          f"max {max(cost):.2f})")
    return {"size": f"{width}×{height}", "cost": cost, "t": t}


def shadow(width: int, height: int, per_domain: int, rounds: int) -> dict:
    """The textured look with and without the key light's shadow, sides alternating."""
    configs = [sample_scene(get_spec(d), scene_seed(0, d, i)) for d in spec_files() for i in range(per_domain)]
    renderers = {"shadow": Renderer(width, height), "no shadow": Renderer(width, height)}
    renderers["no shadow"].key_shadow = False
    t = alternate({name: (lambda r=r: [r.render(c) for c in configs]) for name, r in renderers.items()}, rounds)
    print(f"\nkey light's shadow at {width}x{height}, {len(configs)} scenes per round, {rounds} rounds")
    print(t.summary("frames/s", len(configs)))
    cost = t.ratios("no shadow", "shadow")
    print(f"with / without the shadow, time per frame: median {statistics.median(cost):.2f} (min {min(cost):.2f}, "
          f"max {max(cost):.2f})")
    return {"size": f"{width}×{height}", "cost": cost, "t": t}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--per-domain", type=int, default=3)
    parser.add_argument("--large-per-domain", type=int, default=1)
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--only", choices=("build", "styles", "shadow"), default=None,
                        help="run one benchmark (shadow: the key light's shadow in the textured look, 256x144)")
    args = parser.parse_args()
    if args.only == "shadow":
        shadow(256, 144, args.per_domain, args.rounds)
        return
    if args.only != "build":
        looks = [styles(256, 144, args.per_domain, args.rounds), styles(1920, 1080, args.large_per_domain, args.rounds)]
        record("bench_render.py", "textured vs flat look, build + draw per frame, 256×144 and 1920×1080",
                   "; ".join(f"{r['size']}: textured / flat time {statistics.median(r['cost']):.2f} (min "
                             f"{min(r['cost']):.2f}, max {max(r['cost']):.2f}), {r['t'].load_text()}" for r in looks))
    if args.only == "styles":
        return
    rows = [bench(256, 144, args.per_domain, args.rounds), bench(1920, 1080, args.large_per_domain, args.rounds)]
    peak = peak_memory_mib()
    print(f"\npeak memory of this process (VmHWM): {peak:.0f} MiB")
    measured = "; ".join(
        f"{r['size']}: build {r['build']:.1f} ms vs render {r['render']:.1f} ms per frame (build/render "
        f"{statistics.median(r['share']):.2f}, min {min(r['share']):.2f}, max {max(r['share']):.2f})" for r in rows)
    record("bench_render.py", "building a new scene vs rendering it, per frame, 256×144 and 1920×1080",
               f"{measured}; peak {peak / 1024:.1f} GiB; {rows[0]['t'].load_text()}, {rows[1]['t'].load_text()}")


if __name__ == "__main__":
    main()
