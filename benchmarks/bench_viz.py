"""Benchmark: logging a dataset to Rerun vs rendering it, measured in the same run.

    python benchmarks/bench_viz.py                    # 100 images, generated once into out/bench/viz-data
    python benchmarks/bench_viz.py --data ROOT --n 100

Rendering: :class:`edd_sim.scene.render.Renderer` over the same SceneConfigs (from the
sidecars), at the dataset's resolution; the first frame (shader compile) is timed
apart. Logging: :func:`viz.rerun_log.log_dataset` into a new .rrd file (RGB, instance
map + boxes, bbox views + decoys, scores, scene text per image), flushed to disk;
the first image of a fresh process (imports, first decomposition) is timed apart too.
The two sides alternate over ``--rounds`` rounds (``benchmarks/measure.py``); the
headline is the median of the per-round ratios log time / render time. The CPU time of
each logging round (``getrusage``, every thread of the process) says how far the wall
time could fall if the work were spread perfectly over the cores.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from measure import alternate, peak_memory_mib, record  # noqa: E402

DOMAINS = ("Home", "BigOffice-2", "BigOffice-3", "Hallway", "MeetingRoom", "SmallOffice")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--data", type=Path, default=Path("out/bench/viz-data"),
                   help="A rendered dataset; generated there (6 domains, seed 0) when missing.")
    p.add_argument("--n", type=int, default=100, help="Images.")
    p.add_argument("--strategy", default="bbox")
    p.add_argument("--rounds", type=int, default=5)
    a = p.parse_args()

    from edd_sim.data.dataset import load_dataset

    data = a.data
    if not data.exists():
        from edd_sim.data.generate import generate

        per = -(-a.n // len(DOMAINS))
        print(f"generating {per * len(DOMAINS)} images into {data} (once; reused afterwards) ...", flush=True)
        generate(list(DOMAINS), per, seed=0, out=data, progress=False)
    table = load_dataset(data)
    table = table[table["scene_path"].notna()].head(a.n).reset_index(drop=True)
    n = len(table)
    if n == 0:
        raise SystemExit(f"{data}: no rendered images (Scenes/ sidecars) to render again")

    # ---- render the same scenes, and log them, in alternating rounds
    from edd_sim.io import read_rgb
    from edd_sim.scene.render import Renderer
    from edd_sim.scene.scene_config import SceneConfig

    configs = [SceneConfig.from_dict(json.loads(Path(s).read_text())["config"]) for s in table["scene_path"]]
    h, w = read_rgb(table["image_path"].iloc[0]).shape[:2]

    with tempfile.TemporaryDirectory() as tmp:
        # first calls, timed apart: a fresh process's first image (imports, first decomposition) and first frame
        t = time.perf_counter()
        from viz.rerun_blueprint import dataset_blueprint, new_recording
        from viz.rerun_log import log_dataset

        rec = new_recording()
        rec.save(Path(tmp) / "first.rrd", default_blueprint=dataset_blueprint(a.strategy))
        log_dataset(table.head(1), rec, strategy=a.strategy)
        rec.flush()
        log_first = time.perf_counter() - t
        rec.disconnect()
        t = time.perf_counter()
        renderer = Renderer(w, h)
        renderer.render(configs[0])
        render_first = time.perf_counter() - t
        sizes = []

        def render():
            for config in configs:
                renderer.render(config)

        cpu = []  # CPU seconds of each logging round, all threads of this process (Rerun's encoder threads too)

        def log():
            path = Path(tmp) / f"bench{len(sizes)}.rrd"
            before = resource.getrusage(resource.RUSAGE_SELF)
            rec = new_recording()
            rec.save(path, default_blueprint=dataset_blueprint(a.strategy))
            log_dataset(table, rec, strategy=a.strategy)
            rec.flush()
            rec.disconnect()
            after = resource.getrusage(resource.RUSAGE_SELF)
            cpu.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
            sizes.append(path.stat().st_size)
            path.unlink()

        timings = alternate({"render": render, "log": log}, rounds=a.rounds)

        # where one logging round goes (one extra round, after the timed ones)
        from viz.rerun_log import scene_info

        t0 = time.perf_counter()
        rec = new_recording()
        rec.save(Path(tmp) / "split.rrd", default_blueprint=dataset_blueprint(a.strategy))
        t1 = time.perf_counter()
        log_dataset(table, rec, strategy=a.strategy)
        t2 = time.perf_counter()
        rec.flush()
        t3 = time.perf_counter()
        rec.disconnect()
        t4 = time.perf_counter()
        for row in table.to_dict("records"):  # what log_dataset reads before its first image (the decoy pools)
            scene_info(row)
        t5 = time.perf_counter()
        split = (f"set-up {1e3 * (t1 - t0):.0f} ms, log_dataset {1e3 * (t2 - t1):.0f} ms (of which about "
                 f"{1e3 * (t5 - t4):.0f} ms reading the sidecars for the pools), final flush {1e3 * (t3 - t2):.0f} ms, "
                 f"disconnect {1e3 * (t4 - t3):.0f} ms")
    print(f"\n{n} images at {w}x{h} (strategy {a.strategy})")
    print(timings.summary("img/s", n))
    ratios = [lg / r for lg, r in zip(timings.seconds["log"], timings.seconds["render"])]
    share = f"{statistics.median(ratios):.3f} (min {min(ratios):.3f}, max {max(ratios):.3f})"
    print(f"logging / rendering time per round: median {share} over {len(ratios)} rounds (aim <= 0.1)")
    cpu = cpu[-a.rounds:]  # the timed rounds (the first call was the warm-up)
    cpu_ms = 1e3 * statistics.median(cpu) / n
    cores = os.cpu_count() or 1
    print(f"logging CPU time: {cpu_ms:.1f} ms per image (all threads; median of {len(cpu)} rounds): spread over "
          f"{cores} cores at best {cpu_ms / cores:.1f} ms, {cpu_ms / cores / (1e3 * timings.median('render') / n):.3f} "
          "of rendering")
    print(f"one logging round: {split}")
    print(f"first logged image (fresh imports): {log_first:.2f} s (aim < 2 s); first frame: {render_first:.2f} s")
    print(f"recording: {sizes[-1] / 1e6:.1f} MB ({sizes[-1] / n / 1e3:.0f} KB/image); "
          f"peak memory {peak_memory_mib():.0f} MiB")
    record("bench_viz.py", f"logging {n} images ({w}×{h}) to an .rrd vs rendering them",
               f"logging / rendering {share} in steady state ({1e3 * timings.median('log') / n:.1f} vs "
               f"{1e3 * timings.median('render') / n:.1f} ms per image; logging CPU {cpu_ms:.1f} ms per image, all threads; "
               f"{sizes[-1] / n / 1e3:.0f} KB per image); "
               f"first logged image {log_first:.2f} s; {timings.load_text()}")


if __name__ == "__main__":
    main()
